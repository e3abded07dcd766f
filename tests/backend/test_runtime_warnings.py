"""Bug 8 (issue 12): a warning is news. A HALT's cut cycle is not a sensor fault; a gait
without a classifier is said once; an armed wave switch with no waves says so and expires."""

from __future__ import annotations

from collections import deque
from typing import Any

from runtime_doubles import FakeEngine, FakeSource, wait, wave
from test_runtime import TOKEN, events, lease, make

from pipeline.events import PacketClassified, PipelineWarning
from pipeline.gaits import get_gait


class ScriptedEngine(FakeEngine):
    """FakeEngine plus events a test queues for the next step (as the real engine's)."""

    def __init__(self) -> None:
        super().__init__(every=10_000)
        self.queued: deque[list[Any]] = deque()

    def step(self, frame: Any, gait: Any) -> list[Any]:
        out = super().step(frame, gait)
        if self.queued:
            out = out + [e if not callable(e) else e(frame.t_ns) for e in self.queued.popleft()]
        return out


def stalled(t_ns: int) -> PipelineWarning:
    return PipelineWarning(t_ns=t_ns, code="stalled",
                           message="packet dropped: the reference leg stopped turning")


def no_classifier(t_ns: int) -> PipelineWarning:
    return PipelineWarning(t_ns=t_ns, code="no_classifier", message="packet dropped: no "
                           "classifier was trained for this gait (gait 'A')")


def usable(t_ns: int) -> PacketClassified:
    return PacketClassified(t_ns=t_ns, cycle_index=0, gait="A", t_start_ns=t_ns - 1,
                            features=(0.0,), posteriors={"tile": 1.0}, label="tile")


def _warned(sink: Any, code: str) -> list[Any]:
    return [m for m in events(sink, "pipeline_warning") if m.details.get("code") == code]


def _run(engine: ScriptedEngine, batch: list[Any]) -> None:
    engine.queued.append(batch)
    wait(lambda: not engine.queued)


def test_the_cycle_cut_by_a_halt_is_not_warned_after_resume() -> None:
    engine = ScriptedEngine()
    rt, source, _, sink = make(FakeSource(period_s=0.002), engine)
    with rt:
        wait(lambda: rt.frames > 5)
        lease_id = lease(rt)
        c = rt.control
        c.execute("halt", c.modes.halt, token=TOKEN, lease_id=lease_id, needs_lease=False)
        c.execute("resume", c.modes.resume, token=TOKEN, lease_id=lease_id)
        _run(engine, [stalled])  # the packet spanning the halt closes after the resume
        assert _warned(sink, "stalled") == []
        _run(engine, [usable])  # walking again: a later stall is a real one
        _run(engine, [stalled])
        wait(lambda: len(_warned(sink, "stalled")) == 1)
    assert rt._warnings.halt_cut == 1


def test_a_stall_without_a_halt_is_still_warned() -> None:
    engine = ScriptedEngine()
    rt, _, _, sink = make(FakeSource(period_s=0.002), engine)
    with rt:
        wait(lambda: rt.frames > 5)
        _run(engine, [stalled])
        wait(lambda: len(_warned(sink, "stalled")) == 1)


def test_a_gait_without_a_classifier_is_warned_once_until_the_gait_changes() -> None:
    engine = ScriptedEngine()
    rt, source, _, sink = make(FakeSource(period_s=0.002), engine)
    with rt:
        wait(lambda: rt.frames > 5)
        for _ in range(5):  # one a leg cycle, for as long as the robot walks that gait
            _run(engine, [no_classifier])
        wait(lambda: len(_warned(sink, "no_classifier")) == 1)
        (first,) = _warned(sink, "no_classifier")
        assert "said once" in first.message
        source.command_gait(get_gait("B"))
        n = rt.frames
        wait(lambda: rt.frames > n + 3)
        source.command_gait(get_gait("A"))
        n = rt.frames
        wait(lambda: rt.frames > n + 3)
        _run(engine, [no_classifier])
        wait(lambda: len(_warned(sink, "no_classifier")) == 2)
    assert rt._warnings.repeats == 4


def _arm(rt: Any, lease_id: str) -> None:
    c = rt.control
    c.execute("arm_wave_switch", lambda: c.modes.arm_wave_switch(
        "swim", confirm=True, operator="alice", reason="drill"), token=TOKEN, lease_id=lease_id)


def test_an_armed_switch_in_waves_counts_down_to_the_next_trough() -> None:
    source = FakeSource(period_s=0.002, heave=wave(period_s=2.0))
    rt, _, _, sink = make(source, ScriptedEngine())
    with rt:
        wait(lambda: len(rt._troughs) >= 3)  # two periods seen
        lease_id = lease(rt)
        assert rt.state().wave_switch_eta_s is None  # only while armed
        source.stall()  # no trough can fire the switch while the state is read
        _arm(rt, lease_id)
        eta = rt.state().wave_switch_eta_s
        assert eta is not None and 0 < eta <= 2.0 + 0.05
        assert events(sink, "wave_switch_no_waves") == []
        source.unstall()


def test_arming_on_land_tells_the_operator_no_waves_are_detected() -> None:
    rt, _, _, sink = make(FakeSource(period_s=0.002), ScriptedEngine())
    with rt:
        wait(lambda: rt.frames > 20)
        _arm(rt, lease(rt))
        (told,) = events(sink, "wave_switch_no_waves")
        assert "but no waves detected" in told.message
        assert rt.state().wave_switch_eta_s is None
