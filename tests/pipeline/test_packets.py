"""Packetizer: cycles from the encoder angle, resampling over phase, bad input, stream == batch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.frames import FRAME_PERIOD_NS, FrameBlock, SensorFrame
from pipeline.gaits import angle_at_phase, get_gait, wrap_angle
from pipeline.packets import (
    ANGLE_ROW,
    SENSOR_NAMES,
    Packet,
    Packetizer,
    packets_to_array,
    run_groups,
)


def make_block(gait_name: str, duration_s: float, *, t0_ns: int = 0, phase0: float = 0.0,
               seed: int = 0, angle_noise: float = 0.0) -> FrameBlock:
    """Frames of a constant gait; every signal a smooth function of the clock phase."""
    gait = get_gait(gait_name)
    n = int(round(duration_s * 50))
    t_ns = t0_ns + np.arange(n, dtype=np.int64) * FRAME_PERIOD_NS
    phase = phase0 + (t_ns - t0_ns) / 1e9 * gait.fc_hz
    ang = np.stack([angle_at_phase(phase, gait, leg) for leg in range(6)], axis=1)
    rng = np.random.default_rng(seed)
    ang_meas = ang + angle_noise * rng.normal(size=ang.shape)
    p = 2 * np.pi * phase
    cur = np.stack([np.sin(p + leg) for leg in range(6)], axis=1)
    acc = np.stack([0.3 * np.cos(p), 0.1 * np.sin(2 * p), 9.81 + np.sin(p)], axis=1)
    gyr = np.stack([0.05 * np.sin(p), 0.02 * np.cos(p), 0.01 * np.sin(3 * p)], axis=1)
    return FrameBlock(t_ns=t_ns, leg_angle_rad=wrap_angle(ang_meas), motor_current_a=cur,
                      accel_mps2=acc, gyro_radps=gyr, battery_v=np.full(n, 16.0),
                      battery_a=np.ones(n))


def test_sensor_names_and_shape() -> None:
    assert len(SENSOR_NAMES) == 13 and SENSOR_NAMES[ANGLE_ROW] == "leg_angle"
    packets = Packetizer().push_block(make_block("speed_0.4", 5.0), "speed_0.4")
    assert packets and all(p.data.shape == (13, 30) for p in packets)
    assert all(p.usable and p.reason is None for p in packets)


def test_one_packet_per_cycle_with_exact_period() -> None:
    gait = get_gait("speed_0.4")  # 1.332 Hz
    packets = Packetizer().push_block(make_block("speed_0.4", 20.0), "speed_0.4")
    # About 20 s * 1.332 Hz cycles, minus the partial first and last.
    assert abs(len(packets) - 20.0 * gait.fc_hz) <= 2
    durations = np.array([(p.t_end_ns - p.t_start_ns) / 1e9 for p in packets])
    # The swing is linear in time, so the interpolated crossings are exact.
    np.testing.assert_allclose(durations, 1.0 / gait.fc_hz, atol=1e-6)
    for a, b in zip(packets[:-1], packets[1:], strict=True):
        assert b.t_start_ns == a.t_end_ns
        assert b.cycle_index == a.cycle_index + 1


def test_angle_row_unwrapped_over_cycle() -> None:
    packets = Packetizer().push_block(make_block("speed_0.6", 4.0), "speed_0.6")
    for p in packets:
        row = p.data[ANGLE_ROW]
        assert row[0] == pytest.approx(math.pi)
        assert np.all(np.diff(row) > 0)
        assert row[-1] < 3 * math.pi


def test_packets_line_up_across_fc() -> None:
    """The same signal-vs-phase gives the same packet at 1.146 Hz and at 2.05 Hz."""
    slow = Packetizer().push_block(make_block("speed_0.1", 10.0), "speed_0.1")
    fast = Packetizer().push_block(make_block("speed_0.8", 10.0), "speed_0.8")
    a, b = slow[3].data, fast[3].data
    rows = [r for r in range(13) if r != ANGLE_ROW]
    # Different sampling of the same curves: only interpolation error remains.
    assert np.max(np.abs(a[rows] - b[rows])) < 0.15
    # Sanity: a packet shifted by a quarter cycle does not line up.
    assert np.max(np.abs(a[rows] - np.roll(b[rows], 7, axis=1))) > 0.5


def test_jitter_at_the_boundary_does_not_split_cycles() -> None:
    clean = Packetizer().push_block(make_block("speed_0.4", 20.0), "speed_0.4")
    noisy = Packetizer().push_block(make_block("speed_0.4", 20.0, angle_noise=0.03),
                                    "speed_0.4")
    assert len(noisy) == len(clean)
    assert all(p.usable for p in noisy)


def test_swim_cycle_is_one_oscillation() -> None:
    gait = get_gait("swim")
    packets = Packetizer().push_block(make_block("swim", 12.0), "swim")
    assert abs(len(packets) - 12.0 * gait.fc_hz) <= 2
    durations = np.array([(p.t_end_ns - p.t_start_ns) / 1e9 for p in packets])
    np.testing.assert_allclose(durations, 1.0 / gait.fc_hz, atol=2e-3)
    assert all(p.usable for p in packets)
    # Starts at the centre going up: angle row starts at the swim offset.
    assert packets[0].data[ANGLE_ROW, 0] == pytest.approx(gait.swim_offset_rad, abs=1e-9)
    assert packets[0].data[ANGLE_ROW, 1] > gait.swim_offset_rad


def _count(packets: list[Packet], reason: str) -> int:
    return sum(1 for p in packets if p.reason == reason)


def test_gap_marks_the_cycle_and_recovers() -> None:
    blk = make_block("speed_0.4", 10.0)
    keep = np.ones(len(blk), bool)
    keep[200:220] = False  # 0.4 s hole
    idx = np.flatnonzero(keep)
    cut = FrameBlock(**{f: getattr(blk, f)[idx] for f in (
        "t_ns", "leg_angle_rad", "motor_current_a", "accel_mps2", "gyro_radps", "battery_v",
        "battery_a")})
    pk = Packetizer()
    packets = pk.push_block(cut, "speed_0.4")
    assert _count(packets, "gap") == 1 and pk.dropped == {"gap": 1}
    bad = next(p for p in packets if p.reason == "gap")
    assert not bad.usable and bad.t_start_ns < 200 * FRAME_PERIOD_NS < bad.t_end_ns
    after = [p for p in packets if p.t_start_ns > bad.t_end_ns - 1]
    assert after and all(p.usable for p in after)


def test_nan_backwards_and_missing_sensor_are_counted_not_raised() -> None:
    frames = list(make_block("speed_0.4", 10.0))
    f = frames[100]
    frames[100] = SensorFrame(f.t_ns, f.leg_angle_rad, f.motor_current_a,
                              np.array([0.0, np.nan, 9.8]), f.gyro_radps, 16.0, 1.0)
    g = frames[200]
    frames[200] = SensorFrame(g.t_ns - 10 * FRAME_PERIOD_NS, g.leg_angle_rad,
                              g.motor_current_a, g.accel_mps2, g.gyro_radps, 16.0, 1.0)
    h = frames[300]
    frames[300] = SensorFrame(h.t_ns, h.leg_angle_rad, h.motor_current_a,
                              np.array([0.0, 9.8]), h.gyro_radps, 16.0, 1.0)
    pk = Packetizer()
    packets = [p for fr in frames for p in pk.push(fr, "speed_0.4")]
    assert pk.dropped == {"non_finite": 1, "time_backwards": 1, "missing_sensor": 1}
    assert {p.reason for p in packets if not p.usable} == {
        "non_finite", "time_backwards", "missing_sensor"}
    # Marked packets still carry finite best-effort data (the bad frame is skipped).
    assert all(np.isfinite(p.data).all() for p in packets)


def test_clock_reset_recovers() -> None:
    a = make_block("speed_0.4", 6.0, t0_ns=10**12)
    b = make_block("speed_0.4", 6.0, t0_ns=0)  # the next recording starts at t = 0 again
    pk = Packetizer()
    first = pk.push_block(a, "speed_0.4")
    second = pk.push_block(b, "speed_0.4")
    assert pk.dropped == {"time_backwards": 1}
    assert all(p.usable for p in first + second)
    assert len(second) >= len(first) - 1
    assert all(0 <= p.t_start_ns < 6 * 10**9 for p in second)


def test_gait_change_marks_exactly_the_spanning_cycle() -> None:
    a = make_block("speed_0.4", 6.0)
    b = make_block("speed_0.6", 6.0, t0_ns=int(a.t_ns[-1]) + FRAME_PERIOD_NS, phase0=6.0 * 1.332)
    both = FrameBlock.concat([a, b])
    gaits = ["speed_0.4"] * len(a) + ["speed_0.6"] * len(b)
    pk = Packetizer()
    packets = pk.push_block(both, gaits)
    marked = [p for p in packets if not p.usable]
    assert [p.reason for p in marked] == ["gait_change"]
    assert marked[0].t_start_ns < b.t_ns[0] <= marked[0].t_end_ns
    assert {p.gait for p in packets if p.usable} == {"speed_0.4", "speed_0.6"}


def test_walk_to_swim_change_is_marked_and_swim_cycles_follow() -> None:
    a = make_block("speed_0.4", 5.0)
    b = make_block("swim", 6.0, t0_ns=int(a.t_ns[-1]) + FRAME_PERIOD_NS)
    gaits = ["speed_0.4"] * len(a) + ["swim"] * len(b)
    packets = Packetizer().push_block(FrameBlock.concat([a, b]), gaits)
    swim = [p for p in packets if p.gait == "swim" and p.usable]
    assert len(swim) >= 6
    assert sum(not p.usable for p in packets) == 1


def test_too_few_samples() -> None:
    blk = make_block("speed_0.4", 20.0)
    idx = np.arange(0, len(blk), 7)  # ~5 frames per cycle, steps of 0.14 s (< max gap)
    sparse = FrameBlock(**{f: getattr(blk, f)[idx] for f in (
        "t_ns", "leg_angle_rad", "motor_current_a", "accel_mps2", "gyro_radps", "battery_v",
        "battery_a")})
    pk = Packetizer()
    packets = pk.push_block(sparse, "speed_0.4")
    assert packets and all(p.reason == "too_few_samples" for p in packets)
    assert pk.dropped["too_few_samples"] == len(packets)


def test_stalled_leg_abandons_the_cycle() -> None:
    blk = make_block("speed_0.4", 3.0)
    n = 400
    still = FrameBlock(
        t_ns=int(blk.t_ns[-1]) + FRAME_PERIOD_NS * (1 + np.arange(n, dtype=np.int64)),
        leg_angle_rad=np.repeat(blk.leg_angle_rad[-1:], n, 0),
        motor_current_a=np.zeros((n, 6)), accel_mps2=np.tile([0, 0, 9.81], (n, 1)),
        gyro_radps=np.zeros((n, 3)), battery_v=np.full(n, 16.0), battery_a=np.ones(n))
    pk = Packetizer()
    pk.push_block(FrameBlock.concat([blk, still]), "speed_0.4")
    assert pk.dropped.get("stalled") == 1


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="reference_leg"):
        Packetizer(reference_leg=6)
    with pytest.raises(ValueError, match="phase"):
        Packetizer(phase="turns")
    with pytest.raises(ValueError, match="gaits has"):
        Packetizer().push_block(make_block("speed_0.4", 1.0), ["speed_0.4"])


def test_phase_angle_mode_samples_evenly_in_angle() -> None:
    packets = Packetizer(phase="angle").push_block(make_block("speed_0.4", 5.0), "speed_0.4")
    row = packets[1].data[ANGLE_ROW]
    np.testing.assert_allclose(np.diff(row), 2 * np.pi / 30, atol=1e-9)


def test_helpers_array_and_groups() -> None:
    packets = Packetizer().push_block(make_block("speed_0.4", 5.0), "speed_0.4")
    assert packets_to_array(packets).shape == (len(packets), 13, 30)
    groups = run_groups(packets[:3] + packets[4:])
    assert groups.tolist() == [0, 0, 0] + [1] * (len(packets) - 4)


# -- streaming == batch -------------------------------------------------------------------

def _messy_stream(seed: int, n_segments: int) -> tuple[FrameBlock, list[str]]:
    rng = np.random.default_rng(seed)
    blocks, gaits = [], []
    t0 = 0
    names = ["speed_0.1", "speed_0.8", "A", "swim", "wheel_0.4"]
    for _ in range(n_segments):
        name = names[rng.integers(len(names))]
        b = make_block(name, float(rng.uniform(0.3, 3.0)), t0_ns=t0,
                       phase0=float(rng.uniform(0, 5)), seed=int(rng.integers(1_000_000)),
                       angle_noise=float(rng.choice([0.0, 0.02])))
        blocks.append(b)
        gaits += [name] * len(b)
        gap = int(rng.choice([1, 1, 1, 3, 15, -500])) * FRAME_PERIOD_NS  # -500: clock reset
        t0 = int(b.t_ns[-1]) + gap
    blk = FrameBlock.concat(blocks)
    acc = blk.accel_mps2.copy()
    t_ns = blk.t_ns.copy()
    for i in rng.integers(0, len(blk), size=3):
        acc[i, 1] = np.nan
    for i in rng.integers(1, len(blk), size=2):
        t_ns[i] = t_ns[i - 1] - 1
    return FrameBlock(t_ns=t_ns, leg_angle_rad=blk.leg_angle_rad,
                      motor_current_a=blk.motor_current_a, accel_mps2=acc,
                      gyro_radps=blk.gyro_radps, battery_v=blk.battery_v,
                      battery_a=blk.battery_a), gaits


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n_segments=st.integers(1, 5),
       cuts=st.lists(st.integers(0, 2000), max_size=4))
def test_streaming_equals_batch(seed: int, n_segments: int, cuts: list[int]) -> None:
    blk, gaits = _messy_stream(seed, n_segments)
    batch = Packetizer()
    whole = batch.push_block(blk, gaits)
    stream = Packetizer()
    one_by_one = [p for i, fr in enumerate(blk) for p in stream.push(fr, gaits[i])]
    chunked_pk = Packetizer()
    chunked: list[Packet] = []
    bounds = sorted({0, len(blk), *[c for c in cuts if c < len(blk)]})
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        chunked += chunked_pk.push_block(blk.slice(a, b), gaits[a:b])
    assert one_by_one == whole
    assert chunked == whole
    assert stream.dropped == batch.dropped == chunked_pk.dropped
