"""Cluster -> terrain names from true labels (the thesis's semi-supervised step, sec. 5.1.3).

Unsupervised clusters are numbered arbitrarily; after training, the true terrain labels of
the training run give each cluster a name. ``name_clusters`` uses the Hungarian algorithm on
the cluster x terrain contingency table, so each terrain names at most one cluster and the
total agreement is maximal; clusters left over (more clusters than terrains) take the terrain
most of their samples have.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment


def contingency(pred: ArrayLike, true: ArrayLike) -> tuple[
        NDArray[np.int64], list[Hashable], list[Hashable]]:
    """Counts table, shape (n_clusters, n_terrains), with its row and column values."""
    p = np.asarray(pred)
    t = np.asarray(true)
    if p.shape != t.shape or p.ndim != 1:
        raise ValueError(
            f"pred_labels and true_labels must be 1-D of equal length; got {p.shape} and "
            f"{t.shape}")
    if p.size == 0:
        raise ValueError("pred_labels is empty: nothing to name")
    clusters, pi = np.unique(p, return_inverse=True)
    terrains, ti = np.unique(t, return_inverse=True)
    table = np.zeros((clusters.size, terrains.size), dtype=np.int64)
    np.add.at(table, (pi, ti), 1)
    return table, clusters.tolist(), terrains.tolist()


def name_clusters(pred_labels: ArrayLike, true_labels: ArrayLike) -> dict[Hashable, Hashable]:
    """Map each predicted cluster to a true label, maximising agreement (Hungarian).

    Parameters
    ----------
    pred_labels : array_like, shape (n,)
        Cluster of each sample.
    true_labels : array_like, shape (n,)
        True terrain of each sample.

    Returns
    -------
    dict
        cluster -> terrain for every cluster that occurs in ``pred_labels``.
    """
    table, clusters, terrains = contingency(pred_labels, true_labels)
    rows, cols = linear_sum_assignment(-table)
    mapping: dict[Hashable, Hashable] = {clusters[r]: terrains[c] for r, c in zip(rows, cols,
                                                                                  strict=True)}
    for r, cluster in enumerate(clusters):
        if cluster not in mapping:
            mapping[cluster] = terrains[int(np.argmax(table[r]))]
    return mapping


def apply_names(pred_labels: ArrayLike, mapping: Mapping[Hashable, Hashable]) -> list[Hashable]:
    """Names of predicted clusters; a cluster missing from ``mapping`` raises KeyError."""
    return [mapping[c] for c in np.asarray(pred_labels).tolist()]


def matched_accuracy(pred_labels: ArrayLike, true_labels: ArrayLike) -> float:
    """Fraction of samples whose cluster's name (``name_clusters``) is their true label."""
    mapping = name_clusters(pred_labels, true_labels)
    named = apply_names(pred_labels, mapping)
    truth: Sequence[Hashable] = np.asarray(true_labels).tolist()
    return float(np.mean([a == b for a, b in zip(named, truth, strict=True)]))
