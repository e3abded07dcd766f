"""Our terrain identifier: ``BayesTerrainFilter``, a forward filter over terrains.

A forward recursion with a persistence prior (a Bayesian mixture over several persistence
hypotheses by default) that decides as soon as the evidence suffices instead of waiting for
a fixed window of DPs packets like the thesis's rules (``pipeline.identify.window``): it needs one
clear packet after a change, where a 3-packet majority needs two. The likelihood of a packet
comes from its classifier's tempered posteriors (``pipeline.identify.trust``) or from that
classifier's confusion matrix. Same interface as ``WindowIdentifier``: ``update``, ``skip``,
``reset``, ``get_state`` / ``set_state``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.identify.result import Identification, as_vector
from pipeline.identify.trust import temper


def transition_matrix(k: int, persistence: float) -> NDArray[np.float64]:
    """Terrain transition per packet, shape (k, k): stay with ``persistence``, else uniform.

    ``T[i, j] = p(terrain j at packet t+1 | terrain i at t)``; rows sum to 1. With one
    terrain it is [[1]].
    """
    if k == 1:
        return np.ones((1, 1))
    off = (1.0 - persistence) / (k - 1)
    t = np.full((k, k), off)
    np.fill_diagonal(t, persistence)
    return t


def posterior_likelihood(
    posteriors: NDArray[np.float64], class_prior: NDArray[np.float64] | None, floor: float
) -> NDArray[np.float64]:
    """Likelihood p(x | terrain) up to a constant from a classifier's posteriors, shape (k,).

    Bayes: p(x | c) = p(c | x) p(x) / p(c), so ``max(p(c|x), floor) / p(c)`` where p(c) is the
    class frequency of the classifier's training set (uniform when None). The floor bounds
    what one packet can do to the belief.
    """
    like = np.maximum(posteriors, floor)
    if class_prior is not None:
        like = like / np.maximum(class_prior, 1e-12)
    return like


def confusion_likelihood(
    label: int, confusion: NDArray[np.float64], floor: float
) -> NDArray[np.float64]:
    """Likelihood of the classifier's label given each true terrain, shape (k,).

    ``confusion[i, j]`` = p(label j | true terrain i) (rows sum to 1), measured on labelled
    data; the likelihood is column ``label``, floored.
    """
    return np.maximum(confusion[:, label], floor)


def bayes_step(
    belief: NDArray[np.float64], likelihood: NDArray[np.float64], transition: NDArray[np.float64]
) -> NDArray[np.float64]:
    """One forward step: predict with the transition, weight by the likelihood, normalise.

    ``b'_j ∝ L_j * sum_i b_i T[i, j]``; all shapes (k,) except ``transition`` (k, k).
    """
    predicted = belief @ transition
    post = predicted * likelihood
    total = post.sum()
    if not np.isfinite(total) or total <= 0.0:
        return predicted  # a useless likelihood carries no information
    return post / total


DEFAULT_PERSISTENCE_GRID: tuple[float, ...] = (0.5, 0.75, 0.9, 0.97, 0.99)


class BayesTerrainFilter:
    """Forward filter over terrains that decides as soon as the evidence suffices.

    The terrain is a Markov chain: it stays with probability ``persistence`` per packet and
    otherwise moves to any other terrain equally. How persistent the terrain is depends on
    the course (a patchwork changes every few steps, a beach every few dozen), so by default
    the filter is a Bayesian mixture over several persistence hypotheses: each runs its own
    forward recursion and is weighted by how well it predicted the packets so far (its
    evidence). A little forgetting (``forgetting``) keeps every hypothesis alive, so the
    filter follows a course whose character changes. With one persistence value it is the
    plain forward recursion.

    Parameters
    ----------
    terrains : sequence of str
    persistence : float or sequence of float
        p(same terrain next packet), each in (0, 1).
    confidence : float
        Decide terrain j once its filtered probability >= this; until then the previous
        decision stands unless its own probability has fallen below ``1 - confidence``:
        then the most probable terrain is decided (as it is after the first packet, when
        there is no decision yet). At or below 1/k the filter decides the most probable
        terrain after every packet.
    likelihood_floor : float
        Floor on (tempered) posteriors or confusion entries before they become
        likelihoods: one packet moves the odds by at most about 1 / floor.
    forgetting : float
        Per packet, this fraction of the hypothesis weights is spread evenly, in [0, 1).
    """

    strategy = "bayes"

    def __init__(
        self,
        terrains: Sequence[str],
        *,
        persistence: float | Sequence[float] = DEFAULT_PERSISTENCE_GRID,
        confidence: float = 0.6,
        likelihood_floor: float = 0.02,
        forgetting: float = 0.01,
    ) -> None:
        if len(terrains) < 1 or len(set(terrains)) != len(terrains):
            raise ValueError(f"terrains must be distinct names, got {list(terrains)}")
        grid = (persistence,) if isinstance(persistence, (int, float)) else tuple(persistence)
        if not grid or not all(0.0 < float(p) < 1.0 for p in grid):
            raise ValueError(
                f"persistence must be in (0, 1) (one value or several), got {persistence}"
            )
        if not 0.0 < confidence <= 1.0:
            raise ValueError(f"confidence must be in (0, 1], got {confidence}")
        if not 0.0 < likelihood_floor < 0.5:
            raise ValueError(f"likelihood_floor must be in (0, 0.5), got {likelihood_floor}")
        if not 0.0 <= forgetting < 1.0:
            raise ValueError(f"forgetting must be in [0, 1), got {forgetting}")
        self.terrains: tuple[str, ...] = tuple(terrains)
        self.persistence: tuple[float, ...] = tuple(float(p) for p in grid)
        self.confidence = float(confidence)
        self.likelihood_floor = float(likelihood_floor)
        self.forgetting = float(forgetting)
        k = len(self.terrains)
        # (m, k, k): one transition matrix per persistence hypothesis (kept for reference).
        self._transitions = np.stack([transition_matrix(k, p) for p in self.persistence])
        # The uniform-leave matrix T = (p - q) I + q 1 1^T (q = (1 - p) / (k - 1)), so
        # b @ T = (p - q) b + q for a belief b that sums to 1: no matrix product per packet.
        p = np.array(self.persistence)
        q = (1.0 - p) / (k - 1) if k > 1 else np.zeros_like(p)
        self._stay = (p - q if k > 1 else np.ones_like(p))[:, None]
        self._leak = q[:, None]
        self.reset()

    def reset(self) -> None:
        k, m = len(self.terrains), len(self.persistence)
        self._beliefs = np.full((m, k), 1.0 / k)  # per hypothesis
        self._weights = np.full(m, 1.0 / m)
        self._belief = np.full(k, 1.0 / k)  # the mixture
        self._decided: int | None = None
        self._argmax = -1
        self._since_argmax = 0
        self._since_change = 0

    @property
    def belief(self) -> NDArray[np.float64]:
        """Filtered p(terrain | packets so far), shape (k,) (a copy)."""
        return self._belief.copy()

    @property
    def weights(self) -> NDArray[np.float64]:
        """Posterior weight of each persistence hypothesis, shape (m,) (a copy)."""
        return self._weights.copy()

    @property
    def terrain(self) -> str | None:
        return None if self._decided is None else self.terrains[self._decided]

    def _predict(self) -> NDArray[np.float64]:
        # Each hypothesis with its own transition: (m, k) -> (m, k).
        out: NDArray[np.float64] = self._beliefs * self._stay + self._leak
        return out

    def skip(self) -> None:
        """An unusable leg cycle: time passed, so predict without an observation."""
        self._beliefs = self._predict()
        self._belief = self._weights @ self._beliefs

    def update(
        self,
        posteriors: Mapping[str, float] | ArrayLike,
        *,
        label: str | int | None = None,
        class_prior: Mapping[str, float] | ArrayLike | None = None,
        confusion: ArrayLike | None = None,
        temperature: float = 1.0,
    ) -> Identification | None:
        """Add one usable packet; the decision, or None while no terrain is confident yet.

        Parameters
        ----------
        posteriors : mapping terrain -> p, or array, shape (k,)
            The packet's classifier posteriors (from the classifier of the gait it was
            walked with).
        label : str or int, optional
            The classifier's label; used only with ``confusion``.
        class_prior : mapping terrain -> p or array_like, shape (k,), optional
            That classifier's training class frequencies (the per-gait prior); uniform if None.
        confusion : array_like, shape (k, k), optional
            That classifier's confusion matrix p(label | true); when given, the likelihood is
            the confusion column of the label instead of posterior / prior.
        temperature : float
            That classifier's trust temperature (``fit_temperature``).
        """
        post = as_vector(posteriors, self.terrains)
        if confusion is not None:
            if label is None:
                idx = int(np.argmax(post))
            elif isinstance(label, str):
                idx = self.terrains.index(label)
            else:
                idx = int(label)
            like = confusion_likelihood(
                idx, np.asarray(confusion, dtype=np.float64), self.likelihood_floor
            )
        else:
            prior = None if class_prior is None else as_vector(class_prior, self.terrains)
            like = posterior_likelihood(
                temper(post, float(temperature)), prior, self.likelihood_floor
            )
        if not math.isfinite(float(like.sum())):
            raise ValueError(f"posteriors must be finite, got {post.tolist()}")
        predicted = self._predict()
        joint = predicted * like
        evidence = joint.sum(axis=1)
        if evidence.min() > 0.0:
            self._beliefs = joint / evidence[:, None]
            w = self._weights * (evidence / evidence.max())
            w /= w.sum()
            self._weights = (1.0 - self.forgetting) * w + self.forgetting / w.size
        else:
            self._beliefs = predicted  # a useless likelihood carries no information
        self._belief = self._weights @ self._beliefs
        top = int(np.argmax(self._belief))
        if top == self._argmax:
            self._since_argmax += 1
        else:
            self._argmax, self._since_argmax = top, 1
        previous = self._decided
        # Decide a terrain once it is confident; and drop a decision the evidence has turned
        # against (its probability below 1 - confidence) for the best guess, so a belief
        # split between two look-alike terrains cannot keep a third, refuted one.
        if (
            previous is None
            or self._belief[top] >= self.confidence
            or self._belief[previous] < 1.0 - self.confidence
        ):
            self._decided = top
        if self._decided is None:
            return None
        d = self._decided
        self._since_change = 1 if previous != d else self._since_change + 1
        return Identification(
            terrain=self.terrains[d],
            confidence=float(self._belief[d]),
            strategy=self.strategy,
            # The evidence behind the decision: the run of packets in which the decided
            # terrain has been the most probable; if it no longer is, the decision stands on
            # the packets since it was made.
            packets_used=self._since_argmax if d == top else self._since_change,
            posteriors={t: float(p) for t, p in zip(self.terrains, self._belief, strict=True)},
            changed=previous != d,
        )

    def get_state(self) -> dict[str, Any]:
        return {
            "beliefs": self._beliefs.copy(),
            "weights": self._weights.copy(),
            "belief": self._belief.copy(),
            "decided": self._decided,
            "argmax": self._argmax,
            "since_argmax": self._since_argmax,
            "since_change": self._since_change,
        }

    def set_state(self, state: Mapping[str, Any]) -> None:
        self._beliefs = np.array(state["beliefs"], dtype=np.float64)
        self._weights = np.array(state["weights"], dtype=np.float64)
        self._belief = np.array(state["belief"], dtype=np.float64)
        self._decided = state["decided"]
        self._argmax = state["argmax"]
        self._since_argmax = state["since_argmax"]
        self._since_change = state["since_change"]
