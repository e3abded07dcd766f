"""On-line terrain identification: decide the terrain from the classified packets.

The thesis (sec. 5.1.4) decides over a list of the last DPs packet labels with one of three
strategies; it used *maximum appearance*: ``WindowIdentifier`` here. Ours is
``BayesTerrainFilter`` (``pipeline.identify.bayes``): a forward recursion over terrains with a
persistence prior, which decides as soon as the evidence suffices instead of waiting for a
fixed window (it needs one clear packet after a change, where a 3-packet majority needs two).

Both identifiers share one interface: ``update(posteriors, ...) -> Identification | None``
once per usable packet, ``skip()`` for a leg cycle that could not be used (the terrain may
still have changed during it), ``reset()``, and ``get_state()`` / ``set_state()`` for replay
seek. Posteriors are vectors over the identifier's ``terrains`` (shape (k,)).
``make_identifier`` builds either from a strategy name, ``TrustedIdentifier`` feeds it the
per-gait tempered classifier outputs (the engine's use), and ``identify_sequence`` runs one
over a whole sequence (experiments).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.config import PipelineConfig
from pipeline.identify.bayes import (
    DEFAULT_PERSISTENCE_GRID,
    BayesTerrainFilter,
)
from pipeline.identify.result import Identification, as_vector
from pipeline.identify.trust import GaitTrust, likelihood_tables

WINDOW_STRATEGIES: tuple[str, ...] = ("max_appearance", "certainty", "consecutive_similarity")


# ---------------------------------------------------------------- window strategies (thesis)


def max_appearance(
    labels: Sequence[int], posteriors: NDArray[np.float64], previous: int | None = None
) -> int:
    """Majority label of the window (the thesis's choice).

    Ties: the previous decision if it is among the tied labels (a tie is no evidence of a
    change), else the tied label with the highest mean posterior, else the most recent.

    Parameters
    ----------
    labels : sequence of int, length n
        Label index of each packet, oldest first.
    posteriors : ndarray, shape (n, k)
    previous : int or None
        The decision before this window.
    """
    counts = np.bincount(np.asarray(labels, dtype=np.intp), minlength=posteriors.shape[1])
    tied = np.flatnonzero(counts == counts.max())
    if tied.size == 1:
        return int(tied[0])
    if previous is not None and previous in tied:
        return int(previous)
    means = posteriors.mean(axis=0)[tied]
    best = tied[means == means.max()]
    if best.size == 1:
        return int(best[0])
    for label in reversed(labels):
        if label in best:
            return int(label)
    return int(best[0])  # pragma: no cover - labels always contain a tied label


def certainty(posteriors: NDArray[np.float64]) -> int:
    """The class with the least uncertainty: highest mean posterior over the window.

    Parameters
    ----------
    posteriors : ndarray, shape (n, k)

    Ties go to the lowest index (terrain order), deterministically.
    """
    return int(np.argmax(posteriors.mean(axis=0)))


def consecutive_similarity(labels: Sequence[int], previous: int | None = None) -> int | None:
    """The window's label if all DPs packets agree, else the previous decision (or None)."""
    first = labels[0]
    if all(label == first for label in labels):
        return int(first)
    return previous


class WindowIdentifier:
    """The thesis's decision over the last ``dps`` usable packets.

    Parameters
    ----------
    terrains : sequence of str
        Terrain names; posterior vectors follow this order.
    strategy : {"max_appearance", "certainty", "consecutive_similarity"}
    dps : int
        Window length in packets (thesis: 3). No decision until the window is full.
    """

    def __init__(
        self, terrains: Sequence[str], *, strategy: str = "max_appearance", dps: int = 3
    ) -> None:
        if strategy not in WINDOW_STRATEGIES:
            raise ValueError(f"strategy must be one of {list(WINDOW_STRATEGIES)}, got {strategy!r}")
        if isinstance(dps, bool) or not isinstance(dps, int) or dps < 1:
            raise ValueError(f"dps must be an integer >= 1, got {dps!r}")
        if len(terrains) < 1 or len(set(terrains)) != len(terrains):
            raise ValueError(f"terrains must be distinct names, got {list(terrains)}")
        self.terrains: tuple[str, ...] = tuple(terrains)
        self.strategy = strategy
        self.dps = dps
        self.reset()

    def reset(self) -> None:
        self._labels: deque[int] = deque(maxlen=self.dps)
        self._posts: deque[NDArray[np.float64]] = deque(maxlen=self.dps)
        self._decided: int | None = None

    @property
    def terrain(self) -> str | None:
        """The last decided terrain, or None before the first decision."""
        return None if self._decided is None else self.terrains[self._decided]

    def skip(self) -> None:
        """An unusable leg cycle: the window covers usable packets only, so nothing changes."""

    def update(
        self,
        posteriors: Mapping[str, float] | ArrayLike,
        *,
        label: str | int | None = None,
        class_prior: Mapping[str, float] | ArrayLike | None = None,
    ) -> Identification | None:
        """Add one usable packet; the decision once ``dps`` packets are in the window.

        Parameters
        ----------
        posteriors : mapping terrain -> p, or array, shape (k,)
        label : str or int, optional
            The classifier's label; defaults to the argmax of ``posteriors``.
        class_prior : ignored (accepted so both identifiers take the same arguments).
        """
        post = as_vector(posteriors, self.terrains)
        if label is None:
            idx = int(np.argmax(post))
        elif isinstance(label, str):
            if label not in self.terrains:
                raise ValueError(f"label {label!r} is not one of {list(self.terrains)}")
            idx = self.terrains.index(label)
        else:
            idx = int(label)
        self._labels.append(idx)
        self._posts.append(post)
        if len(self._labels) < self.dps:
            return None
        labels = list(self._labels)
        window = np.stack(self._posts)
        mean = window.mean(axis=0)
        previous = self._decided
        if self.strategy == "max_appearance":
            winner = max_appearance(labels, window, previous)
            decided: int | None = winner
            conf = labels.count(winner) / len(labels)
        elif self.strategy == "certainty":
            decided = certainty(window)
            conf = float(mean[decided])
        else:
            decided = consecutive_similarity(labels, previous)
            if decided is None:
                return None
            conf = float(mean[decided])
        assert decided is not None
        self._decided = decided
        return Identification(
            terrain=self.terrains[decided],
            confidence=float(conf),
            strategy=self.strategy,
            packets_used=len(labels),
            posteriors={t: float(p) for t, p in zip(self.terrains, mean, strict=True)},
            changed=previous != decided,
        )

    def get_state(self) -> dict[str, Any]:
        return {
            "labels": list(self._labels),
            "posts": [p.copy() for p in self._posts],
            "decided": self._decided,
        }

    def set_state(self, state: Mapping[str, Any]) -> None:
        self._labels = deque(state["labels"], maxlen=self.dps)
        self._posts = deque((np.array(p) for p in state["posts"]), maxlen=self.dps)
        self._decided = state["decided"]


# ---------------------------------------------------------------- either identifier


Identifier = WindowIdentifier | BayesTerrainFilter


def make_identifier(
    terrains: Sequence[str],
    *,
    strategy: str,
    dps: int = 3,
    persistence: float | Sequence[float] = DEFAULT_PERSISTENCE_GRID,
    confidence: float = 0.6,
    likelihood_floor: float = 0.02,
    forgetting: float = 0.01,
) -> Identifier:
    """The identifier for a strategy name (``PipelineConfig.strategy``)."""
    if strategy == "bayes":
        return BayesTerrainFilter(
            terrains,
            persistence=persistence,
            confidence=confidence,
            likelihood_floor=likelihood_floor,
            forgetting=forgetting,
        )
    return WindowIdentifier(terrains, strategy=strategy, dps=dps)


class TrustedIdentifier:
    """The identifier a ``PipelineConfig`` asks for, fed with tempered classifier outputs.

    Each packet comes from the classifier of the gait it was walked with; the Bayes filter
    weighs it with that classifier's trust (temperature and class prior, or confusion
    matrix with ``config.likelihood = "confusion"``), the window rules take its label.

    Parameters
    ----------
    terrains : sequence of str, length k
        The bank's terrains; posterior vectors follow this order.
    config : PipelineConfig
        ``strategy``, ``dps``, ``persistence``, ``confidence``, ``likelihood``,
        ``likelihood_floor``, ``persistence_forgetting``.
    trust : mapping gait -> GaitTrust, optional
        None or a missing gait: posteriors as they are.
    """

    def __init__(self, terrains: Sequence[str], config: PipelineConfig,
                 trust: Mapping[str, GaitTrust] | None = None) -> None:
        self.terrains: tuple[str, ...] = tuple(terrains)
        self.identifier = make_identifier(
            self.terrains,
            strategy=config.strategy,
            dps=config.dps,
            persistence=config.persistence,
            confidence=config.confidence,
            likelihood_floor=config.likelihood_floor,
            forgetting=config.persistence_forgetting,
        )
        # Per gait (temperature, prior (k,), confusion (k, k)): no dict work per packet.
        self.tables = likelihood_tables(trust or {}, self.terrains,
                                        likelihood=config.likelihood,
                                        floor=config.likelihood_floor)

    def update(self, posteriors: NDArray[np.float64], *, label: str,
               gait: str) -> Identification | None:
        """One usable packet: posteriors (k,), the classifier's label, the gait walked."""
        idx = self.terrains.index(label) if label in self.terrains else None
        if not isinstance(self.identifier, BayesTerrainFilter):
            return self.identifier.update(posteriors, label=idx)
        temperature, prior, confusion = self.tables.get(gait, (1.0, None, None))
        if confusion is not None and idx is not None:
            return self.identifier.update(posteriors, label=idx, confusion=confusion)
        return self.identifier.update(posteriors, class_prior=prior, temperature=temperature)

    def skip(self) -> None:
        self.identifier.skip()

    def reset(self) -> None:
        self.identifier.reset()

    def get_state(self) -> dict[str, Any]:
        return self.identifier.get_state()

    def set_state(self, state: Mapping[str, Any]) -> None:
        self.identifier.set_state(state)


def identify_sequence(
    posteriors: ArrayLike,
    terrains: Sequence[str],
    *,
    strategy: str,
    dps: int = 3,
    persistence: float | Sequence[float] = DEFAULT_PERSISTENCE_GRID,
    confidence: float = 0.6,
    likelihood_floor: float = 0.02,
    forgetting: float = 0.01,
    class_prior: ArrayLike | None = None,
    temperature: float = 1.0,
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Run a strategy over a whole sequence of packets (experiments, offline what-ifs).

    Parameters
    ----------
    posteriors : array_like, shape (n, k)
        Per-packet posteriors in time order; a row of NaN marks an unusable packet.
    temperature, class_prior
        The classifier's trust (bayes only; see ``BayesTerrainFilter.update``).

    Returns
    -------
    decided : ndarray of intp, shape (n,)
        Terrain index decided after each packet; -1 while undecided.
    confidence : ndarray, shape (n,)
        The decision's confidence (NaN while undecided).
    """
    post = np.asarray(posteriors, dtype=np.float64)
    if post.ndim != 2 or post.shape[1] != len(terrains):
        raise ValueError(f"posteriors must have shape (n, {len(terrains)}), got {post.shape}")
    ident = make_identifier(
        terrains,
        strategy=strategy,
        dps=dps,
        persistence=persistence,
        confidence=confidence,
        likelihood_floor=likelihood_floor,
        forgetting=forgetting,
    )
    decided = np.full(post.shape[0], -1, dtype=np.intp)
    conf = np.full(post.shape[0], np.nan)
    index = {t: i for i, t in enumerate(terrains)}
    last: Identification | None = None
    for i, row in enumerate(post):
        if np.isnan(row).any():
            ident.skip()
        elif isinstance(ident, BayesTerrainFilter):
            out = ident.update(row, class_prior=class_prior, temperature=temperature)
            last = out if out is not None else last
        else:
            out = ident.update(row)
            last = out if out is not None else last
        if ident.terrain is not None:
            decided[i] = index[ident.terrain]
            conf[i] = last.confidence if last is not None else np.nan
    return decided, conf
