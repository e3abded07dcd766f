"""What each headline number is: a fit target, a held-out measurement or an independent one.

- ``fit target``: the simulator was fitted to the thesis's value (backend/sim/fit.py: the
  speed and energy-per-metre tables, which carry Table 3-1 and Table 5-2), so agreeing with
  the thesis shows the fit worked, not that anything was reproduced.
- ``held-out``: the same simulator (or the semi-synthetic Gaussians), on seeds the fit and
  the training never used. Nothing in the simulator is fitted to these numbers, but they
  measure the method in a world this project built, not on a robot.
- ``independent``: real data recorded by someone else (e.g. ../shared/data/dogsurf).
"""

from __future__ import annotations

from typing import Any

FIT_TARGET, HELD_OUT, INDEPENDENT = "fit target", "held-out", "independent"
KINDS: tuple[str, ...] = (FIT_TARGET, HELD_OUT, INDEPENDENT)

LEGEND: dict[str, str] = {
    FIT_TARGET: "the simulator was fitted to the thesis's value (speed and J/m tables): "
                "agreement shows the fit, not a reproduction",
    HELD_OUT: "same simulator (or semi-synthetic data), unseen seeds; not fitted to, but "
              "measured in a world this project built",
    INDEPENDENT: "real data recorded by others",
}

# headline key -> (kind, what the number is measured on)
HEADLINE: dict[str, tuple[str, str]] = {
    "four_terrain_accuracy": (HELD_OUT, "simulated walks, unseen seeds"),
    "four_terrain_baselines": (HELD_OUT, "simulated walks, unseen seeds"),
    "four_terrain_over_seeds": (HELD_OUT, "simulated walks, unseen seeds"),
    "two_class_accuracy_best_fc": (HELD_OUT, "simulated walks, unseen seeds"),
    "two_class_best_fc_hz": (HELD_OUT, "simulated walks, unseen seeds"),
    "best_fc_per_pair": (HELD_OUT, "simulated walks, unseen seeds"),
    "gait_choice_error": (HELD_OUT, "semi-synthetic two Gaussians"),
    "gait_choice_error_random_phase": (HELD_OUT, "semi-synthetic two Gaussians"),
    "decision_latency_cycles": (HELD_OUT, "semi-synthetic two Gaussians"),
    "classification_error_semisynthetic": (HELD_OUT, "semi-synthetic two Gaussians"),
    "robot_data_gait_choice_error": (
        HELD_OUT, "SIMULATED 'robot data' (simulated dry sand / grass walks; the thesis's "
                  "robot logs are not available)"),
    "decision_latency_cycles_robot_data": (HELD_OUT, "SIMULATED 'robot data'"),
    "courses": (HELD_OUT, "simulated closed-loop courses"),
    "courses_vs_oracle": (HELD_OUT, "simulated closed-loop courses"),
    "course_switch_latency_cycles": (HELD_OUT, "simulated closed-loop courses (closed loop)"),
    "over_seeds": (HELD_OUT, "simulated, 5 unseen seeds"),
    "speed_energy_tables": (FIT_TARGET, "simulator calibration vs facts.json tables"),
    "table_3_1": (FIT_TARGET, "simulator calibration vs facts.json tables"),
    "table_5_2": (FIT_TARGET, "simulator calibration vs facts.json tables"),
    "real": (INDEPENDENT, "real IMU runs (../shared/data/dogsurf)"),
    # Two parts: the simulator's leave-one-out is held-out; its "real" part (DogSurf runs)
    # is independent. The label is the weaker of the two.
    "unknown_terrain": (HELD_OUT, "simulated leave-one-terrain-out; the 'real' part is "
                                  "DogSurf IMU runs (independent)"),
}

NOTES: tuple[str, ...] = (
    "The thesis's 92.11 % four-terrain figure may be Garcia Bermudez et al.'s rate rather "
    "than the thesis's own: its sentence is ambiguous. It is shown as a reference, not a "
    "target this simulator was tuned to.",
    "'Robot data' numbers (Figs 5-15 .. 5-18) are simulated walks, not the thesis's robot "
    "logs.",
    "Nothing in the simulator is fitted to a classification accuracy; only the speed and "
    "energy-per-metre tables are fit targets (backend/sim/fit.py).",
)


def label_headline(h: dict[str, Any]) -> dict[str, dict[str, str]]:
    """Provenance of every headline key present in ``h``: key -> {"kind", "data"}.

    A key this module does not know is reported as held-out simulation (never silently as
    independent); ``seed``, ``quick``, ``thesis`` and ``targets`` are not measurements.
    """
    skip = {"seed", "quick", "thesis", "targets", "provenance", "provenance_legend", "notes",
            "seeds"}
    out: dict[str, dict[str, str]] = {}
    for key in h:
        if key in skip:
            continue
        kind, data = HEADLINE.get(key, (HELD_OUT, "simulated"))
        out[key] = {"kind": kind, "data": data}
    return out
