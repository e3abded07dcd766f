"""A recording that fails (disk full) is shown as failed, does not block a new one, and the
shutdown summary says what the file kept instead of "recording finished"."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from runtime_doubles import FakeEngine, FakeSource, FillableDisk, ListSink
from runtime_doubles import wait as wait_for

from backend.commands.serve import shutdown_lines
from backend.core.settings import Settings
from backend.live.runtime import Runtime
from backend.recording import Recording, recover


def make(**kw: Any) -> tuple[Runtime, ListSink]:
    settings = Settings(viser=False, rerun=False, record=False, stall_timeout_s=5.0,
                        state_rate_hz=50.0, **kw)
    sink = ListSink()
    rt = Runtime(settings, FakeSource(), engine=FakeEngine(), token="t", source_name="fake",
                 sinks=(sink,))
    return rt, sink


def failed_events(sink: ListSink) -> list[Any]:
    return [m for m in sink.of("/operator/event") if m.kind == "recording_failed"]


def test_disk_full_shows_the_recorder_failed_a_new_recording_starts_and_shutdown_says_so(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    disk = FillableDisk().install(monkeypatch)
    rt, sink = make()
    first = tmp_path / "first.mcap"
    rt.start_recording(first, {"course": "test", "seed": 0})
    with rt:
        recorder = rt.recorder_sink.recorder  # type: ignore[union-attr]
        wait_for(lambda: recorder.messages_kept > 0)  # one flush (1 s) reached the file
        disk.fill()
        # The recorder reports itself failed at once; the loop detaches it (recording None)
        # and tells the operator on its next turn: wait for that.
        wait_for(lambda: len(failed_events(sink)) == 1)
        state = rt.state()
        assert state.recorder is not None and state.recorder.status == "failed"
        assert state.recording is None and state.recorder is not None
        assert state.recorder.path == str(first)
        assert state.recorder.reason is not None and "ENOSPC" in state.recorder.reason
        assert "No space left on device" in state.recorder.reason
        kept = state.recorder.messages_kept
        assert 0 < kept <= state.recorder.messages
        assert state.recorder.kept_until_s is not None and state.recorder.kept_until_s > 0
        (event,) = failed_events(sink)
        assert event.severity == "error" and str(first) in event.message
        assert f"{kept} messages up to" in event.message
        # The published state shows it too (the console), and nothing refuses a new start.
        wait_for(lambda: sink.of("state")[-1].recorder.status == "failed")
        disk.full = False  # space freed (or another folder)
        second = tmp_path / "second.mcap"
        rt.start_recording(second, {"course": "test", "seed": 0})
        state = rt.state()
        assert state.recording == "second.mcap"
        assert state.recorder is not None and state.recorder.status == "recording"
        wait_for(lambda: rt.recorder_sink.recorder.message_count > 100)  # type: ignore[union-attr]
    lines = shutdown_lines(rt)
    # The loop's write or the recorder's flush thread, whichever meets the full disk first.
    assert re.match(rf"recording {re.escape(str(first))} failed: (write|flush) failed: No "
                    rf"space left on device \(ENOSPC\); {kept} messages up to ", lines[0]), lines[0]
    assert lines[1].startswith(f"recording finished: {second}")
    assert not any("finished" in line and str(first) in line for line in lines)
    # What the line promises is what a recover gets back.
    report = recover(first, tmp_path / "fixed.mcap")
    assert report.messages == kept
    assert Recording.open(second).topics["/robot/sensors"] > 10


def test_a_recording_that_cannot_be_finished_at_shutdown_is_reported_failed(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    disk = FillableDisk().install(monkeypatch)
    rt, sink = make()
    path = tmp_path / "run.mcap"
    rt.start_recording(path, {"course": "test", "seed": 0})
    with rt:
        wait_for(lambda: rt.recorder_sink.recorder.messages_kept > 0)  # type: ignore[union-attr]
        # Filled between two flushes: the stop's finish is the write that fails.
        disk.fill()
    (line,) = shutdown_lines(rt)
    # Usually the stop's finish; on a loaded machine the flush thread may get there first.
    assert re.match(rf"recording {re.escape(str(path))} failed: (cannot finish the recording|"
                    r"flush failed): No space", line), line
    assert "messages up to" in line and "gaitwise recover" in line
