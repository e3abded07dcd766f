"""Constants of the simulated robot: what is fitted to the thesis, and what is set by hand.

Fitted (fit targets: the thesis's speed and energy tables, facts.json
``calibration_ground_speed_mps`` and ``calibration_energy_per_metre_j``, which also carry
Table 3-1 and Table 5-2): ``SLIP`` and ``DRIVE_LOSS``, at the thesis's five cycle frequencies
``FC_KNOTS_HZ`` and interpolated linearly in fc (clamped outside), and where needed
``STANCE_CURRENT_A`` (below). They are written by
``python -m backend.sim.fit --iters 8 --write`` (simulate -> measure -> correct on seeds
100..109, which the tests, the experiments and ``gaitwise calibrate`` never use). ``SLIP``
sets the speed and touches no signal the terrain classifier sees beyond the body's forward
sway; ``DRIVE_LOSS`` sets the battery power and touches none.

Set by hand (physical, documented here and in ``terrains.py``; nothing is fitted to a
classification accuracy): ``IRREGULARITY``, the terrains' hardness, damping and sinkage, the
battery and motor constants. ``STANCE_CURRENT_A`` (the load a terrain puts on a leg in
stance) was fitted to energy per metre in an earlier version and is kept; the fit scales it
only where energy per metre would otherwise need a drive loss below 1 (dry sand, wet sand at
2.05 Hz, grass at 1.146 Hz in the fit of issue 10). How well the terrains can then be told
apart is measured, not chosen: ``gaitwise calibrate --separability``, ``gaitwise experiments``.

Re-run the fit to change the fitted tables; ``tests/backend/sim/test_sim_calibration.py``
checks the result on held-out seeds 0..4.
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
# terrain puts on a leg in stance, per terrain and fc. Fitted to energy per metre (module
# docstring): lowered by the fit only where a drive loss would have to fall below 1.
STANCE_CURRENT_A: dict[str, tuple[float, ...]] = {
    'concrete': (1.7743, 1.6843, 1.9162, 2.2325, 2.0112),
    'grass': (1.769, 1.6903, 1.8442, 1.9175, 1.3483),
    'dry_sand': (0.9077, 0.9915, 1.122, 1.3112, 1.7653),
    'wet_sand': (1.1996, 1.2678, 1.3643, 1.3326, 1.3731),
}

# Drive losses: battery power per unit of motor electrical power, per terrain and fc (>= 1).
# The leg currents in the frames are estimates from a motor model (facts.json
# robot.motor_current); the battery sees the real draw, which also pays for gearbox and driver
# losses that grow with load (grit in the gearboxes on sand, stalls on hard ground at high
# fc). This is the table the energy-per-metre calibration adjusts, so that calibrating energy
# does not change the signals the terrain classifier sees.
DRIVE_LOSS: dict[str, tuple[float, ...]] = {
    'concrete': (1.0638, 1.1814, 1.0055, 1.1319, 1.1668),
    'grass': (1.0051, 1.0942, 1.0745, 1.0682, 1.2595),
    'dry_sand': (1.0285, 1.0125, 1.0366, 1.0315, 1.0427),
    'wet_sand': (1.0473, 1.0244, 1.0464, 1.1289, 1.0127),
}

# Ground irregularity per terrain: the standard deviation of the stance-to-stance variation
# of hardness, sinkage and load (relative units; hardness and sinkage vary by irr * (0.3 +
# 0.7 * property), load by 0.4 * irr), drawn for every touchdown of every leg. Set by hand
# from what the ground is like, one value per terrain at every fc, never fitted: poured
# concrete and tile are even (joints, grit); wet sand is firm and fairly even; dry sand is
# loose, rippled and full of footprints; grass hides tufts, roots and holes; the surf's
# bottom is scoured and moved by every wave. Deep water has no ground to vary.
IRREGULARITY: dict[str, float] = {
    "concrete": 0.10,
    "tile": 0.05,
    "grass": 0.35,
    "dry_sand": 0.30,
    "wet_sand": 0.20,
    "surf": 0.40,
    "water": 0.0,
}

# Version of the signal model in physics.py: part of the training-recipe fingerprint (every
# UPPER_CASE constant here is), so a changed physics retrains the cached default model.
# 2: each leg feels the ground under its own foot; ground drawn per leg and stance.
PHYSICS_VERSION = 2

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
