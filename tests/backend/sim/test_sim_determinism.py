"""Same seed -> byte-identical frames; the stepwise simulator equals the batch run."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.sim.courses import Course
from backend.sim.simulate import Simulator, TruthBlock, simulate
from pipeline.frames import FrameBlock

FRAME_COLS = ("t_ns", "leg_angle_rad", "motor_current_a", "accel_mps2", "gyro_radps",
              "battery_v", "battery_a")
TRUTH_COLS = ("t_ns", "terrain_code", "x_m", "yaw_rad", "speed_mps", "depth_m", "heave_m")

SCHEDULE = [(0.0, "speed_0.4"), (3.01, "B"), (5.0, None), (6.0, "swim"), (9.0, "D"),
            (40.0, "wheel_0.6")]


def _same(a: FrameBlock | TruthBlock, b: FrameBlock | TruthBlock, cols: tuple[str, ...]
          ) -> None:
    for c in cols:
        x, y = getattr(a, c), getattr(b, c)
        assert x.shape == y.shape, c
        assert x.tobytes() == y.tobytes(), c


def test_same_seed_same_bytes_other_seed_differs() -> None:
    a = simulate("beach", SCHEDULE, seed=7, duration_s=30)
    b = simulate("beach", SCHEDULE, seed=7, duration_s=30)
    c = simulate("beach", SCHEDULE, seed=8, duration_s=30)
    _same(a.frames, b.frames, FRAME_COLS)
    _same(a.truth, b.truth, TRUTH_COLS)
    assert not np.array_equal(a.frames.motor_current_a, c.frames.motor_current_a)


@pytest.mark.parametrize("chunk_seed", [0, 1])
def test_stepwise_equals_batch_with_commands(chunk_seed: int) -> None:
    n_total = 3000
    batch = simulate("beach", SCHEDULE, seed=3, duration_s=n_total / 50)
    cmds = {int(np.ceil(t * 50 - 1e-9)): g for t, g in SCHEDULE[1:]}
    sim = Simulator("beach", "speed_0.4", seed=3)
    rng = np.random.default_rng(chunk_seed)
    fs, ts = [], []
    k = 0
    while k < n_total:
        nxt = min([c for c in cmds if c > k] + [n_total])
        n = int(min(rng.integers(1, 300), nxt - k))
        f, t = sim.advance(n)
        fs.append(f)
        ts.append(t)
        k += n
        if k in cmds:
            sim.command_gait(cmds[k])
    _same(FrameBlock.concat(fs), batch.frames, FRAME_COLS)
    tb = TruthBlock.concat(ts)
    _same(tb, batch.truth, TRUTH_COLS)
    assert list(tb.gait) == list(batch.truth.gait)
    assert {"speed_0.4", "B", "halt", "swim", "D", "wheel_0.6"} <= set(tb.gait)


def test_rewind_regenerates_the_same_frames() -> None:
    sim = Simulator(Course.single("grass", 5.0), "speed_0.6", seed=1)
    f1, _ = sim.advance(120)
    sim.rewind(70)
    f2, _ = sim.advance(70)
    assert f2.motor_current_a.tobytes() == f1.slice(50, 120).motor_current_a.tobytes()
    with pytest.raises(ValueError, match="rewind"):
        sim.rewind(71)


def test_leg_angles_never_jump_across_switches() -> None:
    run = simulate("beach", SCHEDULE, seed=0, duration_s=50)
    step = np.diff(np.unwrap(run.frames.leg_angle_rad, axis=0), axis=0)
    # Fastest leg motion: the Buehler swing at 2.05 Hz, about 30 rad/s = 0.6 rad per frame.
    assert np.abs(step).max() < 0.7


def test_halt_stops_legs_and_robot() -> None:
    run = simulate(Course.single("concrete", 100.0), [(0, "speed_0.4"), (2.0, None)],
                   seed=0, duration_s=4)
    halted = run.truth.gait == "halt"
    assert halted.sum() == 100
    assert np.all(run.truth.speed_mps[halted] == 0.0)
    angles = run.frames.leg_angle_rad[halted]
    assert np.abs(angles - angles[0]).max() < 0.02  # encoder noise only


@settings(max_examples=25, deadline=None)
@given(chunks=st.lists(st.integers(min_value=1, max_value=120), min_size=1, max_size=12),
       command_at=st.integers(min_value=1, max_value=400),
       gait=st.sampled_from(["speed_0.8", "wheel_0.2", "swim", "C"]))
def test_any_chunking_gives_the_batch_bytes(chunks: list[int], command_at: int,
                                            gait: str) -> None:
    n_total = 450
    batch = simulate("patchwork", [(0.0, "speed_0.4"), (command_at / 50, gait)], seed=5,
                     duration_s=n_total / 50)
    sim = Simulator("patchwork", "speed_0.4", seed=5)
    fs = []
    k, i = 0, 0
    while k < n_total:
        n = min(chunks[i % len(chunks)], n_total - k, command_at - k if k < command_at
                else n_total)
        f, _ = sim.advance(n)
        fs.append(f)
        k += n
        i += 1
        if k == command_at:
            sim.command_gait(gait)
    _same(FrameBlock.concat(fs), batch.frames, FRAME_COLS)


def test_truth_rows_match_the_protocol_truth() -> None:
    run = simulate("beach", "speed_0.4", seed=0, duration_s=2.0)
    t = run.truth.truth(10)
    assert t.t_ns == int(run.frames.t_ns[10])
    assert t.terrain == "concrete"
    assert t.x_m == pytest.approx(float(run.truth.x_m[10]))
    assert run.truth.x_m[0] == 0.0 and np.all(np.diff(run.truth.x_m) >= 0)
