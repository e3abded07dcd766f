"""Terrain classification on the simulator (thesis sec. 5.3.1-5.3.2, Figs 5-4 .. 5-7).

- ``angle_profiles``: motor current I0 and vertical acceleration Az as functions of the
  reference leg's angle per terrain, the best sampling angle (largest mean class distance,
  Fig 5-4), and (I0, Az) at that angle for every fc with the class separation (Fig 5-5).
- ``pairwise_accuracy``: unsupervised two-terrain accuracy for every pair and fc (Fig 5-6).
- ``four_terrains``: all four terrains at 1.332 Hz, top-2 PCA features, confusion matrix
  (Fig 5-7, thesis 92.11 %), beside k-means, a Gaussian mixture, an HMM and supervised
  logistic regression on the same features.

Training walks are unlabelled and time-ordered: patchwork courses of the terrains under
test with patches of ``PATCH_CYCLES`` leg cycles. Accuracy is measured on a separate walk
(another seed) after naming the clusters from the training walk's true labels (Hungarian).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from numpy.typing import NDArray

from backend.experiments.decide import cluster_mapping
from backend.experiments.simdata import SimPackets, walk_packets
from backend.experiments.tables import Table
from backend.experiments.thesis_values import FC_HZ, TERRAINS
from backend.sim.courses import Course, get_course
from pipeline.clustering.baselines import (
    GaussianMixtureBaseline,
    HMMBaseline,
    KMeansBaseline,
    SupervisedLogistic,
)
from pipeline.clustering.estimator import TimeDependentClustering
from pipeline.features import (
    AXES_SCALING,
    GaitFeatures,
    sampling_angle_profile,
    single_angle_features,
)
from pipeline.gaits import get_gait

SPEED_GAITS: dict[float, str] = {1.146: "speed_0.1", 1.187: "speed_0.2", 1.332: "speed_0.4",
                                 1.703: "speed_0.6", 2.05: "speed_0.8"}
PATCH_CYCLES = 15.0


def _patchwork(terrains: tuple[str, ...], gait: str, *, seed: int, n_patches: int
               ) -> SimPackets:

    course = get_course("patchwork", seed=seed, transition_cycles=PATCH_CYCLES,
                        terrains=terrains, n_patches=n_patches)
    return walk_packets(course, gait, seed=seed, distance_m=course.length_m)


def _single(terrain: str, gait: str, *, seed: int, cycles: int) -> SimPackets:

    duration = cycles / get_gait(gait).fc_hz
    return walk_packets(Course.single(terrain, 1000.0), gait, seed=seed, duration_s=duration)


def _labels(terrain: NDArray[np.str_], names: tuple[str, ...]) -> NDArray[np.int64]:
    index = {t: i for i, t in enumerate(names)}
    return np.array([index[t] for t in terrain], dtype=np.int64)


def _named(pred_train: NDArray[np.int64], y_train: NDArray[np.int64], n: int
           ) -> NDArray[np.int64]:
    """Cluster -> class mapping from the training labels (Hungarian), shape (n,)."""
    return cluster_mapping(pred_train, y_train, n)


def fit_and_score(train: SimPackets, test: SimPackets, names: tuple[str, ...], *, seed: int,
                  classifier: str = "linear", baselines: bool = False
                  ) -> dict[str, object]:
    """PCA-2 features, TimeDependentClustering, then accuracy on ``test``.

    Returns
    -------
    dict with accuracy, confusion (n x n, rows true, columns predicted, row-normalised),
    features_test (n_test, 2), y_test, pred_test and, with ``baselines``, the accuracy of
    each baseline on the same features.
    """

    k = len(names)
    feats = GaitFeatures(n_components=2).fit(train.data)
    Xtr, Xte = feats.transform(train.data), feats.transform(test.data)
    ytr, yte = _labels(train.terrain, names), _labels(test.terrain, names)
    tdc = TimeDependentClustering(n_classes=k, classifier=classifier, random_state=seed,
                                  scaling=AXES_SCALING)
    tdc.fit(Xtr, groups=train.groups)
    mapping = _named(tdc.predict(Xtr), ytr, k)
    pred = mapping[tdc.predict(Xte)]
    conf = np.zeros((k, k))
    np.add.at(conf, (yte, pred), 1.0)
    conf = conf / np.maximum(conf.sum(axis=1, keepdims=True), 1.0)
    out: dict[str, object] = {"accuracy": float(np.mean(pred == yte)), "confusion": conf,
                              "features_test": Xte, "y_test": yte, "pred_test": pred}
    if baselines:
        out["baselines"] = _baselines(Xtr, ytr, train.groups, Xte, yte, test.groups, k,
                                       seed=seed)
    return out


def _baselines(Xtr: NDArray[np.float64], ytr: NDArray[np.int64], gtr: NDArray[np.int64],
               Xte: NDArray[np.float64], yte: NDArray[np.int64], gte: NDArray[np.int64],
               k: int, *, seed: int) -> dict[str, float]:
    """Test accuracy of each baseline of ``pipeline.clustering.baselines`` on the same features.

    The HMM decodes the test walk as a sequence (forward-backward), so it uses time order
    at test time too; the others classify packet by packet like the clustering.
    """

    out: dict[str, float] = {}
    models: dict[str, KMeansBaseline | GaussianMixtureBaseline | HMMBaseline] = {
        "kmeans": KMeansBaseline(k, random_state=seed),
        "gmm": GaussianMixtureBaseline(k, random_state=seed),
        "hmm": HMMBaseline(k, random_state=seed)}
    for name, model in models.items():
        model.fit(Xtr, groups=gtr)
        if isinstance(model, HMMBaseline):
            train_pred, test_pred = model.predict(Xtr, groups=gtr), model.predict(Xte, groups=gte)
        else:
            train_pred, test_pred = model.predict(Xtr), model.predict(Xte)
        pred = _named(np.asarray(train_pred), ytr, k)[np.asarray(test_pred)]
        out[name] = float(np.mean(pred == yte))
    sup = SupervisedLogistic().fit(Xtr, ytr)
    out["supervised"] = float(np.mean(np.asarray(sup.predict(Xte)) == yte))
    return out


def angle_profiles(*, seed: int = 0, quick: bool = False) -> Table:
    """Figs 5-4 / 5-5: features vs leg angle, best sampling angle, separation vs fc.

    Returns
    -------
    Table ``fig_5_4``: one row per (fc, packet) with fc, terrain, i0_a, az_mps2 sampled at
    the best angle found at 1.332 Hz. meta: best_angle_rad (per fc), separation (per fc, at
    the common angle), profile (angles, score, per-terrain mean I0 and Az at 1.332 Hz).
    """

    cycles = 25 if quick else 60
    data: dict[float, SimPackets] = {}
    for fc in FC_HZ:
        data[fc] = SimPackets.concat([_single(t, SPEED_GAITS[fc], seed=seed + i, cycles=cycles)
                                      for i, t in enumerate(TERRAINS)])
    ref = data[1.332]
    y_ref = _labels(ref.terrain, TERRAINS)
    angles, score = sampling_angle_profile(ref.data, y_ref)
    best = float(angles[int(np.nanargmax(score))])
    grid = np.linspace(-np.pi, np.pi, 61 if quick else 121, endpoint=False)
    mean_i0: dict[str, list[float | None]] = {t: [] for t in TERRAINS}
    mean_az: dict[str, list[float | None]] = {t: [] for t in TERRAINS}
    for a in grid:
        f = single_angle_features(ref.data, float(a))
        for c, t in enumerate(TERRAINS):
            sel = f[y_ref == c]
            mean_i0[t].append(float(np.nanmean(sel[:, 0])) if np.isfinite(sel).any() else None)
            mean_az[t].append(float(np.nanmean(sel[:, 1])) if np.isfinite(sel).any() else None)
    cols: dict[str, list[object]] = {"fc_hz": [], "terrain": [], "i0_a": [], "az_mps2": []}
    best_per_fc: dict[float, float] = {}
    sep_per_fc: dict[float, float] = {}
    for fc, sp in data.items():
        y = _labels(sp.terrain, TERRAINS)
        a_fc, s_fc = sampling_angle_profile(sp.data, y)
        best_per_fc[fc] = float(a_fc[int(np.nanargmax(s_fc))])
        _, s_common = sampling_angle_profile(sp.data, y, angles_rad=[best])
        sep_per_fc[fc] = float(s_common[0])
        f = single_angle_features(sp.data, best)
        ok = np.all(np.isfinite(f), axis=1)
        cols["fc_hz"] += [fc] * int(ok.sum())
        cols["terrain"] += sp.terrain[ok].tolist()
        cols["i0_a"] += f[ok, 0].tolist()
        cols["az_mps2"] += f[ok, 1].tolist()
    meta = {"seed": seed, "cycles_per_terrain": cycles, "best_angle_rad": best,
            "best_angle_rad_per_fc": best_per_fc, "separation_per_fc": sep_per_fc,
            "profile": {"angles_rad": angles.tolist(), "score": score.tolist(),
                        "grid_rad": grid.tolist(), "mean_i0_a": mean_i0,
                        "mean_az_mps2": mean_az}}
    return Table("fig_5_4", cols, meta)


def pairwise_accuracy(*, seed: int = 0, quick: bool = False,
                      fcs: tuple[float, ...] = FC_HZ) -> Table:
    """Fig 5-6: unsupervised two-terrain accuracy for every pair of terrains at every fc.

    Returns
    -------
    Table ``fig_5_6``: columns fc_hz, pair, accuracy. meta: mean accuracy per fc,
    best_fc_hz (highest mean over pairs), best_mean_accuracy, best_fc_per_pair.
    """
    n_patches = 6 if quick else 10
    cols: dict[str, list[object]] = {"fc_hz": [], "pair": [], "accuracy": []}
    for fc in fcs:
        gait = SPEED_GAITS[fc]
        for j, (a, b) in enumerate(combinations(TERRAINS, 2)):
            pair = (a, b)
            train = _patchwork(pair, gait, seed=seed + 10 * j, n_patches=n_patches)
            test = _patchwork(pair, gait, seed=seed + 10 * j + 1000, n_patches=n_patches)
            res = fit_and_score(train, test, pair, seed=seed)
            cols["fc_hz"].append(fc)
            cols["pair"].append(f"{pair[0]}/{pair[1]}")
            cols["accuracy"].append(res["accuracy"])
    t = Table("fig_5_6", cols, {"seed": seed, "n_patches": n_patches,
                                "patch_cycles": PATCH_CYCLES})
    fc_col, acc = t.col("fc_hz"), t.col("accuracy")
    means = {float(fc): float(acc[fc_col == fc].mean()) for fc in fcs}
    best_fc = max(means, key=lambda f: means[f])
    per_pair: dict[str, float] = {}
    for name in dict.fromkeys(cols["pair"]):
        sub = t.where(pair=name)
        per_pair[str(name)] = float(sub.col("fc_hz")[int(np.argmax(sub.col("accuracy")))])
    t.meta.update({"mean_accuracy_per_fc": means, "best_fc_hz": best_fc,
                   "best_mean_accuracy": means[best_fc], "best_fc_per_pair": per_pair})
    return t


def four_terrains(*, seed: int = 0, quick: bool = False, fc_hz: float = 1.332,
                  n_seeds: int | None = None) -> Table:
    """Fig 5-7: four terrains at 1.332 Hz, PCA-2, unsupervised, with baselines.

    The experiment is repeated for ``n_seeds`` seeds (``seed``, ``seed + 1``, ...; default 1
    quick, 5 full, so a headline number is a mean over 5 seeds with its spread): other
    training and test walks, other clustering starts. The accuracy reported is the mean;
    the figure shows the first seed.

    Returns
    -------
    Table ``fig_5_7``: the first seed's test packets with f1, f2, terrain (true), predicted.
    meta: accuracy (mean over seeds), accuracy_per_seed, accuracy_std, baselines_std,
    confusion (4 x 4, rows true, first seed), baselines (name -> mean accuracy),
    baselines_per_seed, terrains.
    """
    n_patches = 10 if quick else 16
    n_seeds = (1 if quick else 5) if n_seeds is None else n_seeds
    if n_seeds < 1:
        raise ValueError(f"n_seeds must be >= 1, got {n_seeds}")
    gait = SPEED_GAITS[fc_hz]
    results, sizes = [], []
    for s in range(seed, seed + n_seeds):
        train = _patchwork(TERRAINS, gait, seed=s, n_patches=n_patches)
        test = _patchwork(TERRAINS, gait, seed=s + 1000, n_patches=n_patches)
        results.append(fit_and_score(train, test, TERRAINS, seed=s, baselines=True))
        sizes.append((len(train), len(test)))
    res = results[0]
    X = np.asarray(res["features_test"])
    y = np.asarray(res["y_test"])
    pred = np.asarray(res["pred_test"])
    cols = {"f1": X[:, 0].tolist(), "f2": X[:, 1].tolist(),
            "terrain": [TERRAINS[i] for i in y], "predicted": [TERRAINS[i] for i in pred]}
    per_seed = [float(r["accuracy"]) for r in results]  # type: ignore[arg-type]
    bl_seeds: list[dict[str, float]] = [r["baselines"] for r in results]  # type: ignore[misc]
    meta = {"seed": seed, "n_seeds": n_seeds, "fc_hz": fc_hz, "n_train_test": sizes,
            "accuracy": float(np.mean(per_seed)), "accuracy_per_seed": per_seed,
            # spread over seeds (sample sd; 0 with one seed)
            "accuracy_std": float(np.std(per_seed, ddof=1)) if len(per_seed) > 1 else 0.0,
            "baselines_std": {k: float(np.std([b[k] for b in bl_seeds], ddof=1))
                              if len(bl_seeds) > 1 else 0.0 for k in bl_seeds[0]},
            "confusion": np.asarray(res["confusion"]).tolist(),
            "baselines": {k: float(np.mean([b[k] for b in bl_seeds])) for k in bl_seeds[0]},
            "baselines_per_seed": bl_seeds, "terrains": list(TERRAINS)}
    return Table("fig_5_7", cols, meta)
