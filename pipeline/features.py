"""Per-gait packet features: standardise + PCA (thesis sec. 5.1.2), and single-angle features.

``GaitFeatures`` reduces a packet (13 x 30 = 390 values) to ``n_components`` numbers:
standardise, then PCA keeps the top components. ``scaling="feature"`` (default, as the thesis
and the simulator's calibration) divides each of the 390 values by its own spread; on the
simulator's four terrains at 1.332 Hz it separates best (a supervised classifier on the top two
components: 92.9 % vs 84.9 %), because the terrain shows in small, consistent differences of
individual samples. ``scaling="sensor"`` divides each sensor row by the spread of its whole
signal instead, which keeps a nearly constant value (encoder jitter at one phase) from being
blown up to unit variance; it is there for data where that matters. Values that never change
keep scale 1 (they stay exactly zero). Scaling and projection fold into one matrix
(``matrix_``, ``offset_``), so the on-line path is a single matrix-vector product.

Which principal axes are kept (``select=``): ``"variance"`` (default, the thesis) keeps the
top ``n_components`` by variance. ``"persistence"`` keeps the ``n_components`` axes whose
scores change least from one packet to the next, in time order: the lag-1 autocorrelation
``sum z_t z_{t+1} / sum (z_t^2 + z_{t+1}^2) / 2`` over consecutive pairs inside a run
(``groups``), in [-1, 1]. It is the time-dependent clustering's own assumption (the terrain is
piecewise constant in time, so a direction that carries it persists while noise does not),
needs no labels, and matters where the ground shows in a low-variance axis. (It was the
window models' default while DogSurf's window packets depended on the log's sample rate: there
the sixth axis by variance, the second most persistent, separated firm from slippery floors.
On rate-independent packets the largest axes do better, ``backend.experiments.real``.)

``single_angle_features`` are the thesis's (I0, Az) at one leg angle (Fig 5-4/5-5), and
``best_sampling_angle`` finds the angle where terrain classes lie farthest apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from pipeline.clustering.cost import pair_mask
from pipeline.packets import ANGLE_ROW, AZ_ROW, CURRENT_ROW0, N_SENSORS, Packet
from pipeline.threads import single_thread

SCALINGS = ("sensor", "feature")
SELECTIONS = ("variance", "persistence")
# How TimeDependentClustering weighs these principal axes (its ``scaling=``): one common
# scale, since an axis's spread is information (the estimator's module docstring has the
# measurements); its default, persistence over spread, is for arrays in arbitrary units.
AXES_SCALING = "common"


def _as_array(packets: Sequence[Packet] | ArrayLike) -> NDArray[np.float64]:
    if isinstance(packets, (list, tuple)) and packets and isinstance(packets[0], Packet):
        return np.stack([p.data for p in packets]).astype(np.float64)
    return np.asarray(packets, dtype=np.float64)


class GaitFeatures(TransformerMixin, BaseEstimator):  # type: ignore[misc]
    """Standardise packets and project them on their top principal components.

    Parameters
    ----------
    n_components : int or float
        Number of features Nf (thesis: 2); a float in (0, 1) is a fraction of variance, as
        in scikit-learn's PCA: the fewest principal axes whose explained variance ratios sum
        to more than it (that many axes are kept, chosen by ``select``; ``n_components_``).
    scaling : {"feature", "sensor"}
        "feature" (default): one scale per value (also for arbitrary (n, d) input);
        "sensor": one scale per sensor row (input must be 13 x m packets).
    select : {"variance", "persistence"}
        Which principal axes to keep (module docstring): the top ``n_components`` by
        variance (default), or by lag-1 autocorrelation in time order (``fit`` takes the
        packets in time order, ``groups`` marks separate runs).

    Attributes
    ----------
    mean_ : ndarray, shape (d,)
        Mean of each flattened value.
    scale_ : ndarray, shape (d,)
        Divisor of each flattened value.
    components_ : ndarray, shape (n_components, d)
        Principal axes in the standardised space (sign fixed: largest |loading| positive).
    explained_variance_ratio_ : ndarray, shape (n_components,)
    n_components_ : int
        Number of axes kept.
    persistence_ : ndarray, shape (n_components,)
        Lag-1 autocorrelation of each kept axis on the training packets (NaN where the
        packets have no consecutive pair in one run).
    matrix_ : ndarray, shape (d, n_components)
        ``features = x @ matrix_ - offset_`` for flattened packets x.
    offset_ : ndarray, shape (n_components,)
    """

    def __init__(self, n_components: int | float = 2, *, scaling: str = "feature",
                 select: str = "variance") -> None:
        self.n_components = n_components
        self.scaling = scaling
        self.select = select

    def _flatten(self, X: ArrayLike, *, fitting: bool) -> NDArray[np.float64]:
        """Packets (n, 13, m) or a list of Packet -> (n, 13*m); (n, d) passes through.

        scikit-learn's ``validate_data`` then checks finiteness, sparse and complex input and
        the feature count against the fit, with its usual messages.
        """
        if isinstance(X, (list, tuple)) and X and isinstance(X[0], Packet):
            X = np.stack([p.data for p in X])  # type: ignore[union-attr]
        ndim = getattr(X, "ndim", None)
        if ndim is None and not hasattr(X, "tocsr"):
            X = np.asarray(X)
            ndim = X.ndim
        if ndim == 3:
            A3 = np.asarray(X)
            if A3.shape[1] != N_SENSORS:
                raise ValueError(
                    f"packets must have shape (n, {N_SENSORS}, m); got {A3.shape}")
            X = A3.reshape(A3.shape[0], -1)
        elif ndim is not None and ndim > 3:
            raise ValueError(
                f"X must have shape (n, {N_SENSORS}, m) or (n, d); got shape {np.shape(X)}")
        A: NDArray[np.float64] = validate_data(self, X, reset=fitting, dtype=np.float64,
                                               ensure_min_samples=3 if fitting else 1)
        return A

    def fit(self, X: ArrayLike, y: object = None, groups: ArrayLike | None = None
            ) -> GaitFeatures:
        """Fit on packets, shape (n, 13, m) or flattened (n, 13*m) (or (n, d) for "feature").

        ``groups`` (shape (n,), ``select="persistence"`` only) marks separate runs: no pair
        of packets across a change of group counts towards an axis's persistence.
        """
        if self.scaling not in SCALINGS:
            raise ValueError(f"scaling must be one of {list(SCALINGS)}, got {self.scaling!r}")
        if self.select not in SELECTIONS:
            raise ValueError(f"select must be one of {list(SELECTIONS)}, got {self.select!r}")
        A = self._flatten(X, fitting=True)
        n, d = A.shape
        fraction = isinstance(self.n_components, (float, np.floating))
        if isinstance(self.n_components, bool) or not (
                (isinstance(self.n_components, (int, np.integer)) and self.n_components >= 1)
                or (fraction and 0.0 < float(self.n_components) < 1.0)):
            raise ValueError(f"n_components must be an int >= 1 or a fraction of variance in "
                             f"(0, 1), got {self.n_components!r}")
        if not fraction and self.n_components > min(n, d):
            raise ValueError(
                f"n_components={self.n_components} exceeds min(n_samples, n_values) = "
                f"{min(n, d)}")
        mean = A.mean(axis=0)
        if self.scaling == "sensor":
            if d % N_SENSORS:
                raise ValueError(
                    f"scaling='sensor' needs 13 x m packets; got {d} values per sample "
                    "(use scaling='feature' for other data)")
            m = d // N_SENSORS
            per_sensor = A.reshape(n, N_SENSORS, m)
            spread = per_sensor.transpose(1, 0, 2).reshape(N_SENSORS, -1).std(axis=1)
            scale = np.repeat(spread, m)
        else:
            scale = A.std(axis=0)
        # A constant signal carries no information; scale 1 keeps it at exactly zero.
        scale = np.where(scale > 1e-12, scale, 1.0)
        Z = (A - mean) / scale
        with single_thread():
            _, s, vt = np.linalg.svd(Z, full_matrices=False)
        var = s**2 / max(n - 1, 1)
        if fraction:
            ratio = np.cumsum(var) / max(float(var.sum()), 1e-300)
            reach = int(np.searchsorted(ratio, float(self.n_components), side="right"))
            n_keep = min(reach + 1, len(var))
        else:
            n_keep = int(self.n_components)
        if self.select == "persistence":
            # Only axes with variance (a direction of constant values has no scores to rank).
            live = np.flatnonzero(s > 1e-9 * max(float(s[0]), 1e-300))
            pers = persistence(Z @ vt[live].T, pair_mask(n, groups))
            # Most persistent first; NaN (no pairs) ranks last, ties keep variance order.
            order = live[np.argsort(-np.nan_to_num(pers, nan=-np.inf), kind="stable")]
            if order.size < n_keep:  # too few live axes: fill by variance
                order = np.concatenate([order, np.setdiff1d(np.arange(vt.shape[0]), order)])
            keep = order[:n_keep]
        else:
            keep = np.arange(n_keep)
        comps = vt[keep]
        # Deterministic signs (like sklearn's svd_flip): the largest loading is positive.
        signs = np.sign(comps[np.arange(comps.shape[0]), np.argmax(np.abs(comps), axis=1)])
        comps = comps * np.where(signs == 0, 1.0, signs)[:, None]
        self.mean_ = mean
        self.scale_ = scale
        self.components_ = comps
        self.n_components_ = n_keep
        self.explained_variance_ = var[keep]
        self.explained_variance_ratio_ = var[keep] / max(var.sum(), 1e-300)
        self.persistence_ = persistence(Z @ comps.T, pair_mask(n, groups))
        self.matrix_ = np.ascontiguousarray((comps / scale).T)
        self.offset_ = (mean / scale) @ comps.T
        self.n_features_in_ = d
        return self

    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Features of packets (n, 13, m) or (n, d) -> shape (n, n_components)."""
        check_is_fitted(self, "matrix_")
        A = self._flatten(X, fitting=False)
        out: NDArray[np.float64] = A @ self.matrix_ - self.offset_
        return out


def persistence(F: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Lag-1 autocorrelation of each column of F (n, d) over the consecutive pairs (t, t+1)
    with ``mask[t]`` (``pipeline.clustering.cost.pair_mask``): ``sum z_t z_{t+1} /
    sum (z_t^2 + z_{t+1}^2) / 2`` with z the column centred on its mean; in [-1, 1], NaN
    for a column that is constant on the pairs or when there is no pair."""
    Fa = np.asarray(F, dtype=np.float64)
    Z = Fa - Fa.mean(axis=0)
    a, b = Z[:-1][mask], Z[1:][mask]
    num = np.sum(a * b, axis=0)
    den = 0.5 * np.sum(a * a + b * b, axis=0)
    out: NDArray[np.float64] = np.full(Fa.shape[1], np.nan)
    ok = den > 1e-300
    out[ok] = num[ok] / den[ok]
    return out


def _sample_at_angle(data: NDArray[np.float64], angle_rad: float) -> NDArray[np.float64]:
    """Rows of packets (n, 13, m) interpolated where the reference angle equals ``angle_rad``.

    The angle is taken modulo 2*pi into each packet's own angle range; a packet whose angle
    never reaches it (a swim oscillation) gives NaN.
    """
    n, _, m = data.shape
    out = np.full((n, N_SENSORS), np.nan)
    for i in range(n):
        ang = np.maximum.accumulate(data[i, ANGLE_ROW])
        target = ang[0] + (angle_rad - ang[0]) % (2 * math.pi)
        if target > ang[-1]:
            continue
        j = int(np.searchsorted(ang, target, side="right")) - 1
        j = min(max(j, 0), m - 2)
        span = ang[j + 1] - ang[j]
        w = (target - ang[j]) / span if span > 0 else 0.0
        out[i] = data[i, :, j] * (1 - w) + data[i, :, j + 1] * w
    return out


def single_angle_features(
    packets: Sequence[Packet] | ArrayLike, angle_rad: float = 1.25, *, leg: int = 0
) -> NDArray[np.float64]:
    """The thesis's features: leg motor current I0 and vertical acceleration Az at one angle.

    Parameters
    ----------
    packets : list of Packet or ndarray, shape (n, 13, m)
    angle_rad : float
        Reference-leg angle to sample at (thesis: 1.25 rad); taken modulo 2*pi.
    leg : int
        Whose motor current is I0 (the reference leg, 0 by default).

    Returns
    -------
    ndarray, shape (n, 2)
        Columns (current in A, Az in m/s^2); NaN rows for packets that never reach the angle.
    """
    if isinstance(packets, (list, tuple)) and any(
            isinstance(p, Packet) and p.kind != "cycle" for p in packets):
        raise ValueError("single-angle features need leg-cycle packets (a leg phase); these "
                         "are time-window packets (PipelineConfig.packets='window'), which "
                         "have window statistics instead: use GaitFeatures")
    data = _as_array(packets)
    if data.ndim != 3 or data.shape[1] != N_SENSORS or data.shape[2] < 2:
        raise ValueError(f"packets must have shape (n, {N_SENSORS}, m >= 2); got {data.shape}")
    if not 0 <= leg < 6:
        raise ValueError(f"leg must be 0..5, got {leg!r}")
    rows = _sample_at_angle(data, float(angle_rad))
    return rows[:, [CURRENT_ROW0 + leg, AZ_ROW]]


def sampling_angle_profile(
    packets: Sequence[Packet] | ArrayLike,
    labels: ArrayLike,
    *,
    angles_rad: ArrayLike | None = None,
    leg: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Average class distance of the (I0, Az) features as a function of leg angle (Fig 5-4).

    The distance between two classes is the distance between their mean (I0, Az), each
    feature divided by its pooled within-class standard deviation at that angle (amps and
    m/s^2 are not commensurable, and a large raw gap swamped by noise does not separate).

    Parameters
    ----------
    packets : list of Packet or ndarray, shape (n, 13, m)
    labels : array_like, shape (n,)
        Terrain (class) of each packet; at least two distinct values.
    angles_rad : array_like, shape (a,), optional
        Candidate angles (default 121 angles over [-pi, pi)).

    Returns
    -------
    angles_rad : ndarray, shape (a,)
    score : ndarray, shape (a,)
        Mean pairwise separation (dimensionless); NaN where an angle is never reached.
    """
    data = _as_array(packets)
    y = np.asarray(labels)
    if data.ndim != 3 or y.shape != (data.shape[0],):
        raise ValueError(
            f"labels must have one entry per packet: {y.shape} labels for data {data.shape}")
    classes = np.unique(y)
    if classes.size < 2:
        raise ValueError("labels must contain at least two classes to measure separation")
    angles = (np.linspace(-math.pi, math.pi, 121, endpoint=False) if angles_rad is None
              else np.asarray(angles_rad, dtype=np.float64))
    score = np.full(angles.shape, np.nan)
    for a_i, angle in enumerate(angles):
        feats = single_angle_features(data, float(angle), leg=leg)
        ok = np.all(np.isfinite(feats), axis=1)
        means, resid = [], []
        for c in classes:
            f = feats[ok & (y == c)]
            if f.shape[0] < 2:
                break
            means.append(f.mean(axis=0))
            resid.append(f - f.mean(axis=0))
        else:
            pooled = np.concatenate(resid).std(axis=0)
            pooled = np.where(pooled > 1e-12, pooled, 1e-12)
            mu = np.array(means) / pooled
            diff = mu[:, None, :] - mu[None, :, :]
            dist = np.sqrt((diff**2).sum(axis=2))
            iu = np.triu_indices(len(classes), 1)
            score[a_i] = float(dist[iu].mean())
    return angles, score


def best_sampling_angle(
    packets: Sequence[Packet] | ArrayLike,
    labels: ArrayLike,
    *,
    angles_rad: ArrayLike | None = None,
    leg: int = 0,
) -> float:
    """The leg angle (rad) with the largest average class distance (thesis Fig 5-4).

    See ``sampling_angle_profile`` for the distance. Raises ValueError if no candidate angle
    is reached by at least two packets of every class.
    """
    angles, score = sampling_angle_profile(packets, labels, angles_rad=angles_rad, leg=leg)
    if not np.any(np.isfinite(score)):
        raise ValueError("no candidate angle is reached by two packets of every class")
    return float(angles[int(np.nanargmax(score))])
