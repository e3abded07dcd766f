"""How separable the simulated terrains are, measured like the thesis (ch. 5).

A reference packetizer (one packet per cycle of the reference leg, leg 0: 13 sensors x 30
samples resampled over the cycle), standardisation, the top-2 PCA features and a supervised
LDA scored with leave-one-trial-out cross-validation. ``gaitwise calibrate --separability``
reports it; it is a measurement of the simulator, never a fit target (``backend.sim.fit``
fits speed and energy only). The tests carry their own, independent packetizer.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from sklearn.decomposition import PCA
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.model_selection import GroupKFold, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from backend.sim.simulate import SimRun
from backend.sim.trials import run_trials, speed_gait

N_SAMPLES = 30


def packets(run: SimRun) -> NDArray[np.float64]:
    """Packets of one run, shape (n_cycles, 13 * 30).

    Cycles start where the reference leg's wrapped encoder angle wraps (+pi -> -pi); each of
    the 13 signals (accel x/y/z, gyro x/y/z, leg-0 angle, 6 currents) is resampled linearly
    to 30 points evenly spaced in time over the cycle.
    """
    f = run.frames
    sig = np.column_stack([f.accel_mps2, f.gyro_radps, f.leg_angle_rad[:, :1],
                           f.motor_current_a])
    bounds = np.flatnonzero(np.diff(f.leg_angle_rad[:, 0]) < -math.pi) + 1
    if bounds.size < 2:
        return np.empty((0, 13 * N_SAMPLES))
    a, b = bounds[:-1], bounds[1:]
    # Fractional frame positions of 30 points evenly spaced in time over each cycle.
    pos = a[:, None] + (b - a)[:, None] * (np.arange(N_SAMPLES) / N_SAMPLES)[None, :]
    i0 = np.floor(pos).astype(np.int64)
    w = (pos - i0)[:, :, None]
    res = sig[i0] * (1 - w) + sig[np.minimum(i0 + 1, len(sig) - 1)] * w  # (cycles, 30, 13)
    return res.transpose(0, 2, 1).reshape(len(a), 13 * N_SAMPLES)


def terrain_packets(terrain: str, fc_hz: float, seeds: Sequence[int], distance_m: float = 20.0
                    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Packets of ``seeds`` trials and the trial (seed) of each packet."""
    xs, gs = [], []
    for seed, run in zip(seeds, run_trials(terrain, speed_gait(fc_hz), seeds=seeds,
                                           distance_m=distance_m), strict=True):
        p = packets(run)
        xs.append(p)
        gs.append(np.full(len(p), seed))
    return np.concatenate(xs), np.concatenate(gs)


def lda_accuracy(x: NDArray[np.float64], y: NDArray[np.int64], groups: NDArray[np.int64]
                 ) -> float:
    """Leave-one-trial-out accuracy of standardise -> PCA(2) -> LDA."""
    model = make_pipeline(StandardScaler(), PCA(n_components=2), LinearDiscriminantAnalysis())
    n_groups = len(np.unique(groups))
    return float(cross_val_score(model, x, y, groups=groups,
                                 cv=GroupKFold(n_splits=n_groups)).mean())


def separability(terrains: Sequence[str], fcs: Sequence[float], seeds: Sequence[int],
                 distance_m: float = 20.0) -> dict[str, object]:
    """Four-terrain accuracy per fc and pairwise accuracy per (pair, fc)."""
    data = {(t, fc): terrain_packets(t, fc, seeds, distance_m) for t in terrains for fc in fcs}
    multi: dict[float, float] = {}
    pairs: dict[str, list[float]] = {}
    for fc in fcs:
        x = np.concatenate([data[(t, fc)][0] for t in terrains])
        y = np.concatenate([np.full(len(data[(t, fc)][0]), i) for i, t in enumerate(terrains)])
        g = np.concatenate([data[(t, fc)][1] for t in terrains])
        multi[fc] = lda_accuracy(x, y, g)
    for a, b in itertools.combinations(terrains, 2):
        accs = []
        for fc in fcs:
            xa, ga = data[(a, fc)]
            xb, gb = data[(b, fc)]
            accs.append(lda_accuracy(np.concatenate([xa, xb]),
                                     np.r_[np.zeros(len(xa)), np.ones(len(xb))].astype(int),
                                     np.r_[ga, gb]))
        pairs[f"{a}|{b}"] = accs
    return {"fc_hz": list(fcs), "four_terrain": multi, "pairs": pairs}
