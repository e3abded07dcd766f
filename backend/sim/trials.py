"""The thesis's flag-post trials (sec. 3.3) in the simulator: the unit every measurement uses.

A trial walks ``distance_m`` on one terrain with one gait; ground speed = distance / time and
energy per metre = battery energy / distance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from backend.sim.courses import Course
from backend.sim.simulate import SimRun, simulate
from pipeline.gaits import SPEED_FC_HZ, SPEED_SETTINGS, Gait, get_gait

__all__ = ["mean_metrics", "run_trials", "speed_gait", "trial_metrics"]


def speed_gait(fc_hz: float) -> Gait:
    """The thesis's Buehler gait at one of its five speed settings' fc."""
    for s, fc in zip(SPEED_SETTINGS, SPEED_FC_HZ, strict=True):
        if math.isclose(fc, fc_hz):
            return get_gait(f"speed_{s}")
    return Gait(name=f"buehler_{fc_hz:g}", mode="walk", pattern="buehler_tripod", fc_hz=fc_hz)


def trial_metrics(run: SimRun) -> tuple[float, float]:
    """(ground speed m/s, energy per metre J/m) of one flag-post trial."""
    dist = run.distance_m
    if dist <= 0 or run.duration_s <= 0:
        raise ValueError("trial made no progress")
    return dist / run.duration_s, run.energy_j / dist


def run_trials(terrain: str, gait: Gait, *, seeds: Sequence[int], distance_m: float = 20.0,
               leg_type: str = "rhex") -> list[SimRun]:
    """One ``distance_m`` run per seed of ``gait`` on ``terrain`` alone."""
    course = Course.single(terrain, max(distance_m, 1.0) + 5.0)
    return [simulate(course, gait, seed=int(s), distance_m=distance_m, leg_type=leg_type)
            for s in seeds]


def mean_metrics(terrain: str, gait: Gait, *, seeds: Sequence[int], distance_m: float = 20.0,
                 leg_type: str = "rhex") -> tuple[float, float]:
    """Trial-averaged (speed m/s, J/m)."""
    m = np.array([trial_metrics(r) for r in run_trials(terrain, gait, seeds=seeds,
                                                       distance_m=distance_m,
                                                       leg_type=leg_type)])
    return float(m[:, 0].mean()), float(m[:, 1].mean())
