"""Robot sensor data: simulated dry sand / grass, kNN (k = 3), Ts in {22, 3, 2} (Figs 5-15..5-18).

As in the thesis, packets from walks on each terrain are split and stitched into sequences
that change terrain every Ts packets; the kNN variant of TimeDependentClustering is trained
without labels on a separate walk that changes between the two terrains, and the thesis's
rule and ours decide on the same stitched sequences.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from backend.experiments import decide
from backend.experiments.classification import _labels, _named, _patchwork, _single
from backend.experiments.semisynthetic import transition_labels
from backend.experiments.simdata import SimPackets
from backend.experiments.tables import Table
from backend.experiments.thesis_values import DPS
from pipeline.clustering.estimator import TimeDependentClustering
from pipeline.features import AXES_SCALING, GaitFeatures

PAIR: tuple[str, str] = ("dry_sand", "grass")
TS_VALUES: tuple[int, ...] = (22, 3, 2)
DEFAULT_GAIT = "speed_0.4"  # 1.332 Hz, the thesis's classification setting (sec. 5.3.2)


def stitch(pools: list[NDArray[np.float64]], ts: int, n: int, *, offset: int = 0
           ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Split-and-stitch: alternate ``ts`` consecutive rows from each terrain's pool.

    Parameters
    ----------
    pools : list of ndarray, shape (m_c, d)
        Per-terrain features in time order; reused cyclically if ``n`` needs more.
    ts : int
        Transition step length (packets per terrain visit).
    n : int
        Length of the sequence.
    offset : int
        Packets of the first visit already done before packet 0 (0 <= offset < ts).

    Returns
    -------
    truth : ndarray of int, shape (n,)
    X : ndarray, shape (n, d)
    """

    truth = transition_labels(n, ts, offset=offset)
    X = np.empty((n, pools[0].shape[1]))
    cursor = [0] * len(pools)
    for i, c in enumerate(truth):
        pool = pools[int(c)]
        X[i] = pool[cursor[c] % pool.shape[0]]
        cursor[c] += 1
    return truth, X


def robot_timelines(*, seed: int = 0, quick: bool = False, gait: str = DEFAULT_GAIT,
                    ts_values: tuple[int, ...] = TS_VALUES, shown: int = 40) -> Table:
    """Figs 5-16 .. 5-18 and their error numbers.

    Returns
    -------
    Table ``fig_5_16_18``: the first ``shown`` packets of each Ts sequence (columns ts, t,
    terrain, classified, gait_<method>). meta: gait_choice_error (method -> Ts -> error over
    ``repeats`` longer sequences), decision_latency_cycles (method -> median, Ts = 22),
    classification_error, scatter (Fig 5-15: test features and labels).
    """

    n_patches = 6 if quick else 10
    cycles = 60 if quick else 150
    n_seq = 120 if quick else 400
    repeats = 2 if quick else 5
    train = _patchwork(PAIR, gait, seed=seed, n_patches=n_patches)
    test = SimPackets.concat([_single(t, gait, seed=seed + 500 + i, cycles=cycles)
                              for i, t in enumerate(PAIR)])
    feats = GaitFeatures(n_components=2).fit(train.data)
    Xtr, Xte = feats.transform(train.data), feats.transform(test.data)
    ytr, yte = _labels(train.terrain, PAIR), _labels(test.terrain, PAIR)
    tdc = TimeDependentClustering(n_classes=2, classifier="knn", k=3, random_state=seed,
                                  scaling=AXES_SCALING)
    tdc.fit(Xtr, groups=train.groups)
    mapping = _named(tdc.predict(Xtr), ytr, 2)

    def proba(X: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(tdc.predict_proba(X))
        out = np.zeros((p.shape[0], 2))
        for k, c in enumerate(mapping):
            out[:, c] += p[:, k]
        return out

    trust = decide.measure_trust(proba(Xtr), ytr)
    pools = [Xte[yte == c] for c in (0, 1)]
    rng = np.random.default_rng(seed + 3)
    cols: dict[str, list[object]] = {"ts": [], "t": [], "terrain": [], "classified": []}
    for m in decide.METHODS:
        cols[f"gait_{m}"] = []
    errors: dict[str, dict[int, list[float]]] = {m: {} for m in decide.METHODS}
    lat: dict[str, list[float]] = {m: [] for m in decide.METHODS if decide.CAUSAL[m]}
    cls_err: list[float] = []
    for ts in ts_values:
        for r in range(repeats):
            # Each repeat starts at another place in the pools (stitching other packets).
            shift = [np.roll(p, -int(rng.integers(p.shape[0])), axis=0) for p in pools]
            truth, X = stitch(shift if r else pools, ts, n_seq)
            P = proba(X)
            cls_err.append(decide.error_rate(truth, np.argmax(P, axis=1)))
            for m in decide.METHODS:
                chosen = decide.decide(m, P, dps=DPS, trust=trust)
                errors[m].setdefault(ts, []).append(decide.error_rate(truth, chosen))
                if ts == max(ts_values) and m in lat:
                    lat[m] += decide.latencies(truth, chosen).tolist()
                if r == 0:
                    cols[f"gait_{m}"] += chosen[:shown].tolist()
            if r == 0:
                cols["ts"] += [ts] * shown
                cols["t"] += list(range(shown))
                cols["terrain"] += truth[:shown].tolist()
                cols["classified"] += np.argmax(P[:shown], axis=1).tolist()
    mean_err = {m: {ts: float(np.mean(v)) for ts, v in d.items()} for m, d in errors.items()}
    meta = {
        "seed": seed, "gait": gait, "pair": list(PAIR), "dps": DPS, "n_train": len(train),
        "n_sequence": n_seq, "repeats": repeats,
        "classification_error": float(np.mean(cls_err)),
        "temperature": trust.temperature,
        "gait_choice_error": mean_err,
        "decision_latency_cycles": {m: float(np.median(v)) for m, v in lat.items() if v},
        "scatter": {"f1": Xte[:, 0].tolist(), "f2": Xte[:, 1].tolist(),
                    "terrain": yte.tolist()},
    }
    return Table("fig_5_16_18", cols, meta)
