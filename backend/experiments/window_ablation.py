"""Which window statistics carry the ground, on real and on simulated data (issue 10 §2).

``python -m backend.experiments.window_ablation [--variant base|nomean|accel|gyro|noaccelmean]
[--where real|sim] [--select variance|persistence] [--drop SURFACE] [--window-s S]``

On DogSurf held-out (``backend.experiments.real``'s protocol, 5 seeds) the time-dependent
clustering's edge over k-means and GMM is a few points and fragile (README: the perturbations
below, measured on 614ac0f). One suspect: a window's *mean* of an IMU axis is the sensor's bias
plus gravity projected on how the IMU is mounted (DogSurf's is strapped to a leg), which can
change from run to run without the ground changing, and the time-dependency cost rewards
exactly such slowly drifting directions. ``nomean`` zeroes the six IMU means (their spread and
rate stay), the way the reference leg's mean is already zeroed; ``noaccelmean`` zeroes only the
accelerometer's three (the gravity direction in the sensor's frame; the gyroscope's means, the
turning rate, stay). ``sim`` checks the same on the simulator's held-out seeds 100-104 (window
packets, gait B, the four land terrains, fitted on seed s, scored on seed s + 50). Prints mean
+- sd of held-out accuracy per method and the seeds on which each TDC variant beats both
k-means and GMM. ``--select`` is which principal axes ``GaitFeatures`` keeps (``real.SELECT``,
variance, by default; ``persistence`` was the default from bf5b024 until 38922d1, chosen on
window packets that depended on the log's rate).

Measured on 1ee9fbf (held-out accuracy, 5 seeds; wins of TDC linear / kNN over both
baselines): ``noaccelmean`` on DogSurf TDC linear 47.2 +- 2.5 %, kNN 41.5 +- 6.5 %, k-means
34.3 +- 6.8 %, GMM 34.9 +- 3.6 % (5 / 4 wins; base 40.5 / 36.2 / 31.4 / 34.9 %, 4 / 3), and
under the perturbations below 3 / 4 without concrete, 5 / 3 without ice, 0 / 2 without wood,
5 / 4 without wet floor, 5 / 4 without tiles, 5 / 4 with 2 s windows. On the simulator it
costs TDC linear 90.4 -> 82.7 % (kNN 78.1 -> 79.9 %, k-means 67.8 -> 67.3 %): there the
window's mean acceleration carries the ground. ``nomean`` on DogSurf: 40.6 / 37.9 / 40.2 /
40.4 % (2 / 0). Not adopted as the window default: chosen after seeing this one data set
(whose IMU is strapped to a leg, so its mean gravity direction follows the leg's posture),
worse on the simulator and without wood, and the target (both variants, every seed) is still
not met.

The same command perturbs the real protocol, to see how much its result hangs on this one
data set (a held-out run of another robot is scored the same way): ``accel`` / ``gyro``
keep one IMU (the other's rows read 0, as for a robot without it), ``--drop`` leaves a surface
out (4 surfaces, K = 4), ``--window-s`` cuts other windows than 1 s.
"""

from __future__ import annotations

import argparse

import numpy as np
from numpy.typing import NDArray

from backend.experiments import real
from backend.models.training_sets import LAND_TERRAINS
from backend.sim.courses import get_course
from backend.sim.simulate import simulate
from pipeline.features import SELECTIONS, GaitFeatures
from pipeline.learning import packet_terrain
from pipeline.packets import SENSOR_NAMES
from pipeline.windows import WindowPacketizer

IMU_ROWS = [SENSOR_NAMES.index(s) for s in ("accel_x", "accel_y", "accel_z", "gyro_x",
                                            "gyro_y", "gyro_z")]
METHODS = ("tdc_linear", "tdc_knn", "kmeans", "gmm")


VARIANTS = ("base", "nomean", "accel", "gyro", "noaccelmean")


def apply(X: NDArray[np.float64], variant: str) -> NDArray[np.float64]:
    """Window packets (n, 13, 3) under ``variant`` (a copy)."""
    out = np.array(X, dtype=np.float64)
    if variant == "nomean":
        out[:, IMU_ROWS, 0] = 0.0
    elif variant == "noaccelmean":  # the accelerometer's means only (the gyro's stay)
        out[:, IMU_ROWS[:3], 0] = 0.0
    elif variant == "accel":  # a robot with an accelerometer only
        out[:, IMU_ROWS[3:], :] = 0.0
    elif variant == "gyro":
        out[:, IMU_ROWS[:3], :] = 0.0
    elif variant != "base":
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    return out


def _sim_walk(seed: int, gait: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    course = get_course("patchwork", seed=seed, transition_cycles=15, n_patches=16,
                        terrains=LAND_TERRAINS)
    run = simulate(course, gait, seed=seed, distance_m=course.length_m)
    t = np.asarray(run.frames.t_ns)
    terr = [str(x) for x in run.truth.terrain]
    names = sorted(LAND_TERRAINS)
    kept = [(p, packet_terrain(p, t, terr)) for p in
            WindowPacketizer(window_s=1.0).push_block(run.frames, gait) if p.usable]
    pairs = [(p, lab) for p, lab in kept if lab is not None]
    return (np.stack([p.data for p, _ in pairs]),
            np.array([names.index(lab) for _, lab in pairs], dtype=np.int64))


def sim_scores(variant: str, *, gait: str = "B", seeds: range = range(100, 105),
               select: str = real.SELECT) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {m: [] for m in METHODS}
    for seed in seeds:
        (X, y), (Xt, yt) = _sim_walk(seed, gait), _sim_walk(seed + 50, gait)
        A, At = apply(X, variant), apply(Xt, variant)
        feats = GaitFeatures(4, select=select).fit(A)
        F, Ft = feats.transform(A), feats.transform(At)
        for m in METHODS:
            fit = real.fit_method(m, F, y, Ft, len(LAND_TERRAINS), seed)
            out[m].append(float(np.mean(np.argmax(fit.test_proba, axis=1) == yt)))
    return out


def real_scores(variant: str, *, seeds: range = range(5), select: str = real.SELECT,
                drop: str | None = None, window_s: float = real.WINDOW_S
                ) -> dict[str, list[float]]:
    loaded = real.load_windows(window_s=window_s)
    if drop is not None and drop not in loaded:
        raise ValueError(f"--drop must name a surface of {sorted(loaded)}, got {drop!r}")
    windows = {k: [apply(r, variant) for r in runs] for k, runs in loaded.items() if k != drop}
    out: dict[str, list[float]] = {m: [] for m in METHODS}
    for seed in seeds:
        r = real.run_seed(seed, windows, methods=METHODS, select=select)
        for m in METHODS:
            out[m].append(float(r[m]["accuracy"]))  # type: ignore[arg-type]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        prog="python -m backend.experiments.window_ablation",
        description="Held-out accuracy of TDC (linear, kNN), k-means and GMM on window "
                    "packets, 5 seeds, with the window statistics or the real protocol "
                    "perturbed (module docstring).")
    ap.add_argument("--variant", choices=VARIANTS, default="base",
                    help="nomean: the IMU means zeroed (noaccelmean: the accelerometer's only); "
                         "accel / gyro: that IMU only")
    ap.add_argument("--where", choices=("real", "sim"), default="real")
    ap.add_argument("--select", choices=SELECTIONS, default=real.SELECT)
    ap.add_argument("--drop", metavar="SURFACE", help="real only: leave this surface out")
    ap.add_argument("--window-s", type=float, default=real.WINDOW_S,
                    help="real only: window length in s (default %(default)s)")
    args = ap.parse_args()
    if args.where == "sim" and (args.drop is not None or args.window_s != real.WINDOW_S):
        ap.error("--drop and --window-s perturb the real protocol only (--where real)")
    try:
        res = (real_scores(args.variant, select=args.select, drop=args.drop,
                           window_s=args.window_s) if args.where == "real"
               else sim_scores(args.variant, select=args.select))
    except ValueError as exc:
        ap.error(str(exc))
    n = len(res["kmeans"])
    wins = {m: sum(all(res[m][i] > res[b][i] for b in ("kmeans", "gmm")) for i in range(n))
            for m in ("tdc_linear", "tdc_knn")}
    print(args.where, args.variant, args.select,
          *([f"without {args.drop}"] if args.drop else []),
          *([f"{args.window_s:g} s windows"] if args.window_s != real.WINDOW_S else []),
          {m: f"{100 * np.mean(v):.1f} +- {100 * np.std(v):.1f}" for m, v in res.items()},
          "wins of", n, wins)


if __name__ == "__main__":
    main()
