"""TimeDependentClustering's two feature scalings on DogSurf, as an outside user calls it.

``python -m backend.experiments.scaling_ablation`` clusters each seed's training sequence of
``backend.experiments.real`` (each surface's first run, switching stretches of 10-40 windows)
with the public API on plain feature arrays, beside scikit-learn's k-means (``n_init=10``)
and Gaussian mixture, and scores each by Hungarian accuracy on the sequence it clustered.
The feature arrays are what a user would pass:

- ``raw12``: the std and mean |rate| of the six IMU axes per window, unscaled (m/s^2,
  m/s^3, rad/s, rad/s^2: mixed units);
- ``std12``: the same, standardised;
- ``pca4``: the 4 largest principal axes of all 18 standardised window values (plain
  scikit-learn PCA, as the product's window features ``GaitFeatures`` are made).

Each TDC row is given for ``scaling="persistence"`` (the estimator's default) and
``"common"`` (one scale, the product's on principal axes: ``pipeline.features.AXES_SCALING``).
Needs ../shared/data/dogsurf (``GAITWISE_SHARED``); about 4 minutes on one core.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from sklearn.cluster import KMeans
from sklearn.decomposition import PCA
from sklearn.mixture import GaussianMixture

from backend.experiments.real import load_windows, seed_sequences
from pipeline.clustering.estimator import SCALINGS, TimeDependentClustering
from pipeline.clustering.naming import matched_accuracy

Arr = NDArray[np.float64]


def _standardised(X: Arr) -> Arr:
    sd = X.std(axis=0)
    out: Arr = (X - X.mean(axis=0)) / np.where(sd > 0, sd, 1.0)
    return out


def _raw12(P: Arr) -> Arr:
    return P[:, :6, 1:].reshape(len(P), -1)  # WINDOW_STATS columns 1, 2: std, mean |rate|


FEATURES: dict[str, Callable[[Arr], Arr]] = {
    "raw12": _raw12,
    "std12": lambda P: _standardised(_raw12(P)),
    "pca4": lambda P: PCA(4, random_state=0).fit_transform(
        _standardised(P[:, :6, :].reshape(len(P), -1))),
}


def run(seeds: tuple[int, ...] = (0, 1, 2, 3, 4)) -> dict[str, dict[str, list[float]]]:
    """features -> method -> Hungarian accuracy per seed (0..1)."""
    windows = load_windows()
    k = len(windows)
    out: dict[str, dict[str, list[float]]] = {}
    for name, make in FEATURES.items():
        acc: dict[str, list[float]] = {}
        for seed in seeds:
            train, y, _, _ = seed_sequences(seed, windows)
            X = make(train)
            for clf in ("linear", "knn"):
                for scaling in SCALINGS:
                    m = TimeDependentClustering(k, classifier=clf, random_state=seed,
                                                scaling=scaling).fit(X)
                    acc.setdefault(f"tdc_{clf} {scaling}", []).append(
                        matched_accuracy(m.labels_, y))
            acc.setdefault("kmeans", []).append(matched_accuracy(
                KMeans(k, n_init=10, random_state=seed).fit(X).labels_, y))
            acc.setdefault("gmm", []).append(matched_accuracy(
                GaussianMixture(k, random_state=seed).fit(X).predict(X), y))
        out[name] = acc
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    args = ap.parse_args(argv)
    for name, acc in run(tuple(range(args.seeds))).items():
        base = np.maximum(acc["kmeans"], acc["gmm"])
        print(name)
        for method, a in acc.items():
            v = 100 * np.asarray(a)
            wins = "" if not method.startswith("tdc") else \
                f"  beats k-means and GMM on {int(np.sum(v > 100 * base))} of {len(v)}"
            print(f"  {method:26s} {v.mean():5.1f} +- {v.std():4.1f} %{wins}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
