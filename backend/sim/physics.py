"""The physical story that turns gait + ground under each foot + leg type into sensor signals.

Everything here is vectorised over frames (and legs): one call makes a whole segment of
frames with one gait and one terrain under each of the six feet. Values at frame ``k``
depend only on ``k``, the gait clock, the terrains, the seed and the distance at the segment
start, never on how a run is cut into segments, so chunked and batch runs agree to the byte.

The story (issue 2 sec. 3, issue 10 sec. 4):

- Each leg feels the ground under its own foot. The feet are under the hips, 0.24 m ahead of
  and behind the body centre (``backend.sim.legs.LEG_X_M``), so a boundary between terrains
  reaches the front legs first and the rear legs 0.48 m (about a stride) later; the body's
  signals (bounce, speed, waves) blend the legs' grounds.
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
- Ground irregularity: every touchdown of every leg meets its own patch of ground (harder or
  softer, deeper or shallower, more or less load; ``params.IRREGULARITY``, hand-set per
  terrain), drawn per leg and per stance. A leg's stance index turns over in mid-swing, while
  that foot is in the air, so the draws follow each leg's own steps, not the reference leg's
  encoder wrap where the packetizer cuts (tripod B's stances straddle every packet boundary).
- White sensor noise is seeded. ``noise_scale`` and ``irregularity_scale`` multiply both for
  robustness runs (1 = nominal).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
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
# Ground draws per stance: (hardness, sinkage, load) for each of the 6 legs.
LATENT_PER_LEG = 3
LATENT_WIDTH = 6 * LATENT_PER_LEG
# A leg's stance index turns over at this fraction of its own cycle: in the Buehler clock's
# swing (lift-off at duty 0.62, the earliest touchdown, a sunk Ninja leg, at 0.94) and in the
# airborne part of the wheel-mode tripod's turn, so no stance is ever split between two draws.
STANCE_CUT_CYCLES = 0.78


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
    latent: BlockedNormal  # per stance index, each leg in its own columns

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


def _ground_waves(t_s: NDArray[np.float64], ground: Sequence[Terrain], trial: TrialDraw
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The waves each foot's ground would give the body, averaged over the six legs.

    Straddling the surf line, the body is only partly in the breaking waves.
    """
    out = [np.zeros_like(t_s), np.zeros_like(t_s), np.zeros_like(t_s)]
    for terrain, count in Counter(ground).items():
        for acc, part in zip(out, _waves(t_s, terrain, trial), strict=True):
            acc += part * (count / len(ground))
    return out[0], out[1], out[2]


def synthesize(
    *, k0: int, n: int, run_k0: int, clock: LegClock, gait: Gait, ground: Sequence[Terrain],
    leg: LegType, trial: TrialDraw, streams: Streams, x0_m: float,
    halted: bool = False, halt_angles: NDArray[np.float64] | None = None,
    noise_scale: float = 1.0, irregularity_scale: float = 1.0,
) -> Segment:
    """Synthesize frames ``k0 .. k0+n-1`` with one gait and one terrain under each foot.

    Parameters
    ----------
    k0, n : int
        First frame index of the run and number of frames.
    run_k0 : int
        Gait-clock frame count at ``k0`` (frames spent walking, halts excluded).
    clock : LegClock
        Gait clock in gait time ``run_k * DT_S`` (s).
    ground : sequence of 6 Terrain
        The terrain under each leg's foot, in leg order.
    x0_m : float
        Distance travelled by the body centre at frame ``k0`` (m).
    halted : bool
        Legs stopped at ``halt_angles`` (shape (6,), rad unwrapped); the robot stands.
    noise_scale, irregularity_scale : float
        Multipliers (>= 0) on the white sensor noise and on the ground irregularity.
    """
    if len(ground) != 6:
        raise ValueError(f"ground must give the terrain under each of 6 legs, got {len(ground)}")
    t_s = np.asarray((k0 + np.arange(n, dtype=np.int64)) * DT_S, dtype=np.float64)
    noise = streams.noise.rows(k0, k0 + n) * noise_scale
    heave, wave_az, wave_pitch = _ground_waves(t_s, ground, trial)
    buoy = np.array([t.buoyancy for t in ground])
    touch = np.array([t.ground_contact for t in ground])
    accel = np.zeros((n, 3))
    gyro = np.zeros((n, 3))
    if halted:
        assert halt_angles is not None
        theta = np.broadcast_to(halt_angles, (n, 6)).copy()
        omega = np.zeros((n, 6))
        idle = np.where(touch, idle_current_a(leg) * (1.0 - buoy), 0.0)
        current = np.broadcast_to(idle, (n, 6)).copy()
        spike_fix = None
        speed = np.zeros(n)
    else:
        tg = (run_k0 + np.arange(n, dtype=np.int64)) * DT_S
        p = clock.phase(tg)
        theta = clock.angles(tg)
        if gait.mode == "walk":
            current, omega, speed, spike_fix = _walk(p, theta, gait, ground, leg, trial,
                                                     streams, accel, gyro, irregularity_scale)
        else:
            current, omega, speed = _swim(p, theta, gait, ground, trial, accel, gyro)
            spike_fix = None
    accel[:, 2] += GRAVITY_MPS2 + wave_az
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
    # Battery: electronics plus each motor's electrical power I * (I R + ke * omega), no regen,
    # through the drive losses of the ground that motor's leg is on.
    i_power = i_power + trial.current_bias
    motor_w = np.maximum(i_power * (P.MOTOR_R_OHM * i_power + P.MOTOR_KE_V_S_PER_RAD * omega),
                         0.0)
    power_w = P.ELECTRONICS_POWER_W + (motor_w * _drive_loss(gait, ground, halted)).sum(axis=1)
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


def _drive_loss(gait: Gait, ground: Sequence[Terrain], halted: bool) -> NDArray[np.float64]:
    """Battery power per unit of motor power of each leg (params.DRIVE_LOSS; 1 when halted)."""
    if halted:
        return np.ones(len(ground))
    return np.array([P.interp_table(P.DRIVE_LOSS[_table_terrain(t)], gait.fc_hz)
                     for t in ground])


def stance_index(p: NDArray[np.float64]) -> NDArray[np.int64]:
    """Each leg's stance count at clock phase ``p`` (cycles, shape (n,)): shape (n, 6), >= 0.

    Leg ``i`` starts a new stance index when its own cycle passes ``STANCE_CUT_CYCLES``
    (mid-swing, foot in the air), so one index covers exactly one ground contact.
    """
    q = np.asarray(p, dtype=np.float64)[:, None] - _LAG - STANCE_CUT_CYCLES
    return np.floor(q).astype(np.int64) + 2  # >= 0 from phase 0 on (lag 0.5 + cut 0.78 < 2)


def _stance_latent(p: NDArray[np.float64], streams: Streams) -> NDArray[np.float64]:
    """Ground draws of each leg's current stance: standard normals, shape (n, 6, 3).

    Row ``s`` of the latent stream holds stance ``s`` of every leg (leg ``i`` in columns
    ``3i .. 3i+2``: hardness, sinkage, load).
    """
    idx = stance_index(p)
    n = idx.shape[0]
    rows = streams.latent.take(idx.ravel()).reshape(n, 6, 6, LATENT_PER_LEG)
    legs = np.arange(6)
    return rows[:, legs, legs, :]


def _walk(p: NDArray[np.float64], theta: NDArray[np.float64], gait: Gait,
          ground: Sequence[Terrain], leg: LegType, trial: TrialDraw, streams: Streams,
          accel: NDArray[np.float64], gyro: NDArray[np.float64], irregularity_scale: float
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                     NDArray[np.float64]]:
    """Walking gait: (leg currents (n, 6) A, leg speeds (n, 6) rad/s, body speed (n,) m/s,
    battery-side spike correction (n, 6) A); adds to ``accel`` and ``gyro`` in place.

    Per-leg quantities (shape (6,) or (n, 6)) use the terrain under that leg; body
    quantities average over the legs.
    """
    fc = gait.fc_hz
    n = p.shape[0]
    q = p[:, None] - _LAG
    f = q - np.floor(q)
    d, sweep = gait.duty_factor, gait.sweep_rad
    wheel = gait.pattern == "wheel_tripod"
    if wheel:
        omega = np.full((n, 6), _TWO_PI * fc)
        w_st = w_sw = _TWO_PI * fc
    else:
        w_st = sweep * fc / d
        w_sw = (_TWO_PI - sweep) * fc / (1 - d)
        omega = np.where(f < d, w_st, w_sw)
    names = [_table_terrain(t) for t in ground]
    hard = np.array([t.hardness for t in ground])
    sink = np.array([t.sinkage for t in ground])
    damping = np.array([t.damping for t in ground])
    buoy = np.array([t.buoyancy for t in ground])
    drag = np.array([t.drag for t in ground])
    touch = np.array([t.ground_contact for t in ground])
    irr = np.array([P.IRREGULARITY[t.name] for t in ground]) * irregularity_scale
    # Each stance the leg meets its own patch of ground: harder or softer, deeper or
    # shallower, more or less load (params.IRREGULARITY). Gaussian variation, clipped at 0
    # only in rare stances on soft ground.
    z = _stance_latent(p, streams)
    hard_c = np.maximum(hard + irr * (0.3 + 0.7 * hard) * z[:, :, 0], 0.0)  # (n, 6)
    sink_c = np.maximum(sink + irr * (0.3 + 0.7 * sink) * z[:, :, 1], 0.0)
    load_c = np.maximum(1.0 + 0.4 * irr * z[:, :, 2], 0.2)

    speed_m = float(np.mean([mean_walk_speed_mps(gait, t, leg) for t in ground]))
    speed_m *= trial.speed_factor
    # Ground contact window of each leg: from touchdown of the compliant arc (earlier when
    # sinking) to lift-off at the end of the Buehler stance (wheel mode: the arc's far end).
    half_span = 0.5 * leg.compliance_span_rad * (1.0 + 0.3 * sink)  # (6,)
    f_td = np.array([_frac_at_angle(-h, gait) for h in half_span])
    f_lo = np.array([_frac_at_angle(h, gait) for h in half_span]) if wheel else np.full(6, d)
    contact_frac = (f_lo - f_td) % 1.0
    late = f_td >= d  # touchdown at the end of the fast swing (Buehler clock)
    w_td = np.where(wheel | late, w_sw, w_st)
    brake = np.where(~wheel & late, w_sw - w_st, 0.0)
    tau_f = np.mod(f - f_td, 1.0)
    contact = (tau_f < contact_frac) & touch
    u = np.where(contact, tau_f / contact_frac, 0.0)
    tau_s = tau_f / fc

    stance_a = np.array([P.interp_table(P.STANCE_CURRENT_A[nm], fc) for nm in names])
    stance_a = stance_a * leg.current_scale * trial.current_factor * (1.0 - buoy)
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
    i_water = WATER_DRAG_A * drag * omega * omega * (~contact)
    current = i_stance + i_spike + i_damp + i_motor + i_water

    # Body: bounce at 2*fc (tripods alternate), roll at fc, impulses at touchdown; the body
    # rides on all six legs, so it feels the mean of their grounds.
    rhythm = 2.0 * _TWO_PI * p
    on_ground = touch.astype(np.float64)
    bounce_gain = (fc / 1.332) ** 2 * (0.5 + 0.5 * hard_c.mean(axis=1) - 0.3 * sink_c.mean(axis=1))
    bounce_gain *= max(1.0 - 0.5 * float(damping.mean()), 0.1) * (1.0 - float(buoy.mean()))
    bounce_gain *= 0.1 + 0.9 * float(on_ground.mean())  # afloat, the legs barely bounce it
    impulse_leg = np.where(contact, hard_c * IMPACT_MPS2_PER_RADPS * w_td
                           * np.exp(-tau_s / 0.03), 0.0)
    # Over a steady cycle the body does not accelerate on average: the touchdown impulses
    # and the sag are felt relative to their cycle means (the legs' average push holds g).
    impulse = (impulse_leg - on_ground * hard_c * IMPACT_MPS2_PER_RADPS * w_td * 0.03 * fc
               ).sum(axis=1)
    sag = SAG_MPS2 * (np.where(contact, sink_c * np.sin(np.pi * u), 0.0)
                      - on_ground * sink_c * contact_frac * 2.0 / np.pi).sum(axis=1) / 3.0
    damp_body = float(damping.mean())
    accel[:, 2] += BOUNCE_MPS2 * bounce_gain * np.cos(rhythm) + impulse - sag
    accel[:, 0] += (-speed_m * 0.25 * 2 * _TWO_PI * fc * np.sin(rhythm) + 0.3 * impulse)
    accel[:, 1] += 0.5 * max(1.0 - 0.4 * damp_body, 0.1) * np.sin(_TWO_PI * p)
    gyro[:, 0] += 0.12 * np.cos(_TWO_PI * p) + 0.01 * (i_spike * _LEFT).sum(axis=1)
    gyro[:, 1] += 0.08 * np.cos(rhythm + 0.6) + 0.01 * impulse
    gyro[:, 2] += 0.03 * np.sin(_TWO_PI * p) + 0.004 * (i_stance * _TRIPOD_SIGN).sum(axis=1)

    if touch.any():
        speed = speed_m * (1.0 + 0.25 * np.cos(rhythm))
    else:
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


def _swim(p: NDArray[np.float64], theta: NDArray[np.float64], gait: Gait,
          ground: Sequence[Terrain], trial: TrialDraw, accel: NDArray[np.float64],
          gyro: NDArray[np.float64]
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    fc = gait.fc_hz
    n = p.shape[0]
    omega = np.zeros((n, 6))
    for i in range(6):
        if swim_leg_active(gait, i):
            lag = 0.5 if i in (2, 5) else 0.0
            omega[:, i] = -gait.swim_amplitude_rad * _TWO_PI * fc * np.sin(
                _TWO_PI * (p - lag))
    speed_m = float(np.mean([mean_swim_speed_mps(gait, t) for t in ground]))
    speed_m *= trial.speed_factor
    wet = np.array([t.depth_m > 0 for t in ground])
    drag = np.array([max(t.drag, 0.3) for t in ground])
    # In water the flippers push water: current ~ omega^2 (thrust), sign of motion. On land
    # they scrape the ground: friction, no thrust. Each flipper by the ground under it.
    in_water = 0.05 * omega * np.abs(omega) * drag + FRICTION_A * np.sign(omega)
    on_land = 0.4 * np.sign(omega) * (np.abs(omega) > 0.05) + 0.02 * omega
    current = np.where(wet, in_water, on_land) * trial.current_factor
    stroke = 2.0 * _TWO_PI * p
    accel[:, 0] += 0.3 * np.sin(stroke) * (speed_m / 0.5)
    accel[:, 2] += 0.2 * np.cos(_TWO_PI * p)
    gyro[:, 1] += 0.1 * np.sin(_TWO_PI * p)
    speed = np.maximum(speed_m * (1.0 + 0.3 * np.cos(stroke)), 0.0)
    return current, omega, speed
