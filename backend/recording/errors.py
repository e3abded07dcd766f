"""The recording package's narrow exception hierarchy.

Every error derives from ``RecordingError``, itself a ``SourceError``, so the command line
prints it as ``gaitwise: error: ...`` (exit 2) and the server turns it into a refusal rather
than a crash. Messages name the file, the problem and what would be accepted.
"""

from __future__ import annotations

from backend.core.errors import SourceError


class RecordingError(SourceError):
    """A recording cannot be read, written or converted."""


class NotMcapError(RecordingError):
    """The file is not an MCAP file at all (wrong magic bytes, empty, a directory)."""


class UnfinishedRecordingError(RecordingError):
    """The file was not closed cleanly (crash, kill -9, disk full): no summary or footer.

    ``gaitwise recover IN OUT`` rewrites its readable part into a valid file.
    """


class DamagedRecordingError(UnfinishedRecordingError):
    """Part of the file failed its checks (a bad chunk, bit rot) and was skipped.

    Like an unfinished file it is read only when asked (``allow_unfinished``); ``gaitwise
    recover IN OUT`` saves every readable part and reports the gaps.
    """


class MissingChannelError(RecordingError):
    """A channel the operation needs (e.g. /robot/sensors) is not in the recording."""


class MissingTopicError(RecordingError):
    """A ROS 2 bag lacks a required topic; the message lists the topics it does have."""


class OutputExistsError(RecordingError):
    """An output file exists already or is one of the inputs; nothing is ever replaced."""
