"""The physical story, case by case, on short seeded runs (hand-checkable expectations)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim import params as P
from backend.sim import physics as PH
from backend.sim.calibrate import idle_current_measured_a, spike_amplitude_a
from backend.sim.courses import Course
from backend.sim.legs import LEG_X_M, get_leg_type, sit_to_stand
from backend.sim.physics import _frac_at_angle
from backend.sim.simulate import SimRun, simulate
from pipeline.gaits import Gait, get_gait


def _run(terrain: str, gait: str, seconds: float = 20.0, seed: int = 0,
         leg_type: str = "rhex") -> SimRun:
    return simulate(Course.single(terrain, 1000.0), gait, seed=seed, duration_s=seconds,
                    leg_type=leg_type)


def _band_amplitude(x: np.ndarray, f_hz: float, rate_hz: float = 50.0) -> float:
    """Amplitude of the sinusoid at f_hz in x (projection on sin/cos)."""
    t = np.arange(len(x)) / rate_hz
    x = x - x.mean()
    c = 2 * np.mean(x * np.cos(2 * np.pi * f_hz * t))
    s = 2 * np.mean(x * np.sin(2 * np.pi * f_hz * t))
    return float(math.hypot(c, s))


def test_frames_are_50_hz_with_wrapped_encoders() -> None:
    run = _run("concrete", "speed_0.4", seconds=2.0)
    assert len(run.frames) == 100
    assert np.all(np.diff(run.frames.t_ns) == 20_000_000)
    assert run.frames.leg_angle_rad.min() >= -math.pi
    assert run.frames.leg_angle_rad.max() < math.pi
    assert run.frames.motor_current_a.shape == (100, 6)
    assert run.frames.accel_mps2.shape == (100, 3) and run.frames.gyro_radps.shape == (100, 3)


def test_speed_is_stride_times_fc_times_one_minus_slip() -> None:
    # Hand check: grass at 1.703 Hz, slip from the frozen table, RHex stride 0.628 m.
    run = _run("grass", "speed_0.6", seconds=60.0)
    slip = P.SLIP["grass"][3]
    expected = 1.703 * get_leg_type("rhex").stride_m * (1 - slip)
    assert run.distance_m / run.duration_s == pytest.approx(expected, rel=0.03)
    assert expected == pytest.approx(0.816, rel=0.02)  # thesis Table 5-2 gait B on grass


def test_hard_ground_slips_at_high_fc_sand_does_not() -> None:
    def speed(terrain: str, gait: str) -> float:
        r = _run(terrain, gait, seconds=30.0)
        return r.distance_m / r.duration_s

    assert speed("concrete", "speed_0.8") < speed("concrete", "speed_0.6")
    assert speed("dry_sand", "speed_0.8") > speed("dry_sand", "speed_0.6")


def test_vertical_acceleration_carries_the_2fc_tripod_rhythm() -> None:
    run = _run("concrete", "speed_0.4", seconds=30.0)
    az = run.frames.accel_mps2[:, 2]
    assert az.mean() == pytest.approx(9.81, abs=0.3)  # gravity in the accelerometer
    at_2fc = _band_amplitude(az, 2 * 1.332)
    assert at_2fc > 3 * _band_amplitude(az, 1.332)
    assert at_2fc > 3 * _band_amplitude(az, 1.9)


def test_grass_damps_the_bounce() -> None:
    concrete = _run("concrete", "speed_0.4", seconds=30.0).frames.accel_mps2[:, 2]
    grass = _run("grass", "speed_0.4", seconds=30.0).frames.accel_mps2[:, 2]
    assert _band_amplitude(grass, 2 * 1.332) < 0.8 * _band_amplitude(concrete, 2 * 1.332)


def test_buehler_touchdown_spikes_at_least_twice_wheel_mode_and_hard_beats_soft() -> None:
    buehler = spike_amplitude_a(_run("concrete", "speed_0.4"))
    wheel = spike_amplitude_a(_run("concrete", "wheel_0.4"))
    sand = spike_amplitude_a(_run("dry_sand", "speed_0.4"))
    assert buehler >= 2.0 * wheel
    assert buehler > 2.0 * sand


def test_current_follows_stance_load_and_buoyancy_takes_it_away() -> None:
    run = _run("wet_sand", "speed_0.4", seconds=30.0)
    surf = _run("surf", "speed_0.4", seconds=30.0)
    # Legs carry less weight in the surf: less current per leg on average.
    assert np.abs(surf.frames.motor_current_a).mean() < np.abs(run.frames.motor_current_a).mean()
    # Current is highest when the reference leg is in stance (angle near its stance centre).
    ang = run.frames.leg_angle_rad[:, 0]
    cur = run.frames.motor_current_a[:, 0]
    stance = np.abs(ang - (-0.15)) < 0.3
    swing = np.abs(ang) > 2.0
    assert cur[stance].mean() > 3 * cur[swing].mean()


def test_sand_sinkage_raises_the_stance_current_late_in_stance() -> None:
    def late_over_early(terrain: str) -> float:
        run = _run(terrain, "speed_0.4", seconds=40.0)
        ang = run.frames.leg_angle_rad[:, 0]
        cur = run.frames.motor_current_a[:, 0]
        early = cur[(ang > -0.3) & (ang < -0.15)].mean()  # after the touchdown ring
        late = cur[(ang > 0.0) & (ang < 0.15)].mean()
        return float(late / early)

    assert late_over_early("dry_sand") > late_over_early("concrete") + 0.1


def test_only_swimming_makes_progress_in_water_and_not_on_land() -> None:
    def speed(terrain: str, gait: str) -> float:
        r = _run(terrain, gait, seconds=20.0)
        return r.distance_m / r.duration_s

    assert speed("water", "swim") > 0.3
    assert speed("water", "speed_0.6") < 0.05
    assert speed("concrete", "swim") < 0.05
    assert speed("concrete", "speed_0.6") > 0.5


def test_surf_waves_heave_the_body_about_one_metre_over_several_seconds() -> None:
    run = _run("surf", "speed_0.4", seconds=70.0)
    heave = run.truth.heave_m
    assert heave.max() - heave.min() == pytest.approx(1.0, abs=0.05)  # ~1 m waves
    # Wave period: mean time between upward zero crossings, several seconds.
    up = np.flatnonzero((heave[:-1] < 0) & (heave[1:] >= 0))
    period_s = float(np.mean(np.diff(up))) / 50.0
    assert 4.0 < period_s < 12.0
    assert np.all(run.truth.depth_m >= 0) and run.truth.depth_m.max() > 0.5
    land = _run("concrete", "speed_0.4", seconds=5.0)
    assert np.all(land.truth.depth_m == 0) and np.all(land.truth.heave_m == 0)


def test_energy_is_battery_power_integrated() -> None:
    run = _run("concrete", "speed_0.4", seconds=10.0)
    f = run.frames
    assert run.energy_j == pytest.approx(float(np.sum(f.battery_v * f.battery_a)) * 0.02)
    assert np.all(f.battery_v < P.BATTERY_OPEN_V)  # sags under load
    power = f.battery_v * f.battery_a
    assert power.min() >= P.ELECTRONICS_POWER_W - 0.5


def test_sensor_noise_is_seeded_and_trials_vary() -> None:
    a = _run("grass", "speed_0.4", seconds=20.0, seed=1)
    b = _run("grass", "speed_0.4", seconds=20.0, seed=2)
    assert not np.array_equal(a.frames.accel_mps2, b.frames.accel_mps2)
    va, vb = a.distance_m / a.duration_s, b.distance_m / b.duration_s
    assert va != vb and va == pytest.approx(vb, rel=0.1)  # trial-to-trial variation, small


def test_legs_sit_to_stand_and_idle_currents() -> None:
    rhex = float(sit_to_stand(get_leg_type("rhex"))[1].max())
    ninja = float(sit_to_stand(get_leg_type("ninja"))[1].max())
    assert rhex == pytest.approx(1.96, rel=0.10)
    assert ninja == pytest.approx(0.65, rel=0.10)
    assert abs(idle_current_measured_a("ninja")) < 0.05
    assert idle_current_measured_a("rhex") > 0.2


def test_gait_names_resolve_and_bad_input_is_rejected() -> None:
    c = Course.single("concrete", 10.0)
    with pytest.raises(ValueError, match="duration_s or distance_m"):
        simulate(c, "speed_0.4", seed=0)
    with pytest.raises(ValueError, match="duration_s must be a finite number > 0"):
        simulate(c, "speed_0.4", seed=0, duration_s=-1.0)
    with pytest.raises(ValueError, match="distance_m must be a finite number > 0"):
        simulate(c, "speed_0.4", seed=0, distance_m=float("nan"))
    with pytest.raises(ValueError, match="unknown gait 'trot'"):
        simulate(c, "trot", seed=0, duration_s=1.0)
    with pytest.raises(ValueError, match="unknown leg_type 'wheel'.*rhex.*ninja"):
        simulate(c, "speed_0.4", seed=0, duration_s=1.0, leg_type="wheel")
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        simulate(c, "speed_0.4", seed=-1, duration_s=1.0)
    with pytest.raises(ValueError, match=r"schedule\[0\] must be a gait at t_s = 0"):
        simulate(c, [(1.0, "speed_0.4")], seed=0, duration_s=2.0)
    with pytest.raises(ValueError, match=r"schedule\[2\].t_s must not go back"):
        simulate(c, [(0.0, "speed_0.4"), (2.0, "B"), (1.0, "D")], seed=0, duration_s=3.0)
    with pytest.raises(ValueError, match=r"schedule\[1\].t_s must be a finite time"):
        simulate(c, [(0.0, "speed_0.4"), (float("nan"), "B")], seed=0, duration_s=3.0)
    with pytest.raises(ValueError, match="not reached"):
        simulate(c, [(0.0, "speed_0.4"), (1.0, None)], seed=0, distance_m=50.0)
    run = simulate(c, get_gait("B"), seed=0, duration_s=1.0)
    assert set(run.truth.gait) == {"B"}


def test_distance_limited_run_stops_at_the_distance() -> None:
    run = simulate(Course.single("wet_sand", 25.0), "speed_0.4", seed=0, distance_m=20.0)
    assert run.truth.x_m[-1] >= 20.0
    assert run.truth.x_m[-2] < 20.0
    assert set(run.truth.terrain) == {"wet_sand"}


def test_beach_course_crosses_every_terrain_and_turns_back() -> None:
    sched = [(0.0, "speed_0.6"), (150.0, "swim"), (200.0, "speed_0.6")]
    run = simulate("beach", sched, seed=0, duration_s=400.0)
    seen = list(dict.fromkeys(run.truth.terrain))
    assert seen[:6] == ["concrete", "grass", "dry_sand", "wet_sand", "surf", "water"]
    assert run.truth.yaw_rad[-1] == pytest.approx(math.pi)


# -- ground under each foot, drawn per leg and stance (issue 10 sec. 4) ---------------------

def test_each_leg_feels_the_ground_under_its_own_foot() -> None:
    # Without noise and irregularity a leg's current at a frame depends only on the clock and
    # the ground under that foot: it is the pure-concrete run's until the foot is on the
    # sand, then the pure-sand run's (same seed, same clock).
    kw = {"seed": 0, "duration_s": 16.0, "noise_scale": 0.0, "irregularity_scale": 0.0}
    mixed = simulate(Course(name="edge", patches=(("concrete", 5.0), ("dry_sand", 50.0))),
                     "speed_0.4", **kw)
    conc = simulate(Course.single("concrete", 100.0), "speed_0.4", **kw)
    sand = simulate(Course.single("dry_sand", 100.0), "speed_0.4", **kw)
    foot_x = mixed.truth.x_m[:, None] + np.asarray(LEG_X_M)[None, :]
    on_sand = foot_x >= 5.0
    assert on_sand[-1].all() and not on_sand[0].any()
    want = np.where(on_sand, sand.frames.motor_current_a, conc.frames.motor_current_a)
    np.testing.assert_array_equal(mixed.frames.motor_current_a, want)
    # The front legs are on the sand first, the rear legs 0.48 m later: about a second at
    # these speeds, more than a leg cycle (0.75 s) with the body on two grounds.
    first = on_sand.argmax(axis=0)
    assert first[0] == first[3] < first[1] == first[4] < first[2] == first[5]
    dt_s = (first[2] - first[0]) * 0.02
    v = float(mixed.truth.speed_mps[first[0]:first[2]].mean())
    assert dt_s == pytest.approx(0.48 / v, rel=0.05)
    assert dt_s > 0.75
    # Ground truth names the terrain under the body centre (the middle hips).
    change = int(np.flatnonzero(mixed.truth.terrain == "dry_sand")[0])
    assert change == first[1]


def test_ground_draws_turn_over_in_each_legs_own_swing_not_at_the_reference_wrap() -> None:
    d = get_gait("A").duty_factor
    # Cycle fraction where leg 0's encoder wraps (+pi -> -pi), where the packetizer cuts.
    wrap = _frac_at_angle(math.pi, get_gait("A"))
    assert d < PH.STANCE_CUT_CYCLES < wrap < 1.0
    p = np.arange(0, 4, 0.001)
    idx = PH.stance_index(p)
    turns = {leg: p[1:][np.diff(idx[:, leg]) != 0] for leg in range(6)}
    # Tripod A's draws turn over at 0.78 of its cycle, tripod B's half a cycle later, in
    # the middle of every packet of the reference leg.
    np.testing.assert_allclose(turns[0] % 1.0, PH.STANCE_CUT_CYCLES, atol=2e-3)
    np.testing.assert_allclose(turns[1] % 1.0, PH.STANCE_CUT_CYCLES - 0.5, atol=2e-3)
    for t in turns[1]:
        assert wrap < t % 1.0 + 1.0 < wrap + 1.0  # strictly inside a packet
    # The cut never falls inside a ground contact: every leg type, sinkage and walking gait.
    for leg_name in ("rhex", "ninja"):
        leg = get_leg_type(leg_name)
        for gait in ("A", "B", "C", "D", "wheel_0.4"):
            g = get_gait(gait)
            for sinkage in (0.0, 1.0):
                half = 0.5 * leg.compliance_span_rad * (1 + 0.3 * sinkage)
                f_td = _frac_at_angle(-half, g)
                f_lo = _frac_at_angle(half, g) if g.pattern == "wheel_tripod" else d
                assert f_lo < PH.STANCE_CUT_CYCLES < f_td, (leg_name, gait, sinkage)


def _stance_peaks(run: SimRun, leg: int) -> np.ndarray:
    """Largest current of ``leg`` in each of its own cycles (angle wrap to wrap)."""
    ang, cur = run.frames.leg_angle_rad[:, leg], run.frames.motor_current_a[:, leg]
    wraps = np.flatnonzero(np.diff(ang) < -math.pi) + 1
    return np.array([cur[a:b].max() for a, b in zip(wraps[:-1], wraps[1:], strict=True)])


def test_irregularity_scale_scales_the_stance_to_stance_variation() -> None:
    # fc 1.25 Hz: 40 frames per cycle, so every cycle is sampled at the same phases and
    # only the ground can make one stance differ from the next.
    gait = Gait(name="g1.25", mode="walk", pattern="buehler_tripod", fc_hz=1.25)

    def spread(scale: float) -> float:
        run = simulate(Course.single("concrete", 1000.0), gait, seed=0, duration_s=60.0,
                       noise_scale=0.0, irregularity_scale=scale)
        return float(np.std(_stance_peaks(run, 1)))

    assert spread(0.0) < 1e-9  # every stance alike: no ground variation, no noise
    nominal, rough = spread(1.0), spread(1.5)
    assert nominal > 0.05
    assert rough / nominal == pytest.approx(1.5, rel=0.05)  # linear in the draws on concrete
    with pytest.raises(ValueError, match="noise_scale must be a finite number >= 0"):
        simulate(Course.single("concrete", 10.0), "A", seed=0, duration_s=1.0, noise_scale=-1)
