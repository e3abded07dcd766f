"""Decision methods compared in every experiment, applied to a sequence of packet posteriors.

The strategies themselves live in ``pipeline.identify.window``; this module only runs them over a
whole recorded sequence the way each experiment scores them:

- ``thesis_block``: the thesis's protocol for Figs 5-9 .. 5-13 — the packets are cut into
  consecutive blocks of DPs, each block's maximum-appearance class is the gait for every
  packet of that block (it sees up to DPs - 1 packets ahead; not causal).
- ``thesis_block_walked``: the same blocks as a robot walks them (Algorithm 1): a block's
  decision is made once its last packet is in and holds until the next block is complete,
  so the decision at packet t uses packets <= t only, as the causal methods'.
- ``thesis``: the thesis's rule on line — maximum appearance over the last DPs packets,
  decided after each packet (causal, what the engine runs).
- ``ours``: the Bayesian terrain filter, decided after each packet (causal).

All methods return one decided terrain per packet, so they are scored on the same data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.clustering.naming import name_clusters
from pipeline.config import PipelineConfig
from pipeline.identify.trust import fit_temperature
from pipeline.identify.window import identify_sequence, max_appearance

METHODS: tuple[str, ...] = ("raw", "thesis_block", "thesis_block_walked", "thesis", "ours")
CAUSAL: dict[str, bool] = {"raw": True, "thesis_block": False, "thesis_block_walked": True,
                           "thesis": True, "ours": True}
LABELS: dict[str, str] = {
    "raw": "raw per-packet label (DPs = 1): the baseline every rule must beat",
    "thesis_block": "thesis rule, thesis's protocol (blocks of DPs, labelled after the block)",
    "thesis_block_walked": "thesis rule in blocks of DPs as walked (held until the next block)",
    "thesis": "thesis rule on line (last DPs packets)",
    "ours": "ours: Bayesian terrain filter",
}


def _terrains(k: int) -> list[str]:
    return [f"terrain_{i}" for i in range(k)]


@dataclass(frozen=True, slots=True)
class Trust:
    """How far the filter trusts a classifier (what ``GaitAdaptation.train`` measures).

    ``temperature`` from ``pipeline.identify.trust.fit_temperature`` on labelled training packets,
    ``class_prior`` the mean training posterior per class, shape (k,).
    """

    temperature: float = 1.0
    class_prior: NDArray[np.float64] | None = None


def measure_trust(train_proba: NDArray[np.float64], train_truth: NDArray[np.int64]) -> Trust:
    """The engine's trust step (``pipeline.learning.measure_trust``) for one classifier."""

    p = np.asarray(train_proba, dtype=np.float64)
    t = fit_temperature(p, np.asarray(train_truth), floor=PipelineConfig().likelihood_floor)
    return Trust(temperature=t, class_prior=p.mean(axis=0))


def decide(method: str, proba: NDArray[np.float64], *, dps: int = 3,
           trust: Trust | None = None) -> NDArray[np.int64]:
    """Decided terrain per packet.

    Parameters
    ----------
    method : {"raw", "thesis_block", "thesis_block_walked", "thesis", "ours"}
        ``"raw"`` is each packet's own most likely terrain (DPs = 1, no filter).
    proba : ndarray, shape (n, n_terrains)
        Each packet's terrain posterior from the classifier (rows sum to 1).
    dps : int
        Packets per decision of the thesis's rule.
    trust : Trust, optional
        The classifier's trust for the Bayes filter (default: trust it as it is).
        The filter's other settings are ``PipelineConfig``'s defaults, as the engine uses.

    Returns
    -------
    ndarray of int, shape (n,)
        Decided terrain index; -1 while a method has not decided yet (counts as an error).
    """
    proba = np.asarray(proba, dtype=np.float64)
    if proba.ndim != 2 or proba.shape[0] == 0:
        raise ValueError(f"proba must have shape (n, n_terrains) with n >= 1, got {proba.shape}")
    if dps < 1:
        raise ValueError(f"dps must be >= 1, got {dps}")
    n, k = proba.shape
    labels = np.argmax(proba, axis=1).astype(np.int64)
    if method == "raw":
        return labels
    if method == "thesis_block":
        out = np.empty(n, dtype=np.int64)
        for start in range(0, n, dps):
            block = slice(start, start + dps)
            out[block] = max_appearance(labels[block].tolist(), proba[block])
        return out
    if method == "thesis_block_walked":
        out = np.full(n, -1, dtype=np.int64)
        for start in range(0, n - dps + 1, dps):
            out[start + dps - 1:start + 2 * dps - 1] = max_appearance(
                labels[start:start + dps].tolist(), proba[start:start + dps])
        return out
    if method == "thesis":
        decided, _ = identify_sequence(proba, _terrains(k), strategy="max_appearance", dps=dps)
        return decided.astype(np.int64)
    if method == "ours":
        cfg = PipelineConfig()
        cal = trust or Trust()
        decided, _ = identify_sequence(
            proba, _terrains(k), strategy="bayes", persistence=cfg.persistence,
            confidence=cfg.confidence, likelihood_floor=cfg.likelihood_floor,
            forgetting=cfg.persistence_forgetting, temperature=cal.temperature,
            class_prior=cal.class_prior)
        return decided.astype(np.int64)
    raise ValueError(f"unknown decision method {method!r}; valid: {list(METHODS)}")


def cluster_mapping(pred: NDArray[np.int64], truth: NDArray[np.int64], n_clusters: int
                    ) -> NDArray[np.int64]:
    """Cluster -> true class from training labels (Hungarian, ``pipeline.clustering.naming``).

    Shape (n,).

    A cluster that never occurs in ``pred`` keeps its own index (it cannot be named).
    """

    named = name_clusters(np.asarray(pred), np.asarray(truth))
    return np.array([int(named.get(k, k)) for k in range(n_clusters)],  # type: ignore[call-overload]
                    dtype=np.int64)


def error_rate(truth: NDArray[np.int64], decided: NDArray[np.int64]) -> float:
    """Fraction of packets whose decision differs from the truth."""
    truth = np.asarray(truth)
    decided = np.asarray(decided)
    if truth.shape != decided.shape:
        raise ValueError(f"truth {truth.shape} and decided {decided.shape} differ in shape")
    return float(np.mean(truth != decided))


def latencies(truth: NDArray[np.int64], decided: NDArray[np.int64]) -> NDArray[np.float64]:
    """Leg cycles walked on each new terrain until the decision first names it.

    A decision made right after the first packet on the new terrain counts 1 cycle (that
    packet had to be walked). A segment whose terrain is never named gets its full length
    + 1 (censored: the method missed it).

    Returns
    -------
    ndarray, shape (n_changes,)
    """
    truth = np.asarray(truth)
    decided = np.asarray(decided)
    changes = np.flatnonzero(np.diff(truth) != 0) + 1
    ends = np.append(changes[1:], truth.shape[0])
    out = []
    for start, end in zip(changes, ends, strict=True):
        hit = np.flatnonzero(decided[start:end] == truth[start])
        out.append(float(hit[0] + 1) if hit.size else float(end - start + 1))
    return np.asarray(out, dtype=np.float64)
