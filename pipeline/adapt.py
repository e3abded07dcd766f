"""Gait switching: the terrain -> gait map, the value of switch, dwell, and the explanation.

Thesis sec. 5.1.5 and Algorithm 1: look the identified terrain up in the map (Table 5-1),
then switch only if the value of switch, the utility of the mapped gait over that of the
current gait on that terrain (Table 5-2 uses ground speed), reaches ``switchThreshold``. We
add a minimum dwell in leg cycles so a noisy boundary cannot make the gait chatter, and every
decision carries a ``DecisionExplanation`` (the console's "why" card).

The utility tables are the simulator calibration of facts.json (``calibration_ground_speed_mps``
and ``calibration_energy_per_metre_j``, exact at the Table 5-2 points). They are embedded
here because the pipeline does no file I/O; the backend may pass its own ``UtilityTable``
(e.g. from ``gaitwise calibrate``). Gaits between calibrated settings (A at 1.5175 Hz, C at
1.8765 Hz) are interpolated linearly in fc.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.events import Alternative, DecisionExplanation
from pipeline.gaits import CATALOGUE, SPEED_FC_HZ, Gait

# facts.json "calibration_ground_speed_mps" / "calibration_energy_per_metre_j" (thesis
# Figs 3-4, 3-5, Tables 3-1 and 5-2).
CALIBRATION_FC_HZ: tuple[float, ...] = SPEED_FC_HZ  # the tables' columns
CALIBRATION_SPEED_MPS: dict[str, tuple[float, ...]] = {
    "concrete": (0.48, 0.52, 0.64, 0.90, 0.78),
    "grass": (0.44, 0.48, 0.60, 0.816, 0.717),
    "dry_sand": (0.22, 0.25, 0.33, 0.47, 0.60),
    "wet_sand": (0.26, 0.29, 0.37, 0.516, 0.666),
}
CALIBRATION_ENERGY_J_PER_M: dict[str, tuple[float, ...]] = {
    "concrete": (50.0, 48.0, 42.0, 46.0, 54.0),
    "grass": (58.0, 55.0, 51.0, 45.0, 49.0),
    "dry_sand": (61.0, 59.0, 55.0, 52.0, 65.0),
    "wet_sand": (62.0, 59.0, 54.0, 46.0, 38.0),
}
# Terrains with the same walking behaviour as a calibrated one (facts.json extra_terrains).
TERRAIN_ALIASES: dict[str, str] = {"tile": "concrete"}
# Where only swimming moves the robot (surf: waves heave it off its feet; water: no ground).
WATER_TERRAINS: frozenset[str] = frozenset({"surf", "water"})
# The value of switch when the current gait cannot move at all on the terrain (walking in
# deep water, swimming on land): any finite threshold is met. Kept finite so it survives
# JSON (the wire schema and MCAP).
FORCED_VALUE = 1000.0
# The terrain name of a stretch that fits no trained terrain (pipeline/identify/unknown.py).
UNKNOWN_TERRAIN = "unknown"
# How GaitSwitcher picks the gait to switch to (PipelineConfig.decision).
DECISION_RULES: tuple[str, ...] = ("map", "expected")


def _belief(posteriors: Mapping[str, float] | None) -> dict[str, float] | None:
    """``posteriors`` normalised to sum 1 (finite, non-negative entries only), or None."""
    if not posteriors:
        return None
    clean = {str(t): float(p) for t, p in posteriors.items()
             if isinstance(p, (int, float)) and np.isfinite(p) and p > 0.0}
    total = sum(clean.values())
    if not clean or not np.isfinite(total) or total <= 0.0:
        return None
    return {t: p / total for t, p in clean.items()}


def _floats(values: object, what: str) -> tuple[float, ...]:
    if not isinstance(values, (list, tuple)):
        raise ValueError(f"calibration {what} must be a list of numbers, got {values!r}")
    return tuple(float(x) for x in values)


def _rows(table: Mapping[str, object]) -> dict[str, tuple[float, ...]]:
    return {k: _floats(v, k) for k, v in table.items() if k not in ("fc_hz", "source")}


@dataclass(frozen=True)
class UtilityTable:
    """Ground speed and energy per metre per terrain x fc for the Buehler tripod.

    Attributes
    ----------
    fc_hz : tuple of float, shape (m,)
        Calibrated cycle frequencies, increasing.
    speed_mps, energy_per_metre_j : dict terrain -> tuple of float, shape (m,)
    """

    fc_hz: tuple[float, ...] = CALIBRATION_FC_HZ
    speed_mps: dict[str, tuple[float, ...]] = field(
        default_factory=lambda: dict(CALIBRATION_SPEED_MPS), hash=False
    )
    energy_per_metre_j: dict[str, tuple[float, ...]] = field(
        default_factory=lambda: dict(CALIBRATION_ENERGY_J_PER_M), hash=False
    )

    def __post_init__(self) -> None:
        fc = np.asarray(self.fc_hz, dtype=np.float64)
        if fc.ndim != 1 or fc.size < 1 or np.any(np.diff(fc) <= 0):
            raise ValueError(f"UtilityTable.fc_hz must be increasing, got {self.fc_hz}")
        for name in ("speed_mps", "energy_per_metre_j"):
            table = getattr(self, name)
            for terrain, row in table.items():
                r = np.asarray(row, dtype=np.float64)
                if r.shape != fc.shape or not np.all(np.isfinite(r)) or np.any(r <= 0):
                    raise ValueError(
                        f"UtilityTable.{name}[{terrain!r}] must be {fc.size} positive numbers, "
                        f"got {row!r}"
                    )

    @classmethod
    def from_calibration(
        cls, speed: Mapping[str, object], energy: Mapping[str, object]
    ) -> UtilityTable:
        """From facts.json-shaped tables: ``{"fc_hz": [...], terrain: [...], ...}``."""
        fc = _floats(speed.get("fc_hz"), "speed fc_hz")
        if _floats(energy.get("fc_hz"), "energy fc_hz") != fc:
            raise ValueError("speed and energy calibration tables must share fc_hz")
        return cls(fc_hz=fc, speed_mps=_rows(speed), energy_per_metre_j=_rows(energy))

    def _row(
        self, table: Mapping[str, tuple[float, ...]], terrain: str
    ) -> tuple[float, ...] | None:
        return table.get(terrain) or table.get(TERRAIN_ALIASES.get(terrain, ""))

    def speed(self, gait: Gait, terrain: str) -> float | None:
        """Ground speed (m/s) of a walking gait on a terrain, or None if not tabulated."""
        row = self._row(self.speed_mps, terrain)
        return None if row is None else float(np.interp(gait.fc_hz, self.fc_hz, row))

    def energy(self, gait: Gait, terrain: str) -> float | None:
        """Energy per metre (J/m) of a walking gait on a terrain, or None if not tabulated."""
        row = self._row(self.energy_per_metre_j, terrain)
        return None if row is None else float(np.interp(gait.fc_hz, self.fc_hz, row))


@dataclass(frozen=True)
class MeasuredUtility:
    """Speed and energy per metre per terrain x gait, measured on the robot's own logs.

    The backend measures them per (cluster, gait) when it trains from recordings
    (``backend.models.properties``) and passes them in; ``PipelineConfig(utility_source=
    "measured")`` makes the gait map and the value of switch use them instead of the
    calibration table. A (terrain, gait) pair that was never walked is absent: its utility
    is 0 (no evidence, no reason to prefer it), as for a terrain the table does not cover.

    Attributes
    ----------
    speed_mps, energy_per_metre_j : dict terrain -> dict gait -> float (> 0)
    """

    speed_mps: dict[str, dict[str, float]] = field(default_factory=dict, hash=False)
    energy_per_metre_j: dict[str, dict[str, float]] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        for name in ("speed_mps", "energy_per_metre_j"):
            for terrain, row in getattr(self, name).items():
                for g, v in row.items():
                    if g not in CATALOGUE:
                        raise ValueError(f"MeasuredUtility.{name}[{terrain!r}]: unknown gait "
                                         f"{g!r}")
                    if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                        raise ValueError(f"MeasuredUtility.{name}[{terrain!r}][{g!r}] must be "
                                         f"a positive number, got {v!r}")

    def speed(self, gait: Gait, terrain: str) -> float | None:
        return self.speed_mps.get(terrain, {}).get(gait.name)

    def energy(self, gait: Gait, terrain: str) -> float | None:
        return self.energy_per_metre_j.get(terrain, {}).get(gait.name)

    @property
    def terrains(self) -> list[str]:
        return sorted(set(self.speed_mps) | set(self.energy_per_metre_j))


def measured_gait_map(measured: MeasuredUtility, *, kind: str = "speed", weight: float = 0.5,
                      base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` with each measured terrain mapped to its best measured gait by ``kind``.

    Terrains where no measured gait has a positive utility (e.g. energy per metre without a
    speed source) keep their ``base`` gait.
    """
    out = dict(base or {})
    for terrain in measured.terrains:
        gaits = sorted(set(measured.speed_mps.get(terrain, {}))
                       | set(measured.energy_per_metre_j.get(terrain, {})))
        scored = [(utility(CATALOGUE[g], terrain, kind=kind, weight=weight, table=measured), g)
                  for g in gaits if g in CATALOGUE]
        scored = [(u, g) for u, g in scored if u > 0]
        if scored:
            out[terrain] = max(scored, key=lambda ug: (ug[0], ug[1] == out.get(terrain)))[1]
    return out


def utility(
    gait: Gait,
    terrain: str,
    *,
    kind: str = "speed",
    weight: float = 0.5,
    table: UtilityTable | MeasuredUtility | None = None,
) -> float:
    """Utility of walking ``gait`` on ``terrain`` (higher is better).

    speed: m/s. energy: 1 / (J/m), so the ratio of two utilities is the inverse ratio of
    their energies per metre. tradeoff: ``speed**weight * (1/energy)**(1 - weight)``.

    A swim gait in surf or water has utility 1 (the only way to move there; no table); a
    walking gait there, or a swim gait on land, has 0. A walking gait on a terrain the
    table does not cover also gets 0 (unknown = no reason to prefer it).
    """
    t = table if table is not None else UtilityTable()
    if gait.mode == "swim":
        return 1.0 if terrain in WATER_TERRAINS else 0.0
    if terrain in WATER_TERRAINS:
        return 0.0
    speed = t.speed(gait, terrain)
    energy = t.energy(gait, terrain)
    if kind == "speed":
        return speed if speed is not None else 0.0
    if kind == "energy":
        return 1.0 / energy if energy is not None else 0.0
    if kind == "tradeoff":
        if speed is None or energy is None:
            return 0.0
        return float(speed**weight * (1.0 / energy) ** (1.0 - weight))
    raise ValueError(f"utility kind must be one of ['speed', 'energy', 'tradeoff'], got {kind!r}")


def value_of_switch(new_utility: float, current_utility: float) -> float:
    """Thesis's value of switch: utility of the new gait over the current one.

    ``FORCED_VALUE`` when the current gait cannot move at all and the new one can; 0 when
    neither can.
    """
    if current_utility <= 0.0:
        return FORCED_VALUE if new_utility > 0.0 else 0.0
    return new_utility / current_utility


@dataclass(frozen=True, slots=True)
class SwitchDecision:
    """What ``GaitSwitcher.decide`` concluded."""

    current_gait: str
    chosen_gait: str
    switched: bool
    explanation: DecisionExplanation


_UNITS = {
    "speed": "ground speed (m/s)",
    "energy": "inverse energy per metre (m/J)",
    "tradeoff": "speed^w x (1/energy per metre)^(1-w)",
}


class GaitSwitcher:
    """Value-of-switch rule with a minimum dwell, and its explanations.

    Parameters
    ----------
    gait_map : mapping terrain -> gait name
    utility : {"speed", "energy", "tradeoff"}
    tradeoff_weight : float
    switch_threshold : float
    min_dwell_cycles : int
    table : UtilityTable or MeasuredUtility, optional
        Defaults to the embedded facts.json calibration.
    candidates : sequence of str, optional
        Gaits listed as alternatives; default the map's gaits (plus the current gait).
    allowed : collection of str, optional
        Gaits the rule may switch to (the engine passes the gaits its bank can classify:
        switching into a gait without a classifier would leave the robot unable to tell
        the terrain, so it could never switch back). None = any.
    rule : {"map", "expected"}
        "map" (the thesis's Algorithm 1): the target is ``gait_map[terrain]`` of the
        identified terrain. "expected": the target is the candidate gait with the highest
        expected utility over the identifier's terrain posterior, ``EU(g) = sum_t p(t)
        U(g, t)``, and the value of switch is ``EU(target) / EU(current)`` (see
        ``expected_utilities``). With a certain posterior it is the thesis's value of
        switch towards the fastest (cheapest) gait on the identified terrain; while the
        identifier is unsure (a boundary, a classifier that confuses two terrains) a gait
        that is good on both is kept instead of chasing the arg-max terrain's gait. Walk
        or swim is still the identified terrain's (``_decide_expected``).
    """

    def __init__(
        self,
        gait_map: Mapping[str, str],
        *,
        utility: str = "speed",
        tradeoff_weight: float = 0.5,
        switch_threshold: float = 1.05,
        min_dwell_cycles: int = 2,
        table: UtilityTable | MeasuredUtility | None = None,
        candidates: Sequence[str] | None = None,
        allowed: Collection[str] | None = None,
        rule: str = "map",
    ) -> None:
        if utility not in _UNITS:
            raise ValueError(f"utility must be one of {list(_UNITS)}, got {utility!r}")
        if rule not in DECISION_RULES:
            raise ValueError(f"rule must be one of {list(DECISION_RULES)}, got {rule!r}")
        self.rule = rule
        for terrain, g in gait_map.items():
            if g not in CATALOGUE:
                raise ValueError(
                    f"gait_map[{terrain!r}] = {g!r} is not a catalogue gait; "
                    f"valid gaits: {sorted(CATALOGUE)}"
                )
        self.gait_map = dict(gait_map)
        self.utility = utility
        self.tradeoff_weight = float(tradeoff_weight)
        self.switch_threshold = float(switch_threshold)
        self.min_dwell_cycles = int(min_dwell_cycles)
        self.table: UtilityTable | MeasuredUtility = (
            table if table is not None else UtilityTable())
        names = (
            list(candidates) if candidates is not None else list(dict.fromkeys(gait_map.values()))
        )
        self.candidates: tuple[str, ...] = tuple(names)
        self.allowed: frozenset[str] | None = None if allowed is None else frozenset(allowed)
        self._cache: dict[tuple[str, str], float] = {}

    def utility_of(self, gait: str, terrain: str) -> float:
        """Utility of a catalogue gait on a terrain (cached: decisions are per packet)."""
        key = (gait, terrain)
        u = self._cache.get(key)
        if u is None:
            u = utility(
                CATALOGUE[gait],
                terrain,
                kind=self.utility,
                weight=self.tradeoff_weight,
                table=self.table,
            )
            self._cache[key] = u
        return u

    def rule_text(self) -> str:
        if self.rule == "expected":
            return (
                "switch to the gait g of highest expected utility EU(g) = sum_t p(t) U(g, t) "
                "over the terrain posterior when EU(g) / EU(current) >= "
                f"{self.switch_threshold:g} and >= {self.min_dwell_cycles} leg cycles since "
                f"the last switch; U = {_UNITS[self.utility]}"
                + (f", w = {self.tradeoff_weight:g}" if self.utility == "tradeoff" else "")
            )
        return (
            f"switch to map[terrain] when U(mapped) / U(current) >= {self.switch_threshold:g} "
            f"and >= {self.min_dwell_cycles} leg cycles since the last switch; "
            f"U = {_UNITS[self.utility]}"
            + (f", w = {self.tradeoff_weight:g}" if self.utility == "tradeoff" else "")
        )

    def decide(
        self,
        terrain: str,
        confidence: float,
        *,
        strategy: str,
        packets_used: int,
        current_gait: str,
        cycles_since_switch: int,
        auto: bool = True,
        posteriors: Mapping[str, float] | None = None,
    ) -> SwitchDecision:
        """The gait decision after a terrain estimate.

        Parameters
        ----------
        terrain, confidence, strategy, packets_used
            The terrain estimate (pipeline/identify/window.py ``Identification``).
        current_gait : str
            The gait being walked.
        cycles_since_switch : int
            Leg cycles since the last gait change.
        auto : bool
            False while the operator holds the gait: the rule is evaluated and explained,
            but the gait is kept.
        posteriors : mapping terrain -> probability, optional
            The identifier's belief over terrains (``Identification.posteriors``); used by
            the "expected" rule (without it, or with no mass on any terrain, that rule
            takes ``terrain`` as certain).
        """
        if self.rule == "expected":
            return self._decide_expected(
                terrain, confidence, _belief(posteriors) or {terrain: 1.0}, strategy=strategy,
                packets_used=packets_used, current_gait=current_gait,
                cycles_since_switch=cycles_since_switch, auto=auto)
        u_cur = self.utility_of(current_gait, terrain) if current_gait in CATALOGUE else 0.0
        names = (
            self.candidates if current_gait in self.candidates else (*self.candidates, current_gait)
        )
        alts = []
        for g in names:
            u = self.utility_of(g, terrain) if g in CATALOGUE else 0.0
            alts.append(Alternative(gait=g, utility=u, value=value_of_switch(u, u_cur)))
        alternatives = tuple(alts)
        mapped = self.gait_map.get(terrain)
        switched = False
        wanted = current_gait
        if mapped is None:
            value = 1.0
            reason = f"kept {current_gait}: no gait is mapped for terrain {terrain!r}"
        elif mapped == current_gait:
            value = 1.0
            reason = f"kept {current_gait}: already the mapped gait for {terrain}"
        else:
            value = value_of_switch(self.utility_of(mapped, terrain), u_cur)
            worth = value >= self.switch_threshold
            why = (
                f"{mapped} on {terrain} is {value:.3f}x {current_gait} "
                f"({'>=' if worth else '<'} threshold {self.switch_threshold:g})"
            )
            if value == FORCED_VALUE:
                why = f"{current_gait} cannot move on {terrain}, {mapped} can"
            if worth and (self.allowed is None or mapped in self.allowed):
                wanted = mapped
            if not worth:
                reason = f"kept {current_gait}: {why}"
            elif self.allowed is not None and mapped not in self.allowed:
                reason = (
                    f"kept {current_gait}: would switch to {mapped} ({why}), but there is "
                    f"no trained classifier for {mapped}, so the terrain could not be "
                    "told after the switch"
                )
            else:
                switched, reason = self._gate(current_gait, mapped, why, auto=auto,
                                              cycles_since_switch=cycles_since_switch)
        chosen = mapped if switched and mapped is not None else current_gait
        return self._decision(current_gait, chosen, switched, terrain=terrain,
                              confidence=confidence, strategy=strategy,
                              packets_used=packets_used, value=value,
                              alternatives=alternatives, reason=reason, wanted=wanted)

    def _decision(self, current_gait: str, chosen: str, switched: bool, *, terrain: str,
                  confidence: float, strategy: str, packets_used: int, value: float,
                  alternatives: tuple[Alternative, ...], reason: str, wanted: str | None,
                  rule: str | None = None) -> SwitchDecision:
        """The decision and its explanation, as every rule words them (the rule text, the
        utility and the threshold are the switcher's)."""
        return SwitchDecision(
            current_gait=current_gait,
            chosen_gait=chosen,
            switched=switched,
            explanation=DecisionExplanation(
                terrain=terrain,
                confidence=float(confidence),
                strategy=strategy,
                packets_used=int(packets_used),
                rule=self.rule_text() if rule is None else rule,
                utility=self.utility,
                value=float(value),
                threshold=self.switch_threshold,
                alternatives=alternatives,
                reason=reason,
                wanted_gait=wanted,
            ),
        )

    def _gate(self, current_gait: str, target: str, why: str, *, auto: bool,
              cycles_since_switch: int) -> tuple[bool, str]:
        """A switch worth making, past the last two checks both rules share: the operator
        holding the gait, and the dwell since the last switch -> (switched, reason)."""
        if not auto:
            return False, (f"kept {current_gait} (operator holds the gait): auto would switch "
                           f"to {target}: {why}")
        if cycles_since_switch < self.min_dwell_cycles:
            return False, (f"kept {current_gait}: would switch to {target} ({why}), but only "
                           f"{cycles_since_switch} of {self.min_dwell_cycles} dwell cycles "
                           "since the last switch")
        return True, f"switched {current_gait} -> {target}: {why}"

    def expected_utilities(self, belief: Mapping[str, float],
                           gaits: Sequence[str]) -> dict[str, float]:
        """``EU(g) = sum_t p(t) U(g, t)`` for each of ``gaits`` (catalogue names; others 0).

        ``belief`` maps terrain -> probability (summing to 1); a terrain the table does not
        know contributes 0 for every walking gait, as in ``utility``.
        """
        return {g: float(sum(p * self.utility_of(g, t) for t, p in belief.items()))
                if g in CATALOGUE else 0.0 for g in gaits}

    def _decide_expected(
        self,
        terrain: str,
        confidence: float,
        belief: dict[str, float],
        *,
        strategy: str,
        packets_used: int,
        current_gait: str,
        cycles_since_switch: int,
        auto: bool,
    ) -> SwitchDecision:
        """The "expected" rule: switch to the gait of highest expected utility.

        The mode (walk or swim) is the identified terrain's, as in the "map" rule: a swim
        gait's utility (1 where it is the only way to move) is not on the scale of a walking
        gait's speed or inverse energy, so the two cannot be traded in one expectation.
        Within the mode, ``belief`` is conditioned on that mode's terrains.
        """
        names = (
            self.candidates if current_gait in self.candidates else (*self.candidates, current_gait)
        )
        water = terrain in WATER_TERRAINS
        cond = {t: p for t, p in belief.items() if (t in WATER_TERRAINS) == water}
        mass = sum(cond.values())
        belief = {t: p / mass for t, p in cond.items()} if mass > 0.0 else {terrain: 1.0}
        eu = self.expected_utilities(belief, names)
        u_cur = eu.get(current_gait, 0.0)
        alternatives = tuple(Alternative(gait=g, utility=u, value=value_of_switch(u, u_cur))
                             for g, u in eu.items())
        # Only gaits the bank can classify are targets; ties keep the current gait, then go
        # to the identified terrain's mapped gait (the thesis's choice), then to map order.
        mapped = self.gait_map.get(terrain)
        targets = [g for g in names if g in CATALOGUE
                   and (self.allowed is None or g in self.allowed or g == current_gait)]
        best = max(targets, key=lambda g: (eu[g], g == current_gait, g == mapped),
                   default=current_gait)
        # Most probable first, ties by name: not by the posterior's key order (a flat belief
        # over surf and water ties exactly), so the text is the same whatever order the
        # terrains came in.
        top = ", ".join(f"{t} {p:.2f}" for t, p in sorted(
            belief.items(), key=lambda tp: (-tp[1], tp[0]))[:3] if p >= 0.005)
        switched = False
        wanted = current_gait
        if best == current_gait or eu[best] <= 0.0:
            value = 1.0
            reason = (f"kept {current_gait}: the best gait in expectation over the terrain "
                      f"posterior ({top}), EU {u_cur:.3g}")
        else:
            value = value_of_switch(eu[best], u_cur)
            worth = value >= self.switch_threshold
            why = (f"{best} is {value:.3f}x {current_gait} in expected utility over the "
                   f"terrain posterior ({top}) ({'>=' if worth else '<'} threshold "
                   f"{self.switch_threshold:g})")
            if value == FORCED_VALUE:
                why = (f"{current_gait} cannot move on the likely terrains ({top}), "
                       f"{best} can")
            if not worth:
                reason = f"kept {current_gait}: {why}"
            else:
                wanted = best
                switched, reason = self._gate(current_gait, best, why, auto=auto,
                                              cycles_since_switch=cycles_since_switch)
        return self._decision(current_gait, best if switched else current_gait, switched,
                              terrain=terrain, confidence=confidence, strategy=strategy,
                              packets_used=packets_used, value=value,
                              alternatives=alternatives, reason=reason, wanted=wanted)

    def decide_unknown(
        self,
        why: str,
        *,
        nearest: str,
        confidence: float,
        strategy: str,
        packets_used: int,
        current_gait: str,
        cycles_since_switch: int,
        auto: bool = True,
        safe_gait: str = "",
        posteriors: Mapping[str, float] | None = None,
    ) -> SwitchDecision:
        """The gait decision on unknown terrain: hold the gait, or walk ``safe_gait``, under
        either rule: the classifiers' names are not acted on (issue 10 sec. 3). (The
        "expected" rule walked the best gait over a flat belief here while the test called
        the rougher world's known ground unknown; with the stretch test it does not, and
        holding is as good on the robustness runs: backend/experiments/robustness.py.)

        Except where the gait walked cannot move at all on the nearest trained terrain
        (swimming where the classifiers name land, walking where they name surf or water):
        holding it would leave the robot standing on ground it does not know, so walk or
        swim follows the nearest terrain, by the usual rule (``decide``).

        Parameters
        ----------
        why : str
            What the unknown-terrain test saw (e.g. "3 of the last 3 packets fit no trained
            terrain (score 9.1 > threshold 3.2)").
        nearest, confidence
            The terrain the classifiers would have named, and its confidence: shown, not used.
        safe_gait : str
            A catalogue gait to walk on unknown terrain; "" holds the current gait.
        """
        if current_gait in CATALOGUE and self.utility_of(current_gait, nearest) <= 0.0:
            dec = self.decide(nearest, confidence, strategy=strategy, packets_used=packets_used,
                              current_gait=current_gait, cycles_since_switch=cycles_since_switch,
                              auto=auto, posteriors=posteriors)
            if dec.explanation.value == FORCED_VALUE:
                reason = (f"unknown terrain: {why}; but {current_gait} cannot move on {nearest}, "
                          f"the nearest trained terrain ({confidence:.2f}), so walk or swim "
                          f"follows it: {dec.explanation.reason}")
                return replace(dec, explanation=replace(dec.explanation, reason=reason))
        said = f"the classifiers would say {nearest} ({confidence:.2f}), not trusted"
        switched = False
        wanted = current_gait
        if not safe_gait or safe_gait == current_gait:
            reason = (f"kept {current_gait}: unknown terrain: {why}; {said}"
                      + (f"; {safe_gait} is the safe gait" if safe_gait else ""))
        else:
            if self.allowed is None or safe_gait in self.allowed:
                wanted = safe_gait
            if self.allowed is not None and safe_gait not in self.allowed:
                reason = (f"kept {current_gait}: unknown terrain: {why}; the safe gait "
                          f"{safe_gait} has no trained classifier; {said}")
            elif not auto:
                reason = (f"kept {current_gait} (operator holds the gait): unknown terrain: "
                          f"{why}; auto would walk the safe gait {safe_gait}; {said}")
            elif cycles_since_switch < self.min_dwell_cycles:
                reason = (f"kept {current_gait}: unknown terrain: {why}; would walk the safe "
                          f"gait {safe_gait}, but only {cycles_since_switch} of "
                          f"{self.min_dwell_cycles} dwell cycles since the last switch")
            else:
                switched = True
                reason = (f"switched {current_gait} -> {safe_gait} (safe gait): unknown "
                          f"terrain: {why}")
        rule = self.rule_text() + "; on unknown terrain: " + (
            f"walk the safe gait {safe_gait}" if safe_gait else "hold the gait")
        return self._decision(current_gait, safe_gait if switched else current_gait,
                              switched, terrain=UNKNOWN_TERRAIN, confidence=confidence,
                              strategy=strategy, packets_used=packets_used, value=1.0,
                              alternatives=(), reason=reason, wanted=wanted, rule=rule)
