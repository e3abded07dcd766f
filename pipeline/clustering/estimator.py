"""Time-dependent unsupervised clustering (Giguère & Dudek, RSS 2008; thesis sec. 5.1.3).

Samples come in time order from a robot on piecewise-constant terrain, so the class
posteriors should change rarely between consecutive samples while staying widely spread over
the whole set. The classifier's parameters minimise the cost of ``pipeline.clustering.cost``

    sum_c  [ sum_t (p(c|x_{t+1}) - p(c|x_t))^2 ]  /  var_t(p(c|x_t))^2

with differences only inside a group (run). A one-class solution has zero variance and
infinite cost, so the cost itself rules it out (the optimisers add a tiny regulariser so that
stays true in floating point, see ``cost_and_grad``).

How the features are weighted (``scaling=``), before either classifier sees them:

- ``"persistence"`` (default; any array, in any units): each feature centred and weighted by
  its persistence over its spread, ``feature_weights``: r_j / sd_j, r_j its lag-1
  autocorrelation over the pairs the cost compares (clipped to [0, 1]). The clusters then do
  not depend on the features' units, and a feature that does not persist from one sample to
  the next (noise, by the same assumption the cost makes) weighs in proportion to its sample
  persistence, a small share of one that persists (``R_FLOOR``). On features in mixed units
  one common scale lets the widest decide: on 12 unscaled DogSurf window features (std and
  mean |rate| of the six IMU axes; each seed's training sequence clustered, 5 seeds) TDC
  linear scored 38.9 +- 2.0 % and kNN 41.4 +- 2.8 % against k-means 37.8 and GMM 38.2;
  weighted, 55.8 +- 2.6 % and 48.9 +- 4.3 % (``python -m
  backend.experiments.scaling_ablation``, which also runs them standardised and on principal
  axes). Dividing by the spread alone (plain standardising) did as well there for linear,
  but gives a noise feature the weight of the one that separates terrains: on a synthetic
  walk whose second principal axis is noise, 3 linear restarts reached 74 % instead of
  100 %.
- ``"common"``: one scale for all features (the RMS spread; kNN distances unscaled), for
  features whose spread is itself information: principal axes (``GaitFeatures``), where a
  wide axis is wide because the data vary along it. The product's banks and the experiments
  use it: on the simulator's window packets (``python -m backend.experiments.window_ablation
  --where sim``, held-out seeds) TDC linear scores 90.4 +- 5.6 % and kNN 78.1 +- 13.6 % with
  it, 78.7 +- 4.0 % and 74.9 +- 5.0 % with ``"persistence"``; on DogSurf's (real) switching
  sequences (4 principal axes, held-out, 20 seeds) 41.4 +- 4.6 and 36.5 +- 3.9 % against
  40.2 +- 5.8 and 33.7 +- 3.1 %.

Two classifiers (``classifier=``):

- ``"linear"``: softmax separator p = softmax(x W + b) on the weighted features. The cost
  keeps falling as W grows (posteriors saturate to 0/1 and the ratio tends to a finite
  limit), so its optimum lies at infinite steepness where the gradients vanish. We fix the
  steepness instead: W = s * V / ||V|| (V centred across classes), and L-BFGS with the
  analytic gradient optimises direction V and bias b while s is annealed through
  ``steepness``, each stage warm-started from the last. Restart 0 starts from the k-means
  partition (nearest-centroid logits are a softmax separator) at the final steepness only (a
  soft first stage would flatten it); odd restarts from C random samples taken as centroids,
  also at the final steepness; even ones from random directions, annealed.
- ``"knn"``: the labels of the training samples are the parameters; a sample's posterior is
  the label fraction among the k training samples nearest to it. Labels are relaxed to soft
  labels softmax(U) on the neighbour graph and optimised with L-BFGS, then hardened and
  polished by greedy single-label flips until none lowers the cost. Restart 0 starts from
  the k-means labels, the others from random soft labels.

The lowest final cost wins among the restarts that use the most classes (a restart can stall
at a symmetric saddle where two classes coincide). Classes are numbered by first appearance
in time, so a fit is deterministic per ``random_state``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.cluster import KMeans
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

from pipeline.clustering.cost import (
    cost_and_grad,
    flip_polish,
    knn_graph,
    knn_objective,
    linear_objective,
    linear_objective_t,
    pair_mask,
    softmax,
    time_dependent_cost,
)
from pipeline.clustering.naming import name_clusters
from pipeline.threads import single_thread

CLASSIFIERS = ("linear", "knn")
SCALINGS = ("persistence", "common")


class TimeDependentClustering(ClusterMixin, BaseEstimator):  # type: ignore[misc]
    """Unsupervised clustering of time-ordered samples by the Giguère-Dudek cost.

    Parameters
    ----------
    n_classes : int
        Number of classes Nc (>= 2).
    classifier : {"linear", "knn"}
    k : int
        Neighbours for ``classifier="knn"`` (thesis: 3).
    n_restarts : int or None
        Starts; the lowest final cost wins. None: 10 for "linear" (cheap), 5 for "knn".
    random_state : int, RandomState or None
    steepness : tuple of float
        Linear only: weight-norm schedule on the weighted features (``feature_weights``,
        normalised to unit RMS spread), annealed stage
        by stage (the k-means start runs only the last stage).
    max_iter : int
        L-BFGS iterations per stage.
    scaling : {"persistence", "common"}
        How features are weighted before the classifier (module docstring): persistence
        over spread (unit-free; the default), or one common scale (for principal axes).

    Attributes
    ----------
    labels_ : ndarray of int, shape (n_samples,)
        Training labels (argmax of the training posteriors).
    cost_ : float
        Final cost of the chosen restart (with the optimisers' 1/n regulariser, see
        ``cost_and_grad``; ``time_dependent_cost`` gives the bare formula).
    restart_costs_ : ndarray, shape (n_restarts,)
    x_mean_ : ndarray, shape (n_features,)
        Centring (linear only).
    x_weight_ : ndarray, shape (n_features,)
        Each feature's weight (``feature_weights``, 0 for a feature left out; with
        ``scaling="common"`` one over the RMS spread, for kNN 1).
    coef_ : ndarray, shape (n_features, n_classes); intercept_ : ndarray, shape (n_classes,)
        Linear: logits = X @ coef_ + intercept_ on raw (unstandardised) features.
    fit_X_ : ndarray, shape (n_samples, n_features); fit_labels_ : ndarray (knn only)
        The training samples times ``x_weight_``, and their labels.
    n_iter_ : int
        L-BFGS iterations of the chosen restart (all its stages).
    n_features_in_ : int
    """

    def __init__(
        self,
        n_classes: int = 2,
        *,
        classifier: str = "linear",
        k: int = 3,
        n_restarts: int | None = None,
        random_state: int | np.random.RandomState | None = None,
        steepness: tuple[float, ...] = (3.0, 10.0, 30.0),
        max_iter: int = 200,
        scaling: str = "persistence",
    ) -> None:
        self.n_classes = n_classes
        self.classifier = classifier
        self.k = k
        self.n_restarts = n_restarts
        self.random_state = random_state
        self.steepness = steepness
        self.max_iter = max_iter
        self.scaling = scaling

    # -- fitting ---------------------------------------------------------------------------

    def _validate(self, X: ArrayLike, groups: ArrayLike | None) -> tuple[
            NDArray[np.float64], NDArray[np.bool_]]:
        if self.classifier not in CLASSIFIERS:
            raise ValueError(
                f"classifier must be one of {list(CLASSIFIERS)}, got {self.classifier!r}")
        if self.scaling not in SCALINGS:
            raise ValueError(
                f"scaling must be one of {list(SCALINGS)}, got {self.scaling!r}")
        if not isinstance(self.n_classes, (int, np.integer)) or self.n_classes < 2:
            raise ValueError(f"n_classes must be an int >= 2, got {self.n_classes!r}")
        if self.n_restarts is not None and (
                not isinstance(self.n_restarts, (int, np.integer)) or self.n_restarts < 1):
            raise ValueError(f"n_restarts must be an int >= 1 or None, got {self.n_restarts!r}")
        if self.classifier == "knn" and (not isinstance(self.k, (int, np.integer))
                                         or self.k < 1):
            raise ValueError(f"k must be an int >= 1, got {self.k!r}")
        try:
            stages = [float(s) for s in self.steepness]
        except (TypeError, ValueError):
            stages = []
        if not stages or min(stages) <= 0:
            raise ValueError(f"steepness must be a tuple of positive numbers, got "
                             f"{self.steepness!r}")
        Xa: NDArray[np.float64] = validate_data(self, X, dtype=np.float64)
        n = Xa.shape[0]
        need = max(10, 3 * int(self.n_classes), int(self.k) + 2 if self.classifier == "knn" else 0)
        if n < need:
            raise ValueError(
                f"TimeDependentClustering needs at least {need} samples for "
                f"n_classes={self.n_classes}, classifier={self.classifier!r}; got "
                f"n_samples={n}")
        if not np.any(Xa != Xa[0]):
            raise ValueError("all samples in X are identical: there is nothing to cluster")
        mask = pair_mask(n, groups)
        if not mask.any():
            raise ValueError("no two consecutive samples share a group: the time-dependent "
                             "cost needs runs of at least two samples")
        return Xa, mask

    def fit(self, X: ArrayLike, y: object = None, groups: ArrayLike | None = None
            ) -> TimeDependentClustering:
        """Fit on samples in time order, shape (n_samples, n_features).

        ``groups`` (shape (n_samples,)) marks separate runs: no temporal difference is taken
        across a change of group. ``y`` is ignored (scikit-learn convention).
        """
        Xa, mask = self._validate(X, groups)
        rng = check_random_state(self.random_state)
        with single_thread():
            if self.classifier == "linear":
                self._fit_linear(Xa, mask, rng)
            else:
                self._fit_knn(Xa, mask, rng)
        return self

    def _fit_linear(self, X: NDArray[np.float64], mask: NDArray[np.bool_],
                    rng: np.random.RandomState) -> None:
        C = int(self.n_classes)
        mean = X.mean(axis=0)
        if self.scaling == "persistence":
            weight = feature_weights(X, mask)
            Xs = (X - mean) * weight
        else:  # one scale for all (principal axes: the spread of each is information)
            rms = float(np.sqrt(np.mean(X.var(axis=0))))
            scale = np.full(X.shape[1], rms if rms > 1e-12 else 1.0)
            Xs, weight = (X - mean) / scale, 1.0 / scale
        d = Xs.shape[1]
        stages = tuple(float(s) for s in self.steepness)
        # The objective's class-major inputs, made once for all restarts and stages.
        Xt, maskf = np.ascontiguousarray(Xs.T), mask.astype(np.float64)
        results = []
        for r in range(self._restarts()):
            if r == 0:
                # The nearest-centroid partition of k-means is itself a softmax separator
                # (logits x.mu_c - |mu_c|^2 / 2). Refine it at the final steepness only:
                # a soft first stage would flatten it and lose the basin.
                run = stages[-1:]
                mu = _kmeans_centres(Xs, C, rng)
                f = run[0] / max(float(np.sqrt(np.sum(mu**2))), 1e-12)
                theta = np.concatenate([(mu.T * f).ravel(), -0.5 * np.sum(mu**2, axis=1) * f])
            elif r % 2 == 1:
                # C random samples as centroids: data-shaped partitions, at full steepness.
                run = stages[-1:]
                mu = Xs[rng.choice(Xs.shape[0], size=C, replace=False)]
                f = run[0] / max(float(np.sqrt(np.sum(mu**2))), 1e-12)
                theta = np.concatenate([(mu.T * f).ravel(), -0.5 * np.sum(mu**2, axis=1) * f])
            else:
                # Random directions, annealed from a soft start.
                run = stages
                theta = np.concatenate([rng.normal(size=d * C), np.zeros(C)])
            cost, nit = np.inf, 0
            for s in run:
                res = minimize(linear_objective_t, theta, args=(Xt, maskf, C, s), jac=True,
                               method="L-BFGS-B", options={"maxiter": int(self.max_iter)})
                theta, cost, nit = res.x, float(res.fun), nit + int(res.nit)
            W, b = self._linear_weights(theta, d, C, stages[-1])
            labels = np.argmax(Xs @ W + b, axis=1)
            results.append((cost, nit, W, b, labels))
        best = self._choose(results)
        cost, self.n_iter_, W, b, labels = results[best]
        order = _first_appearance_order(labels, C)
        W, b = W[:, order], b[order]
        self.x_mean_, self.x_weight_ = mean, weight
        if self.scaling == "persistence":
            self.coef_ = W * weight[:, None]
            self.intercept_ = b - (mean * weight) @ W
        else:  # divided, as before the weights: the same bits as the models trained then
            self.coef_ = W / scale[:, None]
            self.intercept_ = b - (mean / scale) @ W
        self.cost_ = cost
        self.restart_costs_ = np.array([r[0] for r in results])
        self.labels_ = np.argmax(Xs @ W + b, axis=1)

    @staticmethod
    def _linear_weights(theta: NDArray[np.float64], d: int, C: int, s: float) -> tuple[
            NDArray[np.float64], NDArray[np.float64]]:
        V = theta[: d * C].reshape(d, C)
        Vc = V - V.mean(axis=1, keepdims=True)
        return s * Vc / (np.sqrt(np.sum(Vc * Vc)) + 1e-300), theta[d * C:].copy()

    def _fit_knn(self, X: NDArray[np.float64], mask: NDArray[np.bool_],
                 rng: np.random.RandomState) -> None:
        C = int(self.n_classes)
        n = X.shape[0]
        # a common scale leaves the neighbours as they are
        self.x_weight_ = (feature_weights(X, mask) if self.scaling == "persistence"
                          else np.ones(X.shape[1]))
        X = X * self.x_weight_
        A = knn_graph(X, int(self.k))
        At = A.T.tocsr()
        results = []
        for r in range(self._restarts()):
            if r == 0:
                u0 = (2.0 * np.eye(C)[_kmeans_labels(X, C, rng)]).ravel()
            else:
                u0 = rng.normal(scale=0.5, size=n * C)
            res = minimize(knn_objective, u0, args=(A, At, mask, C), jac=True,
                           method="L-BFGS-B", options={"maxiter": int(self.max_iter)})
            labels = np.argmax(res.x.reshape(n, C), axis=1)
            labels = flip_polish(labels, A, mask, C, max_passes=30)
            cost = cost_and_grad(A @ np.eye(C)[labels], mask, reg=1.0 / n)[0]
            results.append((cost, int(res.nit), labels))
        best = self._choose(results)
        cost, self.n_iter_, labels = results[best]
        order = _first_appearance_order(labels, C)
        remap = np.empty(C, dtype=np.int64)
        remap[order] = np.arange(C)
        self.fit_X_ = X.copy()
        self.fit_labels_ = remap[labels]
        self._tree = cKDTree(self.fit_X_)
        self.cost_ = cost
        self.restart_costs_ = np.array([r[0] for r in results])
        self.labels_ = np.argmax(A @ np.eye(C)[self.fit_labels_], axis=1)

    def _restarts(self) -> int:
        if self.n_restarts is None:
            return 10 if self.classifier == "linear" else 5
        return int(self.n_restarts)

    def _choose(self, results: list[Any]) -> int:
        """Index of the restart to keep.

        Lowest cost among the restarts whose labels use every class (a restart can stall
        at a symmetric saddle where two classes coincide and neither wins anywhere); if
        none does, among those using the most classes, never fewer than two. (Lowest cost
        alone preferred solutions with a class left empty: on the simulated six-terrain
        training walks that cut linear accuracy from about 74 % to 46 %.)
        """
        costs = np.array([r[0] for r in results], dtype=np.float64)
        labels = [np.asarray(r[-1]) for r in results]
        min_size = max(1, int(0.005 * labels[0].shape[0]))
        used = np.array([int(np.sum(np.bincount(lab, minlength=int(self.n_classes))
                                    >= min_size)) for lab in labels])
        top = used.max()
        if top >= 2:
            costs = np.where(used == top, costs, np.inf)
        return int(np.argmin(costs))

    # -- prediction ------------------------------------------------------------------------

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Posteriors p(c | x), shape (n_samples, n_classes)."""
        check_is_fitted(self, "labels_")
        Xa: NDArray[np.float64] = validate_data(self, X, dtype=np.float64, reset=False)
        if self.classifier == "linear":
            return softmax(Xa @ self.coef_ + self.intercept_)
        if not hasattr(self, "_tree"):
            self._tree = cKDTree(self.fit_X_)
        k = min(int(self.k), self.fit_X_.shape[0])
        _, idx = self._tree.query(Xa * getattr(self, "x_weight_", 1.0), k=k)
        idx = np.asarray(idx).reshape(Xa.shape[0], k)
        onehot = np.eye(int(self.n_classes))[self.fit_labels_]
        out: NDArray[np.float64] = onehot[idx].mean(axis=1)
        return out

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        """Class index per sample, shape (n_samples,)."""
        out: NDArray[np.int64] = np.argmax(self.predict_proba(X), axis=1)
        return out

    def fit_predict(self, X: ArrayLike, y: object = None, groups: ArrayLike | None = None
                    ) -> NDArray[np.int64]:
        out: NDArray[np.int64] = self.fit(X, groups=groups).labels_
        return out

    def score_cost(self, X: ArrayLike, groups: ArrayLike | None = None) -> float:
        """The time-dependent cost of this model's posteriors on X (lower is better)."""
        return time_dependent_cost(self.predict_proba(X), groups)


# Every feature's persistence counts at least this much: continuous as the last one stops
# persisting (then all weigh alike, plain standardising). A noise feature's sample r is
# itself noise, ~1/sqrt(pairs): beside one that persists (r ~0.5-0.8 on real logs) it
# weighs that small share (on 500 samples typically under a tenth).
R_FLOOR = 1e-3
# Fewer consecutive pairs than this say nothing about persistence: plain standardising.
MIN_PAIRS = 10


def feature_weights(X: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per-feature weights (``scaling="persistence"``), shape (n_features,):
    max(r_j, ``R_FLOOR``) / sd_j, with r_j the lag-1 autocorrelation of feature j over the
    consecutive pairs ``mask`` keeps (clipped to [0, 1]), scaled so the weighted features'
    RMS spread is 1; with fewer than ``MIN_PAIRS`` pairs, 1 / sd_j.

    Scaling a feature by any positive factor scales its weight by the inverse (the clusters
    are unit-free). A feature that does not vary beyond rounding (its range under 1e-12 of
    its magnitude: a constant read back from a file) weighs 0. The statistics are taken on
    each feature mapped onto [0, 1], so no magnitude over- or underflows them. ValueError
    when no feature varies, or when a weight would not be finite (spreads near the limits
    of floating point).
    """
    lo, hi = X.min(axis=0), X.max(axis=0)
    span = hi - lo
    live = span > 1e-12 * np.maximum(np.abs(lo), np.abs(hi))
    if not live.any():
        raise ValueError("no feature varies beyond rounding: nothing to weigh")
    U = np.where(live, (X - lo) / np.where(live, span, 1.0), 0.0)
    sd = U.std(axis=0)
    if int(mask.sum()) < MIN_PAIRS:
        r = np.ones(X.shape[1])
    else:
        Z = (U - U.mean(axis=0)) / np.where(live, sd, 1.0)
        a, b = Z[:-1][mask], Z[1:][mask]
        den = np.sqrt(np.mean(a * a, axis=0) * np.mean(b * b, axis=0))
        r = np.clip(np.divide(np.mean(a * b, axis=0), den, out=np.zeros_like(den),
                              where=den > 0), 0.0, 1.0)
    r = np.where(live, np.maximum(r, R_FLOOR), 0.0)
    # r / sd on [0, 1]; unit RMS spread over the features keeps the steepness's meaning
    w = r / np.where(live, sd, 1.0) / float(np.sqrt(np.mean(r ** 2)))
    with np.errstate(over="ignore"):
        out: NDArray[np.float64] = np.where(live, w / np.where(live, span, 1.0), 0.0)
    if not np.isfinite(out).all():
        raise ValueError(f"feature spreads from {float(span[live].min()):.3g} to "
                         f"{float(span.max()):.3g} cannot be weighed in floating point; "
                         "rescale the features")
    return out


def _kmeans_labels(X: NDArray[np.float64], C: int, rng: np.random.RandomState
                   ) -> NDArray[np.int64]:
    km = KMeans(n_clusters=C, n_init=4, random_state=rng.randint(2**31 - 1)).fit(X)
    out: NDArray[np.int64] = km.labels_.astype(np.int64)
    return out


def _kmeans_centres(X: NDArray[np.float64], C: int, rng: np.random.RandomState
                    ) -> NDArray[np.float64]:
    km = KMeans(n_clusters=C, n_init=4, random_state=rng.randint(2**31 - 1)).fit(X)
    out: NDArray[np.float64] = km.cluster_centers_
    return out


def _first_appearance_order(labels: NDArray[np.int64], n_classes: int) -> NDArray[np.int64]:
    """Old class indices sorted by when each first appears (unused classes last)."""
    first = np.full(n_classes, labels.shape[0] + np.arange(n_classes))
    for c in range(n_classes):
        hit = np.flatnonzero(labels == c)
        if hit.size:
            first[c] = hit[0]
    return np.argsort(first, kind="stable")


__all__ = [
    "CLASSIFIERS", "TimeDependentClustering", "time_dependent_cost", "cost_and_grad",
    "pair_mask", "name_clusters", "linear_objective", "knn_objective", "knn_graph",
    "flip_polish",
]
