"""Crash safety: kill -9 loses at most the last second; a full disk never stops the loop."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from backend.core.schemas import PowerMsg
from backend.recording import Recorder, Recording, recover
from backend.recording.scan import scan
from backend.recording.synthetic import synthetic_samples, write_run

ROOT = Path(__file__).resolve().parents[3]

_CHILD = textwrap.dedent("""
    import sys, time
    from backend.recording import Recorder
    from backend.recording.synthetic import synthetic_samples
    path = sys.argv[1]
    samples = synthetic_samples(2000)
    now_s = [0.0]
    start = time.monotonic()
    # The recorder's flush clock is the log time of the sample being written, so what is on
    # disk at the kill depends on what was written, not on how the scheduler treated us.
    with Recorder(path, metadata={"course": "beach", "seed": 0}, flush_interval_s=1.0,
                  clock=lambda: now_s[0]) as rec:
        for s in samples:
            # Paced at 50 Hz of wall time only so that the parent kills us mid-run.
            due = start + s.frame.t_ns / 1e9
            time.sleep(max(0.0, due - time.monotonic()))
            now_s[0] = s.frame.t_ns / 1e9
            rec.record_sample(s)
            print(s.frame.t_ns, flush=True)
""")


@pytest.mark.slow
def test_kill_9_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], cwd=ROOT,
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    seen: list[int] = []  # t_ns the child reported written
    try:
        for line in child.stdout:
            seen.append(int(line))
            if seen[-1] >= 2_700_000_000:  # 2.7 s written: at least two flushes behind us
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    with pytest.raises(Exception, match="recover"):
        Recording.open(path)
    report = recover(path, tmp_path / "fixed.mcap")
    assert report.messages > 0 and report.end_ns is not None
    # A write flushes once a second of the recorder's clock (here log time) has passed since
    # the last flush, so at most the last second (plus the frame that triggers the flush) of
    # what the child reported written can be lost.
    assert report.end_ns >= seen[-1] - 1_000_000_000 - 20_000_000, (seen[-1], report.end_ns)
    assert report.end_ns >= 1_000_000_000  # at least one flush really reached the file
    fixed = Recording.open(tmp_path / "fixed.mcap")
    assert len(fixed.sensors()) == report.channels["/robot/sensors"]
    assert fixed.metadata["course"] == "beach"


class FullDisk:
    """A binary file that accepts ``capacity`` bytes, then fails like a full disk."""

    def __init__(self, path: Path, capacity: int) -> None:
        self.f = open(path, "wb", buffering=0)  # noqa: SIM115
        self.capacity = capacity
        self.written = 0

    def write(self, data: bytes) -> int:
        room = self.capacity - self.written
        if room <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = self.f.write(bytes(data[:room]))
        self.written += n
        return n

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self.f.fileno()

    def close(self) -> None:
        self.f.close()


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_full_disk_reports_once_stops_writing_and_keeps_what_was_written(
        tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    errors: list[str] = []
    clock = FakeClock()
    rec = Recorder(path, metadata={"course": "beach"}, on_error=errors.append,
                   opener=lambda p: FullDisk(p, 60_000), clock=clock)  # type: ignore[arg-type,return-value]
    rec.open()
    results = []
    for i, s in enumerate(synthetic_samples(3000)):
        clock.t = i * 0.02  # 50 Hz: a flush every 50 frames
        rec.record_sample(s)  # must never raise
        results.append(rec.write("/power", PowerMsg(t_ns=s.frame.t_ns, battery_v=12,
                                                    battery_a=1, power_w=12, energy_j=0,
                                                    distance_m=0)))
    rec.close()  # must not raise either
    assert len(errors) == 1 and rec.error == errors[0]
    assert "No space left on device" in errors[0] and "ENOSPC" in errors[0]
    assert "gaitwise recover" in errors[0]
    assert results[0] and not results[-1] and not rec.ok
    assert path.stat().st_size == 60_000
    report = recover(path, tmp_path / "fixed.mcap")
    # Every chunk pushed before the disk filled is intact.
    assert report.messages > 0
    fixed = Recording.open(tmp_path / "fixed.mcap")
    assert fixed.topics["/robot/sensors"] == report.channels["/robot/sensors"]


def test_unwritable_folder_reports_an_error_instead_of_raising(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    errors: list[str] = []
    with Recorder(blocker / "sub" / "run.mcap", metadata={}, on_error=errors.append) as rec:
        assert not rec.ok
        assert rec.write("/power", PowerMsg(t_ns=0, battery_v=1, battery_a=1, power_w=1,
                                            energy_j=0, distance_m=0)) is False
    assert len(errors) == 1 and "cannot create the recording" in errors[0]


def test_flush_interval_puts_messages_on_disk_while_running(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    clock = FakeClock()
    rec = Recorder(path, metadata={}, clock=clock, flush_interval_s=1.0)
    rec.open()
    samples = synthetic_samples(200)
    for i, s in enumerate(samples[:120]):
        clock.t = i * 0.02
        rec.record_sample(s)
    # 2.38 s of data: flushed at 1.0 s and 2.0 s; what is on disk now is recoverable.
    report = recover(path, tmp_path / "mid.mcap")
    assert report.end_ns is not None
    assert 2_000_000_000 - 40_000_000 <= report.end_ns <= 2_400_000_000
    rec.close()
    assert len(Recording.open(path).sensors()) == 120


def test_on_error_callback_that_raises_does_not_escape(tmp_path: Path) -> None:
    def boom(msg: str) -> None:
        raise RuntimeError("callback broken")

    rec = Recorder(tmp_path / "x.mcap", metadata={}, on_error=boom,
                   opener=lambda p: FullDisk(p, 10))  # type: ignore[arg-type,return-value]
    rec.open()
    assert rec.error is not None
    rec.close()


def test_fsync_option_writes_a_valid_file(tmp_path: Path) -> None:
    write_run(tmp_path / "f.mcap", n=100, fsync=True)
    assert len(Recording.open(tmp_path / "f.mcap").sensors()) == 100


def test_a_recorder_that_is_closed_twice_or_never_written_is_valid(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "empty.mcap", metadata={"course": "x"})
    with rec:
        pass
    rec.close()
    r = Recording.open(tmp_path / "empty.mcap")
    assert r.complete and r.topics == {} and r.metadata["course"] == "x"


def test_messages_reach_the_file_even_when_writes_stop(tmp_path: Path) -> None:
    """A stalled source or a paused replay writes nothing; the background flush still runs."""
    path = tmp_path / "idle.mcap"
    with Recorder(path, metadata={}, flush_interval_s=0.2) as rec:
        for s in synthetic_samples(10):
            rec.record_sample(s)
        deadline = time.monotonic() + 20.0  # generous: a busy machine may delay the thread
        while time.monotonic() < deadline:
            on_disk = scan(path.read_bytes()).message_count
            if on_disk == 20:
                break
            time.sleep(0.05)
        assert on_disk == 20  # on disk while the recorder is still open
