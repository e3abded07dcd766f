"""The thesis's numbers that the experiments are compared against, with where each comes from.

Copied from ``shared/thesis/facts.json`` (S. Manjanna, "Efficient Robotic Walking by Learning
Gaits and Terrain Properties", McGill University, 2013) so the report does not depend on the
shared folder at run time. ``kind`` says how exact a value is: ``"thesis"`` = stated in the
text or a table, ``"figure"`` = read approximately off a plot (trend right, value
approximate), ``"calibration"`` = what the simulator was calibrated to reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from backend.sim.targets import TABLE_3_1
from pipeline.gaits import SPEED_FC_HZ

TERRAINS: tuple[str, ...] = ("concrete", "grass", "dry_sand", "wet_sand")
FC_HZ: tuple[float, ...] = SPEED_FC_HZ  # the thesis's five speed settings (sec. 3.3.2)
DPS = 3  # data packets per decision (sec. 5.3.3)


@dataclass(frozen=True, slots=True)
class ThesisValue:
    """One number (or short text) from the thesis and where it is stated."""

    value: Any
    where: str
    kind: str = "thesis"
    unit: str = ""  # "%" shows a fraction as a percentage

    def text(self) -> str:
        """Human form for report.md: value with unit, ``~`` for a figure reading."""
        v = self.value
        if self.unit == "%" and isinstance(v, float):
            s = f"{100 * v:.4g} %"
        elif isinstance(v, float):
            s = f"{v:.4g}" + (f" {self.unit}" if self.unit else "")
        else:
            s = str(v) + (f" {self.unit}" if self.unit and isinstance(v, int) else "")
        return f"~{s}" if self.kind == "figure" else s


THESIS: dict[str, ThesisValue] = {
    # ch. 5 classification
    "four_terrain_accuracy": ThesisValue(0.9211, "sec. 5.3.2, Fig 5-7", unit="%"),
    "two_class_accuracy_best_fc": ThesisValue(0.90, "sec. 5.3.2, Fig 5-6", unit="%"),
    "giguere_accuracy": ThesisValue(0.7375, "sec. 5.3.2 (Giguere & Dudek, cited)",
                                    unit="%"),
    "best_fc_most_pairs_hz": ThesisValue(1.332, "sec. 5.3.2, Fig 5-6", unit="Hz"),
    "best_fc_dry_sand_vs_grass_hz": ThesisValue(2.05, "sec. 5.3.2, Fig 5-6", unit="Hz"),
    "best_fc_grass_vs_concrete_hz": ThesisValue(1.187, "sec. 5.3.2, Fig 5-6", unit="Hz"),
    "best_sampling_angle_rad": ThesisValue(1.25, "sec. 5.3.1, Fig 5-4", unit="rad"),
    "dps": ThesisValue(DPS, "sec. 5.3.3"),
    "fig_5_13_trend": ThesisValue(
        "error falls as Ts grows (0-70 % axis); dip at Ts = DPs = 3; fails when Ts < DPs",
        "sec. 5.3.3, Fig 5-13", "figure"),
    "fig_5_14_trend": ThesisValue(
        "classification error (0-90 % axis) falls as the Gaussians move apart",
        "sec. 5.3.3, Fig 5-14", "figure"),
    "robot_data_trend": ThesisValue(
        "gait adaptation poor when Ts < DPs (Ts = 2), good at Ts = 22 and Ts = 3",
        "sec. 5.3.3, Figs 5-16..5-18", "figure"),
    # ch. 3 (Table 3-1)
    "table_3_1": ThesisValue(TABLE_3_1, "Table 3-1"),
    "table_5_2": ThesisValue(
        {"grass": {"B": 0.816, "D": 0.717, "value": 1.138},
         "wet_sand": {"B": 0.516, "D": 0.666, "value": 1.29}},
        "Table 5-2",
    ),
    "speed_range_mps": ThesisValue("0.2 .. 0.9", "Fig 3-4", "figure"),
    "energy_range_j_per_m": ThesisValue("35 .. 65", "Fig 3-5", "figure"),
    # ch. 4 legs
    "rhex_sit_to_stand_current_a": ThesisValue(1.96, "sec. 4.2, Fig 4-10", unit="A"),
    "ninja_sit_to_stand_current_a": ThesisValue(0.65, "sec. 4.2, Fig 4-10", unit="A"),
    "rhex_compliance_span_deg": ThesisValue(78.39, "sec. 4.2.2", unit="deg"),
    "ninja_compliance_span_deg": ThesisValue(120.9, "sec. 4.2.2", unit="deg"),
    "legs_on_tile": ThesisValue(
        "Ninja legs faster at high fc and costlier per metre than RHex legs "
        "(fc 1-2.5 Hz, 0.2-1.0 m/s, 45-75 J/m)", "Figs 4-7, 4-8", "figure"),
    "buehler_current_peak_a": ThesisValue(8.0, "Fig 4-12, about +-8 A", "figure", unit="A"),
    "wheel_vs_buehler": ThesisValue(
        "wheel-mode tripod has much smaller current spikes than the Buehler tripod",
        "sec. 4.2.3, Fig 4-12", "figure"),
}

def thesis_text(key: str) -> str:
    """The thesis's value for ``key`` as report text, with its source."""
    try:
        tv = THESIS[key]
    except KeyError:
        raise ValueError(f"unknown thesis value {key!r}; known: {sorted(THESIS)}") from None
    return f"{tv.text()} ({tv.where})"
