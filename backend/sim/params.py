"""Calibrated constants of the simulated robot, frozen here.

Tables are given at the thesis's five cycle frequencies ``FC_KNOTS_HZ`` (facts.json
cycle_frequencies) and interpolated linearly in fc (clamped outside). How they were made:

1. ``python -m backend.sim.fit --iters 12 --write`` (simulate -> measure -> correct on
   seeds 100..109, which the tests and ``gaitwise calibrate`` never use) against facts.json
   ``calibration_ground_speed_mps`` (SLIP) and ``calibration_energy_per_metre_j`` (first
   STANCE_CURRENT_A, later frozen; then DRIVE_LOSS, which leaves the frames untouched).
2. ``python -m backend.sim.fit --iters 12 --sep-passes 2 --sep-seeds 10 --write``:
   Levenberg-Marquardt on IRREGULARITY and the signature gains against the thesis's
   separability (Fig 5-6 best fc per pair; 92.11 % four-terrain success at 1.332 Hz), then by
   hand at two knots (checked on seeds 100..109): 1.187 Hz concrete irregularity 0.2, grass
   hardness gain 0.5 and damping gain 2.5 (grass vs concrete best at 1.187 Hz); 1.332 Hz
   concrete irregularity 0.35 (four-terrain accuracy into 90-96 %).
3. ``python -m backend.sim.fit --iters 6 --write`` again (energy via DRIVE_LOSS only).

Re-run the fit to change them; ``tests/backend/sim/test_sim_calibration.py`` checks the
result on held-out seeds 0..4.
"""

from __future__ import annotations

import numpy as np

from pipeline.gaits import SPEED_FC_HZ

FC_KNOTS_HZ: tuple[float, ...] = SPEED_FC_HZ

# Slip: fraction of the nominal stride (leg rolling circumference) lost, per terrain and fc.
# Hard ground slips more at high fc (legs bounce off); sand slips a lot at low fc (the legs
# dig instead of pushing) and less as fc rises.
SLIP: dict[str, tuple[float, ...]] = {
    'concrete': (0.3315, 0.3008, 0.2332, 0.1569, 0.3929),
    'grass': (0.3873, 0.3548, 0.2813, 0.2354, 0.4418),
    'dry_sand': (0.6937, 0.6639, 0.6047, 0.5596, 0.533),
    'wet_sand': (0.638, 0.6101, 0.5567, 0.5165, 0.4816),
}

# Stance current (A per leg at mid-stance, full body weight on the tripod): the load the
# terrain puts on a leg in stance, per terrain and fc. First fitted to energy per metre,
# then frozen; the energy fit now adjusts DRIVE_LOSS only.
STANCE_CURRENT_A: dict[str, tuple[float, ...]] = {
    'concrete': (1.7743, 1.6843, 1.9162, 2.2325, 2.0112),
    'grass': (1.7889, 1.6903, 1.8442, 1.9175, 1.3483),
    'dry_sand': (0.9997, 1.0318, 1.244, 1.4484, 1.9621),
    'wet_sand': (1.1996, 1.2678, 1.3643, 1.3326, 1.4962),
}

# Drive losses: battery power per unit of motor electrical power, per terrain and fc (>= 1).
# The leg currents in the frames are estimates from a motor model (facts.json
# robot.motor_current); the battery sees the real draw, which also pays for gearbox and driver
# losses that grow with load (grit in the gearboxes on sand, stalls on hard ground at high
# fc). This is the table the energy-per-metre calibration adjusts, so that calibrating energy
# does not change the signals the terrain classifier sees.
DRIVE_LOSS: dict[str, tuple[float, ...]] = {
    'concrete': (1.0, 1.039, 1.0248, 1.0, 1.0),
    'grass': (1.0, 0.887, 1.0, 1.0, 1.0),
    'dry_sand': (0.9999, 1.0001, 1.0, 1.0, 1.0),
    'wet_sand': (1.0, 1.0, 1.0, 1.0, 1.0),
}

# Per-cycle terrain irregularity (standard deviation of the cycle-to-cycle variation of
# hardness, sinkage and load, relative units) per terrain and fc: how much the terrain's
# signature varies from one leg cycle to the next. Lowest at 1.332 Hz for most terrains,
# which makes 1.332 Hz the most separable fc (thesis Fig 5-6).
IRREGULARITY: dict[str, tuple[float, ...]] = {
    'concrete': (0.6601, 0.2, 0.35, 0.5473, 0.7),
    'grass': (0.7, 0.7, 0.4148, 0.4467, 0.1717),
    'dry_sand': (0.1857, 0.4461, 0.0579, 0.1118, 0.1968),
    'wet_sand': (0.3384, 0.0903, 0.0433, 0.2228, 0.2106),
}

# Signature gains: how strongly each terrain's hardness, sinkage and damping show in the
# signals at each fc (rate-dependent ground response: sand resists a fast leg differently
# from a slow one, grass damps a fast leg more).
HARDNESS_GAIN: dict[str, tuple[float, ...]] = {
    'concrete': (1.0801, 2.0, 0.7036, 1.5655, 1.3116),
    'grass': (0.779, 0.5, 1.0383, 1.5473, 2.0),
    'dry_sand': (1.0, 1.0, 1.0, 1.0, 1.0),
    'wet_sand': (1.4937, 2.0, 0.7783, 1.6169, 0.5),
}
SINKAGE_GAIN: dict[str, tuple[float, ...]] = {
    'concrete': (1.0, 1.0, 1.0, 1.0, 1.0),
    'grass': (1.0, 1.0, 1.0, 1.0, 1.0),
    'dry_sand': (0.6, 0.7838, 0.6, 0.6, 0.6),
    'wet_sand': (1.1245, 0.6, 1.5793, 1.6908, 0.6286),
}
DAMPING_GAIN: dict[str, tuple[float, ...]] = {
    'concrete': (1.0, 1.0, 1.0, 1.0, 1.0),
    'grass': (0.6, 2.5, 1.5324, 1.2114, 1.5315),
    'dry_sand': (1.0, 1.0, 1.0, 1.0, 1.0),
    'wet_sand': (1.0, 1.0, 1.0, 1.0, 1.0),
}

# Which thesis terrain's tables the extra terrains borrow (then modified by their physics).
BORROW: dict[str, str] = {"tile": "concrete", "surf": "wet_sand", "water": "wet_sand"}

# Tile is slicker than concrete: extra slip per Hz above 1.5 Hz (thesis Figs 4-7/4-8: RHex
# legs get bumpy and slow down at high fc on tile).
TILE_EXTRA_SLIP_PER_HZ = 0.06

# Electronics (computers, IMU, radios) draw this all the time (W).
ELECTRONICS_POWER_W = 3.0
BATTERY_OPEN_V = 25.2
BATTERY_R_OHM = 0.15
MOTOR_R_OHM = 0.8  # winding resistance seen at the leg current
MOTOR_KE_V_S_PER_RAD = 0.3  # back-EMF per leg angular speed

# Trial-to-trial variation (one draw per seed): relative sd of speed and current.
TRIAL_SPEED_SD = 0.012
TRIAL_CURRENT_SD = 0.012


def interp_table(table: tuple[float, ...], fc_hz: float) -> float:
    """Linear interpolation of a 5-knot table at ``fc_hz`` (clamped outside the knots)."""
    return float(np.interp(fc_hz, FC_KNOTS_HZ, table))
