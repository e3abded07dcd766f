"""Calibration: measure the simulator the way the thesis measured the robot.

Each setting is run as the thesis's flag-post trials (sec. 3.3): ``seeds`` seeded runs of
``distance_m`` on one terrain with one gait; ground speed = distance / time and energy per
metre = battery energy / distance, averaged over the trials. ``calibrate`` returns the tables
in the shape of facts.json's ``calibration_*`` entries plus the re-derived Table 3-1, the leg
comparison on tile and the gait-variant spike comparison.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.ndimage import median_filter

from backend.sim.courses import Course
from backend.sim.legs import get_leg_type, idle_current_a, sit_to_stand
from backend.sim.separability import separability as measure
from backend.sim.simulate import SimRun, simulate
from backend.sim.terrains import THESIS_TERRAINS
from backend.sim.trials import mean_metrics, run_trials, speed_gait
from pipeline.gaits import SPEED_FC_HZ, get_gait

FC_HZ: tuple[float, ...] = SPEED_FC_HZ
LEG_FC_HZ: tuple[float, ...] = (1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5)  # Figs 4-7 / 4-8 axis


def derive_table_3_1(speed: dict[str, list[float]], energy: dict[str, list[float]],
                     fc_hz: Sequence[float] = FC_HZ) -> dict[str, dict[str, float]]:
    """Per terrain: fc of the highest ground speed and fc of the lowest energy per metre."""
    return {t: {"max_ground_speed_fc": float(fc_hz[int(np.argmax(speed[t]))]),
                "acceptable_power_fc": float(fc_hz[int(np.argmin(energy[t]))])}
            for t in speed}


def spike_amplitude_a(run: SimRun) -> float:
    """Typical touchdown current spike (A), all legs.

    The spike is what a 5-frame (100 ms) running median does not follow: per leg cycle of the
    reference leg, the largest ``|I - median5(I)|`` over the six legs; the median over cycles.
    """

    cur = run.frames.motor_current_a
    dev = np.abs(cur - median_filter(cur, size=(5, 1), mode="nearest"))
    angle = run.frames.leg_angle_rad[:, 0]
    bounds = np.flatnonzero(np.diff(angle) < -math.pi) + 1
    peaks = [dev[a:b].max() for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return float(np.median(peaks)) if peaks else float(dev.max())


def idle_current_measured_a(leg_type: str, *, seed: int = 0) -> float:
    """Mean leg motor current (A) of a robot standing still on tile after walking 1 s."""
    run = simulate(Course.single("tile", 100.0), [(0.0, "speed_0.4"), (1.0, None)], seed=seed,
                   duration_s=4.0, leg_type=leg_type)
    halted = run.truth.gait == "halt"
    return float(run.frames.motor_current_a[halted].mean())


def calibrate(*, seeds: int = 5, distance_m: float = 20.0, first_seed: int = 0,
              separability: bool = False,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure speed and energy per metre per terrain x fc, legs on tile, gait variants.

    Parameters
    ----------
    seeds : int
        Trials per setting (the thesis ran 5); seeds ``first_seed .. first_seed+seeds-1``.
    distance_m : float
        Trial length (the thesis's flag posts were 20 m apart).
    separability : bool
        Also measure terrain separability like the thesis's ch. 5 (adds ``separability``:
        four-terrain PCA-2 + LDA accuracy per fc, pairwise accuracy per fc, best fc per pair).
    progress : callable, optional
        Called with a short label before each setting (for a progress bar).

    Returns
    -------
    dict with ``fc_hz``, ``ground_speed_mps`` and ``energy_per_metre_j`` ({terrain: [value
    per fc]}, facts.json shape), ``table_3_1``, ``legs`` and ``gait_variants``.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    if not isinstance(distance_m, (int, float)) or not math.isfinite(distance_m) \
            or distance_m <= 0:
        raise ValueError(f"distance_m must be a finite number > 0, got {distance_m!r}")
    seed_list = list(range(first_seed, first_seed + seeds))
    say = progress or (lambda _label: None)
    speed: dict[str, list[float]] = {}
    energy: dict[str, list[float]] = {}
    for terrain in THESIS_TERRAINS:
        speed[terrain], energy[terrain] = [], []
        for fc in FC_HZ:
            say(f"{terrain} fc {fc}")
            v, e = mean_metrics(terrain, speed_gait(fc), seeds=seed_list,
                                distance_m=distance_m)
            speed[terrain].append(round(v, 4))
            energy[terrain].append(round(e, 3))
    legs: dict[str, Any] = {"terrain": "tile", "fc_hz": list(LEG_FC_HZ)}
    for leg_type in ("rhex", "ninja"):
        say(f"tile {leg_type}")
        vs, es = [], []
        for fc in LEG_FC_HZ:
            v, e = mean_metrics("tile", speed_gait(fc), seeds=seed_list,
                                distance_m=distance_m, leg_type=leg_type)
            vs.append(round(v, 4))
            es.append(round(e, 3))
        leg = get_leg_type(leg_type)
        peaks = [float(sit_to_stand(leg, seed=s)[1].max()) for s in seed_list]
        legs[leg_type] = {"ground_speed_mps": vs, "energy_per_metre_j": es,
                          "sit_to_stand_peak_a": round(float(np.mean(peaks)), 3),
                          "idle_current_a": round(float(np.mean(
                              [idle_current_measured_a(leg_type, seed=s) for s in seed_list])), 3),
                          "idle_current_model_a": round(idle_current_a(leg), 3)}
    say("gait variants")
    variants: dict[str, Any] = {"terrain": "concrete", "fc_hz": 1.332}
    for label, name in (("buehler_tripod", "speed_0.4"), ("wheel_tripod", "wheel_0.4")):
        runs = run_trials("concrete", get_gait(name), seeds=seed_list, distance_m=distance_m)
        variants[label] = {"gait": name, "spike_amplitude_a": round(float(np.mean(
            [spike_amplitude_a(r) for r in runs])), 3)}
    variants["ratio"] = round(variants["buehler_tripod"]["spike_amplitude_a"]
                              / variants["wheel_tripod"]["spike_amplitude_a"], 3)
    out: dict[str, Any] = {
        "fc_hz": list(FC_HZ),
        "seeds": seed_list,
        "distance_m": distance_m,
        "ground_speed_mps": speed,
        "energy_per_metre_j": energy,
        "table_3_1": derive_table_3_1(speed, energy),
        "legs": legs,
        "gait_variants": variants,
    }
    if separability:

        say("separability")
        sep = measure(THESIS_TERRAINS, FC_HZ, seed_list, distance_m)
        pairs = sep["pairs"]
        assert isinstance(pairs, dict)
        out["separability"] = {
            "method": "packets of 13 x 30 per leg-0 cycle, standardise, PCA 2, LDA, "
                      "leave-one-trial-out",
            "four_terrain_accuracy": {str(k): round(v, 4) for k, v in
                                      sep["four_terrain"].items()},  # type: ignore[attr-defined]
            "pair_accuracy": {k: [round(x, 4) for x in v] for k, v in pairs.items()},
            "best_fc": {k: FC_HZ[int(np.argmax(v))] for k, v in pairs.items()},
        }
    return out
