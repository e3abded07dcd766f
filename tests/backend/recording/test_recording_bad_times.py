"""A recording whose times do not fit int64 is refused by name, never a traceback."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/: cli_errors

from cli_errors import assert_refused  # noqa: E402

from backend.core.schemas import sensors_msg, truth_msg  # noqa: E402
from backend.recording import Recording, RecordingError  # noqa: E402
from backend.recording.synthetic import synthetic_samples  # noqa: E402
from backend.recording.writer import Recorder  # noqa: E402
from backend.sources.replay import ReplaySource  # noqa: E402

TOO_BIG = 2**64 + 5  # a valid JSON integer, and a valid MCAP log time is what it is not


def write_overflowing(path: Path, *, topic: str = "/robot/sensors", n: int = 50) -> Path:
    """A finished run whose last ``topic`` message carries t_ns past int64."""
    samples = synthetic_samples(n)
    with Recorder(path, metadata={"course": "beach"}) as rec:
        for s in samples:
            rec.record_sample(s)
        last = samples[-1]
        if topic == "/robot/sensors":
            msg = sensors_msg(last.frame, "A").model_copy(update={"t_ns": TOO_BIG})
        else:
            assert last.truth is not None
            msg = truth_msg(last.truth).model_copy(update={"t_ns": TOO_BIG})  # type: ignore[assignment]
        rec.write(topic, msg, log_time_ns=n * 20_000_000)
    return path


@pytest.mark.parametrize("topic", ["/robot/sensors", "/robot/truth"])
def test_a_time_past_int64_names_the_file_and_the_message(tmp_path: Path, topic: str) -> None:
    path = write_overflowing(tmp_path / "big.mcap", topic=topic)
    with pytest.raises(RecordingError, match=rf"{path}: {topic} message 50 has t_ns {TOO_BIG}"):
        rec = Recording.open(path)
        rec.sensors()
        rec.truth()
    with pytest.raises(RecordingError, match="int64"):
        ReplaySource(path)


def test_replay_cli_refuses_it_in_one_line(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = write_overflowing(tmp_path / "big.mcap")
    assert_refused(["replay", str(path)], capsys, str(path), "/robot/sensors message 50",
                   "0..9223372036854775807")
