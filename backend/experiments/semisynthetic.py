"""Semi-synthetic experiments (thesis sec. 5.3.3, Figs 5-8 .. 5-14).

Two 2-D Gaussians stand for the dry-sand and grass features of Fig 5-8 (feature 1 about
-25..15, feature 2 about -30..30). A linear separator is learnt from *unlabelled*
time-ordered samples by ``TimeDependentClustering`` and its two clusters are named from the
true labels afterwards (the thesis's semi-supervised step). Test sequences switch terrain
every ``Ts`` packets; on the same sequence we run the thesis's rule (maximum appearance over
DPs = 3 packets) and ours (the Bayesian terrain filter) and score

- gait-choice error: fraction of packets whose chosen gait is not the true terrain's gait,
- decision latency: leg cycles walked on a new terrain until the decision names it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import multivariate_normal

from backend.experiments import decide
from backend.experiments.tables import Table
from backend.experiments.thesis_values import DPS
from pipeline.clustering.estimator import TimeDependentClustering

TS_TIMELINES: tuple[int, ...] = (100, 20, 3, 2)
TS_ERROR_CURVE: tuple[int, ...] = (1, 2, 3, 5, 10, 20, 30, 50, 80, 100)
MEAN_DISTANCES: tuple[float, ...] = (5.0, 7.0, 10.0, 12.0, 15.0, 17.0, 20.0, 25.0)
DEFAULT_DISTANCE = 12.0
TERRAIN_NAMES: tuple[str, str] = ("dry_sand", "grass")


@dataclass(frozen=True, slots=True)
class TwoGaussians:
    """Two 2-D Gaussians shaped like the dry-sand / grass features of Fig 5-8.

    The means lie ``distance`` apart along feature 1, centred on -5 so that the default
    distance 12 spans feature 1 about -25..15; feature 2 spreads about -30..30. Both
    covariances are tilted (correlated features) so the best separator is not axis-aligned.

    Parameters
    ----------
    distance : float
        Distance between the two means (feature units), > 0.
    """

    distance: float = DEFAULT_DISTANCE

    def __post_init__(self) -> None:
        if not np.isfinite(self.distance) or self.distance <= 0:
            raise ValueError(f"TwoGaussians.distance must be > 0, got {self.distance!r}")

    @property
    def means(self) -> NDArray[np.float64]:
        """shape (2, 2): row c is the mean of class c."""
        d = self.distance / 2
        return np.array([[-5.0 - d, -2.0], [-5.0 + d, 2.0]])

    @property
    def covariances(self) -> NDArray[np.float64]:
        """shape (2, 2, 2): class covariances (std about 4 along feature 1, 9-10 along 2)."""
        return np.array([[[16.0, 12.0], [12.0, 100.0]], [[16.0, -10.0], [-10.0, 81.0]]])

    def sample(self, labels: NDArray[np.int64], rng: np.random.Generator) -> NDArray[np.float64]:
        """One sample per label: shape (n, 2) for labels of shape (n,) in {0, 1}."""
        labels = np.asarray(labels)
        out = np.empty((labels.shape[0], 2))
        for c in (0, 1):
            idx = np.flatnonzero(labels == c)
            out[idx] = rng.multivariate_normal(self.means[c], self.covariances[c], size=idx.size)
        return out


def transition_labels(n: int, ts: int, *, first: int = 0, offset: int = 0) -> NDArray[np.int64]:
    """True terrain of each of ``n`` packets when the terrain switches every ``ts`` packets.

    Parameters
    ----------
    offset : int
        Packets of the first segment already walked before packet 0 (0 <= offset < ts):
        shifts the transitions against a decision grid that starts at packet 0.

    Returns
    -------
    ndarray of int, shape (n,)
        ``first`` for packets 0..ts-1-offset, the other class for the next ts, and so on.
    """
    if ts < 1:
        raise ValueError(f"ts (transition step length) must be >= 1, got {ts}")
    if n < 1:
        raise ValueError(f"n (number of packets) must be >= 1, got {n}")
    if not 0 <= offset < ts:
        raise ValueError(f"offset must be in 0..ts-1 = 0..{ts - 1}, got {offset}")
    return (((np.arange(n) + offset) // ts + first) % 2).astype(np.int64)


@dataclass(slots=True)
class TrainedSeparator:
    """A linear separator learnt without labels, clusters named by the true labels.

    ``proba(X)`` gives terrain posteriors, shape (n, 2), column c = terrain c.
    """

    model: object
    cluster_to_terrain: NDArray[np.int64]  # shape (n_clusters,)
    trust: decide.Trust = decide.Trust()

    def proba(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(self.model.predict_proba(X))  # type: ignore[attr-defined]
        out = np.zeros((p.shape[0], 2))
        for k, terrain in enumerate(self.cluster_to_terrain):
            out[:, terrain] += p[:, k]
        return out

    def predict(self, X: NDArray[np.float64]) -> NDArray[np.int64]:
        return np.argmax(self.proba(X), axis=1).astype(np.int64)


def train_separator(gaussians: TwoGaussians, *, seed: int, n_train: int = 400,
                    segment: int = 50, classifier: str = "linear") -> TrainedSeparator:
    """Learn the separator from an unlabelled walk that changes terrain every ``segment``.

    The walk is time-ordered (the temporal cost needs that); the true labels are used only
    afterwards to name the two clusters (Hungarian matching).
    """

    rng = np.random.default_rng(seed)
    labels = transition_labels(n_train, segment)
    X = gaussians.sample(labels, rng)
    # "common": two Gaussians of one spread, as clustered before the persistence weights
    # (the numbers in its docstring and the report)
    model = TimeDependentClustering(n_classes=2, classifier=classifier, random_state=seed,
                                    scaling="common")
    model.fit(X)
    mapping = decide.cluster_mapping(model.predict(X), labels, 2)
    sep = TrainedSeparator(model, mapping)
    sep.trust = decide.measure_trust(sep.proba(X), labels)
    return sep


def _sequence(sep: TrainedSeparator, gaussians: TwoGaussians, ts: int, n: int,
              rng: np.random.Generator, *, offset: int = 0
              ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    truth = transition_labels(n, ts, offset=offset)
    return truth, sep.proba(gaussians.sample(truth, rng))


def timelines(*, seed: int = 0, ts_values: tuple[int, ...] = TS_TIMELINES, n: int = 200,
              distance: float = DEFAULT_DISTANCE) -> Table:
    """Figs 5-9 .. 5-12: per-packet truth, classifier output and each method's gait.

    Returns
    -------
    Table ``fig_5_9_12`` with one row per (ts, packet): columns ts, t, terrain, classified,
    p_terrain1 and ``gait_<method>`` for every method of ``decide.METHODS``.
    """
    g = TwoGaussians(distance)
    sep = train_separator(g, seed=seed)
    rng = np.random.default_rng(seed + 1)
    cols: dict[str, list[object]] = {"ts": [], "t": [], "terrain": [], "classified": [],
                                     "p_terrain1": []}
    for m in decide.METHODS:
        cols[f"gait_{m}"] = []
    errors: dict[str, dict[int, float]] = {m: {} for m in decide.METHODS}
    for ts in ts_values:
        truth, proba = _sequence(sep, g, ts, n, rng)
        cols["ts"] += [ts] * n
        cols["t"] += list(range(n))
        cols["terrain"] += truth.tolist()
        cols["classified"] += np.argmax(proba, axis=1).tolist()
        cols["p_terrain1"] += proba[:, 1].tolist()
        for m in decide.METHODS:
            chosen = decide.decide(m, proba, dps=DPS, trust=sep.trust)
            cols[f"gait_{m}"] += chosen.tolist()
            errors[m][ts] = decide.error_rate(truth, chosen)
    return Table("fig_5_9_12", cols, {"seed": seed, "n": n, "distance": distance,
                                      "dps": DPS, "gait_choice_error": errors})


def gait_choice_error(*, seed: int = 0, ts_values: tuple[int, ...] = TS_ERROR_CURVE,
                      n: int = 600, repeats: int = 5,
                      distance: float = DEFAULT_DISTANCE) -> Table:
    """Fig 5-13: gait-choice error vs Ts, every method on the same sequences.

    Two phasings of the terrain changes: ``aligned`` (the thesis's setup: changes at
    multiples of Ts, so with Ts a multiple of DPs they fall on the block rule's block
    boundaries) and ``random`` (the first change at a random packet, as a robot meets
    terrain). Also measures the decision latency (leg cycles on a new terrain until the
    decision names it) of the causal methods on random-phase sequences with Ts = 20.

    Returns
    -------
    Table ``fig_5_13``: columns ts, phase, method, error (mean over ``repeats`` sequences of
    ``n`` packets), error_std. meta: classification_error, decision_latency_cycles (median
    per method), latencies.
    """
    g = TwoGaussians(distance)
    runs: dict[tuple[int, str, str], list[float]] = {}
    cls_err: list[float] = []
    lat: dict[str, list[float]] = {m: [] for m in decide.METHODS if decide.CAUSAL[m]}
    for r in range(repeats):
        sep = train_separator(g, seed=seed + 100 * r)
        rng = np.random.default_rng(seed + 100 * r + 1)
        for ts in ts_values:
            for phase in ("aligned", "random"):
                offset = 0 if phase == "aligned" else int(rng.integers(ts))
                truth, proba = _sequence(sep, g, ts, n, rng, offset=offset)
                cls_err.append(decide.error_rate(truth, np.argmax(proba, axis=1)))
                for m in decide.METHODS:
                    chosen = decide.decide(m, proba, dps=DPS, trust=sep.trust)
                    err = decide.error_rate(truth, chosen)
                    runs.setdefault((ts, phase, m), []).append(err)
        truth, proba = _sequence(sep, g, 20, n, rng, offset=int(rng.integers(20)))
        for m in lat:
            chosen = decide.decide(m, proba, dps=DPS, trust=sep.trust)
            lat[m] += decide.latencies(truth, chosen).tolist()
    rows: dict[str, list[object]] = {"ts": [], "phase": [], "method": [], "error": [],
                                     "error_std": []}
    for (ts, phase, m), vals in sorted(runs.items(), key=lambda kv: (kv[0][1], kv[0][2],
                                                                       kv[0][0])):
        rows["ts"].append(ts)
        rows["phase"].append(phase)
        rows["method"].append(m)
        rows["error"].append(float(np.mean(vals)))
        rows["error_std"].append(float(np.std(vals)))
    meta = {
        "seed": seed, "n": n, "repeats": repeats, "distance": distance, "dps": DPS,
        "classification_error": float(np.mean(cls_err)),
        "decision_latency_cycles": {m: float(np.median(v)) for m, v in lat.items()},
        "latencies": lat,
    }
    return Table("fig_5_13", rows, meta)


def errors_by_method(table: Table, *, phase: str = "aligned") -> dict[str, dict[int, float]]:
    """``fig_5_13`` table -> method -> Ts -> mean gait-choice error, for one phasing."""
    out: dict[str, dict[int, float]] = {}
    sub = table.where(phase=phase)
    for ts, m, e in zip(sub.columns["ts"], sub.columns["method"], sub.columns["error"],
                        strict=True):
        out.setdefault(str(m), {})[int(ts)] = float(e)
    return out


def error_vs_distance(*, seed: int = 0, distances: tuple[float, ...] = MEAN_DISTANCES,
                      n_test: int = 1000, repeats: int = 3) -> Table:
    """Fig 5-14: classification error of the learnt separator vs distance between means.

    Also the gait-choice error of each method at Ts = 20 on the same test data.

    Returns
    -------
    Table ``fig_5_14``: columns distance, classification_error, bayes_error (the optimal
    classifier's, for reference), and ``gait_error_<method>``.
    """
    cols: dict[str, list[object]] = {"distance": [], "classification_error": [],
                                     "bayes_error": []}
    for m in decide.METHODS:
        cols[f"gait_error_{m}"] = []
    for d in distances:
        g = TwoGaussians(d)
        errs, bayes = [], []
        gerr: dict[str, list[float]] = {m: [] for m in decide.METHODS}
        for r in range(repeats):
            sep = train_separator(g, seed=seed + 100 * r)
            rng = np.random.default_rng(seed + 100 * r + 7)
            truth, proba = _sequence(sep, g, 20, n_test, rng)
            errs.append(decide.error_rate(truth, np.argmax(proba, axis=1)))
            bayes.append(_bayes_error(g, truth, rng))
            for m in decide.METHODS:
                chosen = decide.decide(m, proba, dps=DPS, trust=sep.trust)
                gerr[m].append(decide.error_rate(truth, chosen))
        cols["distance"].append(d)
        cols["classification_error"].append(float(np.mean(errs)))
        cols["bayes_error"].append(float(np.mean(bayes)))
        for m in decide.METHODS:
            cols[f"gait_error_{m}"].append(float(np.mean(gerr[m])))
    return Table("fig_5_14", cols, {"seed": seed, "n_test": n_test, "repeats": repeats})


def _bayes_error(g: TwoGaussians, truth: NDArray[np.int64], rng: np.random.Generator) -> float:
    """Error of the optimal (quadratic, known-parameter) classifier on fresh samples."""

    X = g.sample(truth, rng)
    ll = np.column_stack([multivariate_normal(g.means[c], g.covariances[c]).logpdf(X)
                          for c in (0, 1)])
    return decide.error_rate(truth, np.argmax(ll, axis=1))


def scatter(*, seed: int = 0, n: int = 300, distance: float = DEFAULT_DISTANCE) -> Table:
    """Fig 5-8: samples of both Gaussians (columns f1, f2, terrain)."""
    rng = np.random.default_rng(seed)
    labels = np.repeat([0, 1], n)
    X = TwoGaussians(distance).sample(labels, rng)
    return Table("fig_5_8", {"f1": X[:, 0].tolist(), "f2": X[:, 1].tolist(),
                             "terrain": labels.tolist()},
                 {"seed": seed, "distance": distance, "terrain_names": list(TERRAIN_NAMES)})
