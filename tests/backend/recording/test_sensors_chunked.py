"""``Recording.sensors`` decodes the channel a chunk at a time (the decoded dicts are the
reader's largest cost): the same track as decoding it whole, and errors still name the
message by its place in the channel."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

sys.path.insert(0, str(Path(__file__).resolve().parent))  # this folder: the bad-times writer

from test_recording_bad_times import write_overflowing  # noqa: E402

from backend.recording import Recording, RecordingError, reader  # noqa: E402
from backend.recording.reader import sensors_from_dicts  # noqa: E402
from backend.recording.synthetic import synthetic_samples  # noqa: E402
from backend.recording.writer import Recorder  # noqa: E402


@pytest.mark.parametrize("chunk", [1, 7, 50, 10_000])
def test_chunked_track_is_the_whole_channels(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             chunk: int) -> None:
    samples = synthetic_samples(50)
    path = tmp_path / "run.mcap"
    with Recorder(path, metadata={"course": "beach"}) as rec:
        for i, s in enumerate(samples):
            if i == 20:  # a frame back in time: dropped, and counted
                rec.record_sample(samples[3])
            rec.record_sample(s)
    whole = sensors_from_dicts(Recording.open(path).messages("/robot/sensors"))
    monkeypatch.setattr(reader, "SENSOR_CHUNK", chunk)
    got = Recording.open(path).sensors()
    assert len(got) == len(whole) == 50 and got.file_frames == whole.file_frames == 51
    assert got.gaits == whole.gaits and got.problems == whole.problems
    for name in ("t_ns", "leg_angle_rad", "motor_current_a", "accel_mps2", "gyro_radps",
                 "battery_v", "battery_a"):
        np.testing.assert_array_equal(getattr(got.block, name), getattr(whole.block, name))
    # messages() decoded first: sensors() reads those, the same track
    rec = Recording.open(path)
    rec.messages("/robot/sensors")
    assert rec.sensors().gaits == whole.gaits


@pytest.mark.parametrize("chunk", [7, 10_000])
def test_errors_name_the_message_in_the_channel_not_in_the_chunk(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
    monkeypatch.setattr(reader, "SENSOR_CHUNK", chunk)
    path = write_overflowing(tmp_path / "big.mcap")  # message 50's t_ns past int64
    with pytest.raises(RecordingError, match=r"/robot/sensors message 50 has t_ns"):
        Recording.open(path).sensors()
    bad = tmp_path / "bad.mcap"
    with open(bad, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/robot/sensors", "json", 0)
        good = Recording.open(path).raw("/robot/sensors").payload
        for i in range(9):
            w.add_message(ch, i, b"{not json" if i == 8 else good[i], i)
        w.finish()
    with pytest.raises(RecordingError, match="message 8 on /robot/sensors is not valid JSON"):
        Recording.open(bad).sensors()
