"""Unknown terrain: a reject test for packets that fit no trained terrain.

The per-gait classifiers always name one of the terrains they were trained on; a packet from
ground they never saw (tile, gravel) still gets a confident name. ``UnknownTest`` measures how
far a packet lies from every trained terrain in the *full* packet space, not only on the
classifier's PCA axes: standardise the 13 x m values, project them on the top
``n_components`` principal axes of the training packets, and take

    score = min over clusters c of  d2_c / k  +  r / r_ref

where ``d2_c`` is the Mahalanobis distance of the projection to cluster c's mean (shrunk
covariance; k components) and ``r`` the squared residual off those axes (what the axes cannot
express), over ``r_ref``, its median on the training packets. A packet is flagged when its
score exceeds ``threshold``: the ``quantile`` of the scores of *held-out* training cycles
(blocks of consecutive cycles the test was not fitted on), so "known terrain flagged" is
calibrated on data the test has not seen.

``UnknownStretch`` turns per-packet flags into a decision over a stretch: unknown once at
least ``min_flagged`` of the last ``window`` usable packets are flagged, so odd cycles (a
boundary straddled for up to 2 packets, a stumble) do not stop the gait adaptation
(``PipelineConfig.unknown_min_flagged``: 3 of 3), the "count" rule.

The per-packet score grows with the variance of the ground's noise, so known ground in a
rougher world (sensor noise and irregularity x1.5: 91 % of gait B's known packets above the
nominal threshold) is called unknown by any rule that counts per-packet flags. The engine's
default rule ("shift", ``ShiftStretch``) tests a stretch of W consecutive packets of one
gait instead (``UnknownTest.stretch_score``): how far its *mean* lies off the nearest trained
cluster, over what the stretch's own spread explains (noise averages out of the mean and
widens the spread alike, a new terrain moves the mean), calibrated on held-out training
stretches the same cross-fitted way; or a stretch that strays ``spread_factor`` times as
far from every trained terrain as training packets (ground that adds only variance). A
packet's own flag is judged against the threshold times the level of the known ground walked.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.threads import single_thread

DEFAULT_COMPONENTS = 12
DEFAULT_QUANTILE = 0.95
# W = 5 packets: 6 stretches per held-out block of 10. The stretch quantile is 0.99, not
# 0.95: at 0.95, 7.7 % of the simulator's and 8.6 % of DogSurf's known test stretches were
# flagged (leave-one-terrain-out; backend/experiments/unknown.py).
DEFAULT_STRETCH = 5
DEFAULT_STRETCH_QUANTILE = 0.99
# Blocks of HOLDOUT_BLOCK consecutive packets are held out in turn (HOLDOUT_EVERY folds) for
# the threshold: neighbouring cycles are alike, so single held-out packets would be too easy.
HOLDOUT_BLOCK = 10
HOLDOUT_EVERY = 4
_SHRINK = 0.1
# Weight of the off-axes residual in the score (chosen on seed 0's folds of the
# leave-one-terrain-out experiment, backend/experiments/unknown.py).
RESIDUAL_WEIGHT = 1.0
# The live score's numpy calls, looked up once (UnknownTest.score runs cold per packet).
_multiply, _subtract, _dot, _vecdot = np.multiply, np.subtract, np.dot, np.vecdot
_isfinite = math.isfinite
_INF = math.inf
_tuple_new = tuple.__new__


@dataclass
class UnknownTest:
    """The fitted reject test of one gait (plain arrays; ``to_dict`` / ``from_dict``).

    Attributes
    ----------
    matrix : ndarray, shape (d, k)
        ``y = x @ matrix - offset`` projects a flattened packet x (d values) on the k axes.
    offset : ndarray, shape (k,)
    mean, scale : ndarray, shape (d,)
        Standardisation: ``z = (x - mean) / scale``.
    centers : ndarray, shape (C, k)
        Cluster means of the projections.
    whiteners : ndarray, shape (C, k, k)
        ``L_c`` with ``||L_c (y - centers[c])||^2`` the Mahalanobis distance to cluster c.
    residual_ref : float
        Median squared residual off the axes on the fitted training packets.
    threshold : float
        Scores above it are flagged (``quantile`` of held-out training scores).
    quantile : float
    info : dict
        Counts: packets fitted, held out, held-out flagged fraction.
    stretch_window : int
        W, the packets of the stretch test (``stretch_score``); 0: not calibrated (a model
        fitted before it), the engine then counts per-packet flags.
    stretch_threshold : float
        The shift ratio of a stretch above it says "not a trained terrain" (``quantile`` of
        the ratios of held-out training stretches).
    score_median : float
        Median per-packet score of held-out training packets: the unit of the stretch's
        level (``stretch_score``).
    """

    matrix: NDArray[np.float64]
    offset: NDArray[np.float64]
    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    centers: NDArray[np.float64]
    whiteners: NDArray[np.float64]
    residual_ref: float
    threshold: float
    quantile: float = DEFAULT_QUANTILE
    info: dict[str, Any] | None = None
    stretch_window: int = 0
    stretch_threshold: float = float("inf")
    score_median: float = 0.0

    def __post_init__(self) -> None:
        for name in ("matrix", "offset", "mean", "scale", "centers", "whiteners"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float64))
        k = self.matrix.shape[1]
        self._k = float(k)
        self._inv_scale = 1.0 / self.scale
        self._mean_s = self.mean * self._inv_scale
        # The on-line score in few numpy calls (issue 10 §5: <= 50 µs per packet, with the
        # engine's bookkeeping). In the live step each numpy call runs cold (its code out of
        # the caches between packets: ~3-6 µs each, the product over d ~9), so the count of
        # calls is the cost. With z = x / scale - mean / scale (two in-place ufuncs: z from
        # x directly; ||x/scale||^2 - 2 x/scale . mean/scale + ||mean/scale||^2 cancels to
        # far worse than 1e-9 relative near the training mean) into the last row of Q:
        #   v = Q z = [P z; z.z], then 1      (P = comps, k x d: the only product over d)
        #   u = E v = [L_c (y - centers[c]) for each c; y; z.z]   (the last column of E
        #             holds -L_c centers[c]), the first C k + k entries squared in place
        #   s = S u = [d2_c for each c; z.z - y.y]   (S sums blocks of k)
        # into buffers made here.
        c = self.centers.shape[0] if self.centers.ndim == 2 else -1
        d = self.matrix.shape[0]
        # (from_dict names inconsistent shapes; the buffers are made for consistent ones)
        if (self.matrix.ndim == 2 and self.centers.shape == (c, k)
                and self.whiteners.shape == (c, k, k) and self.mean.shape == (d,)
                and self.scale.shape == (d,)):
            n = (c + 1) * k                        # the entries of u that are squared
            self._q = np.zeros((k + 1, d))
            self._q[:k] = (self.matrix * self.scale[:, None]).T
            self._p = self._q[:k]
            self._z = self._q[k]
            e = np.zeros((n + 1, k + 2))
            e[:c * k, :k] = np.concatenate(list(self.whiteners), axis=0)
            e[:c * k, k + 1] = -np.einsum("cij,cj->ci", self.whiteners,
                                          self.centers).reshape(-1)
            e[c * k:n, :k] = np.eye(k)
            e[n, k] = 1.0
            self._e = e
            sums = np.zeros((c + 1, n + 1))
            for j in range(c):
                sums[j, j * k: (j + 1) * k] = 1.0
            sums[c, c * k:n] = -1.0
            sums[c, n] = 1.0
            self._sums = sums
            v = np.ones(k + 2)                     # [y; z.z; 1]: the last entry stays 1
            u = np.empty(n + 1)
            # One set of buffers, taken and put back by each call (list.pop / append are
            # atomic): a second thread scoring meanwhile finds none and makes its own.
            self._buffers = [(self._inv_scale, self._mean_s, self._z, self._q, v[:k + 1],
                              self._e, v, u, u[:n], self._sums, np.empty(c + 1))]

    def __getstate__(self) -> dict[str, Any]:
        # The fields only: the score's buffers are views of each other (z is the last row of
        # Q, [y; z.z] the head of v), which a copy or a pickle would split into stale arrays.
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    def score(self, x: NDArray[np.float64]) -> float:
        """Novelty of one flattened packet, shape (d,) (dimensionless; larger = stranger)."""
        return self.combine(self.score_terms(x))

    def combine(self, terms: list[float]) -> float:
        """The score from ``score_terms``."""
        return (min(terms[:-1]) / self._k
                + RESIDUAL_WEIGHT * max(terms[-1], 0.0) / self.residual_ref)

    def score_terms(self, x: NDArray[np.float64]) -> list[float]:
        """The parts of ``score(x)``: each cluster's squared Mahalanobis distance d2_c on the
        axes, then the squared residual off them (``||z||^2 - ||y||^2``, not clipped). They
        are affine-quadratic in x, so a stretch's spread follows from its packets' terms and
        the terms of its mean (``ShiftStretch.judge``)."""
        pool = self._buffers
        try:
            buf = pool.pop()
        except IndexError:  # in use by another thread: the same maths in fresh arrays
            z = x * self._inv_scale - self._mean_s
            u = self._e @ np.concatenate([self._p @ z, [float(z @ z), 1.0]])
            u[:-1] *= u[:-1]
            s = (self._sums @ u).tolist()
        else:
            inv_scale, mean_s, z, q, v_head, e, v, u, u_sq, sums, out = buf
            try:
                # positional out= arguments: each numpy call here runs cold in the live step
                _multiply(x, inv_scale, z)
                _subtract(z, mean_s, z)
                _dot(q, z, v_head)
                _dot(e, v, u)
                _multiply(u_sq, u_sq, u_sq)
                s = _dot(sums, u, out).tolist()
            finally:
                pool.append(buf)
        return s

    def scores(self, X: ArrayLike) -> NDArray[np.float64]:
        """Novelty of many packets, shape (n, d) or (n, 13, m) -> (n,)."""
        A = np.asarray(X, dtype=np.float64)
        A = A.reshape(A.shape[0], -1)
        Y = A @ self.matrix - self.offset
        Z = A * self._inv_scale - self._mean_s
        resid = np.maximum(np.einsum("nd,nd->n", Z, Z) - np.einsum("nk,nk->n", Y, Y), 0.0)
        diff = Y[:, None, :] - self.centers[None, :, :]          # (n, C, k)
        W = np.einsum("cij,ncj->nci", self.whiteners, diff)
        d2 = np.einsum("nci,nci->nc", W, W).min(axis=1)
        out: NDArray[np.float64] = d2 / self._k + RESIDUAL_WEIGHT * resid / self.residual_ref
        return out

    def stretch_score(self, X: ArrayLike, scores: ArrayLike | None = None
                      ) -> tuple[float, float]:
        """(shift ratio, level) of a stretch of W consecutive packets, shape (W, d), W >= 2
        (``scores``: their per-packet scores if known, else computed).

        The shift ratio is the stretch mean's distance to the nearest cluster (its
        Mahalanobis distance on the axes over k plus the mean's residual off them over
        ``residual_ref``, as in ``score``) over the same distance of the packets to their own
        mean, divided by W - 1 (the spread of a mean of W). Sensor noise and irregularity
        average out of the mean and grow the spread with it, so known ground under more noise
        keeps its ratio, while new ground moves the mean away from every trained cluster.
        The level is the stretch's median per-packet score over ``score_median``: how much
        more the packets stray from every trained terrain than training packets did (a
        ground that only adds variance, loose gravel, has a large level and no shift); the
        median, so one odd packet (a gait switch's first cycle, a stumble) is not a level.
        """
        A = np.asarray(X, dtype=np.float64)
        A = A.reshape(A.shape[0], -1)
        n = A.shape[0]
        if n < 2:
            raise ValueError(f"a stretch needs at least 2 packets, got {n}")
        # Few numpy calls, none of the slow wrappers (mean, median, einsum): it runs on every
        # packet. The residual spread is summed over the stretch, not per packet (each
        # packet's residual is >= 0 already: y is z's orthonormal projection).
        Y = A @ self.matrix
        Y -= self.offset                                       # (W, k)
        Z = A * self._inv_scale
        Z -= self._mean_s                                      # (W, d)
        inv_n = 1.0 / n
        yb = Y.sum(axis=0) * inv_n
        zb = Z.sum(axis=0) * inv_n
        yy, zz = float(yb @ yb), float(zb @ zb)
        wc = self.whiteners @ (yb - self.centers)[:, :, None]  # (C, k, 1)
        d2 = (wc * wc).sum(axis=(1, 2))
        c = int(d2.argmin())
        shift = (float(d2[c]) / self._k
                 + RESIDUAL_WEIGHT * max(zz - yy, 0.0) / self.residual_ref)
        dW = (Y - yb) @ self.whiteners[c].T
        rs = (float(np.vdot(Z, Z)) - n * zz) - (float(np.vdot(Y, Y)) - n * yy)
        spread = (float(np.vdot(dW, dW)) / self._k
                  + RESIDUAL_WEIGHT * max(rs, 0.0) / self.residual_ref) / (n - 1)
        ratio = shift / max(spread * inv_n, 1e-12)
        per = (self.scores(A) if scores is None else
               np.asarray(scores, dtype=np.float64)).tolist()
        return ratio, self.level(per)

    def level(self, scores: list[float]) -> float:
        """A stretch's level: the median of its packets' scores over ``score_median`` (NaN
        for a test without one)."""
        per = sorted(scores)
        n = len(per)
        med = per[n // 2] if n % 2 else 0.5 * (per[n // 2 - 1] + per[n // 2])
        return med / self.score_median if self.score_median > 0 else float("nan")

    def stretch_matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The constant matrices of the live stretch path (``_StretchRing``), made once:
        ``head`` (k + 1, d + 1) = [P 0; 0 1], so ``head @ [z, 1]`` = [y, 1]; ``whiten``
        ((C + 1) k, k + 1) maps [y, 1] to [L_c (y - centers[c]) for each c, y]."""
        cached = self.__dict__.get("_live")
        if cached is not None:
            return cached  # type: ignore[no-any-return]
        d, k = self.matrix.shape
        c = self.centers.shape[0]
        head = np.zeros((k + 1, d + 1))
        head[:k, :d] = (self.matrix * self.scale[:, None]).T   # P, with y = P z
        head[k, d] = 1.0
        whiten = np.zeros(((c + 1) * k, k + 1))
        for j in range(c):
            whiten[j * k:(j + 1) * k, :k] = self.whiteners[j]
            whiten[j * k:(j + 1) * k, k] = -(self.whiteners[j] @ self.centers[j])
        whiten[c * k:, :k] = np.eye(k)
        out = (head, whiten)
        self.__dict__["_live"] = out
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "matrix": self.matrix.tolist(), "offset": self.offset.tolist(),
            "mean": self.mean.tolist(), "scale": self.scale.tolist(),
            "centers": self.centers.tolist(), "whiteners": self.whiteners.tolist(),
            "residual_ref": float(self.residual_ref), "threshold": float(self.threshold),
            "quantile": float(self.quantile), "info": dict(self.info or {}),
            "stretch_window": int(self.stretch_window),
            "stretch_threshold": (float(self.stretch_threshold)
                                  if np.isfinite(self.stretch_threshold) else None),
            "score_median": float(self.score_median),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> UnknownTest:
        """Inverse of ``to_dict``; ValueError names a missing or inconsistent field."""
        try:
            test = cls(
                matrix=np.asarray(d["matrix"], dtype=np.float64),
                offset=np.asarray(d["offset"], dtype=np.float64),
                mean=np.asarray(d["mean"], dtype=np.float64),
                scale=np.asarray(d["scale"], dtype=np.float64),
                centers=np.asarray(d["centers"], dtype=np.float64),
                whiteners=np.asarray(d["whiteners"], dtype=np.float64),
                residual_ref=float(d["residual_ref"]), threshold=float(d["threshold"]),
                quantile=float(d.get("quantile", DEFAULT_QUANTILE)),
                info=dict(d.get("info") or {}),
                stretch_window=int(d.get("stretch_window", 0)),
                stretch_threshold=float(d.get("stretch_threshold") or float("inf")),
                score_median=float(d.get("score_median", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"malformed unknown-terrain test: {exc}") from None
        dd, k = test.matrix.shape if test.matrix.ndim == 2 else (-1, -1)
        c = test.centers.shape[0] if test.centers.ndim == 2 else -1
        ok = (dd > 0 and test.offset.shape == (k,) and test.mean.shape == (dd,)
              and test.scale.shape == (dd,) and test.centers.shape == (c, k) and c > 0
              and test.whiteners.shape == (c, k, k) and test.residual_ref > 0
              and np.isfinite(test.threshold) and np.all(test.scale > 0)
              and test.stretch_window >= 0 and test.score_median >= 0
              and not np.isnan(test.stretch_threshold))
        if not ok:
            raise ValueError("malformed unknown-terrain test: array shapes do not agree")
        return test


def holdout_mask(n: int, *, block: int = HOLDOUT_BLOCK, every: int = HOLDOUT_EVERY
                 ) -> NDArray[np.bool_]:
    """True for the held-out packets: block ``every-1`` of every ``every`` blocks of ``block``.

    Packets are in time order, so each held-out block is a stretch of consecutive cycles.
    """
    return ((np.arange(n) // block) % every) == every - 1


def fit_unknown_test(
    data: ArrayLike,
    labels: ArrayLike,
    *,
    n_components: int = DEFAULT_COMPONENTS,
    quantile: float = DEFAULT_QUANTILE,
    stretch_window: int = DEFAULT_STRETCH,
    stretch_quantile: float = DEFAULT_STRETCH_QUANTILE,
) -> UnknownTest:
    """Fit the reject test of one gait on its training packets and calibrate its threshold.

    Parameters
    ----------
    data : array_like, shape (n, 13, m) or (n, d)
        Training packets of one gait, in time order.
    labels : array_like of int, shape (n,)
        Cluster of each packet (the trained classifier's training labels).
    n_components : int
        Principal axes k (capped by the data).
    quantile : float
        In (0.5, 1): the threshold is this quantile of held-out training scores.
    stretch_window : int
        W of the stretch test (``UnknownTest.stretch_score``), 2 <= W <= ``HOLDOUT_BLOCK``.
    stretch_quantile : float
        In (0.5, 1): the stretch threshold is this quantile of held-out stretches' ratios.

    Raises
    ------
    ValueError
        Too few packets, or bad arguments.
    """
    if not 0.5 < quantile < 1.0:
        raise ValueError(f"quantile must be in (0.5, 1), got {quantile!r}")
    if not 0.5 < stretch_quantile < 1.0:
        raise ValueError(f"stretch_quantile must be in (0.5, 1), got {stretch_quantile!r}")
    if not 2 <= stretch_window <= HOLDOUT_BLOCK:
        raise ValueError(f"stretch_window must be in [2, {HOLDOUT_BLOCK}], got "
                         f"{stretch_window!r}")
    A = np.asarray(data, dtype=np.float64)
    A = A.reshape(A.shape[0], -1)
    y = np.asarray(labels).astype(np.int64)
    if y.shape != (A.shape[0],):
        raise ValueError(f"labels must have one entry per packet: {y.shape} for {A.shape[0]}")
    held = holdout_mask(A.shape[0])
    if held.sum() < 5 or (~held).sum() < 10:
        raise ValueError(f"{A.shape[0]} packets are too few to fit and calibrate the "
                         "unknown-terrain test (need at least 40)")
    if not np.all(np.isfinite(A)):
        raise ValueError("training packets contain NaN or Inf")
    # Cross-fitted calibration: each block of held-out packets in turn (block offset o of
    # every HOLDOUT_EVERY) is scored by a test fitted without it, so every training packet
    # gets an out-of-fold score. One held-out fold alone is a few blocks of one or two
    # terrains: its quantile said more about which terrains it caught than about the test.
    # The stretch test is calibrated the same way, on the stretches of stretch_window
    # consecutive packets inside each held-out block (a stretch never spans two blocks).
    blocks = np.arange(A.shape[0]) // HOLDOUT_BLOCK
    oof = np.empty(A.shape[0])
    ratios: list[float] = []
    for o in range(HOLDOUT_EVERY):
        fold = (blocks % HOLDOUT_EVERY) == o
        if not fold.any():
            continue
        scorer = _fit_scorer(A[~fold], y[~fold], n_components, quantile)
        oof[fold] = scorer.scores(A[fold])
        for b in np.unique(blocks[fold]):
            idx = np.flatnonzero(blocks == b)
            for i in range(idx.size - stretch_window + 1):
                ratios.append(scorer.stretch_score(A[idx[i:i + stretch_window]])[0])
    test = _fit_scorer(A, y, n_components, quantile)
    test.threshold = float(np.quantile(oof, quantile))
    test.score_median = float(max(np.median(oof), 1e-12))
    if len(ratios) >= 20:
        test.stretch_window = int(stretch_window)
        test.stretch_threshold = float(np.quantile(ratios, stretch_quantile))
    test.info = {"n_fit": int(A.shape[0]), "n_held_out": int(A.shape[0]),
                 "n_components": int(test.centers.shape[1]), "calibration": "cross-fitted",
                 "held_out_flagged": float(np.mean(oof > test.threshold)),
                 "n_held_out_stretches": len(ratios)}
    return test


def _fit_scorer(A: NDArray[np.float64], y: NDArray[np.int64], n_components: int,
                quantile: float) -> UnknownTest:
    """The scorer fitted on packets ``A`` (rows) with clusters ``y``; threshold not set."""
    mean = A.mean(axis=0)
    scale = A.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    Z = (A - mean) / scale
    k = int(max(1, min(n_components, Z.shape[0] - 1, Z.shape[1])))
    with single_thread():
        _, _, vt = np.linalg.svd(Z, full_matrices=False)
    comps = vt[:k]
    Y = Z @ comps.T
    resid = np.maximum((Z * Z).sum(axis=1) - (Y * Y).sum(axis=1), 0.0)
    residual_ref = float(max(np.median(resid), 1e-12))
    centers, whiteners = [], []
    pooled = np.cov(Y, rowvar=False).reshape(k, k)
    for c in np.unique(y):
        Yc = Y[y == c]
        if Yc.shape[0] < 3:
            continue
        cov = np.cov(Yc, rowvar=False).reshape(k, k) if Yc.shape[0] > k else pooled
        # Shrink toward the diagonal so a small cluster's covariance stays invertible.
        cov = (1 - _SHRINK) * cov + _SHRINK * np.diag(np.diag(pooled))
        prec = np.linalg.inv(cov)
        prec = 0.5 * (prec + prec.T)
        whiteners.append(np.linalg.cholesky(prec).T)
        centers.append(Yc.mean(axis=0))
    if not centers:
        raise ValueError("no cluster has 3 or more packets to fit the unknown-terrain test on")
    return UnknownTest(
        matrix=(comps / scale).T, offset=(mean / scale) @ comps.T, mean=mean, scale=scale,
        centers=np.stack(centers), whiteners=np.stack(whiteners), residual_ref=residual_ref,
        threshold=np.inf, quantile=quantile)


class UnknownStretch:
    """Unknown once ``min_flagged`` of the last ``window`` usable packets were flagged."""

    def __init__(self, window: int = 3, min_flagged: int = 3) -> None:
        if window < 1 or not 1 <= min_flagged <= window:
            raise ValueError(f"need 1 <= min_flagged <= window, got {min_flagged}, {window}")
        self.window = int(window)
        self.min_flagged = int(min_flagged)
        self._flags: deque[bool] = deque(maxlen=self.window)
        self._count = 0

    def reset(self) -> None:
        self._flags.clear()
        self._count = 0

    def update(self, flagged: bool) -> bool:
        """Add one packet's flag; whether the stretch is unknown now."""
        if len(self._flags) == self.window:
            self._count -= self._flags[0]
        self._flags.append(bool(flagged))
        self._count += bool(flagged)
        return self._count >= self.min_flagged

    @property
    def flagged(self) -> int:
        return self._count

    @property
    def seen(self) -> int:
        return len(self._flags)

    def get_state(self) -> list[bool]:
        return list(self._flags)

    def set_state(self, state: list[bool]) -> None:
        self._flags = deque((bool(f) for f in state), maxlen=self.window)
        self._count = sum(self._flags)


DEFAULT_SPREAD_FACTOR = 4.0


class StretchVerdict(NamedTuple):
    """What the stretch test said about the last W packets of one gait.

    ``ratio`` is the shift ratio over the test's ``stretch_threshold``, ``level`` the
    stretch's median score over ``score_median``; unknown when ratio > 1 or level >
    ``spread_factor``. (A named tuple, not a frozen dataclass: one is made per packet, and
    a frozen dataclass's __init__ costs five object.__setattr__ calls.)
    """

    unknown: bool
    ratio: float
    level: float
    window: int
    spread_factor: float


class _StretchRing:
    """The last W packets of one gait's stretch, kept so that a packet costs seven small
    numpy calls for its own score terms and its stretch mean's (issue 10 §5), all of them
    elementwise ufuncs and matrix-vector products. In the live step each call runs cold, on
    data out of the caches since the packet before: ~2 µs for a small ufunc, ~10 µs for the
    product over the packet's d values, far more for a matrix-matrix product (BLAS gemm, code
    the classifier has not just run).

    - ``q`` holds the ring's W rows [z 1] (z = (x - mean) / scale, written in place at the
      packet's slot), then ``head`` = [P 0; 0 1] (``UnknownTest.stretch_matrices``): one
      product ``q @ [z 1]`` gives the packet's Gram row with the ring (z . z_j + 1), its
      projection y and a 1.
    - ``whiten @ [y 1]`` gives its whitened blocks L_c (y - centers[c]) and y, before the
      square, into row ``slot`` of ``u``; row W is the mean of rows 0..W-1: the mean
      packet's blocks (they are affine in the packet).
    - each block of k of ``u`` dotted with itself in one call (``np.vecdot``, a ufunc: one
      call where a square and a sum were two): every row's squared Mahalanobis distance to
      each cluster and y . y (``product``'s list).
    - z . z is the packet's own Gram entry; the mean packet's z . z the mean of the window's
      Gram matrix, kept in ``gram`` from the Gram rows.

    Rows not written since the last restart hold stale values, computed with the rest and
    never read; the products mix no row into another (a NaN packet spoils only its row and,
    if it completed a window, the mean row, wiped on restart).
    """

    def __init__(self, test: UnknownTest, w: int,
                 features: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                 ) -> None:
        self.test = test
        self.w = w
        head, self._whiten = test.stretch_matrices()
        # The classifier's projection (matrix (d, j), offset (j,)), if given, rides in the
        # same product: f = matrix^T x - offset = [matrix^T diag(scale), matrix^T mean -
        # offset] @ [z 1], so the engine reads the packet once for both (``features``).
        self.matrix = None if features is None else features[0]
        rows = [head]
        if features is not None:
            matrix, offset = features
            rows.append(np.column_stack([(matrix * test.scale[:, None]).T,
                                         matrix.T @ test.mean - offset]))
        self.q = np.zeros((w + sum(r.shape[0] for r in rows), head.shape[1]))
        self.q[:w, -1] = 1.0
        self.q[w:] = np.concatenate(rows)
        self.u = np.zeros((w + 1, self._whiten.shape[0]))
        self._views()
        self.gram = [0.0] * (w * w)  # the window's Gram matrix, row-major
        self.scores = [0.0] * w      # the packets' scores, by slot

    def _views(self) -> None:
        w, k = self.w, self._whiten.shape[1] - 1
        self._z = [self.q[i, :-1] for i in range(w)]
        self._u = [self.u[i] for i in range(w)]
        n_v = self.q.shape[0]
        blocks = self.u.size // k
        # the products' outputs side by side, read by one tolist: [Gram row, y, 1, f | sums]
        self._out = np.empty(n_v + blocks)
        self._v, self._sums = self._out[:n_v], self._out[n_v:]
        self._y1 = self._v[w:w + k + 1]
        self.f0 = w + k + 1
        self.features = self._v[self.f0:]  # the classifier's f (empty without one)
        self.f1 = n_v
        self._ring, self._mean = self.u[:w], self.u[w]
        self._blocks = self.u.reshape(blocks, k)  # a view: each block of k in a row
        self._wvec = np.full(w, 1.0 / w)
        # where ``product``'s list holds what: row j's sums (C distances, then y . y) start
        # at n_v + j (C + 1); the mean packet's after the W rows
        c = blocks // (w + 1) - 1
        t = self.test
        # read by ShiftStretch.judge in one go: W, C, where row 0's sums start, their stride,
        # where the mean packet's start, and the test's constants (taken once: a fitted test
        # is not changed, and a new one gets a new ring)
        self.layout = (w, c, n_v, c + 1, n_v + w * (c + 1), 1.0 / t._k,
                       RESIDUAL_WEIGHT / t.residual_ref, t.stretch_threshold, t.score_median)
        self._qrows = [self.q[i] for i in range(w)]  # each slot's row [z 1], as one view

    def __deepcopy__(self, memo: dict[int, Any]) -> _StretchRing:
        # An engine snapshot: the rows copied, the (read-only) test shared, and the views
        # made afresh (a deep copy of a view is no view of the copied matrix).
        other = copy.copy(self)
        other.q, other.u = self.q.copy(), self.u.copy()
        other._views()
        other.gram = list(self.gram)
        other.scores = list(self.scores)
        return other

    def restart(self) -> None:
        """Start the stretch afresh: the rows before are no longer read, and the mean's row,
        which a NaN packet completing a window would spoil, is wiped."""
        self._mean[...] = 0.0

    def product(self, slot: int, x: NDArray[np.float64], full: bool) -> list[float]:
        """Put packet ``x`` (flattened) in ring slot ``slot``; the list [its Gram row + 1
        (W), y, 1, the classifier's features (if the ring has its rows) | per ring row its C
        squared distances and y . y | the same of the mean packet, when ``full`` (every slot
        written since the last restart)]."""
        z = self._z[slot]
        t = self.test
        _multiply(x, t._inv_scale, z)
        _subtract(z, t._mean_s, z)
        _dot(self.q, self._qrows[slot], self._v)
        _dot(self._whiten, self._y1, self._u[slot])
        if full:
            _dot(self._wvec, self._ring, self._mean)
        _vecdot(self._blocks, self._blocks, self._sums)
        out: list[float] = self._out.tolist()
        w = self.w
        row = out[:w]
        gram = self.gram
        gram[slot * w:(slot + 1) * w] = row               # the row, then the column
        gram[slot::w] = row
        return out


class ShiftStretch:
    """The on-line stretch test: the last W packets of one gait (``UnknownTest.stretch_score``).

    Unknown when the stretch's mean lies farther from every trained cluster than its own
    spread explains (shift ratio above the calibrated ``stretch_threshold``), or when its
    packets stray ``spread_factor`` times as far from every trained terrain as training
    packets did (ground that adds only variance). Noisier known ground does neither below
    that factor: its noise averages out of the mean and widens the spread alike.

    A gait change starts the stretch afresh (each gait's test has its own axes), so the
    first W - 1 packets after a switch are not tested as a stretch; so does a packet the
    test cannot score (not finite).
    """

    def __init__(self, spread_factor: float = DEFAULT_SPREAD_FACTOR) -> None:
        if not (math.isfinite(spread_factor) and spread_factor > 1.0):
            raise ValueError(f"spread_factor must be a finite number > 1, got {spread_factor!r}")
        self.spread_factor = float(spread_factor)
        self._rings: dict[str, _StretchRing] = {}  # per gait: its buffers, kept across resets
        self.reset()

    def reset(self) -> None:
        self._gait: str | None = None
        self._ring: _StretchRing | None = None
        self._rows_n = 0
        self._same = 0
        self._label: str | None = None
        # The level of the ground as last confirmed known (the last tested stretch that was
        # not unknown; 1 before one), in [1, spread_factor]. A packet's own score is judged
        # against threshold times this: a packet stranger than the known ground the robot is
        # on, not merely noisier than the training ground. Kept across gait changes (the
        # level is relative to each gait's training median, so it carries the world's
        # noise); never raised by the packets of a stretch not yet found known, so new ground
        # does not excuse its own packets.
        self.known_level = 1.0
        # what ``project`` left for ``judge``: the ring's list (or, without a ring, the
        # packet) and the test; and for ``discard``, the stretch before a switch of rings
        self._pending: tuple[Any, UnknownTest] | None = None
        self._undo: tuple[_StretchRing | None, str | None, int, int] | None = None

    def step(self, gait: str, x: NDArray[np.float64], test: UnknownTest,
             label: str | None = None) -> tuple[float, StretchVerdict | None]:
        """Add one packet (flattened data ``x`` and the classifier's name for it): its
        ``test.score`` and the verdict once the stretch holds ``test.stretch_window`` packets
        of ``gait`` that the classifier names alike, else None.

        A stretch named differently spans a change of terrain: its mean is a mixture of two
        trained terrains, off both (on the simulator's patchworks 78 of 79 known stretches
        flagged spanned a change), so it is not tested.

        The verdict is ``stretch_score``'s on the same packets (within rounding): with c
        the cluster nearest the stretch's mean, sum_i ||L_c (y_i - y_mean)||^2 = sum_i d2_ic
        - W d2_c(mean) (the projection of the mean is the mean of the projections), and the
        residual spread likewise; every term is in the ring's one list (``product``). The
        arithmetic is written out in ``judge``, not in helpers: each Python call costs ~1 µs
        cold in the live step.

        The engine calls the two halves itself: ``project`` before the classifier (whose
        features come from the same product), ``judge`` with its name, or ``discard`` if it
        drops the packet."""
        self.project(gait, x, test)
        return self.judge(label)

    def project(self, gait: str, x: NDArray[np.float64], test: UnknownTest,
                features: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                ) -> tuple[NDArray[np.float64], list[float]] | None:
        """``step``'s first half: put the packet in the stretch of ``gait``. With the
        classifier's ``features`` = (matrix, offset), its features x @ matrix - offset
        (within rounding) from the same product, as an array (valid until the next packet)
        and as floats; else None. ``judge`` with the classifier's name for the packet
        completes the step."""
        self._pending = self._undo = None
        ring = self._ring
        matrix = None if features is None else features[0]
        if (gait != self._gait or ring is None or ring.test is not test
                or ring.matrix is not matrix):
            # the stretch as it was, for discard(): a packet the classifier then drops must
            # not restart it (the old ring's rows are not touched)
            self._undo = (self._ring, self._gait, self._rows_n, self._same)
            w = int(test.stretch_window)
            if w < 2:  # a test without a stretch calibration: the packet's score only
                self._ring = self._gait = None
                self._pending = (x, test)
                return None
            ring = self._rings.get(gait)
            if (ring is None or ring.test is not test or ring.w != w
                    or ring.matrix is not matrix):
                ring = self._rings[gait] = _StretchRing(test, w, features)
            ring.restart()
            self._ring, self._gait, self._rows_n, self._same = ring, gait, 0, 0
        n = self._rows_n
        w = ring.w
        slot = n % w
        full = n + 1 >= w
        out = ring.product(slot, x, full)
        self._pending = (out, test)
        if matrix is None:
            return None
        return ring.features, out[ring.f0:ring.f1]

    def discard(self) -> None:
        """Forget the packet ``project`` put in last, never to be judged (the classifier
        dropped it, or ``project`` failed): the stretch goes on as if it had not come. Its
        row in the ring is not read before the next packet overwrites it."""
        if self._undo is not None:
            self._ring, self._gait, self._rows_n, self._same = self._undo
        self._pending = self._undo = None

    def judge(self, label: str | None = None) -> tuple[float, StretchVerdict | None]:
        """``step``'s second half, for the packet ``project`` put in last."""
        pending = self._pending
        if pending is None:
            raise RuntimeError("judge() needs a packet put in by project() first")
        self._pending = self._undo = None
        out, test = pending
        ring = self._ring
        if ring is None:
            return test.score(out), None
        # (ik = 1 / k, wr = RESIDUAL_WEIGHT / residual_ref: products, not quotients; and
        # conditional expressions, not min / max calls: each builtin call is ~0.5 µs cold.
        # Each clamp is written "0.0 if x < 0.0 else x" so that a NaN passes through, as
        # max(x, 0.0) let it: an overflowing packet's residual inf - inf must spoil its score.)
        w, c, s0, per, m, ik, wr, thr, unit = ring.layout
        n = self._rows_n
        slot = n % w
        a = s0 + slot * per
        # the packet's score, as UnknownTest.combine
        r_own = out[slot] - 1.0 - out[a + c]
        score = min(out[a:a + c]) * ik + (0.0 if r_own < 0.0 else r_own * wr)
        if not score < _INF:  # NaN or infinite
            ring.restart()
            self._rows_n = self._same = 0
            return score, None
        self._rows_n = n + 1
        scores = ring.scores
        scores[slot] = score
        # the packets in a row the classifier names as this one (the stretch is tested when
        # all W are named alike)
        same = self._same + 1 if label == self._label else 1
        self._same, self._label = same, label
        if n + 1 < w or same < w:
            return score, None
        mean = out[m:m + c]
        d2 = min(mean)
        gram = ring.gram
        r_mean = sum(gram) / (w * w) - 1.0 - out[m + c]
        shift = d2 * ik + (0.0 if r_mean < 0.0 else r_mean * wr)
        axes = sum(out[s0 + mean.index(d2):m:per]) - w * d2
        # the packets' residuals z.z - y.y summed: the Gram diagonal less W (its 1s) less y.y
        resid = sum(gram[::w + 1]) - w - sum(out[s0 + c:m:per]) - w * r_mean
        spread = ((0.0 if axes < 0.0 else axes * ik)
                  + (0.0 if resid < 0.0 else resid * wr)) / ((w - 1) * w)
        r = shift / (1e-12 if spread < 1e-12 else spread) / thr
        # UnknownTest.level, written out (the test of the live ratio holds the two together)
        ranked = sorted(scores)
        h = w // 2
        med = ranked[h] if w % 2 else 0.5 * (ranked[h - 1] + ranked[h])
        level = med / unit if unit > 0 else math.nan
        if not (r < _INF and level < _INF):  # both >= 0: this is "finite"
            return score, None
        factor = self.spread_factor
        unknown = r > 1.0 or level > factor
        if not unknown:
            self.known_level = level if 1.0 <= level <= factor else (
                1.0 if level < 1.0 else factor)
        # tuple.__new__ directly: a named tuple's own __new__ is a Python function (~1 µs
        # cold); the fields in their order
        return score, _tuple_new(StretchVerdict, (unknown, r, level, w, factor))
