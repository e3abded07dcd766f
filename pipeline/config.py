"""PipelineConfig: every knob of on-line identification and gait switching, validated.

One frozen dataclass, so a run's configuration can be recorded (``to_dict``), set from a TOML
table (``from_dict``) and compared in a what-if replay. Bad values raise ``ValueError`` naming
the field and the accepted values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from pipeline.adapt import DECISION_RULES
from pipeline.adapt import utility as gait_utility
from pipeline.gaits import CATALOGUE

CLASSIFIERS: tuple[str, ...] = ("linear", "knn")
LIKELIHOODS: tuple[str, ...] = ("posterior", "confusion")
STRATEGIES: tuple[str, ...] = ("max_appearance", "certainty", "consecutive_similarity", "bayes")
UTILITIES: tuple[str, ...] = ("speed", "energy", "tradeoff")
UTILITY_SOURCES: tuple[str, ...] = ("table", "measured")
PACKETS: tuple[str, ...] = ("cycle", "window")
UNKNOWN_RULES: tuple[str, ...] = ("shift", "count")

# Thesis Table 5-1 (facts.json table_5_1_gait_map), extended: tile is a hard floor like
# concrete (facts.json extra_terrains.tile); in surf and deep water the robot swims (sec. 4.1).
DEFAULT_GAIT_MAP: dict[str, str] = {
    "concrete": "A",
    "tile": "A",
    "grass": "B",
    "dry_sand": "C",
    "wet_sand": "D",
    "surf": "swim",
    "water": "swim",
}


def best_gait_map(utility: str, tradeoff_weight: float = 0.5) -> dict[str, str]:
    """Per terrain of Table 5-1's map, the best of its walking gaits by ``utility`` on the
    calibration table (``pipeline.adapt``), ties to Table 5-1's gait; surf and water swim.

    This is what an oracle that knows the terrain walks; for speed it differs from Table 5-1
    (B is faster than A on concrete, D than C on dry sand).
    """
    _choice("utility", utility, UTILITIES)

    walking = list(dict.fromkeys(
        g for g in DEFAULT_GAIT_MAP.values() if CATALOGUE[g].mode == "walk"))
    out: dict[str, str] = {}
    for terrain, mapped in DEFAULT_GAIT_MAP.items():
        if CATALOGUE[mapped].mode != "walk":
            out[terrain] = mapped
            continue
        score = {g: gait_utility(CATALOGUE[g], terrain, kind=utility, weight=tradeoff_weight)
                 for g in walking}
        out[terrain] = max(walking, key=lambda g: (score[g], g == mapped))
    return out


def default_gait_map(utility: str = "speed", tradeoff_weight: float = 0.5) -> dict[str, str]:
    """The gait map a config of this utility starts from.

    speed: Table 5-1 (plus tile, surf, water), the thesis's map. energy / tradeoff:
    ``best_gait_map`` of that utility. Table 5-1 was drawn up for speed; with it an energy
    run would switch into gaits its own utility rates worse (C on dry sand uses 12 % more
    energy per metre than B), and the value of switch only compares the mapped gait with
    the current one, never with a third.
    """
    _choice("utility", utility, UTILITIES)
    if utility == "speed":
        return dict(DEFAULT_GAIT_MAP)
    return best_gait_map(utility, tradeoff_weight)


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"PipelineConfig.{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"PipelineConfig.{name} must be finite, got {value!r}")
    return float(value)


def _integer(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"PipelineConfig.{name} must be an integer, got {value!r}")
    return value


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"PipelineConfig.{name} must be one of {list(allowed)}, got {value!r}")


@dataclass(frozen=True)
class PipelineConfig:
    """Configuration of terrain identification and gait switching.

    Parameters
    ----------
    classifier : {"linear", "knn"}
        Per-gait classifier of the bank (thesis: linear on semi-synthetic data, kNN k = 3 on
        robot data).
    dps : int
        Data packets per decision for the window strategies (thesis: 3), >= 1.
    strategy : {"max_appearance", "certainty", "consecutive_similarity", "bayes"}
        Terrain decision rule. The first three are the thesis's (it used max_appearance);
        "bayes" is our forward filter (pipeline/identify/window.py).
    utility : {"speed", "energy", "tradeoff"}
        Utility in the value of switch: ground speed (m/s), inverse energy per metre (m/J),
        or the weighted geometric trade-off ``speed**w * (1/energy)**(1-w)``.
    tradeoff_weight : float
        ``w`` in [0, 1]: weight of speed in the trade-off utility.
    switch_threshold : float
        Switch when value of switch >= this (> 0). 1.05 asks for a 5 % gain, so small
        calibration differences do not trigger switches; the thesis does not state its value.
    min_dwell_cycles : int
        Leg cycles (packets, usable or not) that must pass after a switch before the next,
        >= 0; keeps the gait from chattering on a noisy boundary.
    gait_map : dict of str to str
        Terrain name -> gait name (catalogue gaits). Empty (the default) means
        ``default_gait_map(utility, tradeoff_weight)``: Table 5-1 plus tile, surf and water
        for the speed utility; for energy and tradeoff the best of Table 5-1's gaits by that
        utility on each terrain.
    persistence : float or tuple of float
        Bayes filter: probability that the terrain stays the same from one packet to the next,
        each in (0, 1); the rest is spread evenly over the other terrains. Several values are
        hypotheses the filter weighs by their evidence (it learns how often the course
        changes); one value fixes it.
    persistence_forgetting : float
        Bayes filter: per packet, this fraction of the hypothesis weights is spread evenly,
        in [0, 1), so the filter can follow a course whose character changes.
    confidence : float
        Bayes filter: decide a terrain once its filtered probability >= this, in (0, 1];
        otherwise the previous decision stands. 0.6 decides the most probable of two
        terrains almost at once while a near-tie (a boundary packet) changes nothing.
    likelihood_floor : float
        Bayes filter: classifier posteriors are floored at this before they become
        likelihoods, in (0, 0.5), so one overconfident packet (or a kNN zero) cannot pin the
        filter forever. It bounds the likelihood ratio of one packet to about 1 / floor.
    utility_source : {"table", "measured"}
        Where speeds and energies per metre come from: the calibration table of Table 5-1's
        terrains ("table"), or the per (terrain, gait) values measured on the robot's own
        logs when it was trained from recordings ("measured", ``pipeline.adapt.
        MeasuredUtility``, passed to the engine as data); then each measured terrain maps to
        its best measured gait by ``utility``, over ``gait_map``.
    packets : {"cycle", "window"}
        How frames become packets: one per cycle of the reference leg ("cycle", the thesis's,
        ``pipeline.packets.Packetizer``), or one per ``window_s`` seconds ("window",
        ``pipeline.windows.WindowPacketizer``) for robots without a leg phase (wheeled,
        IMU-only); window packets carry per-sensor statistics instead of samples over phase.
        ``min_dwell_cycles`` and the identifier then count windows.
    window_s : float
        Window length in seconds for ``packets="window"`` (> 0, at most 60).
    window_rate_hz : float
        Rate of the time grid a window is resampled on (``pipeline.windows``; > 0, at most
        1000 Hz; default 50). A model trained from logs stores the one it was cut with (the
        slowest training log's rate, at least 50 Hz), and an engine built for it (serve,
        replay, a what-if) uses that whatever a configuration says: the grid is part of what
        the model learnt.
    likelihood : {"posterior", "confusion"}
        Bayes filter: a packet's likelihood is its temperature-calibrated posterior over the
        classifier's class prior ("posterior"), or the column of the classifier's training
        confusion matrix for its label ("confusion"), which knows which terrains that
        classifier mixes up. Both come from the calibration ``GaitAdaptation.train`` stores;
        without one, "posterior" with the raw posteriors is used. Default "confusion": on the
        simulator's patchwork walks it was right more often than "posterior" and than the
        thesis's rule (the per-gait classifiers confuse some terrain pairs far more than
        others, which one temperature cannot express).
    unknown_test : bool
        Use the model's unknown-terrain test (pipeline/identify/unknown.py) when it has one:
        a stretch of packets that fits no trained terrain is "unknown terrain" and the gait
        is held (or ``unknown_gait`` is walked) instead of switching on a wrong name.
    unknown_window, unknown_min_flagged : int
        The stretch is unknown once ``unknown_min_flagged`` of the last ``unknown_window``
        usable packets are flagged (1 <= min_flagged <= window). Default 3 of 3: the flag must
        outlast a boundary straddle. The feet span 0.48 m front to rear and a walking gait
        (1.52-2.05 Hz) covers 0.28-0.59 m per cycle (facts.json's calibration), so crossing
        from one known terrain to another mixes them for 0.8-1.7 cycles, at most 2 packets
        in a row; those look like no trained terrain and were flagged. With 2 of 3 such a
        crossing held the gait (beach seed 0, energy utility: 3489 J vs 3455 J without the
        test); 3 of 3 costs a new, truly unknown ground one packet of delay.
    unknown_gait : str
        A catalogue gait to walk on unknown terrain (a safe gait); "" (default) holds the
        gait walked.
    unknown_rule : {"shift", "count"}
        How a stretch becomes unknown. "shift" (default): the test of the last W packets of
        one gait (``pipeline.identify.unknown.ShiftStretch``; W is the model's
        ``stretch_window``): its mean lies off every trained terrain by more than its own
        spread explains, or it strays ``unknown_spread_factor`` times as far as training
        packets; a stretch the classifiers name differently spans a change of terrain and
        is not tested. A packet is flagged against the per-packet threshold times the level
        of the known ground walked. So a rougher world's known ground is not unknown: with
        noise and irregularity x1.5, 91 % of gait B's known packets exceeded the nominal
        threshold. A model without a calibrated stretch test falls back to "count":
        ``unknown_min_flagged`` of the last ``unknown_window`` per-packet flags.
    unknown_spread_factor : float
        > 1: a stretch whose packets score this many times the training packets' median is
        unknown whatever its mean (default 4: noise amplitude up to about 2x the training
        ground's is still that ground; loose gravel scored about 19x).
    decision : {"map", "expected"}
        Which gait the value of switch compares with the current one (default "expected":
        on the simulator's beach course it beats the best fixed gait on 5/5 seeds for speed
        and for energy, where "map" did on 3/5 and 4/5; ``backend.experiments.robustness``).
        "map": the mapped
        gait of the identified terrain (``gait_map``; the thesis's Algorithm 1). "expected":
        the gait of highest expected utility over the identifier's terrain posterior,
        among the map's gaits (``pipeline.adapt.GaitSwitcher``): the fastest (cheapest)
        gait on the identified terrain once the identifier is sure, and a gait good on
        every likely terrain while it is not.
    """

    classifier: str = "linear"
    dps: int = 3
    strategy: str = "bayes"
    utility: str = "speed"
    tradeoff_weight: float = 0.5
    switch_threshold: float = 1.05
    min_dwell_cycles: int = 2
    gait_map: dict[str, str] = field(default_factory=dict, hash=False)
    persistence: float | tuple[float, ...] = (0.5, 0.75, 0.9, 0.97, 0.99)
    persistence_forgetting: float = 0.01
    confidence: float = 0.6
    likelihood_floor: float = 0.02
    likelihood: str = "confusion"
    utility_source: str = "table"
    unknown_test: bool = True
    unknown_window: int = 3
    unknown_min_flagged: int = 3
    unknown_gait: str = ""
    unknown_rule: str = "shift"
    unknown_spread_factor: float = 4.0
    packets: str = "cycle"
    window_s: float = 1.0
    window_rate_hz: float = 50.0
    decision: str = "expected"

    def __post_init__(self) -> None:
        _choice("packets", self.packets, PACKETS)
        if not 0.0 < _number("window_s", self.window_s) <= 60.0:
            raise ValueError(f"PipelineConfig.window_s must be in (0, 60] s, got {self.window_s}")
        object.__setattr__(self, "window_s", float(self.window_s))
        if not 0.0 < _number("window_rate_hz", self.window_rate_hz) <= 1000.0:
            raise ValueError("PipelineConfig.window_rate_hz must be in (0, 1000] Hz, got "
                             f"{self.window_rate_hz}")
        object.__setattr__(self, "window_rate_hz", float(self.window_rate_hz))
        _choice("classifier", self.classifier, CLASSIFIERS)
        _choice("utility_source", self.utility_source, UTILITY_SOURCES)
        _choice("strategy", self.strategy, STRATEGIES)
        _choice("utility", self.utility, UTILITIES)
        _choice("likelihood", self.likelihood, LIKELIHOODS)
        _choice("decision", self.decision, DECISION_RULES)
        if _integer("dps", self.dps) < 1:
            raise ValueError(f"PipelineConfig.dps must be >= 1, got {self.dps}")
        if _integer("min_dwell_cycles", self.min_dwell_cycles) < 0:
            raise ValueError(
                f"PipelineConfig.min_dwell_cycles must be >= 0, got {self.min_dwell_cycles}"
            )
        if not isinstance(self.unknown_test, bool):
            raise ValueError(
                f"PipelineConfig.unknown_test must be true or false, got {self.unknown_test!r}")
        if _integer("unknown_window", self.unknown_window) < 1:
            raise ValueError(
                f"PipelineConfig.unknown_window must be >= 1, got {self.unknown_window}")
        if not 1 <= _integer("unknown_min_flagged", self.unknown_min_flagged) \
                <= self.unknown_window:
            raise ValueError(
                "PipelineConfig.unknown_min_flagged must be in [1, unknown_window = "
                f"{self.unknown_window}], got {self.unknown_min_flagged}")
        _choice("unknown_rule", self.unknown_rule, UNKNOWN_RULES)
        f = self.unknown_spread_factor
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not math.isfinite(f) \
                or f <= 1.0:
            raise ValueError(
                f"PipelineConfig.unknown_spread_factor must be a finite number > 1, got {f!r}")
        if self.unknown_gait != "" and self.unknown_gait not in CATALOGUE:
            raise ValueError(
                f"PipelineConfig.unknown_gait must be \"\" (hold the gait) or one of "
                f"{sorted(CATALOGUE)}, got {self.unknown_gait!r}")
        w = _number("tradeoff_weight", self.tradeoff_weight)
        if not 0.0 <= w <= 1.0:
            raise ValueError(f"PipelineConfig.tradeoff_weight must be in [0, 1], got {w}")
        if _number("switch_threshold", self.switch_threshold) <= 0.0:
            raise ValueError(
                f"PipelineConfig.switch_threshold must be > 0, got {self.switch_threshold}"
            )
        raw = self.persistence
        values = (raw,) if not isinstance(raw, (list, tuple)) else tuple(raw)
        if not values:
            raise ValueError("PipelineConfig.persistence needs at least one value in (0, 1)")
        for v in values:
            if not 0.0 < _number("persistence", v) < 1.0:
                raise ValueError(f"PipelineConfig.persistence values must be in (0, 1), got {v}")
        object.__setattr__(
            self,
            "persistence",
            float(values[0])
            if not isinstance(raw, (list, tuple))
            else tuple(float(v) for v in values),
        )
        fg = _number("persistence_forgetting", self.persistence_forgetting)
        if not 0.0 <= fg < 1.0:
            raise ValueError(f"PipelineConfig.persistence_forgetting must be in [0, 1), got {fg}")
        c = _number("confidence", self.confidence)
        if not 0.0 < c <= 1.0:
            raise ValueError(f"PipelineConfig.confidence must be in (0, 1], got {c}")
        f = _number("likelihood_floor", self.likelihood_floor)
        if not 0.0 < f < 0.5:
            raise ValueError(f"PipelineConfig.likelihood_floor must be in (0, 0.5), got {f}")
        if not isinstance(self.gait_map, Mapping):
            raise ValueError(
                "PipelineConfig.gait_map must be a mapping terrain -> gait, "
                f"got {self.gait_map!r}"
            )
        if not self.gait_map:
            object.__setattr__(
                self, "gait_map", default_gait_map(self.utility, self.tradeoff_weight))
        for terrain, gait in self.gait_map.items():
            if not isinstance(terrain, str) or not terrain:
                raise ValueError(
                    f"PipelineConfig.gait_map keys must be terrain names, got {terrain!r}"
                )
            if gait not in CATALOGUE:
                raise ValueError(
                    f"PipelineConfig.gait_map[{terrain!r}] must be one of {sorted(CATALOGUE)}, "
                    f"got {gait!r}"
                )
        # A private copy, so the caller's dict cannot change a frozen config afterwards.
        object.__setattr__(self, "gait_map", dict(self.gait_map))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON/TOML form; ``from_dict(to_dict())`` gives an equal config."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        out["gait_map"] = dict(self.gait_map)
        if isinstance(self.persistence, tuple):
            out["persistence"] = list(self.persistence)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PipelineConfig:
        """A config from a mapping (e.g. a TOML ``[pipeline]`` table); missing keys default.

        A ``gait_map`` given here is merged over the default map of the config's utility
        (``default_gait_map``), so a file can change one terrain's gait without restating
        the others.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"PipelineConfig.from_dict needs a mapping, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"unknown PipelineConfig field(s) {unknown}; valid fields: {names}")
        kwargs = dict(data)
        if "gait_map" in kwargs:
            given = kwargs["gait_map"]
            if not isinstance(given, Mapping):
                raise ValueError(
                    f"PipelineConfig.gait_map must be a mapping terrain -> gait, got {given!r}"
                )
            utility = kwargs.get("utility", "speed")
            weight = kwargs.get("tradeoff_weight", 0.5)
            _choice("utility", utility, UTILITIES)
            _number("tradeoff_weight", weight)
            kwargs["gait_map"] = {**default_gait_map(utility, weight), **dict(given)}
        return cls(**kwargs)
