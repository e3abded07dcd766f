"""SimSource: the SensorSource protocol, gait commands from the next frame, pacing."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from backend.core.errors import SourceError
from backend.core.samples import Sample
from backend.sim.simulate import simulate
from backend.sources.base import SensorSource
from backend.sources.sim import SimSource
from pipeline.gaits import get_gait


def test_implements_protocol_and_yields_samples_in_time_order() -> None:
    src = SimSource("thesis-trials", "speed_0.4", seed=1, duration_s=2.0)
    assert isinstance(src, SensorSource)
    with src as s:
        samples = list(s)
    assert len(samples) == 100
    assert all(isinstance(x, Sample) for x in samples)
    t = np.array([x.frame.t_ns for x in samples])
    assert np.all(np.diff(t) == 20_000_000)
    assert samples[0].truth is not None and samples[0].truth.terrain == "concrete"
    assert {x.gait for x in samples} == {"speed_0.4"}
    assert src.gait == get_gait("speed_0.4")


def test_commands_apply_from_the_next_frame_and_match_batch() -> None:
    src = SimSource("beach", "speed_0.4", seed=2, duration_s=20.0)
    out = []
    with src:
        for j, s in enumerate(src):
            out.append(s)
            if j == 99:
                src.command_gait("B")
            elif j == 299:
                src.command_gait(None)  # halt
            elif j == 349:
                src.resume()
            elif j == 449:
                src.halt()
            elif j == 499:
                src.command_gait("swim")
    assert [s.gait for s in out[98:102]] == ["speed_0.4", "speed_0.4", "B", "B"]
    assert out[300].gait == "halt" and out[350].gait == "B" and out[450].gait == "halt"
    assert out[500].gait == "swim"
    assert src.gait.name == "swim"
    batch = simulate("beach", [(0, "speed_0.4"), (2.0, "B"), (6.0, None), (7.0, "B"),
                               (9.0, None), (10.0, "swim")], seed=2, duration_s=20.0)
    cur = np.array([s.frame.motor_current_a for s in out])
    assert cur.tobytes() == batch.frames.motor_current_a.tobytes()


def test_command_from_another_thread_is_applied() -> None:
    src = SimSource("thesis-trials", "speed_0.1", seed=0, duration_s=60.0, chunk_frames=500)
    seen: list[str] = []
    with src:
        it = iter(src)
        for _ in range(10):
            seen.append(next(it).gait)
        th = threading.Thread(target=src.command_gait, args=(get_gait("D"),))
        th.start()
        th.join()
        seen.append(next(it).gait)
        src.stop()
        rest = list(it)
    assert seen[:10] == ["speed_0.1"] * 10
    assert seen[10] == "D"
    assert rest == []  # stop() ends the iteration


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="unknown gait"):
        SimSource("beach", "moonwalk")
    with pytest.raises(ValueError, match="unknown course"):
        SimSource("moon", "speed_0.4")
    with pytest.raises(ValueError, match="leg_type"):
        SimSource("beach", "speed_0.4", leg_type="tentacle")
    src = SimSource("beach", "speed_0.4", duration_s=0.1)
    with pytest.raises(ValueError, match="unknown gait"):
        src.command_gait("moonwalk")
    list(src)
    with pytest.raises(SourceError, match="once"):
        iter(src)


class FakeClock:
    """Monotonic clock + sleep under the test's control (no wall-clock assertions)."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


def test_paced_mode_sleeps_to_absolute_deadlines(monkeypatch: pytest.MonkeyPatch) -> None:
    import backend.sources.sim as sim_mod

    clock = FakeClock()
    monkeypatch.setattr(sim_mod, "time", clock)
    handed: list[float] = []
    with SimSource("beach", "speed_0.4", seed=0, duration_s=1.0, realtime=True) as src:
        for j, _ in enumerate(src):
            handed.append(clock.now)
            clock.now += 0.003  # the consumer's work per frame
            if j == 10:
                clock.now += 0.05  # one slow step: the next frames catch up, no drift
    rel = np.asarray(handed) - handed[0]
    due = np.arange(50) * 0.02
    late = rel - due
    assert len(handed) == 50
    assert np.all(late >= -1e-9)
    assert np.abs(late[:11]).max() < 1e-9  # exactly on the 20 ms grid
    assert np.abs(late[15:]).max() < 1e-9  # back on the grid after the slow step
    assert 0 < late[11] <= 0.05 + 0.003 + 1e-9


def test_unpaced_mode_never_sleeps(monkeypatch: pytest.MonkeyPatch) -> None:
    import backend.sources.sim as sim_mod

    clock = FakeClock()
    monkeypatch.setattr(sim_mod, "time", clock)
    with SimSource("beach", "speed_0.4", seed=0, duration_s=1.0) as src:
        assert sum(1 for _ in src) == 50
    assert clock.sleeps == []


def test_command_arriving_while_paced_source_sleeps_applies_to_the_next_frame(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import backend.sources.sim as sim_mod

    clock = FakeClock()
    monkeypatch.setattr(sim_mod, "time", clock)
    src = SimSource("beach", "speed_0.4", seed=4, duration_s=1.0, realtime=True)
    real_sleep = clock.sleep

    def sleep_and_command(seconds: float) -> None:
        real_sleep(seconds)
        if len(clock.sleeps) == 20:  # another thread commands while frame 20 is due
            src.command_gait("D")

    clock.sleep = sleep_and_command  # type: ignore[method-assign]
    with src:
        gaits = [s.gait for s in src]
    first_d = gaits.index("D")
    assert set(gaits[:first_d]) == {"speed_0.4"} and set(gaits[first_d:]) == {"D"}
    assert first_d in (20, 21)  # the frame being waited for, at the latest the next one
