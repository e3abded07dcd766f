"""Building an engine from labelled runs: packets and their terrains, bank introspection,
and the per-gait trust of a trained bank.

``GaitAdaptation.train`` (``pipeline.engine``) is the entry point; these are its steps, usable
on their own (experiments measure the trust of banks they trained themselves).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.bank import ClassifierBank  # imported here: bank is optional for tests
from pipeline.frames import FrameBlock
from pipeline.identify.trust import GaitTrust, fit_temperature, temper
from pipeline.packets import Packet, run_groups
from pipeline.windows import GRID_RATE_HZ, make_packetizer

# One labelled run: its frames (n), the gait of each frame (or one for all), and the true
# terrain of each frame (n).
Run = tuple[FrameBlock, Sequence[str] | str, Sequence[str]]
# One unlabelled run: its frames (n) and the gait of each frame (or one for all).
UnlabelledRun = tuple[FrameBlock, Sequence[str] | str]
# Packets either side of a packet whose majority is its pseudo-label (unlabelled trust).
SMOOTH_HALF_WIDTH = 2


def bank_terrains(bank: Any) -> tuple[str, ...]:
    """All terrain names a bank can output (the identifier's state space).

    ``bank.terrains`` if it has one, else the union of its per-gait models' terrains
    (``ClassifierBank.model(g).terrains``) in gait-name order. The order is the identifier's
    state order, and so the key order of every posterior in the events and the order the
    filter sums in: it must not come from iterating a set (``bank_gaits`` is a frozenset),
    whose order changes with PYTHONHASHSEED.
    """
    names = getattr(bank, "terrains", None)
    if callable(names):
        names = names()
    if not names and callable(getattr(bank, "model", None)):
        found: dict[str, None] = {}
        for g in sorted(bank_gaits(bank) or ()):
            for t in bank.model(g).terrains:
                found[str(t)] = None
        names = tuple(found)
    if not names:
        raise ValueError(
            "the classifier bank must expose its terrain names "
            "(`terrains`, or `gaits` and `model(gait).terrains`)"
        )
    return tuple(str(t) for t in names)


def bank_gaits(bank: Any) -> frozenset[str] | None:
    """Gait names the bank has classifiers for, or None if it does not say."""
    gaits = getattr(bank, "gaits", None)
    if callable(gaits):
        gaits = gaits()
    return None if gaits is None else frozenset(str(g) for g in gaits)


def fit_bank(
    runs: Sequence[Run],
    *,
    classifier: str = "linear",
    floor: float = 0.02,
    random_state: int = 0,
    bank_factory: Any = None,
    progress: Any = None,
    packets: str = "cycle",
    window_s: float = 1.0,
    rate_hz: float = GRID_RATE_HZ,
    **fit_options: Any,
) -> tuple[Any, dict[str, GaitTrust]]:
    """A bank (one classifier per gait) fitted on labelled runs, and its trust.

    Parameters
    ----------
    runs : sequence of (FrameBlock, gaits, terrains)
        Each run's frames (n,), the gait of each frame (or one for all) and the true
        terrain of each frame (n,) — the semi-supervised step names the clusters with them.
    classifier : {"linear", "knn"}
        ``PipelineConfig.classifier``.
    floor : float
        ``PipelineConfig.likelihood_floor``, for ``measure_trust``.
    bank_factory : callable, optional
        ``() -> bank`` with ``fit(packets, terrain_labels=, classifier=, random_state=,
        progress=)``; default ``pipeline.bank.ClassifierBank``.
    progress : callable(done, total, gait), optional
        Passed to the bank's ``fit``: called after each gait.
    packets, window_s, rate_hz
        ``PipelineConfig.packets``, ``window_s`` and ``window_rate_hz``: leg cycles or time
        windows (of that length, on a grid of that rate).
    **fit_options
        More keywords for the bank's ``fit`` (e.g. ``n_components``, ``n_restarts``).

    Returns
    -------
    (bank, dict of gait -> GaitTrust)
        The trust is measured on the training packets themselves.
    """
    found, labels = packetize_runs(runs, packets=packets, window_s=window_s, rate_hz=rate_hz)
    if not found:
        raise ValueError("the training runs gave no usable packets (too short or all bad)")
    if bank_factory is None:

        bank_factory = ClassifierBank
    bank = bank_factory()
    bank.fit(
        found,
        terrain_labels=labels,
        classifier=classifier,
        random_state=random_state,
        progress=progress,
        **fit_options,
    )
    return bank, measure_trust(bank, found, labels, floor=floor)


def packet_terrain(packet: Packet, t_ns: NDArray[np.int64], terrains: Sequence[str]) -> str | None:
    """The terrain under most of a packet's frames, or None if it changes in the middle.

    A cycle that straddles a boundary is ambiguous as training data (thesis: clean runs per
    terrain), so it is left out unless one terrain covers at least 80 % of its frames.
    """
    lo = int(np.searchsorted(t_ns, packet.t_start_ns, side="left"))
    hi = int(np.searchsorted(t_ns, packet.t_end_ns, side="right"))
    if hi <= lo:
        return None
    names, counts = np.unique(np.asarray(terrains[lo:hi]), return_counts=True)
    best = int(np.argmax(counts))
    return str(names[best]) if counts[best] >= 0.8 * (hi - lo) else None


def packet_terrains(packets: Sequence[Packet], t_ns: NDArray[np.int64],
                    terrains: Sequence[str]) -> list[str | None]:
    """``packet_terrain`` of every packet of one run, in a few numpy calls.

    The same rule and the same answers: per terrain a running count of its frames, so a
    packet's count per terrain is a difference at its two ends; the most frequent terrain
    (the first in sorted name order on a tie, as ``np.unique`` orders them) if it covers at
    least 80 % of the packet's frames.
    """
    if not packets:
        return []
    t = np.asarray(t_ns, dtype=np.int64)
    names = sorted(set(terrains))
    code = {name: i for i, name in enumerate(names)}
    codes = np.fromiter((code[x] for x in terrains), dtype=np.int64, count=len(terrains))
    starts = np.fromiter((p.t_start_ns for p in packets), dtype=np.int64, count=len(packets))
    ends = np.fromiter((p.t_end_ns for p in packets), dtype=np.int64, count=len(packets))
    lo = np.searchsorted(t, starts, side="left")
    hi = np.searchsorted(t, ends, side="right")
    cum = np.zeros((len(names), codes.shape[0] + 1), dtype=np.int64)
    for i in range(len(names)):
        np.cumsum(codes == i, out=cum[i, 1:])
    counts = cum[:, hi] - cum[:, lo]
    best = np.argmax(counts, axis=0)
    top = counts[best, np.arange(len(packets))]
    n = hi - lo
    ok = (n > 0) & (top >= 0.8 * n)
    return [names[b] if k else None for b, k in zip(best.tolist(), ok.tolist(), strict=True)]


def packetize_runs(runs: Sequence[Run], *, packets: str = "cycle", window_s: float = 1.0,
                   rate_hz: float = GRID_RATE_HZ) -> tuple[list[Packet], list[str]]:
    """Usable, unambiguously labelled packets of labelled runs, in time order per run
    (``packets``/``window_s``/``rate_hz`` as ``PipelineConfig``'s packets, window_s and
    window_rate_hz)."""
    out: list[Packet] = []
    labels: list[str] = []
    for block, gaits, terrains in runs:
        if len(terrains) != len(block):
            raise ValueError(f"a run has {len(block)} frames but {len(terrains)} terrain labels")
        pk = make_packetizer(packets, window_s, rate_hz)
        t = np.asarray(block.t_ns, dtype=np.int64)
        names = list(terrains) if not isinstance(terrains, np.ndarray) else terrains.tolist()
        for p in pk.push_block(block, gaits if isinstance(gaits, str) else list(gaits)):
            if not p.usable:
                continue
            label = packet_terrain(p, t, names)
            if label is not None:
                out.append(p)
                labels.append(label)
    return out, labels


def measure_trust(
    bank: Any,
    packets: Sequence[Packet],
    labels: Sequence[str],
    *,
    floor: float = 0.02,
) -> dict[str, GaitTrust]:
    """Per-gait temperature and prior from a trained bank's posteriors on labelled packets."""
    terrains = bank_terrains(bank)
    by_gait: dict[str, tuple[list[NDArray[np.float64]], list[int]]] = {}
    for p, lab in zip(packets, labels, strict=True):
        if lab not in terrains:
            continue
        try:
            _, post, _ = bank.classify(p)
        except Exception:
            continue
        rows, ys = by_gait.setdefault(p.gait, ([], []))
        rows.append(np.array([float(post.get(t, 0.0)) for t in terrains]))
        ys.append(terrains.index(lab))
    out: dict[str, GaitTrust] = {}
    k = len(terrains)
    for gait, (rows, ys) in by_gait.items():
        P = np.stack(rows)
        if not np.all(np.isfinite(P)):
            continue
        y = np.array(ys)
        counts = np.zeros((k, k))
        np.add.at(counts, (y, np.argmax(P, axis=1)), 1.0)
        seen = counts.sum(axis=1) > 0
        smoothed = (counts + 1.0) / (counts.sum(axis=1, keepdims=True) + k)
        confusion = {
            terrains[i]: {terrains[j]: float(smoothed[i, j]) for j in range(k)}
            for i in range(k)
            if seen[i]
        }
        temperature = fit_temperature(P, y, floor=floor)
        # The prior must match the posteriors the filter divides by it: the trusted ones
        # (a raw, overconfident mean would tilt flattened likelihoods toward rare classes).
        mean = temper(P, temperature).mean(axis=0)
        outputs = P.max(axis=0) > 0  # terrains this classifier can name at all
        out[gait] = GaitTrust(
            temperature=temperature,
            class_prior={
                t: float(m) for t, m, o in zip(terrains, mean, outputs, strict=True) if o and m > 0
            },
            confusion=confusion,
        )
    return out


def packetize_unlabelled(runs: Sequence[UnlabelledRun], *, packets: str = "cycle",
                         window_s: float = 1.0, rate_hz: float = GRID_RATE_HZ) -> list[Packet]:
    """Usable packets of unlabelled runs, in time order per run (one packetizer per run, so
    no packet and no temporal difference spans two runs; ``packets``/``window_s``/``rate_hz``
    as ``PipelineConfig``'s packets, window_s and window_rate_hz)."""
    out: list[Packet] = []
    for block, gaits in runs:
        pk = make_packetizer(packets, window_s, rate_hz)
        for p in pk.push_block(block, gaits if isinstance(gaits, str) else list(gaits)):
            if p.usable:
                out.append(p)
    return out


def smoothed_labels(labels: Sequence[str], groups: NDArray[np.int64], *,
                    half_width: int = SMOOTH_HALF_WIDTH) -> list[str]:
    """Each label replaced by the majority of the ``2 * half_width + 1`` labels around it in
    its run (ties keep the label itself).

    On piecewise-constant terrain this is closer to the truth than a single packet's label,
    so the trust of an unlabelled bank (how often a classifier's label disagrees with the
    stretch it is in) is measured against it instead of against the labels themselves, which
    would make every classifier look perfect.
    """
    n = len(labels)
    out = list(labels)
    for i in range(n):
        lo, hi = max(0, i - half_width), min(n, i + half_width + 1)
        window = [labels[j] for j in range(lo, hi) if groups[j] == groups[i]]
        counts: dict[str, int] = {}
        for lab in window:
            counts[lab] = counts.get(lab, 0) + 1
        best = max(counts.values())
        if counts[labels[i]] < best:
            out[i] = max(counts, key=lambda t: (counts[t], t == labels[i]))
    return out


def fit_bank_unlabelled(
    runs: Sequence[UnlabelledRun],
    *,
    classifier: str = "linear",
    n_classes: int | None = None,
    floor: float = 0.02,
    random_state: int = 0,
    progress: Any = None,
    packets: str = "cycle",
    window_s: float = 1.0,
    rate_hz: float = GRID_RATE_HZ,
    **fit_options: Any,
) -> tuple[ClassifierBank, dict[str, GaitTrust], list[Packet]]:
    """A bank fitted on runs without any terrain labels, its trust, and its packets.

    Clusters are named ``"terrain 1"``, ... per gait (``pipeline.bank.UNNAMED``);
    ``n_classes`` None chooses K per gait (``pipeline.clustering.choose_k``). The trust is
    measured against the bank's own labels smoothed over each stretch (``smoothed_labels``).
    ``packets``/``window_s``/``rate_hz`` as ``PipelineConfig``'s packets, window_s and
    window_rate_hz.
    """
    found = packetize_unlabelled(runs, packets=packets, window_s=window_s, rate_hz=rate_hz)
    if not found:
        raise ValueError("the training runs gave no usable packets (too short or all bad)")
    bank = ClassifierBank().fit(found, classifier=classifier, n_classes=n_classes,
                                random_state=random_state, progress=progress, **fit_options)
    return bank, measure_trust(bank, *self_labels(bank, found), floor=floor), found


def self_labels(bank: ClassifierBank, packets: Sequence[Packet]) -> tuple[
        list[Packet], list[str]]:
    """The packets of gaits the bank has, with the bank's smoothed labels (see above)."""
    kept = [p for p in packets if bank.has_gait(p.gait)]
    labels: list[str] = [""] * len(kept)
    for gait in {p.gait for p in kept}:
        idx = [i for i, p in enumerate(kept) if p.gait == gait]
        _, _, named = bank.classify_batch(gait, np.stack([kept[i].data for i in idx]))
        for i, lab in zip(idx, named, strict=True):
            labels[i] = lab
    return kept, smoothed_labels(labels, run_groups(kept))
