"""Unlabelled training measured: the K scan and the scored accuracy beside k-means.

``python -m backend.experiments.unlabelled [--seeds 0 1 2] [--dogsurf DIR]`` (DIR: by default
``dogsurf_dir()``, $GAITWISE_SHARED/data/dogsurf or ../shared beside the checkout)

- Simulator: per seed, patchwork walks over the four land terrains with gaits B and D are
  recorded (sensors, truth, power) and trained with ``train_from_recordings`` (K from the
  data); prints each gait's K scan and the Hungarian accuracy against /robot/truth (which
  never trains) beside k-means on the same features and K.
- DogSurf (real Go1 IMU, ../shared/data/dogsurf): the product's 1 s window packets
  (``backend.experiments.real.load_windows``; per-axis std and mean |rate|, 12 features,
  standardised, 4 PCA axes), the five surfaces' first runs
  cut into a switching sequence of random stretches (10-40 windows); the same K scan and
  TDC (linear) beside k-means.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from backend.core.samples import Sample
from backend.core.shared_data import dogsurf_dir, missing_text
from backend.experiments.real import IMU_SENSORS, load_windows
from backend.models.training import train_from_recordings
from backend.models.training_sets import LAND_TERRAINS
from backend.recording.writer import Recorder
from backend.sim.courses import get_course
from backend.sim.simulate import simulate
from pipeline.clustering.baselines import KMeansBaseline
from pipeline.clustering.choose_k import choose_k
from pipeline.clustering.estimator import TimeDependentClustering
from pipeline.clustering.naming import matched_accuracy
from pipeline.features import AXES_SCALING
from pipeline.packets import SENSOR_NAMES


def simulated(seed: int, folder: Path, *, n_patches: int = 24) -> dict:
    paths = []
    for i, gait in enumerate(("B", "D")):
        course = get_course("patchwork", seed=seed * 10 + i, transition_cycles=15,
                            n_patches=n_patches, terrains=LAND_TERRAINS)
        run = simulate(course, gait, seed=seed * 10 + i, distance_m=course.length_m)
        path = folder / f"sim-{seed}-{gait}.mcap"
        with Recorder(path, metadata={"course": "patchwork", "seed": seed}) as rec:
            for j in range(len(run.frames)):
                rec.record_sample(Sample(run.frames.frame(j), run.truth.truth(j),
                                         str(run.truth.gait[j])))
        paths.append(path)
    bank = train_from_recordings(paths, seed=seed, progress=False)
    return dict(bank.training)  # type: ignore[attr-defined]


def dogsurf(seed: int, folder: Path) -> dict:
    from sklearn.decomposition import PCA

    rng = np.random.default_rng(seed)
    # The product's window packets (the path an imported log takes), not 50 raw samples: on
    # concrete, logged at 100 Hz, those were 0.5 s (its sample rate set it apart).
    windows = load_windows(folder)
    imu = [SENSOR_NAMES.index(n) for n in IMU_SENSORS]
    feats = {name: np.concatenate([runs[0][:, imu, 1], runs[0][:, imu, 2]], axis=1)
             for name, runs in windows.items()}
    names = sorted(feats)
    pos = dict.fromkeys(names, 0)
    parts, ys = [], []
    for _ in range(60):
        k = names[int(rng.integers(len(names)))]
        length = int(rng.integers(10, 40))
        seg = feats[k][pos[k]: pos[k] + length]
        pos[k] += length
        parts.append(seg)
        ys += [k] * len(seg)
    F = np.concatenate(parts)
    F = PCA(4, random_state=0).fit_transform((F - F.mean(0)) / F.std(0))
    fits: dict[int, np.ndarray] = {}

    def fit(k: int) -> np.ndarray:
        fits[k] = TimeDependentClustering(k, random_state=seed, scaling=AXES_SCALING).fit(F).labels_
        return fits[k]

    K, scan = choose_k(fit, None)
    if K == 1:  # K = 2 already failed: one cluster, for the clustering and k-means alike
        fits[1] = km = np.zeros(len(F), dtype=np.int64)
    else:
        km = KMeansBaseline(K, random_state=seed).fit(F).labels_
    return {"k": K, "k_scan": [s.to_dict() for s in scan], "n": len(F),
            "accuracy": matched_accuracy(fits[K], ys), "kmeans_accuracy": matched_accuracy(km, ys)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    # The DogSurf logs where every real-data part looks ($GAITWISE_SHARED or ../shared beside
    # the checkout, DESIGN.md), unless GAITWISE_DOGSURF (this script's own variable before)
    # or --dogsurf names the folder itself.
    own = os.environ.get("GAITWISE_DOGSURF")
    ap.add_argument("--dogsurf", type=Path, default=Path(own) if own else dogsurf_dir())
    ap.add_argument("--no-sim", action="store_true")
    args = ap.parse_args()
    if not args.no_sim:
        with tempfile.TemporaryDirectory() as tmp:
            for seed in args.seeds:
                notes = simulated(seed, Path(tmp))
                score = notes["score"]
                for g, scan in notes["k_scan"].items():
                    vals = ", ".join(f"K={s['k']}: {s['min_dwell']:.1f}" for s in scan)
                    gs = score["gaits"][g]
                    print(f"sim seed {seed} gait {g}: dwell {vals}; chose "
                          f"K = {len(notes['properties'][g])} ({len(gs['terrains'])} walked); "
                          f"TDC {100 * gs['accuracy']:.1f} % vs k-means "
                          f"{100 * gs['kmeans_accuracy']:.1f} % ({gs['packets']} cycles)",
                          flush=True)
    if args.dogsurf.is_dir():
        for seed in args.seeds:
            r = dogsurf(seed, args.dogsurf)
            vals = ", ".join(f"K={s['k']}: {s['min_dwell']:.1f}" for s in r["k_scan"])
            print(f"dogsurf seed {seed}: dwell {vals}; chose {r['k']}; TDC "
                  f"{100 * r['accuracy']:.1f} % vs k-means {100 * r['kmeans_accuracy']:.1f} % "
                  f"({r['n']} windows, 5 surfaces)", flush=True)
    else:
        named = ("--dogsurf" if args.dogsurf != (Path(own) if own else dogsurf_dir())
                 else "GAITWISE_DOGSURF" if own else None)
        print(f"dogsurf: not found at {args.dogsurf} ({named})" if named
              else f"dogsurf: {missing_text(args.dogsurf)}")


if __name__ == "__main__":
    main()
