"""The physical story that turns gait + terrain + leg type into sensor signals.

Everything here is vectorised over frames (and legs): one call makes a whole segment of
frames with one gait on one terrain. Values at frame ``k`` depend only on ``k``, the gait
clock, the terrain, the seed and the distance at the segment start, never on how a run is cut
into segments, so chunked and batch runs agree to the byte.

The story (issue 2 sec. 3):

- Each leg is in ground contact from touchdown (its compliant arc meets the ground, earlier
  on sand where it sinks) until lift-off at the end of the Buehler stance. Stance current
  follows the body weight on the tripod (less in water: buoyancy) and ramps up as the leg digs
  into sand.
- Touchdown after the Buehler clock's fast swing on hard ground gives a current spike (the
  motor is stopped hard, then brakes from swing to stance speed) and a vertical acceleration
  impulse; the wheel-mode tripod touches down at a third of the speed and never brakes.
- Grass damps: vegetation resists the moving leg (current proportional to leg speed) and damps
  the body's bounce.
- The body bounces with the tripod rhythm at 2*fc (vertical acceleration), rolls at fc.
- Speed = stride * fc * (1 - slip): slip grows on hard ground at high fc (legs bounce off)
  and on sand at low fc (legs dig); calibrated per terrain and fc (``params.SLIP``).
- Water: buoyancy takes load off the legs, drag loads paddling legs (current ~ omega^2),
  surf waves heave the body; only a swim gait makes progress in deep water.
- Battery power = electronics + drive loss x sum of the motors' electrical power
  I * (I R + ke * omega) (no regeneration); touchdown spikes enter it as frame averages.
- Cycle-to-cycle terrain irregularity (per leg cycle of the reference leg) and white sensor
  noise are seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.sim import params as P
from backend.sim.legs import GRAVITY_MPS2, LegType, idle_current_a
from backend.sim.noise import BlockedNormal
from backend.sim.terrains import Terrain
from pipeline.gaits import LEG_PHASE_CYCLES, TRIPOD_A, Gait, LegClock, swim_leg_active

DT_S = 0.02
_TWO_PI = 2.0 * math.pi
_LAG = np.asarray(LEG_PHASE_CYCLES)
_LEFT = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
_TRIPOD_SIGN = np.array([1.0 if i in TRIPOD_A else -1.0 for i in range(6)])

# Signal constants (physical scale of each effect); chosen by hand to give the magnitudes
# of the thesis's plots (Fig 4-12 current spikes up to ~8 A, Fig 5-4 currents and Az).
SPIKE_A_PER_RADPS = 0.16  # touchdown spike per unit touchdown leg speed, hardness 1
BRAKE_A_PER_RADPS = 0.06  # extra spike for braking from swing to stance speed
SPIKE_DECAY_S = 0.03
SPIKE_RING_S = 0.13
DAMP_A_PER_RADPS = 0.04  # grass: vegetation drag on the moving leg
FRICTION_A = 0.05
VISCOUS_A_PER_RADPS = 0.004
WATER_DRAG_A = 0.004  # per (rad/s)^2 of paddling leg
IMPACT_MPS2_PER_RADPS = 0.09
BOUNCE_MPS2 = 1.6  # vertical bounce amplitude at fc 1.332 Hz on hard ground
SAG_MPS2 = 1.2
NOISE_CURRENT_A = 0.06
NOISE_ACCEL_MPS2 = 0.12
NOISE_GYRO_RADPS = 0.015
NOISE_ENCODER_RAD = 0.002
SWIM_SPEED_PER_RAD_HZ = 0.6  # m/s per (amplitude rad * fc Hz) in open water
WALK_IN_WATER_MPS = 0.02
SWIM_ON_LAND_MPS = 0.01

# Noise stream widths: 6 currents, 3 accel, 3 gyro, 6 encoders, 2 battery.
NOISE_WIDTH = 20
LATENT_WIDTH = 3


@dataclass(frozen=True, slots=True)
class TrialDraw:
    """What varies from one seeded trial to the next (the thesis ran 5 per setting)."""

    speed_factor: float
    current_factor: float
    wave_phase_rad: float
    accel_bias: NDArray[np.float64]
    gyro_bias: NDArray[np.float64]
    current_bias: NDArray[np.float64]


def trial_draw(seed: int) -> TrialDraw:
    rng = np.random.default_rng([int(seed), 0x7A1])
    return TrialDraw(
        speed_factor=float(1.0 + P.TRIAL_SPEED_SD * rng.standard_normal()),
        current_factor=float(1.0 + P.TRIAL_CURRENT_SD * rng.standard_normal()),
        wave_phase_rad=float(rng.uniform(0, _TWO_PI)),
        # Small, so that trials differ mostly by the terrain they meet, not by the sensors.
        accel_bias=0.01 * rng.standard_normal(3),
        gyro_bias=0.001 * rng.standard_normal(3),
        current_bias=0.005 * rng.standard_normal(6),
    )


@dataclass(frozen=True, slots=True)
class Streams:
    """The seeded random streams of one run."""

    noise: BlockedNormal  # per frame
    latent: BlockedNormal  # per reference-leg cycle

    @staticmethod
    def for_seed(seed: int) -> Streams:
        return Streams(BlockedNormal(seed, 1, NOISE_WIDTH), BlockedNormal(seed, 2, LATENT_WIDTH))


def _table_terrain(terrain: Terrain) -> str:
    return P.BORROW.get(terrain.name, terrain.name)


def mean_walk_speed_mps(gait: Gait, terrain: Terrain, leg: LegType) -> float:
    """Cycle-averaged ground speed (m/s) of a walking gait on a terrain, before trial noise."""
    fc = gait.fc_hz
    if not terrain.ground_contact:
        return WALK_IN_WATER_MPS * fc / 1.5
    slip = P.interp_table(P.SLIP[_table_terrain(terrain)], fc)
    if terrain.name == "tile":  # slick hard tile: RHex legs bounce and slip at high fc
        slip += (leg.high_fc_slip_per_hz + P.TILE_EXTRA_SLIP_PER_HZ) * max(fc - 1.5, 0.0)
    if gait.pattern == "wheel_tripod":
        slip += 0.05  # the slow-stance push of the Buehler clock is lost
    slip = min(max(slip, 0.0), 0.97)
    speed = fc * leg.stride_m * (1.0 - slip)
    # Buoyancy takes weight, and with it traction, off the legs.
    return speed * (1.0 - 0.6 * terrain.buoyancy)


def mean_swim_speed_mps(gait: Gait, terrain: Terrain) -> float:
    """Cycle-averaged speed (m/s) of a swim gait: thrust needs water under the body."""
    if terrain.depth_m <= 0.0:
        return SWIM_ON_LAND_MPS
    open_water = SWIM_SPEED_PER_RAD_HZ * gait.swim_amplitude_rad * gait.fc_hz
    # In surf the flippers hit the bottom and the waves break: about half the thrust.
    return open_water * (1.0 if not terrain.ground_contact else 0.45)


def _frac_at_angle(angle: float, gait: Gait) -> float:
    """Cycle fraction (0..1) at which a walking leg passes ``angle`` (mod 2*pi)."""
    start = gait.offset_rad - gait.sweep_rad / 2
    rel = (angle - start) % _TWO_PI
    if gait.pattern == "wheel_tripod":
        return rel / _TWO_PI
    d, s = gait.duty_factor, gait.sweep_rad
    if rel < s:
        return d * rel / s
    return d + (1 - d) * (rel - s) / (_TWO_PI - s)


@dataclass(frozen=True, slots=True)
class Segment:
    """Output of one synthesis call: n frames (columns) plus truth and the end distance."""

    leg_angle_rad: NDArray[np.float64]
    motor_current_a: NDArray[np.float64]
    accel_mps2: NDArray[np.float64]
    gyro_radps: NDArray[np.float64]
    battery_v: NDArray[np.float64]
    battery_a: NDArray[np.float64]
    speed_mps: NDArray[np.float64]
    x_m: NDArray[np.float64]  # distance at each frame, shape (n,)
    x_next_m: float  # distance at the frame after the segment
    heave_m: NDArray[np.float64]


def _waves(t_s: NDArray[np.float64], terrain: Terrain, trial: TrialDraw
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Heave (m), vertical acceleration (m/s^2) and pitch rate (rad/s) of the waves."""
    if terrain.wave_height_m <= 0:
        z = np.zeros_like(t_s)
        return z, z, z
    w = _TWO_PI / terrain.wave_period_s
    ph = w * t_s + trial.wave_phase_rad
    amp = terrain.wave_height_m / 2
    heave = amp * np.sin(ph)
    return heave, -amp * w * w * np.sin(ph), 0.15 * amp * w * np.cos(ph)


def synthesize(
    *, k0: int, n: int, run_k0: int, clock: LegClock, gait: Gait, terrain: Terrain,
    leg: LegType, trial: TrialDraw, streams: Streams, x0_m: float,
    halted: bool = False, halt_angles: NDArray[np.float64] | None = None,
) -> Segment:
    """Synthesize frames ``k0 .. k0+n-1`` with one gait on one terrain.

    Parameters
    ----------
    k0, n : int
        First frame index of the run and number of frames.
    run_k0 : int
        Gait-clock frame count at ``k0`` (frames spent walking, halts excluded).
    clock : LegClock
        Gait clock in gait time ``run_k * DT_S`` (s).
    x0_m : float
        Distance travelled at frame ``k0`` (m).
    halted : bool
        Legs stopped at ``halt_angles`` (shape (6,), rad unwrapped); the robot stands.
    """
    t_s = np.asarray((k0 + np.arange(n, dtype=np.int64)) * DT_S, dtype=np.float64)
    noise = streams.noise.rows(k0, k0 + n)
    heave, wave_az, wave_pitch = _waves(t_s, terrain, trial)
    buoy = terrain.buoyancy
    g_eff = GRAVITY_MPS2
    accel = np.zeros((n, 3))
    gyro = np.zeros((n, 3))
    if halted:
        assert halt_angles is not None
        theta = np.broadcast_to(halt_angles, (n, 6)).copy()
        omega = np.zeros((n, 6))
        idle = idle_current_a(leg) * (1.0 - buoy) if terrain.ground_contact else 0.0
        current = np.full((n, 6), idle)
        spike_fix = None
        speed = np.zeros(n)
    else:
        tg = (run_k0 + np.arange(n, dtype=np.int64)) * DT_S
        p = clock.phase(tg)
        theta = clock.angles(tg)
        if gait.mode == "walk":
            current, omega, speed, spike_fix = _walk(p, theta, gait, terrain, leg, trial,
                                                     streams, accel, gyro)
        else:
            current, omega, speed = _swim(p, theta, gait, terrain, trial, accel, gyro)
            spike_fix = None
    accel[:, 2] += g_eff + wave_az
    gyro[:, 1] += wave_pitch
    # Sensor noise and the trial's biases.
    # The battery sensor averages over the sample period, the motor-current estimate does
    # not: brief touchdown spikes enter the battery power as their frame average, so energy
    # does not depend on where the 50 Hz samples happen to fall on the spikes.
    i_power = current if spike_fix is None else current + spike_fix
    current = current + trial.current_bias + NOISE_CURRENT_A * noise[:, 0:6]
    accel += trial.accel_bias + NOISE_ACCEL_MPS2 * noise[:, 6:9]
    gyro += trial.gyro_bias + NOISE_GYRO_RADPS * noise[:, 9:12]
    enc = theta + NOISE_ENCODER_RAD * noise[:, 12:18]
    leg_angle = np.mod(enc + math.pi, _TWO_PI) - math.pi
    # Battery: electronics plus each motor's electrical power I * (I R + ke * omega), no regen.
    i_power = i_power + trial.current_bias
    motor_w = np.maximum(i_power * (P.MOTOR_R_OHM * i_power + P.MOTOR_KE_V_S_PER_RAD * omega),
                         0.0).sum(axis=1)
    power_w = P.ELECTRONICS_POWER_W + motor_w * _drive_loss(gait, terrain, halted)
    v_oc = P.BATTERY_OPEN_V
    # V = Voc - R * P / V  ->  the positive root of V^2 - Voc V + R P = 0.
    battery_v = 0.5 * (v_oc + np.sqrt(np.maximum(v_oc * v_oc - 4 * P.BATTERY_R_OHM * power_w, 0.0)))
    battery_a = power_w / battery_v
    battery_v = battery_v + 0.01 * noise[:, 18]
    battery_a = battery_a + 0.005 * noise[:, 19]
    steps = np.empty(n + 1)
    steps[0] = x0_m
    steps[1:] = speed * DT_S
    xs = np.cumsum(steps)  # sequential, so chunked runs give the same sums
    return Segment(leg_angle, current, accel, gyro, battery_v, battery_a, speed, xs[:n],
                   float(xs[n]), heave)


def _drive_loss(gait: Gait, terrain: Terrain, halted: bool) -> float:
    """Battery power per unit of motor power (params.DRIVE_LOSS; 1 when halted)."""
    if halted:
        return 1.0
    return P.interp_table(P.DRIVE_LOSS[_table_terrain(terrain)], gait.fc_hz)


def _cycle_latent(theta0: NDArray[np.float64], streams: Streams) -> NDArray[np.float64]:
    """Per-cycle terrain variation, constant over one encoder cycle of the reference leg.

    The reference leg's encoder wraps at +-pi; its cycle count is ``floor((theta + pi)/2pi)``.
    Returns shape (n, LATENT_WIDTH) standard normals.
    """
    cyc = np.floor((theta0 + math.pi) / _TWO_PI).astype(np.int64)
    return streams.latent.take(np.maximum(cyc, 0))


def _walk(p: NDArray[np.float64], theta: NDArray[np.float64], gait: Gait, terrain: Terrain,
          leg: LegType, trial: TrialDraw, streams: Streams, accel: NDArray[np.float64],
          gyro: NDArray[np.float64]
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                     NDArray[np.float64]]:
    """Walking gait: (leg currents (n, 6) A, leg speeds (n, 6) rad/s, body speed (n,) m/s,
    battery-side spike correction (n, 6) A); adds to ``accel`` and ``gyro`` in place."""
    fc = gait.fc_hz
    n = p.shape[0]
    q = p[:, None] - _LAG
    f = q - np.floor(q)
    d, sweep = gait.duty_factor, gait.sweep_rad
    if gait.pattern == "wheel_tripod":
        omega = np.full((n, 6), _TWO_PI * fc)
        w_st = w_sw = _TWO_PI * fc
    else:
        w_st = sweep * fc / d
        w_sw = (_TWO_PI - sweep) * fc / (1 - d)
        omega = np.where(f < d, w_st, w_sw)
    tname = _table_terrain(terrain)
    irr = P.interp_table(P.IRREGULARITY[tname], fc)
    g_hard = P.interp_table(P.HARDNESS_GAIN[tname], fc)
    g_sink = P.interp_table(P.SINKAGE_GAIN[tname], fc)
    damping = terrain.damping * P.interp_table(P.DAMPING_GAIN[tname], fc)
    z = _cycle_latent(theta[:, 0], streams)
    # Each cycle the leg meets a slightly different patch of ground: harder or softer, deeper
    # or shallower, more or less load. ``irr`` scales that variation (params.IRREGULARITY).
    # Gaussian variation keeps the classes' packets roughly Gaussian (as LDA assumes); the
    # clip at 0 only bites in rare cycles on soft ground.
    hard_c = np.maximum(terrain.hardness * g_hard
                        + irr * (0.3 + 0.7 * terrain.hardness) * z[:, 0], 0.0)
    sink_c = np.maximum(terrain.sinkage * g_sink
                        + irr * (0.3 + 0.7 * terrain.sinkage) * z[:, 1], 0.0)
    hard_c, sink_c = hard_c[:, None], sink_c[:, None]
    load_c = np.maximum(1.0 + 0.4 * irr * z[:, 2], 0.2)[:, None]

    speed_m = mean_walk_speed_mps(gait, terrain, leg) * trial.speed_factor
    # Ground contact window: from touchdown of the compliant arc (earlier when sinking) to
    # lift-off at the end of the Buehler stance (wheel mode: the arc's far end).
    half_span = 0.5 * leg.compliance_span_rad * (1.0 + 0.3 * terrain.sinkage)
    f_td = _frac_at_angle(-half_span, gait)
    if gait.pattern == "wheel_tripod":
        f_lo = _frac_at_angle(half_span, gait)
    else:
        f_lo = d
    contact_frac = (f_lo - f_td) % 1.0
    w_td = w_sw if (gait.pattern == "wheel_tripod" or f_td >= d) else w_st
    brake = (w_sw - w_st) if gait.pattern != "wheel_tripod" and f_td >= d else 0.0
    tau_f = np.mod(f - f_td, 1.0)
    contact = tau_f < contact_frac
    if not terrain.ground_contact:
        contact = np.zeros_like(contact)
    u = np.where(contact, tau_f / contact_frac, 0.0)
    tau_s = tau_f / fc

    stance_a = P.interp_table(P.STANCE_CURRENT_A[tname], fc) * leg.current_scale
    stance_a *= trial.current_factor * (1.0 - buoy_of(terrain))
    profile = (0.55 + 0.9 * np.sin(np.pi * u)) * (1.0 + 1.2 * sink_c * (u - 0.35))
    i_stance = np.where(contact, stance_a * load_c * profile, 0.0)
    ring = np.exp(-tau_s / SPIKE_DECAY_S) * np.cos(_TWO_PI * tau_s / SPIKE_RING_S)
    spike_amp = hard_c * (SPIKE_A_PER_RADPS * w_td + BRAKE_A_PER_RADPS * brake)
    i_spike = np.where(contact, spike_amp * ring, 0.0)
    i_spike_avg = np.where(contact, spike_amp * _ring_frame_mean(tau_s), 0.0)
    psi = np.mod(theta + math.pi, _TWO_PI) - math.pi
    near_ground = contact | (np.abs(psi) < 1.5 * half_span)
    i_damp = np.where(near_ground, damping * DAMP_A_PER_RADPS * omega, 0.0)
    i_motor = FRICTION_A + VISCOUS_A_PER_RADPS * omega
    i_water = WATER_DRAG_A * terrain.drag * omega * omega * (~contact)
    current = i_stance + i_spike + i_damp + i_motor + i_water

    # Body: bounce at 2*fc (tripods alternate), roll at fc, impulses at touchdown.
    rhythm = 2.0 * _TWO_PI * p
    bounce_gain = (fc / 1.332) ** 2 * (0.5 + 0.5 * hard_c[:, 0] - 0.3 * sink_c[:, 0])
    bounce_gain *= max(1.0 - 0.5 * damping, 0.1) * (1.0 - buoy_of(terrain))
    if not terrain.ground_contact:
        bounce_gain = bounce_gain * 0.1
    impulse_leg = np.where(contact, hard_c * IMPACT_MPS2_PER_RADPS * w_td
                           * np.exp(-tau_s / 0.03), 0.0)
    # Over a steady cycle the body does not accelerate on average: the touchdown impulses
    # and the sag are felt relative to their cycle means (the legs' average push holds g).
    impulse = (impulse_leg - hard_c * IMPACT_MPS2_PER_RADPS * w_td * 0.03 * fc).sum(axis=1)
    sag = SAG_MPS2 * (np.where(contact, sink_c * np.sin(np.pi * u), 0.0)
                      - sink_c * contact_frac * 2.0 / np.pi).sum(axis=1) / 3.0
    accel[:, 2] += BOUNCE_MPS2 * bounce_gain * np.cos(rhythm) + impulse - sag
    accel[:, 0] += (-speed_m * 0.25 * 2 * _TWO_PI * fc * np.sin(rhythm) + 0.3 * impulse)
    accel[:, 1] += 0.5 * max(1.0 - 0.4 * damping, 0.1) * np.sin(_TWO_PI * p)
    gyro[:, 0] += 0.12 * np.cos(_TWO_PI * p) + 0.01 * (i_spike * _LEFT).sum(axis=1)
    gyro[:, 1] += 0.08 * np.cos(rhythm + 0.6) + 0.01 * impulse
    gyro[:, 2] += 0.03 * np.sin(_TWO_PI * p) + 0.004 * (i_stance * _TRIPOD_SIGN).sum(axis=1)

    speed = speed_m * (1.0 + 0.25 * np.cos(rhythm))
    if not terrain.ground_contact:
        speed = np.full(n, speed_m)
    return current, omega, speed, i_spike_avg - i_spike


def _ring_frame_mean(tau_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean of the spike ring ``exp(-t/a) cos(2 pi t / T)`` over the frame ending at ``tau_s``.

    Closed form of the integral from ``max(tau - DT, 0)`` to ``tau``, divided by DT.
    """
    c = complex(-1.0 / SPIKE_DECAY_S, _TWO_PI / SPIKE_RING_S)
    lo = np.maximum(tau_s - DT_S, 0.0)
    val = (np.exp(c * tau_s) - np.exp(c * lo)) / c
    return np.asarray(val.real / DT_S)


def buoy_of(terrain: Terrain) -> float:
    """Fraction of the weight the water carries at this terrain."""
    return terrain.buoyancy


def _swim(p: NDArray[np.float64], theta: NDArray[np.float64], gait: Gait, terrain: Terrain,
          trial: TrialDraw, accel: NDArray[np.float64], gyro: NDArray[np.float64]
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    fc = gait.fc_hz
    n = p.shape[0]
    omega = np.zeros((n, 6))
    for i in range(6):
        if swim_leg_active(gait, i):
            lag = 0.5 if i in (2, 5) else 0.0
            omega[:, i] = -gait.swim_amplitude_rad * _TWO_PI * fc * np.sin(
                _TWO_PI * (p - lag))
    speed_m = mean_swim_speed_mps(gait, terrain) * trial.speed_factor
    if terrain.depth_m > 0:
        # Water pushes back on the flippers: current ~ omega^2 (thrust), sign of motion.
        current = 0.05 * omega * np.abs(omega) * max(terrain.drag, 0.3) + FRICTION_A * np.sign(
            omega)
    else:
        # On land the flippers scrape the ground: friction, no thrust.
        current = 0.4 * np.sign(omega) * (np.abs(omega) > 0.05) + 0.02 * omega
    current = current * trial.current_factor
    stroke = 2.0 * _TWO_PI * p
    accel[:, 0] += 0.3 * np.sin(stroke) * (speed_m / 0.5)
    accel[:, 2] += 0.2 * np.cos(_TWO_PI * p)
    gyro[:, 1] += 0.1 * np.sin(_TWO_PI * p)
    speed = np.maximum(speed_m * (1.0 + 0.3 * np.cos(stroke)), 0.0)
    return current, omega, speed
