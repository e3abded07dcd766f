"""What every terrain identifier returns: an ``Identification``, and ``as_vector``.

Shared by the thesis's window rules (``pipeline.identify.window``) and the Bayes filter
(``pipeline.identify.bayes``): the filter needs them without importing
``pipeline.identify.window``, which builds either identifier and so imports the filter.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True, slots=True)
class Identification:
    """A terrain decision.

    Attributes
    ----------
    terrain : str
        Decided terrain.
    confidence : float
        max_appearance: fraction of the window's packets that voted for it; certainty and
        consecutive_similarity: its mean posterior over the window; bayes: its filtered
        probability.
    strategy : str
    packets_used : int
        Window strategies: packets in the window. Bayes: packets since the decided terrain
        last became the filter's most probable one (the evidence behind the decision).
    posteriors : dict of str to float
        The distribution the decision came from: mean window posterior, or the filtered
        belief.
    changed : bool
        Whether this decision differs from the previous one.
    """

    terrain: str
    confidence: float
    strategy: str
    packets_used: int
    posteriors: dict[str, float]
    changed: bool


def as_vector(
    posteriors: Mapping[str, float] | ArrayLike, terrains: Sequence[str]
) -> NDArray[np.float64]:
    """Posteriors over ``terrains`` as a vector, shape (k,); a dict may omit terrains (0)."""
    if isinstance(posteriors, Mapping):
        return np.array([float(posteriors.get(t, 0.0)) for t in terrains], dtype=np.float64)
    v = np.asarray(posteriors, dtype=np.float64)
    if v.shape != (len(terrains),):
        raise ValueError(f"posteriors must have shape ({len(terrains)},), got {v.shape}")
    return v
