"""The runtime loop: fan-out to sinks, failing sinks dropped, stall -> safe halt -> resume,
auto decisions and overrides reaching source and engine, wave-timed switch, clean stop."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from runtime_doubles import (
    SAMPLE_GAITS,
    SAMPLE_RUN,
    FakeEngine,
    FakeSource,
    ListSink,
    TruthBank,
    wave,
)
from runtime_doubles import wait as wait_for

from backend.core.settings import Settings
from backend.live.control import CommandRefused
from backend.live.runtime import Runtime
from backend.live.sinks import STATE_TOPIC

TOKEN = "t0k"


def settings(**kw: Any) -> Settings:
    # A stall takes a second without frames: long enough that a loaded machine starving the
    # reader thread is not taken for one (tests count the stall alerts exactly).
    base = {"viser": False, "rerun": False, "record": False, "stall_timeout_s": 1.0,
            "state_rate_hz": 50.0}
    return Settings(**{**base, **kw})


def make(source: FakeSource | None = None, engine: FakeEngine | None = None,
         **kw: Any) -> tuple[Runtime, FakeSource, FakeEngine, ListSink]:
    source = source or FakeSource()
    engine = engine or FakeEngine()
    sink = ListSink()
    rt = Runtime(settings(**kw), source, engine=engine, token=TOKEN, source_name="fake",
                 sinks=(sink,))
    return rt, source, engine, sink


def lease(rt: Runtime) -> str:
    c = rt.control
    _, lease_ = c.execute("lease", lambda: c.take_lease("alice", lease_id=None, force=False,
                                                        reason=""),
                          token=TOKEN, lease_id=None, needs_lease=False)
    return lease_.lease_id


def events(sink: ListSink, kind: str) -> list[Any]:
    return [m for m in sink.of("/operator/event") if m.kind == kind]


def test_every_frame_and_event_reaches_the_sinks_in_order() -> None:
    rt, source, engine, sink = make(FakeSource(n=60, period_s=0.001))
    with rt:
        wait_for(lambda: rt.ended)
    sensors = sink.of("/robot/sensors")
    assert len(sensors) == 60 and [m.t_ns for m in sensors] == sorted(m.t_ns for m in sensors)
    assert len(sink.of("/robot/truth")) == 60 and len(sink.of("/power")) == 60
    assert len(sink.of("/pipeline/terrain")) == 6 and len(sink.of("/pipeline/gait")) == 6
    assert sink.of(STATE_TOPIC), "state is published"
    assert events(sink, "source_ended")
    assert sink.closed and source.exited
    state = rt.state()
    assert state.running is False and state.frames == 60 and state.terrain == "concrete"


class Boom:
    """Raises OSError on the calls ``fails(n)`` picks."""

    def __init__(self, name: str, fails: Any) -> None:
        self.name = name
        self.fails = fails
        self.calls = 0
        self.closed = False

    def handle(self, topic: str, msg: Any, t_ns: int) -> None:
        self.calls += 1
        if self.fails(self.calls):
            raise OSError("disk on fire")

    def close(self) -> None:
        self.closed = True


def test_a_sink_failing_on_one_message_skips_it_is_reported_once_and_stays() -> None:
    boom = Boom("boom", lambda n: n == 5)
    rt, source, engine, sink = make()
    rt.add_sink(boom)
    with rt:
        wait_for(lambda: events(sink, "sink_skipped"))
        wait_for(lambda: boom.calls > 100)
        assert boom in rt.sinks
    assert not events(sink, "sink_failed")
    (skipped,) = events(sink, "sink_skipped")
    assert skipped.severity == "warning" and "boom" in skipped.message
    assert "disk on fire" in skipped.message and rt.sink_failures["boom"].failed == 1


def test_a_sink_that_always_fails_is_reported_and_dropped_and_the_loop_goes_on() -> None:
    boom = Boom("boom", lambda n: True)
    rt, source, engine, sink = make()
    rt.add_sink(boom)
    with rt:
        wait_for(lambda: events(sink, "sink_failed"))  # after BROKEN_AFTER_S of failures
        frames = rt.frames
        wait_for(lambda: rt.frames > frames + 20)
    assert boom.closed and boom not in rt.sinks
    (failed,) = events(sink, "sink_failed")
    assert failed.severity == "error" and "boom" in failed.message
    assert failed.details["failed"] == boom.calls >= 20
    assert rt.dropped_sinks == [{"name": "boom", "failed": boom.calls,
                                 "error": "OSError: disk on fire"}]


def test_a_pipeline_error_is_reported_and_the_loop_goes_on() -> None:
    engine = FakeEngine()
    engine.fail_at = 3
    rt, source, engine, sink = make(engine=engine)
    with rt:
        wait_for(lambda: events(sink, "runtime_error"))
        wait_for(lambda: engine.steps > 30)


def test_sensor_stall_halts_the_robot_alerts_and_resumes_when_frames_return() -> None:
    rt, source, engine, sink = make()
    with rt:
        wait_for(lambda: rt.frames > 10)
        source.stall()
        wait_for(lambda: rt.stalled)
        assert source.halts == 1 and source.resumes == 0
        (alert,) = events(sink, "stall")
        assert alert.severity == "error" and alert.details["halt_commanded"]
        n_states = len(sink.of(STATE_TOPIC))
        wait_for(lambda: len(sink.of(STATE_TOPIC)) > n_states + 3)  # state goes on
        assert rt.state().stalled is True
        assert sink.of(STATE_TOPIC)[-1].stalled is True
        source.unstall()
        wait_for(lambda: not rt.stalled)
        assert source.resumes == 1
        assert events(sink, "stall_cleared")
        wait_for(lambda: sink.of(STATE_TOPIC)[-1].stalled is False)


def test_after_a_stall_an_operator_halt_stays_in_force() -> None:
    rt, source, engine, sink = make()
    with rt:
        wait_for(lambda: rt.frames > 5)
        rt.control.execute("halt", rt.control.modes.halt, token=TOKEN, lease_id=None,
                           needs_lease=False)
        source.stall()
        wait_for(lambda: rt.stalled)
        source.unstall()
        wait_for(lambda: not rt.stalled)
    assert source.resumes == 0 and rt.control.control == "halted"


def test_auto_decisions_reach_source_and_engine_and_overrides_win() -> None:
    rt, source, engine, sink = make(engine=FakeEngine("grass"))
    with rt:
        wait_for(lambda: source.commands == ["B"])
        assert rt.current_gait() == "B"
        wait_for(lambda: "B:command" in engine.set_gaits)
        assert engine.auto is True
        lid = lease(rt)
        rt.control.execute("override", lambda: rt.control.modes.override(
            "C", expires_s=None, confirm=False), token=TOKEN, lease_id=lid)
        wait_for(lambda: "C:operator" in engine.set_gaits)
        assert engine.auto is False
        engine.terrain = "wet_sand"  # the pipeline now wants D, but the operator holds C
        steps = engine.steps
        wait_for(lambda: engine.steps > steps + 30)
        assert source.commands == ["B", "C"] and rt.state().auto_gait == "D"
        rt.control.execute("auto", rt.control.modes.to_auto, token=TOKEN, lease_id=lid)
        wait_for(lambda: source.commands[-1] == "D")


def test_armed_surf_entry_fires_at_a_wave_trough() -> None:
    source = FakeSource(terrain="surf", heave=wave(period_s=2.0, amplitude_m=0.5),
                        period_s=0.002)
    rt, source, engine, sink = make(source, FakeEngine("surf"))
    with rt:
        wait_for(lambda: rt.terrain_estimate() == "surf")
        lid = lease(rt)
        rt.control.execute("override", lambda: rt.control.modes.override(
            "A", expires_s=None, confirm=False), token=TOKEN, lease_id=lid)
        rt.control.execute("arm_wave_switch", lambda: rt.control.modes.arm_wave_switch(
            "swim", confirm=False, operator="alice", reason="surf entry"),
            token=TOKEN, lease_id=lid)
        assert rt.state().wave_switch_armed == "swim:swim"
        wait_for(lambda: rt.current_gait() == "swim")
    fired = [m for m in sink.of("/operator/command") if m.command == "mode"]
    assert fired and fired[-1].args["armed"] and fired[-1].operator == "alice"
    # When the switch fired: the audit is stamped with the frame it fired on (the latest
    # sensor frame when the test sees the new gait can be frames later on a busy machine).
    t_switch = fired[-1].t_ns / 1e9
    # The switch came near a trough of 0.5 sin(pi t): t = 1.5 + 2k (within 0.3 s).
    assert abs(((t_switch - 1.5) % 2.0 + 1.0) % 2.0 - 1.0) < 0.3


def test_stop_finishes_the_recording_with_the_audit_trail(tmp_path: Path) -> None:
    from backend.recording.catalogue import describe
    from backend.recording.reader import Recording

    rt, source, engine, sink = make()
    path = tmp_path / "run.mcap"
    rt.start_recording(path, {"course": "test", "seed": 1})
    with rt:
        wait_for(lambda: rt.frames > 20)
        rt.control.execute("halt", rt.control.modes.halt, token=TOKEN, lease_id=None,
                           needs_lease=False, reason="test halt")
        with pytest.raises(CommandRefused):
            rt.control.execute("auto", rt.control.modes.to_auto, token="wrong", lease_id=None)
    info = describe(path)
    assert info.status == "ok" and info.channels["/robot/sensors"] > 20
    recording = Recording.open(path)
    commands = recording.messages("/operator/command")
    assert [(c["command"], c["accepted"]) for c in commands] == [("halt", True)]
    # A command refused for its token is recorded too, apart from the operator's commands.
    refused = recording.messages("/operator/refused")
    assert [(c["command"], c["operator"], c["http_status"]) for c in refused] == [
        ("auto", "unauthenticated", 401)]


def _sample_replay_engine() -> Any:
    from backend.recording.reader import Recording
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation

    bank = TruthBank(Recording.open(SAMPLE_RUN, topics=("/robot/truth",)).truth(),
                     gaits=SAMPLE_GAITS)
    return GaitAdaptation(bank, PipelineConfig(), initial_gait="A")


def test_replay_seek_rebuilds_the_engine_of_a_straight_run_and_goes_on_from_there() -> None:
    """Seek forward, back, and to a point after the B -> C switch: the engine, the state's
    terrain and auto gait, and every estimate after the seek are those of a straight run."""
    from backend.replay.rewind import PipelineRewinder
    from backend.sources.replay import ReplaySource

    source = ReplaySource(SAMPLE_RUN, speed=None)
    k = 1500
    straight = PipelineRewinder(source.track, _sample_replay_engine())
    straight.run(0, k)
    expected = straight.engine
    expected_state = (expected.current_gait, expected.last_estimate, expected.last_decision,
                      expected.dropped)
    terrain = expected.last_estimate.terrain
    auto_gait = expected.last_decision.explanation.wanted_gait
    expected_next = [(e.t_ns, e.terrain) for e in straight.run(k, len(source.track))
                     if type(e).__name__ == "TerrainEstimate"]

    sink = ListSink()
    rt = Runtime(settings(), source, engine=_sample_replay_engine(), token=TOKEN,
                 source_name="replay", sinks=(sink,))
    source.pause()
    with rt:
        t_k = int(source.track.block.t_ns[k]) - source.start_ns
        assert rt.seek_replay(4000 * 20_000_000) == 4000
        assert rt.seek_replay(t_k) == k  # back, from a snapshot the first seek took
        engine = rt.engine
        assert (engine.current_gait, engine.last_estimate, engine.last_decision,
                engine.dropped) == expected_state
        assert rt.terrain_estimate() == terrain and rt.state().terrain == terrain
        assert rt.auto_gait() == auto_gait
        source.resume()
        wait_for(lambda: rt.ended)
    got = [(m.t_ns, m.terrain) for m in sink.of("/pipeline/terrain")]
    assert got == expected_next and len(got) > 50
    sensors = [m.t_ns for m in sink.of("/robot/sensors")]
    assert sensors == source.track.block.t_ns[k:].tolist()  # not one frame lost


def test_now_never_steps_back_for_a_late_frame_but_follows_a_seek_back() -> None:
    # Extrapolating past a late frame overshoots the next frame's stamp; clients drop their
    # plots when the state's time goes back, so now_ns holds until the frames catch up.
    clock = [0]
    rt = Runtime(settings(), FakeSource(), engine=FakeEngine(), token=TOKEN,
                 source_name="fake", clock=lambda: clock[0])
    rt._last_t_ns, rt._last_frame_mono = 1_000_000_000, 0
    clock[0] = 60_000_000                                   # 60 ms without a frame
    assert rt.now_ns() == 1_060_000_000
    rt._last_t_ns, rt._last_frame_mono = 1_020_000_000, clock[0]   # the late frame
    assert rt.now_ns() == 1_060_000_000                     # held, not 1.020 s
    clock[0] += 50_000_000
    assert rt.now_ns() == 1_070_000_000                     # moves on once past it
    rt._last_t_ns, rt._last_frame_mono = 10_000_000, clock[0]      # a run 1 s back: follow
    assert rt.now_ns() == 10_000_000


def test_every_event_gets_one_id_that_every_sink_and_the_log_share() -> None:
    # Two events alike while the clock holds (one t_ns): a console tells them apart, and
    # knows each one again in GET /history, GET /log and on /ws, by event_id alone.
    clock = [0]
    sink = ListSink()
    rt = Runtime(settings(), FakeSource(), engine=FakeEngine(), token=TOKEN,
                 source_name="fake", sinks=(sink,), clock=lambda: clock[0])
    rt._last_t_ns, rt._last_frame_mono = 1_000_000_000, 0
    for _ in range(2):
        rt.notify("sink_skipped", "warning", "sink x could not take a message", {})
    sent = events(sink, "sink_skipped")
    assert [e.t_ns for e in sent] == [1_000_000_000] * 2
    ids = [e.event_id for e in sent]
    assert all(ids) and len(set(ids)) == 2, ids
    logged = [r["data"]["event_id"] for r in rt.logbook.records(limit=10)
              if r["type"] == "event"]
    history = [json.loads(t)["data"]["event_id"] for t in rt.history.since(60)
               if json.loads(t)["type"] == "event"]
    assert logged == ids and history == ids
    other = Runtime(settings(), FakeSource(), engine=FakeEngine(), token=TOKEN,
                    source_name="fake", sinks=(ListSink(),), clock=lambda: clock[0])
    other.notify("sink_skipped", "warning", "sink x could not take a message", {})
    assert other.logbook.records(limit=1)[0]["data"]["event_id"] not in ids  # a restart


def test_the_state_says_what_the_source_logs_and_follows_a_switch(tmp_path: Path) -> None:
    """``sensors``: the simulator's (and the live link's) 13 packet rows; a replay's by its
    robot profile, so an IMU-only robot's log says it has no leg angles (the console then
    greys what needs a leg phase); an old CSV import that does not say: None."""
    from backend.recording.synthetic import synthetic_samples
    from backend.recording.writer import Recorder
    from backend.sources.replay import ReplaySource
    from pipeline.packets import SENSOR_NAMES

    imu = ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]
    rt, _, _, _ = make()
    assert rt.state().sensors == list(SENSOR_NAMES)  # not a recording: all of them
    with Recorder(tmp_path / "imu.mcap", metadata={"source": "csv", "sensors": imu}) as rec, \
            Recorder(tmp_path / "old.mcap", metadata={"source": "csv"}) as old:
        for s in synthetic_samples(200):
            rec.record_sample(s)
            old.record_sample(s)
    with rt:
        rt.switch_source(ReplaySource(SAMPLE_RUN, speed=None), source_name="replay:sample")
        assert rt.state().sensors == list(SENSOR_NAMES)
        rt.switch_source(ReplaySource(tmp_path / "imu.mcap", speed=None),
                         source_name="replay:imu")
        assert rt.state().sensors == imu  # the order of SENSOR_NAMES, six IMU axes
        rt.switch_source(ReplaySource(tmp_path / "old.mcap", speed=None),
                         source_name="replay:old")
        assert rt.state().sensors is None


def test_the_loop_deadline_is_the_sources_frame_period() -> None:
    """A live link on a 100 Hz grid (``link.grid_hz``) has a 10 ms deadline per frame: a
    frame handled in 15 ms is a miss there, not on 50 Hz frames."""
    from backend.live.fanout import LoopStats
    from backend.sources.robot import RobotSource
    from backend.sources.robot_profile import RobotProfile

    p = RobotProfile()
    fast = RobotSource(p.model_copy(update={"link": p.link.model_copy(
        update={"grid_hz": 100.0})}))
    assert fast.frame_period_ns == 10_000_000
    assert RobotSource(p).frame_period_ns == 20_000_000
    # and it holds 10 s of frames for a consumer that fell behind, as the 50 Hz link does
    assert (fast._queue_max, RobotSource(p)._queue_max) == (1000, 500)

    class FastSource(FakeSource):
        frame_period_ns = 10_000_000

    rt, _, _, _ = make(FastSource())
    stats = rt.loop_stats
    assert stats.period_ns == 10_000_000 and stats.summary()["frame_period_ms"] == 10.0
    stats.add(15_000_000)
    assert stats.deadline_misses == 1
    fifty = LoopStats()
    fifty.add(15_000_000)
    assert fifty.deadline_misses == 0 and fifty.summary()["frame_period_ms"] == 20.0
    with rt:  # a switch to a 50 Hz source puts the deadline back
        rt.switch_source(FakeSource(), source_name="fake")
        assert rt.loop_stats.period_ns == 20_000_000


def test_a_decision_of_the_pipeline_a_switch_replaced_is_not_applied_to_the_new_run() -> None:
    """The loop applies a sample's gait decision after the engine lock is released; a
    source switch in between (a replay loaded) made it command the new run with the old
    pipeline's gait (seen as a gait marker at 0 s of a replay just loaded). The switch is
    made in that window (the loop's latency count, between the two locks): deterministic."""
    from backend.live.fanout import LoopStats

    old_source, new_source = FakeSource(), FakeSource()
    engine = FakeEngine("wet_sand", every=1)  # the old run's pipeline wants D on every step
    rt, _, _, _ = make(old_source, engine)

    class SwitchOnce(LoopStats):
        def add(self, latency_ns: int) -> None:
            super().add(latency_ns)
            if rt.source_name == "fake":
                engine.terrain = "concrete"  # the new run's pipeline wants what it walks (A)
                rt.switch_source(new_source, source_name="new")

    rt.loop_stats = SwitchOnce()
    with rt:
        wait_for(lambda: rt.source_name == "new" and new_source.produced > 30
                 and engine.steps > 20)
    assert new_source.commands == []  # D, the replaced pipeline's, never reached it
    assert old_source.commands == [] and rt.current_gait() == "A"
