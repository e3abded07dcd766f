"""Baselines beside TimeDependentClustering, behind the same interface (issue 3 sec. 2).

- ``KMeansBaseline``, ``GaussianMixtureBaseline``: ignore time order.
- ``HMMBaseline``: Gaussian-emission hidden Markov model trained with EM (Baum-Welch),
  implemented here in numpy because pipeline/ may not import hmmlearn; it uses time order
  (and ``groups`` as separate sequences), so it is the fair time-aware unsupervised rival.
- ``SupervisedLogistic``: logistic regression on the true labels, the upper bound.

All have ``predict`` and ``predict_proba``; the unsupervised ones ``fit(X, groups=None)`` and
``labels_``; class indices of the unsupervised ones are numbered by first appearance in time.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, ClassifierMixin, ClusterMixin
from sklearn.cluster import KMeans
from sklearn.linear_model import LogisticRegression
from sklearn.mixture import GaussianMixture
from sklearn.preprocessing import StandardScaler
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_array, check_is_fitted

from pipeline.clustering.cost import pair_mask
from pipeline.clustering.estimator import _first_appearance_order
from pipeline.threads import single_thread


def _check_fit_X(X: ArrayLike, n_classes: int, name: str) -> NDArray[np.float64]:
    if not isinstance(n_classes, (int, np.integer)) or n_classes < 2:
        raise ValueError(f"{name}: n_classes must be an int >= 2, got {n_classes!r}")
    Xa = check_array(X, dtype=np.float64)
    need = max(10, 3 * int(n_classes))
    if Xa.shape[0] < need:
        raise ValueError(f"{name} needs at least {need} samples for n_classes={n_classes}; "
                         f"got {Xa.shape[0]}")
    return Xa


def _reorder_columns(P: NDArray[np.float64], order: NDArray[np.int64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = P[:, order]
    return out


class KMeansBaseline(ClusterMixin, BaseEstimator):  # type: ignore[misc]
    """k-means; posteriors are Gaussian soft assignments with the pooled cluster variance."""

    def __init__(self, n_classes: int = 2, *, n_init: int = 10,
                 random_state: int | None = None) -> None:
        self.n_classes = n_classes
        self.n_init = n_init
        self.random_state = random_state

    def fit(self, X: ArrayLike, y: object = None, groups: ArrayLike | None = None
            ) -> KMeansBaseline:
        Xa = _check_fit_X(X, self.n_classes, "KMeansBaseline")
        with single_thread():
            km = KMeans(n_clusters=int(self.n_classes), n_init=self.n_init,
                        random_state=self.random_state).fit(Xa)
        order = _first_appearance_order(km.labels_, int(self.n_classes))
        self.cluster_centers_ = km.cluster_centers_[order]
        self.sigma2_ = max(float(km.inertia_) / Xa.size, 1e-12)
        self.n_features_in_ = Xa.shape[1]
        self.labels_ = self.predict(Xa)
        return self

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        check_is_fitted(self, "cluster_centers_")
        Xa = check_array(X, dtype=np.float64)
        d2 = ((Xa[:, None, :] - self.cluster_centers_[None]) ** 2).sum(axis=2)
        logp = -0.5 * d2 / self.sigma2_
        out: NDArray[np.float64] = np.exp(logp - logsumexp(logp, axis=1, keepdims=True))
        return out

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        out: NDArray[np.int64] = np.argmax(self.predict_proba(X), axis=1)
        return out


class GaussianMixtureBaseline(ClusterMixin, BaseEstimator):  # type: ignore[misc]
    """Gaussian mixture (full covariances) fitted by EM, time order ignored."""

    def __init__(self, n_classes: int = 2, *, n_init: int = 3,
                 random_state: int | None = None) -> None:
        self.n_classes = n_classes
        self.n_init = n_init
        self.random_state = random_state

    def fit(self, X: ArrayLike, y: object = None, groups: ArrayLike | None = None
            ) -> GaussianMixtureBaseline:
        Xa = _check_fit_X(X, self.n_classes, "GaussianMixtureBaseline")
        with single_thread():
            self.gmm_ = GaussianMixture(
                n_components=int(self.n_classes), covariance_type="full", n_init=self.n_init,
                random_state=self.random_state, reg_covar=1e-6).fit(Xa)
        self.order_ = _first_appearance_order(self.gmm_.predict(Xa), int(self.n_classes))
        self.n_features_in_ = Xa.shape[1]
        self.labels_ = self.predict(Xa)
        return self

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        check_is_fitted(self, "gmm_")
        return _reorder_columns(self.gmm_.predict_proba(check_array(X, dtype=np.float64)),
                                self.order_)

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        out: NDArray[np.int64] = np.argmax(self.predict_proba(X), axis=1)
        return out


def _log_gauss(X: NDArray[np.float64], means: NDArray[np.float64],
               covars: NDArray[np.float64]) -> NDArray[np.float64]:
    """log N(x_t; mean_c, cov_c), shape (n, C), for X (n, d), means (C, d), covars (C, d, d)."""
    n, d = X.shape
    out = np.empty((n, means.shape[0]))
    for c in range(means.shape[0]):
        L = np.linalg.cholesky(covars[c])
        z = np.linalg.solve(L, (X - means[c]).T)
        out[:, c] = (-0.5 * np.sum(z * z, axis=0) - np.sum(np.log(np.diag(L)))
                     - 0.5 * d * np.log(2 * np.pi))
    return out


def _segments(n: int, groups: ArrayLike | None) -> list[tuple[int, int]]:
    """(start, stop) of each run of consecutive equal groups."""
    mask = pair_mask(n, groups)
    cuts = np.flatnonzero(~mask) + 1
    bounds = np.concatenate([[0], cuts, [n]])
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def forward_backward(log_b: NDArray[np.float64], startprob: NDArray[np.float64],
                     transmat: NDArray[np.float64]) -> tuple[
                         float, NDArray[np.float64], NDArray[np.float64]]:
    """Scaled forward-backward on one sequence.

    Parameters
    ----------
    log_b : ndarray, shape (T, C)
        Log emission densities.
    startprob : ndarray, shape (C,); transmat : ndarray, shape (C, C)

    Returns
    -------
    loglik : float
    gamma : ndarray, shape (T, C)
        Smoothed state posteriors.
    xi_sum : ndarray, shape (C, C)
        Expected transition counts.
    """
    T, C = log_b.shape
    shift = log_b.max(axis=1, keepdims=True)
    b = np.exp(log_b - shift)
    alpha = np.empty((T, C))
    scale = np.empty(T)
    a = startprob * b[0]
    scale[0] = a.sum()
    alpha[0] = a / scale[0]
    for t in range(1, T):
        a = (alpha[t - 1] @ transmat) * b[t]
        scale[t] = a.sum()
        alpha[t] = a / scale[t]
    beta = np.empty((T, C))
    beta[-1] = 1.0
    xi_sum = np.zeros((C, C))
    for t in range(T - 2, -1, -1):
        nb = b[t + 1] * beta[t + 1]
        xi_sum += transmat * np.outer(alpha[t], nb) / scale[t + 1]
        beta[t] = (transmat @ nb) / scale[t + 1]
    gamma = alpha * beta
    gamma /= gamma.sum(axis=1, keepdims=True)
    loglik = float(np.sum(np.log(scale)) + np.sum(shift))
    return loglik, gamma, xi_sum


_PROB_FLOOR = 1e-12


def _floored(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Probabilities (along the last axis) floored at ``_PROB_FLOOR``, summing to 1 again."""
    q = np.maximum(p, _PROB_FLOOR)
    out: NDArray[np.float64] = q / q.sum(axis=-1, keepdims=True)
    return out


class HMMBaseline(ClusterMixin, BaseEstimator):  # type: ignore[misc]
    """Gaussian hidden Markov model fitted by EM (Baum-Welch), in numpy.

    Parameters
    ----------
    n_classes : int
        Hidden states (terrains).
    n_iter : int
        Maximum EM iterations; stops earlier when the log-likelihood gains less than ``tol``.
    tol : float
    min_covar : float
        Added to covariance diagonals (keeps them positive definite).
    stay_prob : float
        Initial probability of staying in a state (terrain persists).
    random_state : int or None
        Seeds the k-means initialisation.

    Attributes
    ----------
    startprob_ : (C,); transmat_ : (C, C); means_ : (C, d); covars_ : (C, d, d)
    loglik_ : float; n_iter_ : int; labels_ : (n,)
    """

    def __init__(self, n_classes: int = 2, *, n_iter: int = 50, tol: float = 1e-4,
                 min_covar: float = 1e-3, stay_prob: float = 0.9,
                 random_state: int | None = None) -> None:
        self.n_classes = n_classes
        self.n_iter = n_iter
        self.tol = tol
        self.min_covar = min_covar
        self.stay_prob = stay_prob
        self.random_state = random_state

    def _init_params(self, X: NDArray[np.float64]) -> None:
        C = int(self.n_classes)
        d = X.shape[1]
        rs = check_random_state(self.random_state)
        km = KMeans(n_clusters=C, n_init=4, random_state=rs.randint(2**31 - 1)).fit(X)
        self.means_ = km.cluster_centers_.copy()
        cov = np.empty((C, d, d))
        for c in range(C):
            pts = X[km.labels_ == c]
            cov[c] = (np.cov(pts.T).reshape(d, d) if pts.shape[0] > 1
                      else np.cov(X.T).reshape(d, d))
        self.covars_ = cov + self.min_covar * np.eye(d)
        self.startprob_ = np.full(C, 1.0 / C)
        off = (1.0 - self.stay_prob) / (C - 1)
        self.transmat_ = np.full((C, C), off) + (self.stay_prob - off) * np.eye(C)

    def _estep(self, X: NDArray[np.float64], groups: ArrayLike | None) -> tuple[
            float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        log_b = _log_gauss(X, self.means_, self.covars_)
        C = int(self.n_classes)
        gamma = np.empty((X.shape[0], C))
        xi = np.zeros((C, C))
        start = np.zeros(C)
        total = 0.0
        for a, b in _segments(X.shape[0], groups):
            ll, g, x = forward_backward(log_b[a:b], self.startprob_, self.transmat_)
            total += ll
            gamma[a:b] = g
            xi += x
            start += g[0]
        return total, gamma, xi, start

    def _mstep(self, X: NDArray[np.float64], gamma: NDArray[np.float64],
               xi: NDArray[np.float64], start: NDArray[np.float64]) -> None:
        d = X.shape[1]
        rows = xi.sum(axis=1, keepdims=True)
        trans = np.where(rows > 0, xi / np.where(rows > 0, rows, 1.0), 1.0 / xi.shape[0])
        # A floor on every probability: a transition (or start) never seen has probability
        # 0 after EM, and then a time step whose only likely state it leads to has a forward
        # scale of 0 (log 0, a division by zero: on well-separated runs it happened).
        self.startprob_ = _floored(start / start.sum())
        self.transmat_ = _floored(trans)
        w = gamma.sum(axis=0)
        w_safe = np.where(w > 1e-12, w, 1e-12)
        self.means_ = (gamma.T @ X) / w_safe[:, None]
        for c in range(gamma.shape[1]):
            R = X - self.means_[c]
            self.covars_[c] = (gamma[:, c, None] * R).T @ R / w_safe[c] + \
                self.min_covar * np.eye(d)

    def fit(self, X: ArrayLike, y: object = None, groups: ArrayLike | None = None
            ) -> HMMBaseline:
        """EM on samples in time order, shape (n, d); ``groups`` separates sequences."""
        Xa = _check_fit_X(X, self.n_classes, "HMMBaseline")
        pair_mask(Xa.shape[0], groups)  # validates the shape of groups
        with single_thread():
            self._init_params(Xa)
            prev = -np.inf
            self.n_iter_ = 0
            for it in range(int(self.n_iter)):
                ll, gamma, xi, start = self._estep(Xa, groups)
                self._mstep(Xa, gamma, xi, start)
                self.n_iter_ = it + 1
                if ll - prev < self.tol:
                    break
                prev = ll
            self.loglik_, gamma, _, _ = self._estep(Xa, groups)
        order = _first_appearance_order(np.argmax(gamma, axis=1), int(self.n_classes))
        self.startprob_ = self.startprob_[order]
        self.transmat_ = self.transmat_[np.ix_(order, order)]
        self.means_ = self.means_[order]
        self.covars_ = self.covars_[order]
        self.n_features_in_ = Xa.shape[1]
        self.labels_ = self.predict(Xa, groups=groups)
        return self

    def score(self, X: ArrayLike, groups: ArrayLike | None = None) -> float:
        """Total log-likelihood of X (sum over sequences)."""
        check_is_fitted(self, "means_")
        return self._estep(check_array(X, dtype=np.float64), groups)[0]

    def predict_proba(self, X: ArrayLike, groups: ArrayLike | None = None
                      ) -> NDArray[np.float64]:
        """Smoothed state posteriors (forward-backward over each sequence), shape (n, C)."""
        check_is_fitted(self, "means_")
        return self._estep(check_array(X, dtype=np.float64), groups)[1]

    def predict(self, X: ArrayLike, groups: ArrayLike | None = None) -> NDArray[np.int64]:
        out: NDArray[np.int64] = np.argmax(self.predict_proba(X, groups=groups), axis=1)
        return out


class SupervisedLogistic(ClassifierMixin, BaseEstimator):  # type: ignore[misc]
    """Standardise + multinomial logistic regression on true labels: the upper bound."""

    def __init__(self, *, C: float = 1.0, max_iter: int = 1000) -> None:
        self.C = C
        self.max_iter = max_iter

    def fit(self, X: ArrayLike, y: ArrayLike) -> SupervisedLogistic:
        Xa = check_array(X, dtype=np.float64)
        ya = np.asarray(y)
        if ya.shape != (Xa.shape[0],):
            raise ValueError(f"y must have shape ({Xa.shape[0]},), got {ya.shape}")
        if np.unique(ya).size < 2:
            raise ValueError("SupervisedLogistic needs at least two classes in y; got "
                             f"{np.unique(ya).tolist()}")
        self.scaler_ = StandardScaler().fit(Xa)
        self.model_ = LogisticRegression(C=self.C, max_iter=self.max_iter).fit(
            self.scaler_.transform(Xa), ya)
        self.classes_ = self.model_.classes_
        self.n_features_in_ = Xa.shape[1]
        return self

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        check_is_fitted(self, "model_")
        out: NDArray[np.float64] = self.model_.predict_proba(
            self.scaler_.transform(check_array(X, dtype=np.float64)))
        return out

    def predict(self, X: ArrayLike) -> NDArray[np.generic]:
        out: NDArray[np.generic] = self.classes_[np.argmax(self.predict_proba(X), axis=1)]
        return out
