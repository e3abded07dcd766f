"""How far to trust a classifier's posteriors: temperature scaling and per-gait trust.

``temper`` / ``fit_temperature`` make a classifier's posteriors say how often it is right;
``GaitTrust`` is what the engine keeps per gait (temperature, class prior, confusion
matrix; measured on labelled packets by ``pipeline.learning.measure_trust``), and
``likelihood_tables`` turns it into the arrays the Bayes filter (``pipeline.identify.bayes``) takes
per packet.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Per gait: (temperature, class prior (k,) or None, confusion (k, k) or None).
LikelihoodTable = tuple[float, NDArray[np.float64] | None, NDArray[np.float64] | None]


def temper(posteriors: NDArray[np.float64], temperature: float) -> NDArray[np.float64]:
    """Temperature-scaled posteriors ``p**(1/T) / sum``, shape as ``posteriors`` (..., k).

    T > 1 softens an overconfident classifier (a saturated separator or kNN fractions), so its
    posteriors say how often it is right; T = 1 leaves them as they are.
    """
    if temperature == 1.0:
        return posteriors
    q = np.power(np.maximum(posteriors, 1e-300), 1.0 / temperature)
    total = q.sum(axis=-1, keepdims=True)
    out: NDArray[np.float64] = q / np.where(total > 0, total, 1.0)
    return out


def fit_temperature(
    posteriors: ArrayLike,
    labels: ArrayLike,
    *,
    floor: float = 0.02,
    grid: Sequence[float] = tuple(np.geomspace(0.25, 20.0, 60)),
) -> float:
    """Temperature that makes a classifier's posteriors say how often it is right.

    Measured on labelled packets.

    Minimises the mean negative log-likelihood of the true labels under
    ``max(temper(p, T), floor)`` (the filter's likelihood) over a log grid of T.

    Parameters
    ----------
    posteriors : array_like, shape (n, k)
    labels : array_like of int, shape (n,)
        True class index of each packet.
    """
    p = np.asarray(posteriors, dtype=np.float64)
    y = np.asarray(labels, dtype=np.intp)
    if p.ndim != 2 or y.shape != (p.shape[0],) or p.shape[0] == 0:
        raise ValueError(f"need posteriors (n, k) and labels (n,), got {p.shape} and {y.shape}")
    if np.any(y < 0) or np.any(y >= p.shape[1]):
        raise ValueError(f"labels must be class indices 0..{p.shape[1] - 1}")
    if p.shape[1] == 1:
        return 1.0  # one class (a one-terrain gait): its posterior is 1 at any temperature
    best_t, best_nll = 1.0, np.inf
    for t in grid:
        q = np.maximum(temper(p, float(t)), floor)
        q = q / q.sum(axis=1, keepdims=True)
        nll = -float(np.mean(np.log(q[np.arange(y.size), y])))
        if nll < best_nll - 1e-12:
            best_t, best_nll = float(t), nll
    return best_t


@dataclass(frozen=True)
class GaitTrust:
    """How far to trust one gait's classifier, measured on its labelled training packets.

    Attributes
    ----------
    temperature : float
        ``identify.fit_temperature`` of its posteriors (1 = as they are).
    class_prior : dict of str to float
        Its mean tempered training posterior per terrain, p(c) in the Bayes likelihood
        p(c|x) / p(c).
    confusion : dict of str to dict of str to float
        ``confusion[true][label]`` = p(label | true terrain) on the training packets
        (Laplace-smoothed): the likelihood model for ``PipelineConfig.likelihood =
        "confusion"``, which knows *which* terrains a classifier mixes up.
    """

    temperature: float = 1.0
    class_prior: dict[str, float] | None = None
    confusion: dict[str, dict[str, float]] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "temperature": self.temperature,
            "class_prior": self.class_prior,
            "confusion": self.confusion,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> GaitTrust:
        prior = data.get("class_prior")
        conf = data.get("confusion")
        return cls(
            temperature=float(data.get("temperature", 1.0)),
            class_prior=None if prior is None else {str(k): float(v) for k, v in prior.items()},
            confusion=None
            if conf is None
            else {str(t): {str(k): float(v) for k, v in row.items()} for t, row in conf.items()},
        )


def likelihood_tables(
    trust: Mapping[str, GaitTrust],
    terrains: Sequence[str],
    *,
    likelihood: str = "posterior",
    floor: float = 0.02,
) -> dict[str, LikelihoodTable]:
    """Per gait, the trust as arrays over ``terrains`` (k), so a packet needs no dicts.

    Parameters
    ----------
    trust : mapping gait -> GaitTrust
    terrains : sequence of str, length k
        The identifier's terrain order.
    likelihood : {"posterior", "confusion"}
        ``PipelineConfig.likelihood``; the confusion matrix is only built for "confusion".
    floor : float
        ``PipelineConfig.likelihood_floor``: the confusion row of a terrain the classifier
        never saw.

    Returns
    -------
    dict of gait -> (temperature, prior (k,) or None, confusion (k, k) or None)
    """
    k = len(terrains)
    out: dict[str, LikelihoodTable] = {}
    for gait, cal in trust.items():
        prior = None
        if cal.class_prior:
            # A terrain the classifier cannot name keeps the floor likelihood (prior 1).
            prior = np.array([cal.class_prior.get(t, 1.0) for t in terrains])
        confusion = None
        if cal.confusion and likelihood == "confusion":
            # Terrains the classifier never saw get the floor: it cannot vouch for them.
            confusion = np.full((k, k), floor)
            for i, t in enumerate(terrains):
                row = cal.confusion.get(t)
                if row:
                    confusion[i] = [row.get(u, 0.0) for u in terrains]
        out[gait] = (float(cal.temperature), prior, confusion)
    return out
