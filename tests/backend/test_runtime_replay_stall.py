"""A sensor stall during a replay is a gap in the recording: say so, and that nothing was
halted (a replay has no robot), instead of "safe halt commanded"."""

from __future__ import annotations

from pathlib import Path

from runtime_doubles import ListSink
from runtime_doubles import wait as wait_for

from backend.core.settings import Settings
from backend.live.runtime import Runtime
from backend.recording.synthetic import synthetic_samples
from backend.recording.writer import Recorder
from backend.sources.replay import ReplaySource


def test_a_stall_in_a_replayed_recording_says_where_and_that_nothing_halts(
        tmp_path: Path) -> None:
    path = tmp_path / "gap.mcap"
    # 30 frames (0 .. 0.58 s), then the recorded robot's sensors stalled: the next 30 frames
    # start at 3.10 s.
    samples = synthetic_samples(30) + synthetic_samples(30, t0_ns=3_100_000_000)
    with Recorder(path, metadata={"course": "test", "seed": 0}) as rec:
        for s in samples:
            rec.record_sample(s)
    settings = Settings(viser=False, rerun=False, record=False, stall_timeout_s=1.0,
                        state_rate_hz=50.0)
    sink = ListSink()
    rt = Runtime(settings, ReplaySource(path, speed=1.0), engine=None, token="t",
                 source_name="replay:gap.mcap", sinks=(sink,))
    with rt:
        wait_for(lambda: rt.stalled)
        (stall,) = [m for m in sink.of("/operator/event") if m.kind == "stall"]
        assert stall.message == ("sensor stall in the recording at t=0.58 s: it has no frame "
                                 "for 2.52 s (the recorded run's sensors stalled); replay goes "
                                 "on at t=3.10 s (nothing to halt)")
        assert "safe halt" not in stall.message
        assert stall.details["halt_commanded"] is False
        assert stall.details["recorded_gap_s"] == 2.52
        assert rt.state().stall_message == stall.message
        wait_for(lambda: sink.of("state")[-1].stall_message == stall.message)
        wait_for(lambda: rt.ended)
    assert [m.kind for m in sink.of("/operator/event")].count("stall_cleared") == 1
    assert rt.state().stall_message is None and rt.frames == 60
