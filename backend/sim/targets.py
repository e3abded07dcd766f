"""The thesis numbers the simulator is calibrated against (facts.json).

Source: shared/thesis/facts.json (S. Manjanna, "Efficient Robotic Walking by Learning Gaits
and Terrain Properties", McGill 2013) - ``calibration_ground_speed_mps``,
``calibration_energy_per_metre_j`` (calibration values chosen to match Table 3-1, Table 5-2
and the trends of Figs 3-4 and 3-5), ``table_3_1_optimal_fc`` (Table 3-1),
``table_5_2_value_of_switch`` (Table 5-2) and ``legs`` (ch. 4). The calibration tables are
the pipeline's (``pipeline.adapt``, which embeds them because it does no file I/O): one copy,
imported backend -> pipeline. The rest is copied here so the package and its tests do not
depend on the shared folder; a test checks everything against facts.json when it is there.
"""

from __future__ import annotations

from pipeline.adapt import CALIBRATION_ENERGY_J_PER_M as ENERGY_PER_METRE_J
from pipeline.adapt import CALIBRATION_FC_HZ as FC_HZ
from pipeline.adapt import CALIBRATION_SPEED_MPS as GROUND_SPEED_MPS

__all__ = ["BEST_FC_PAIRS", "ENERGY_PER_METRE_J", "FC_HZ", "FOUR_TERRAIN_ACCURACY_1332",
           "GROUND_SPEED_MPS", "SIT_TO_STAND_A", "TABLE_3_1", "TABLE_5_2"]

TABLE_3_1: dict[str, dict[str, float]] = {
    "concrete": {"max_ground_speed_fc": 1.703, "acceptable_power_fc": 1.332},
    "grass": {"max_ground_speed_fc": 1.703, "acceptable_power_fc": 1.703},
    "dry_sand": {"max_ground_speed_fc": 2.05, "acceptable_power_fc": 1.703},
    "wet_sand": {"max_ground_speed_fc": 2.05, "acceptable_power_fc": 2.05},
}

# Table 5-2: ground speed (m/s) of gait B (fc 1.703) and gait D (fc 2.05).
TABLE_5_2: dict[str, dict[str, float]] = {
    "grass": {"gait_B_mps": 0.816, "gait_D_mps": 0.717},
    "wet_sand": {"gait_B_mps": 0.516, "gait_D_mps": 0.666},
}

SIT_TO_STAND_A: dict[str, float] = {"rhex": 1.96, "ninja": 0.65}

# Classification (ch. 5): four-terrain success at 1.332 Hz and Fig 5-6's best fc per pair.
FOUR_TERRAIN_ACCURACY_1332 = 0.9211
BEST_FC_PAIRS: dict[str, float] = {"dry_sand|grass": 2.05, "grass|concrete": 1.187,
                                   "other pairs": 1.332}
