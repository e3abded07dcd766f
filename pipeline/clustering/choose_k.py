"""How many terrains? Choosing the number of clusters K from unlabelled, time-ordered data.

The criterion is the dwell of each cluster: the mean length, in consecutive packets of one
run, of the stretches a cluster holds. Terrain is piecewise constant, so a cluster that is a
real stretch of ground holds several packets in a row; a cluster that splits one terrain in
two (K too large) flickers between packets and its dwell falls to 1-2. We scan K = 2, 3, ...
and keep the largest K before the first whose shortest cluster dwell is below
``min_dwell`` packets (default 3, the thesis's DPs: a stretch the window rule could name), or
that leaves a cluster with under ``min_share`` of the packets. When K = 2 already fails, that
is K = 1: the data hold no two stretches of ground to tell apart (one surface walked, or two
the features cannot separate), and a split would be two names for one ground.

Measured (``python -m backend.experiments.unlabelled``, seeds 0-2): on simulated patchwork
walks of four terrains (gaits B and D) the shortest dwell fell to 1.0-1.6 packets at K = 5
and was 3.5-5.0 at K = 4, so K = 4 was chosen on all six walks; on the real DogSurf IMU
switching sequences of five surfaces it chose K = 3, 4, 4 (the shortest dwell at K = 4 was
just under 3.0 on seed 0, 3.2-3.3 on the others; at K = 5 2.6): real surfaces that feel
alike stay merged. The time-dependency cost itself only grows with K, and split-half
agreement favoured K = 2 on both, so neither is used.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

MIN_DWELL_PACKETS = 3.0
MIN_SHARE = 0.02
K_MAX = 6


def cluster_dwell(labels: ArrayLike, groups: ArrayLike | None, n_classes: int
                  ) -> NDArray[np.float64]:
    """Mean stretch length (consecutive samples of one group) per cluster, shape (n_classes,).

    A cluster that never occurs has dwell 0.
    """
    lab = np.asarray(labels, dtype=np.int64)
    n = lab.shape[0]
    g = np.zeros(n, dtype=np.int64) if groups is None else np.asarray(groups)
    if g.shape != (n,):
        raise ValueError(f"groups must have shape ({n},), got {g.shape}")
    if n == 0:
        return np.zeros(n_classes)
    cut = np.flatnonzero((lab[1:] != lab[:-1]) | (g[1:] != g[:-1])) + 1
    starts = np.concatenate([[0], cut])
    lengths = np.diff(np.concatenate([starts, [n]]))
    owners = lab[starts]
    total = np.bincount(owners, weights=lengths, minlength=n_classes)
    count = np.bincount(owners, minlength=n_classes)
    out: NDArray[np.float64] = np.where(count > 0, total / np.maximum(count, 1), 0.0)
    return out


@dataclass(frozen=True)
class KScore:
    """One K of the scan: the shortest cluster dwell (packets), the smallest share, pass."""

    k: int
    min_dwell: float
    min_share: float
    passed: bool

    def to_dict(self) -> dict[str, float | int | bool]:
        return {"k": self.k, "min_dwell": round(self.min_dwell, 3),
                "min_share": round(self.min_share, 4), "passed": self.passed}


def score_k(labels: ArrayLike, groups: ArrayLike | None, k: int, *,
            min_dwell: float = MIN_DWELL_PACKETS, min_share: float = MIN_SHARE) -> KScore:
    """The criterion for one fitted K."""
    lab = np.asarray(labels, dtype=np.int64)
    dwell = cluster_dwell(lab, groups, k)
    share = np.bincount(lab, minlength=k) / max(lab.shape[0], 1)
    d, s = float(dwell.min()), float(share.min())
    return KScore(k=k, min_dwell=d, min_share=s, passed=d >= min_dwell and s >= min_share)


def choose_k(fit_labels: Callable[[int], ArrayLike], groups: ArrayLike | None, *,
             k_max: int = K_MAX, min_dwell: float = MIN_DWELL_PACKETS,
             min_share: float = MIN_SHARE) -> tuple[int, list[KScore]]:
    """Scan K = 2..k_max; keep the largest K before the first that fails.

    Parameters
    ----------
    fit_labels : callable(K) -> labels, shape (n,)
        Fits the clustering with K classes and returns its training labels.
    groups : array_like, shape (n,), optional
        Run id per sample (no stretch crosses a run boundary).

    Returns
    -------
    (K, scores of every K scanned). K = 1 when K = 2 fails: one terrain (the bank's
    one-cluster model, ``pipeline.bank``).
    """
    if k_max < 2:
        raise ValueError(f"k_max must be >= 2, got {k_max}")
    scores: list[KScore] = []
    chosen = 1
    for k in range(2, k_max + 1):
        s = score_k(fit_labels(k), groups, k, min_dwell=min_dwell, min_share=min_share)
        scores.append(s)
        if not s.passed:
            break
        chosen = k
    return chosen, scores


__all__ = ["K_MAX", "KScore", "MIN_DWELL_PACKETS", "MIN_SHARE", "choose_k", "cluster_dwell",
           "score_k"]
