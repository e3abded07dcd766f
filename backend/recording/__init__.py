"""MCAP recordings: crash-safe writer, fast reader, recover, catalogue."""

from backend.recording.catalogue import RecordingInfo, describe, list_recordings
from backend.recording.errors import (
    DamagedRecordingError,
    MissingChannelError,
    MissingTopicError,
    NotMcapError,
    OutputExistsError,
    RecordingError,
    UnfinishedRecordingError,
)
from backend.recording.reader import Recording, SensorTrack
from backend.recording.recover import RecoverReport, recover
from backend.recording.writer import Recorder, recording_path

__all__ = [
    "DamagedRecordingError", "MissingChannelError", "MissingTopicError", "NotMcapError",
    "OutputExistsError", "Recorder", "Recording", "RecordingError", "RecordingInfo",
    "RecoverReport", "SensorTrack", "UnfinishedRecordingError", "describe", "list_recordings",
    "recording_path", "recover",
]
