"""Events the pipeline emits from ``GaitAdaptation.step``: plain frozen dataclasses.

The backend turns them into the wire models of ``backend/core/schemas.py`` (one per MCAP channel:
/pipeline/packet, /pipeline/terrain, /pipeline/gait) and records every one.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class PacketClassified:
    """One leg cycle was packetized and, if usable, classified.

    ``features`` are the per-gait PCA features (Nf values); ``posteriors`` map terrain name to
    p(terrain | packet). ``usable`` is False for a cycle that spans a gait change or a gap;
    then ``reason`` says why and ``label`` is None.
    """

    t_ns: int
    cycle_index: int
    gait: str
    t_start_ns: int
    features: tuple[float, ...]
    posteriors: dict[str, float]
    label: str | None
    usable: bool = True
    reason: str | None = None
    # The unknown-terrain test (pipeline/identify/unknown.py): score and threshold, None
    # when the model has no test; ``novel`` if the score is above the threshold.
    novelty: float | None = None
    novelty_threshold: float | None = None
    novel: bool = False


@dataclass(frozen=True, slots=True)
class TerrainEstimate:
    """The terrain the robot believes it is on, after a strategy over recent packets."""

    t_ns: int
    terrain: str
    confidence: float
    strategy: str
    packets_used: int
    posteriors: dict[str, float] = field(default_factory=dict)
    # "unknown" terrain: the recent packets fit no trained terrain; ``nearest`` is what the
    # classifiers would have named (the filter's terrain), ``terrain`` is then "unknown".
    unknown: bool = False
    nearest: str | None = None
    unknown_reason: str | None = None


@dataclass(frozen=True, slots=True)
class Alternative:
    """A gait that was considered, with its value of switch."""

    gait: str
    utility: float
    value: float


@dataclass(frozen=True, slots=True)
class DecisionExplanation:
    """Why a gait decision came out as it did (shown in the console's "why" card)."""

    terrain: str
    confidence: float
    strategy: str
    packets_used: int
    rule: str
    utility: str
    value: float
    threshold: float
    alternatives: tuple[Alternative, ...]
    reason: str
    # The gait the rule prefers on this terrain, whether or not it switched: differs from the
    # chosen gait while the operator holds the gait or the dwell is not over.
    wanted_gait: str | None = None


@dataclass(frozen=True, slots=True)
class GaitDecision:
    """The pipeline's gait choice after a terrain estimate; ``switched`` if it changed."""

    t_ns: int
    current_gait: str
    chosen_gait: str
    switched: bool
    explanation: DecisionExplanation


@dataclass(frozen=True, slots=True)
class PipelineWarning:
    """Something went wrong with the input; ``code`` is stable, ``count`` is cumulative."""

    t_ns: int
    code: str
    message: str
    count: int = 1


PipelineEvent = PacketClassified | TerrainEstimate | GaitDecision | PipelineWarning
