"""Time-window packets: hand-computed statistics, coverage of every frame, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.frames import FrameBlock
from pipeline.packets import ANGLE_ROW, SENSOR_NAMES, run_groups
from pipeline.windows import (
    WINDOW_STATS,
    WindowPacketizer,
    grid_rate_for,
    log_rate_hz,
    make_packetizer,
)


def block(t_ns: np.ndarray, accel_x: np.ndarray | None = None, *,
          angle: np.ndarray | None = None) -> FrameBlock:
    n = len(t_ns)
    acc = np.zeros((n, 3))
    if accel_x is not None:
        acc[:, 0] = accel_x
    ang = np.zeros((n, 6))
    if angle is not None:
        ang[:, 0] = angle
    return FrameBlock(t_ns=np.asarray(t_ns, dtype=np.int64), leg_angle_rad=ang,
                      motor_current_a=np.zeros((n, 6)), accel_mps2=acc,
                      gyro_radps=np.zeros((n, 3)), battery_v=np.zeros(n),
                      battery_a=np.zeros(n))


MS = 1_000_000


def test_statistics_of_a_ramp_by_hand() -> None:
    # accel_x = t (s) at 100 Hz, windows of 0.5 s resampled on a 20 Hz grid: the 10 grid
    # points of window 0 are at 0.025, 0.075, ..., 0.475 s -> mean 0.25, rate exactly 1 / s.
    t = np.arange(0, 2000, 10) * MS
    pk = WindowPacketizer(window_s=0.5, rate_hz=20.0)
    packets = pk.push_block(block(t, t / 1e9), "A")
    assert [p.cycle_index for p in packets] == [0, 1, 2]  # the last window stays open
    p0 = packets[0]
    assert p0.kind == "window" and p0.usable and p0.data.shape == (13, len(WINDOW_STATS))
    assert (p0.t_start_ns, p0.t_end_ns, p0.n_frames) == (0, 500 * MS, 50)
    ax = SENSOR_NAMES.index("accel_x")
    grid = 0.025 + 0.05 * np.arange(10)
    np.testing.assert_allclose(p0.data[ax], [grid.mean(), grid.std(), 1.0], atol=1e-9)
    np.testing.assert_allclose(packets[1].data[ax, 0], 0.75, atol=1e-9)
    # Every other sensor is constant zero.
    assert np.count_nonzero(np.delete(p0.data, ax, axis=0)) == 0


def test_rate_does_not_change_the_statistics() -> None:
    # The same sine logged at 100 Hz and at 50 Hz: window statistics agree closely.
    def stats(period_ms: int) -> np.ndarray:
        t = np.arange(0, 3000, period_ms) * MS
        x = np.sin(2 * np.pi * 1.3 * t / 1e9)
        return WindowPacketizer(window_s=1.0).push_block(block(t, x), "A")[0].data[0]

    np.testing.assert_allclose(stats(10), stats(20), rtol=0.02, atol=0.02)


def _stats_at(period_ms: int, signal: object) -> np.ndarray:
    t = np.arange(0, 4000, period_ms) * MS
    x = signal(t / 1e9)  # type: ignore[operator]
    packets = WindowPacketizer(window_s=1.0).push_block(block(t, x), "A")
    return np.array([p.data[0] for p in packets[1:3]])  # windows with neighbours both sides


def test_a_vibration_in_band_reads_the_same_at_50_and_100_hz() -> None:
    # 8 Hz is well inside the 50 Hz grid's band: std and mean |rate| must not depend on the
    # log's rate. Point samples of the linear interpolant read 12 % less std at 50 Hz (the
    # grid points fall between frames, a two-frame average) than at 100 Hz.
    def vib(t: np.ndarray) -> np.ndarray:
        return np.sin(2 * np.pi * 1.3 * t) + 0.5 * np.sin(2 * np.pi * 8.0 * t + 0.3)

    np.testing.assert_allclose(_stats_at(10, vib), _stats_at(20, vib), rtol=0.01, atol=0.01)


def test_content_above_the_grids_band_does_not_alias_into_it() -> None:
    # A 100 Hz log with a 35 Hz vibration (above the 50 Hz grid's 25 Hz) reads as the same
    # motion logged at 50 Hz by a sensor that filtered the 35 Hz out: it is damped, not
    # folded to 15 Hz (plain decimation: mean |rate| 4.4x the filtered log's).
    def slow(t: np.ndarray) -> np.ndarray:
        return np.sin(2 * np.pi * 1.3 * t)

    def buzzing(t: np.ndarray) -> np.ndarray:
        return slow(t) + 0.5 * np.sin(2 * np.pi * 35.0 * t)

    np.testing.assert_allclose(_stats_at(10, buzzing), _stats_at(20, slow), rtol=0.03, atol=0.01)


def test_a_faster_grid_keeps_the_vibration_a_50_hz_grid_smooths_away() -> None:
    # Ground that differs only by a 65 Hz chatter, logged at 200 Hz: on the default 50 Hz
    # grid both read alike (the chatter is smoothed away: std and mean |rate| within 1 %);
    # on a 200 Hz grid (what a model trained on 200 Hz logs picks, ``grid_rate_for``) the
    # chattering one reads far rougher (mean |rate| 7.9x: the 65 Hz passes its smoothing at
    # 0.47; the 1.8 Hz motion alone has a mean |rate| of 4 x 1.8 = 7.2 / s).
    def stats_at(rate_hz: float, chatter: float) -> np.ndarray:
        t = np.arange(0, 4000, 5) * MS
        s = t / 1e9
        x = np.sin(2 * np.pi * 1.8 * s) + chatter * np.sin(2 * np.pi * 65.0 * s)
        packets = WindowPacketizer(window_s=1.0, rate_hz=rate_hz).push_block(block(t, x), "A")
        return np.mean([p.data[0, 1:] for p in packets[1:3]], axis=0)

    np.testing.assert_allclose(stats_at(50.0, 0.6), stats_at(50.0, 0.0), rtol=0.01)
    assert stats_at(200.0, 0.6)[1] > 5 * stats_at(200.0, 0.0)[1]
    pk = make_packetizer("window", 1.0, 200.0)
    assert isinstance(pk, WindowPacketizer) and pk.n_grid == 200


def test_the_grid_rate_for_logs_is_the_slowest_in_50_to_500_hz() -> None:
    assert grid_rate_for([200.0]) == 200.0
    assert grid_rate_for([200.0, 100.0, 1000.0]) == 100.0  # what every log holds
    assert grid_rate_for([199.99]) == 200.0  # the nearest whole Hz (a clock's jitter)
    assert grid_rate_for([100.0, 50.0]) == 50.0  # DogSurf: concrete 100 Hz, the rest 50
    assert grid_rate_for([20.0]) == 50.0  # slower logs read smoother on the 50 Hz grid
    assert grid_rate_for([4000.0]) == 500.0
    assert grid_rate_for([]) == 50.0 and grid_rate_for([float("nan"), 0.0]) == 50.0
    assert log_rate_hz(np.arange(0, 10**9, 5 * MS)) == pytest.approx(200.0)
    t = np.cumsum(np.r_[0, [20 * MS] * 9, 500 * MS])  # a data gap does not set the rate
    assert log_rate_hz(t) == pytest.approx(50.0)
    ms_stamps = np.round(np.arange(120) / 120 * 1000) * MS  # 120 Hz stamped in whole ms
    assert grid_rate_for([log_rate_hz(ms_stamps)]) == 120.0  # (its median step: 125 Hz)
    assert np.isnan(log_rate_hz(np.array([5]))) and np.isnan(log_rate_hz(np.array([5, 5])))


def test_a_short_hole_in_the_log_is_bridged_not_extrapolated() -> None:
    # 150 ms without frames inside a usable window of a 100 Hz log: the grid points in the
    # hole must not extrapolate the slope of the two frames on one side (with a fixed 12 ms
    # sigma: mean |rate| 16.1 against 13.2 without the hole, the mean 0.21 against 0.06).
    def window(hole: bool) -> np.ndarray:
        t = np.arange(0, 4000, 10) * MS
        if hole:
            t = t[(t < 1400 * MS) | (t >= 1550 * MS)]
        s = t / 1e9
        x = np.sin(2 * np.pi * 1.3 * s) + 0.5 * np.sin(2 * np.pi * 8.0 * s)
        p = WindowPacketizer(window_s=1.0).push_block(block(t, x), "A")[1]
        assert p.usable
        return p.data[0]

    full, holed = window(False), window(True)
    assert holed[2] <= 1.02 * full[2]
    assert abs(holed[0] - full[0]) < 0.05


def test_leg_angle_keeps_only_its_turning_rate() -> None:
    t = np.arange(0, 3000, 20) * MS
    angle = (2 * np.pi * 1.5 * t / 1e9 + np.pi) % (2 * np.pi) - np.pi  # 1.5 turns/s, wrapped
    p = WindowPacketizer(window_s=1.0).push_block(block(t, angle=angle), "A")[0]
    np.testing.assert_allclose(p.data[ANGLE_ROW], [0.0, 0.0, 2 * np.pi * 1.5], rtol=1e-6)


def test_absent_sensors_are_zero_and_never_read() -> None:
    t = np.arange(0, 2500, 20) * MS
    b = block(t, np.sin(t / 1e8))
    b.motor_current_a[:] = np.nan  # an IMU-only log
    imu = SENSOR_NAMES[:6]
    packets = WindowPacketizer(window_s=1.0, sensors=imu).push_block(b, "A")
    assert packets and all(p.usable for p in packets)
    assert np.all(packets[0].data[6:] == 0.0)
    # Read, the NaN currents make every window unusable, and say so.
    bad = WindowPacketizer(window_s=1.0).push_block(b, "A")
    assert [p.reason for p in bad] == ["non_finite"] * len(bad)


def test_gap_marks_both_sides_and_skips_the_windows_inside() -> None:
    t = np.concatenate([np.arange(0, 1500, 20), np.arange(4200, 6000, 20)]) * MS
    packets = WindowPacketizer(window_s=1.0).push_block(block(t), "A")
    assert [(p.cycle_index, p.reason) for p in packets] == [
        (0, None), (1, "gap"), (4, "gap")]
    usable = [p for p in packets if p.usable]
    assert len(usable) == 1
    # Windows 2 and 3 lie wholly in the gap: the index jump starts a new run.
    assert run_groups(packets).tolist() == [0, 0, 1]


def test_stray_sample_gait_change_and_clock_reset() -> None:
    t = list(np.arange(0, 3000, 20) * MS)
    t.insert(10, t[9] - 5 * MS)  # one sample out of order in window 0
    gaits = ["A"] * len(t)
    for i in range(60, 70):  # window 1 walked partly with B
        gaits[i] = "B"
    t += list(np.arange(0, 2500, 20) * MS)  # the clock restarts (the next log)
    gaits += ["A"] * (len(t) - len(gaits))
    pk = WindowPacketizer(window_s=1.0)
    packets = pk.push_block(block(np.array(t)), gaits)
    assert [p.reason for p in packets[:2]] == ["time_backwards", "gait_change"]
    assert pk.dropped["time_backwards"] == 2  # the stray sample, and the open window dropped
    later = packets[2:]
    assert later and later[0].t_start_ns == 0 and later[0].cycle_index > packets[1].cycle_index + 1


def test_stream_equals_batch() -> None:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.integers(5, 30, size=400)) * MS
    b = block(t, rng.normal(size=400))
    batch = WindowPacketizer(window_s=0.7).push_block(b, "A")
    one = WindowPacketizer(window_s=0.7)
    stream = [p for i in range(len(b)) for p in one.push(b.frame(i), "A")]
    assert stream == batch


@settings(max_examples=60, deadline=None, derandomize=True)
@given(steps_ms=st.lists(st.integers(1, 150), min_size=2, max_size=300),
       window_ms=st.integers(50, 2000))
def test_windows_cover_exactly_window_s_and_every_frame_once(
        steps_ms: list[int], window_ms: int) -> None:
    t = np.concatenate([[0], np.cumsum(steps_ms)]) * MS
    packets = WindowPacketizer(window_s=window_ms / 1000).push_block(block(t), "A")
    w = window_ms * MS
    for p in packets:
        assert p.t_end_ns - p.t_start_ns == w
        assert p.t_start_ns == p.cycle_index * w
        assert p.n_frames == int(np.sum((t >= p.t_start_ns) & (t < p.t_end_ns)))
    # No frame dropped or doubled: the emitted windows hold every frame before the open one.
    closed = packets[-1].t_end_ns if packets else 0
    assert sum(p.n_frames for p in packets) == int(np.sum(t < closed))
    starts = [p.t_start_ns for p in packets]
    assert starts == sorted(set(starts))


def test_bad_arguments_name_the_problem() -> None:
    with pytest.raises(ValueError, match="window_s"):
        WindowPacketizer(window_s=0)
    with pytest.raises(ValueError, match="sensors"):
        WindowPacketizer(sensors=["accel_q"])


def test_config_packets_and_window_s_are_validated() -> None:
    from pipeline.config import PipelineConfig

    cfg = PipelineConfig(packets="window", window_s=2)
    assert cfg.window_s == 2.0 and PipelineConfig.from_dict(cfg.to_dict()) == cfg
    assert PipelineConfig().packets == "cycle"  # the leg cycle stays the default
    with pytest.raises(ValueError, match="packets"):
        PipelineConfig(packets="stride")
    with pytest.raises(ValueError, match="window_s"):
        PipelineConfig(packets="window", window_s=-1.0)
    assert PipelineConfig().window_rate_hz == 50.0
    fast = PipelineConfig(packets="window", window_rate_hz=200)
    assert fast.window_rate_hz == 200.0 and PipelineConfig.from_dict(fast.to_dict()) == fast
    for bad in (0.0, -5.0, 1001.0, float("nan")):
        with pytest.raises(ValueError, match="window_rate_hz"):
            PipelineConfig(packets="window", window_rate_hz=bad)


def imu_walk(terrains: list[str], seconds: float, seed: int) -> tuple[FrameBlock, list[str]]:
    """An IMU-only robot (no legs): vibration twice as strong on "rough" as on "smooth"."""
    rng = np.random.default_rng(seed)
    n_each = int(seconds * 50)
    t = np.arange(n_each * len(terrains)) * 20 * MS
    names = [name for name in terrains for _ in range(n_each)]
    amp = np.array([2.0 if name == "rough" else 1.0 for name in names])
    b = block(t)
    b.accel_mps2[:] = amp[:, None] * rng.normal(size=(len(t), 3)) + [0.0, 0.0, 9.81]
    b.gyro_radps[:] = 0.1 * amp[:, None] * rng.normal(size=(len(t), 3))
    return b, names


def test_engine_identifies_terrain_from_windows_without_a_leg() -> None:
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation
    from pipeline.events import TerrainEstimate

    cfg = PipelineConfig(packets="window", window_s=1.0, gait_map={"rough": "B", "smooth": "A"})
    train, names = imu_walk(["smooth", "rough"] * 3, 15, seed=0)
    engine = GaitAdaptation.train([(train, "A", names)], config=cfg, initial_gait="A")
    test, truth = imu_walk(["rough", "smooth"], 15, seed=1)
    estimates = [e for e in engine.step_block(test, "A") if isinstance(e, TerrainEstimate)]
    assert len(estimates) >= 25  # one per 1 s window
    t_mid = test.t_ns[len(test) // 2]
    late_rough = [e.terrain for e in estimates if 5e9 < e.t_ns < t_mid]
    late_smooth = [e.terrain for e in estimates if e.t_ns > t_mid + 5e9]
    assert set(late_rough) == {"rough"} and set(late_smooth) == {"smooth"}


def test_an_engine_trains_on_the_grid_its_config_names() -> None:
    """``GaitAdaptation.train`` fits the bank on the same grid its packetizer cuts (it
    fitted on the 50 Hz default whatever ``window_rate_hz`` said)."""
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation
    from pipeline.learning import fit_bank

    train, names = imu_walk(["smooth", "rough"] * 3, 15, seed=0)
    runs = [(train, "A", names)]
    cfg = PipelineConfig(packets="window", window_rate_hz=100.0)
    engine = GaitAdaptation.train(runs, config=cfg, initial_gait="A")
    assert engine.config.window_rate_hz == 100.0
    at_100 = fit_bank(runs, packets="window", rate_hz=100.0)[0].model("A")
    at_50 = fit_bank(runs, packets="window")[0].model("A")
    np.testing.assert_array_equal(engine.bank.model("A").offset, at_100.offset)
    assert not np.allclose(at_100.offset, at_50.offset)


def test_single_angle_features_refuse_window_packets() -> None:
    from pipeline.features import single_angle_features

    t = np.arange(0, 3000, 20) * MS
    packets = WindowPacketizer().push_block(block(t), "A")
    with pytest.raises(ValueError, match="leg-cycle"):
        single_angle_features(packets)
