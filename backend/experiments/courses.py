"""Beyond the thesis: closed-loop runs over the ``beach`` and ``patchwork`` courses.

Each run drives the stepwise simulator and, for the adaptive runs, a ``GaitAdaptation``
engine that classifies every leg cycle and commands the gait back into the simulator (a
decision applies from the next chunk of ``CHUNK_FRAMES`` frames, 0.1 s). Compared on the
same course and seed:

- ``fixed <gait>``: one walking gait all the way. Where only swimming moves the robot (surf,
  deep water) it swims, switched on the true terrain as the operator does by hand in the
  thesis (sec. 4.1), so a fixed gait can finish a course with water at all.
- ``thesis``: the engine with the thesis's rule (maximum appearance over DPs = 3 packets,
  then Table 5-1's map and the value of switch: ``decision="map"``).
- ``ours``: the engine with the Bayesian terrain filter and the expected-utility decision
  (``PipelineConfig(decision=OURS_DECISION)``, the rest defaults): the gait of highest
  expected utility over the filter's terrain posterior, so the fastest (cheapest) gait on
  the identified terrain once the filter is sure, and no switch on a near-tie.
- ``oracle``: knows the true terrain at every chunk and walks the best gait on it by the
  utility (ground speed).

The adaptive runs and the oracle are repeated for every utility of the value of switch
(``UTILITIES``): ``thesis``, ``ours``, ``oracle`` optimise speed (the default), ``thesis
energy``, ``ours energy``, ``oracle energy`` energy per metre, and ``... tradeoff`` the
weighted trade-off. Each adaptive run is compared with the oracle of its own utility.

Both engines share one classifier bank trained on the project's simulated training set
(``backend.models.training_sets.simulated_training_runs``, other seeds), labels used only for
naming.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.experiments.tables import Table
from backend.models.training_sets import simulated_training_runs
from backend.sim.courses import Course, get_course
from backend.sim.simulate import Simulator
from pipeline.adapt import GaitSwitcher
from pipeline.config import PipelineConfig, best_gait_map
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision
from pipeline.frames import FRAME_PERIOD_NS
from pipeline.gaits import CATALOGUE

COURSES: tuple[str, ...] = ("beach", "patchwork")
TRAIN_SEED_OFFSET = 7919  # training walks never share a seed with the scored course
CHUNK_FRAMES = 5  # a decision applies from the next chunk: 0.1 s, well below a leg cycle
DT_S = FRAME_PERIOD_NS / 1e9
WATER = frozenset({"surf", "water"})
UTILITIES: tuple[str, ...] = ("speed", "energy", "tradeoff")
# Our engine's decision rule (PipelineConfig.decision). The thesis's run keeps "map".
OURS_DECISION = "expected"


def run_name(method: str, utility: str) -> str:
    """Row name of an adaptive or oracle run: ``"ours"`` (speed), ``"ours energy"``, ..."""
    return method if utility == "speed" else f"{method} {utility}"


@dataclass(frozen=True, slots=True)
class RunResult:
    """One closed-loop run: time and energy to cover the course (None if not finished)."""

    run: str
    finished: bool
    time_s: float | None
    energy_j: float | None
    distance_m: float
    switches: int
    wrong_gait_fraction: float  # frames off the rule's gait on the true terrain
    off_oracle_fraction: float  # frames off the oracle's (best) gait of the run's utility
    median_latency_cycles: float | None  # leg cycles from a terrain change to its gait


def _course(name: str, *, seed: int, quick: bool) -> Course:
    """The course; ``quick`` keeps the terrain sequence and halves every patch (beach) or
    walks fewer patches (patchwork)."""

    if name == "patchwork":
        return get_course("patchwork", seed=seed, transition_cycles=20,
                          n_patches=8 if quick else 20)
    course = get_course(name, seed=seed)
    if not quick:
        return course
    turn = None if course.turn_at_m is None else course.turn_at_m / 2
    return Course(name=course.name, patches=tuple((t, ln / 2) for t, ln in course.patches),
                  turn_at_m=turn)


def _gait_map() -> dict[str, str]:

    return dict(PipelineConfig().gait_map)


class OraclePolicy:
    """The oracle of one utility: on the true terrain, the best gait by that utility.

    Candidates are Table 5-1's gaits A-D (swim in surf and water); the utility is the one the
    engine's value of switch uses (``pipeline.adapt.utility``, the simulator calibration),
    so the oracle is what the adaptive rule could at best do if it knew the terrain
    (``pipeline.config.best_gait_map``; ties go to Table 5-1's gait). A terrain the map does
    not know keeps the current gait.
    """

    def __init__(self, utility: str = "speed") -> None:

        self.utility = utility
        self._best = best_gait_map(utility, PipelineConfig().tradeoff_weight)

    def gait(self, terrain: str, current: str) -> str:
        """The gait the oracle walks on ``terrain`` (``current`` if nothing is known)."""
        return self._best.get(terrain, current)


def train_engine(*, seed: int, quick: bool) -> GaitAdaptation:
    """An engine trained on the project's simulated training set (``backend.models.training_sets``).

    The walks (patchworks of the four thesis terrains per walking gait, a wade into the sea,
    a swim ashore) use seeds offset from the evaluation's, so no training walk is the course
    being scored; true terrains only name the clusters.
    """

    runs = simulated_training_runs(seed=seed + TRAIN_SEED_OFFSET,
                                   n_patches=6 if quick else None)
    return GaitAdaptation.train(runs, random_state=seed)


def _engine(trained: GaitAdaptation, strategy: str, initial_gait: str, *,
            utility: str = "speed", decision: str = "map") -> GaitAdaptation:
    """An engine with ``trained``'s bank and trust, the given terrain strategy, decision
    rule (``PipelineConfig.decision``) and value-of-switch utility (the rest
    ``PipelineConfig`` defaults)."""

    cfg = PipelineConfig(strategy=strategy, utility=utility, decision=decision)
    return GaitAdaptation(trained.bank, cfg, initial_gait=initial_gait,
                          trust=trained.trust)


def closed_loop(course: Course, run: str, *, seed: int, initial_gait: str = "A",
                engine: GaitAdaptation | None = None, max_time_s: float = 1800.0,
                utility: str = "speed", noise_scale: float = 1.0,
                irregularity_scale: float = 1.0,
                trace: list[tuple[float, float, str, str, float]] | None = None) -> RunResult:
    """Drive one run over ``course`` until its end (or ``max_time_s`` of simulated time).

    Parameters
    ----------
    run : str
        ``"fixed <gait>"``, ``"oracle"`` (or ``"oracle <utility>"``), or an adaptive run's
        name (then ``engine`` is the ``GaitAdaptation`` that commands the gait).
    utility : {"speed", "energy", "tradeoff"}
        The oracle's utility (``OraclePolicy``); also the reference of
        ``wrong_gait_fraction`` and ``median_latency_cycles`` (the gait that oracle walks on
        the true terrain), so a run is judged against the oracle of its own utility.
    noise_scale, irregularity_scale : float
        The simulator's robustness knobs (``Simulator``; 1 = nominal).
    trace : list, optional
        If given, one ``(time_s, x_m, true terrain, gait walked, energy_j)`` tuple per chunk
        (its last frame; time and energy since the start) is appended: where a run spends
        its time and energy, patch by patch.
    """

    if utility not in UTILITIES:
        raise ValueError(f"utility must be one of {list(UTILITIES)}, got {utility!r}")
    oracle = OraclePolicy(utility)
    is_oracle = run == "oracle" or run.startswith("oracle ")
    # What the run should walk if its identification were perfect: the oracle walks its own
    # policy; the others the switching rule of their utility fed the true terrain.
    reference: OraclePolicy | RuleReference = (
        oracle if is_oracle else RuleReference(
            utility, initial_gait=initial_gait,
            decision=engine.config.decision if engine is not None else "map"))
    length = float(course.length_m)
    fixed = run.removeprefix("fixed ") if run.startswith("fixed ") else None
    sim = Simulator(course, fixed or initial_gait, seed=seed, noise_scale=noise_scale,
                    irregularity_scale=irregularity_scale)
    energy, frames, switches, wrong, off = 0.0, 0, 0, 0, 0
    max_frames = int(max_time_s / DT_S)
    x = 0.0
    lat = _LatencyMeter()
    while frames < max_frames:
        fb, tb = sim.advance(CHUNK_FRAMES)
        energy += float(np.sum(fb.battery_v * fb.battery_a)) * DT_S
        frames += len(fb)
        terrain = str(tb.terrain[-1])
        walked = tb.gait.tolist()
        # In frame order: the rule reference has state (the gait it walks).
        refs = [reference.gait(str(t), g) for t, g in zip(tb.terrain, walked, strict=True)]
        best = [oracle.gait(str(t), g) for t, g in zip(tb.terrain, walked, strict=True)]
        wrong += sum(g != r for g, r in zip(walked, refs, strict=True))
        off += sum(g != b for g, b in zip(walked, best, strict=True))
        lat.feed(refs, walked)
        x = float(tb.x_m[-1])
        if trace is not None:
            trace.append((frames * DT_S, x, terrain, walked[-1], energy))
        if x >= length:
            break
        new: str | None = None
        if fixed is not None:
            new = "swim" if terrain in WATER else fixed
        elif is_oracle:
            new = best[-1]
        elif engine is not None:
            for ev in engine.step_block(fb, walked):
                if isinstance(ev, GaitDecision) and ev.switched:
                    new = ev.chosen_gait
        if new is not None and new != sim.gait.name:
            sim.command_gait(new)
            switches += 1
            if engine is not None and fixed is None and not is_oracle:
                engine.set_gait(new, source="command")
    done = x >= length
    return RunResult(run=run, finished=done, time_s=frames * DT_S if done else None,
                     energy_j=energy if done else None, distance_m=x, switches=switches,
                     wrong_gait_fraction=wrong / max(frames, 1),
                     off_oracle_fraction=off / max(frames, 1),
                     median_latency_cycles=lat.median() if fixed is None else None)


class RuleReference:
    """The switching rule of one utility fed the true terrain: what an adaptive run would
    walk if it identified every terrain at once and without error.

    On each change of the true terrain it applies ``pipeline.adapt.GaitSwitcher`` (Table
    5-1's map, the value of switch with that utility and ``PipelineConfig``'s threshold;
    with ``decision="expected"`` the fastest or cheapest gait on the terrain) to the gait it
    walks, so it keeps a gait the rule would keep (e.g. B on concrete under the
    speed utility, where A is slower). Against it, ``wrong_gait_fraction`` and the switch
    latency measure identification only; against ``OraclePolicy`` (``off_oracle_fraction``)
    they would also count what the map itself gives away.
    """

    def __init__(self, utility: str = "speed", *, initial_gait: str = "A",
                 decision: str = "map") -> None:

        cfg = PipelineConfig(utility=utility, decision=decision)
        self._switcher = GaitSwitcher(cfg.gait_map, utility=utility,
                                      tradeoff_weight=cfg.tradeoff_weight,
                                      switch_threshold=cfg.switch_threshold,
                                      min_dwell_cycles=0, rule=cfg.decision)
        self._gait = initial_gait
        self._terrain: str | None = None

    def gait(self, terrain: str, current: str) -> str:
        """The reference gait on ``terrain``; call in time order (``current`` is unused)."""
        if terrain != self._terrain:
            self._terrain = terrain
            self._gait = self._switcher.decide(
                terrain, 1.0, strategy="truth", packets_used=0, current_gait=self._gait,
                cycles_since_switch=1 << 30).chosen_gait
        return self._gait


class _LatencyMeter:
    """Leg cycles walked from each change of the reference gait (``RuleReference``, or the
    oracle's own for an oracle run) until the robot walks it.

    A change whose gait is never reached before the next change counts its full length
    (censored), so a method that misses patches is not flattered.
    """

    def __init__(self) -> None:

        self._fc = {name: g.fc_hz for name, g in CATALOGUE.items()}
        self._want: str | None = None
        self._open = False
        self._cycles = 0.0
        self.samples: list[float] = []

    def feed(self, wanted: list[str], gaits: list[str]) -> None:
        """One chunk: the reference gait and the walked gait of each frame."""
        for want, gait in zip(wanted, gaits, strict=True):
            if want != self._want:
                if self._open:
                    self.samples.append(self._cycles)
                self._open = self._want is not None and gait != want
                self._want, self._cycles = want, 0.0
            self._cycles += self._fc.get(gait, 0.0) * DT_S
            if self._open and gait == want:
                self.samples.append(self._cycles)
                self._open = False

    def median(self) -> float | None:
        return float(np.median(self.samples)) if self.samples else None


def course_comparison(name: str, *, seed: int = 0, quick: bool = False,
                      utilities: tuple[str, ...] = UTILITIES) -> Table:
    """Time and energy over course ``name`` of every fixed gait and, for each utility in
    ``utilities``, the thesis's rule, ours and that utility's oracle (same course, seed).

    Returns
    -------
    Table ``course_<name>``: one row per run with run, utility (the utility the run
    optimises; None for fixed gaits), finished, time_s, energy_j (None if not finished),
    distance_m, switches, wrong_gait_fraction (frames off the gait the switching rule of its
    utility would walk knowing the true terrain, ``RuleReference``; fixed gaits against the
    speed rule; an oracle against itself), off_oracle_fraction (frames off the oracle's
    gait of its utility), median_latency_cycles (from a change of the reference gait until
    the robot walks it),
    time_vs_oracle, energy_vs_oracle (against the oracle of the row's utility; fixed gaits
    against the speed oracle). meta: vs_oracle (adaptive run -> time and energy ratios to
    its own oracle; keys ``thesis``, ``ours`` for speed and e.g. ``ours energy``),
    best_fixed (fastest fixed gait), most_frugal_fixed (least energy), utilities.
    """
    if name not in COURSES:
        raise ValueError(f"unknown course {name!r}; valid: {list(COURSES)}")
    bad = [u for u in utilities if u not in UTILITIES]
    if bad or not utilities:
        raise ValueError(f"utilities must be a non-empty subset of {list(UTILITIES)}, "
                         f"got {list(utilities)}")
    course = _course(name, seed=seed, quick=quick)
    terrains = tuple(dict.fromkeys(t for t, _ in course.patches))
    trained = train_engine(seed=seed, quick=quick)
    gmap = _gait_map()
    walking = sorted({gmap[t] for t in terrains if t in gmap and t not in WATER})
    first = gmap.get(terrains[0], "A")
    results = [closed_loop(course, f"fixed {g}", seed=seed) for g in walking]
    row_utility: list[str | None] = [None] * len(results)
    for u in utilities:
        for strategy, method, decision in (("max_appearance", "thesis", "map"),
                                           ("bayes", "ours", OURS_DECISION)):
            results.append(closed_loop(course, run_name(method, u), seed=seed,
                                       initial_gait=first, utility=u,
                                       engine=_engine(trained, strategy, first, utility=u,
                                                      decision=decision)))
            row_utility.append(u)
        results.append(closed_loop(course, run_name("oracle", u), seed=seed,
                                   initial_gait=first, utility=u))
        row_utility.append(u)
    cols: dict[str, list[object]] = {"run": [r.run for r in results],
                                    "utility": list[object](row_utility)}
    cols.update({k: [getattr(r, k) for r in results] for k in (
        "finished", "time_s", "energy_j", "distance_m", "switches",
        "wrong_gait_fraction", "off_oracle_fraction", "median_latency_cycles")})
    by = {r.run: r for r in results}
    refs = [by[run_name("oracle", u or "speed")] if run_name("oracle", u or "speed") in by
            else None for u in row_utility]
    for key, attr in (("time_vs_oracle", "time_s"), ("energy_vs_oracle", "energy_j")):
        vals: list[object] = []
        for r, ref in zip(results, refs, strict=True):
            v, rv = getattr(r, attr), None if ref is None else getattr(ref, attr)
            vals.append(None if v is None or not rv else v / rv)
        cols[key] = vals
    t = Table(f"course_{name}", cols, {"seed": seed, "course_length_m": course.length_m,
                                       "terrains": list(terrains), "chunk_frames": CHUNK_FRAMES,
                                       "utilities": list(utilities)})
    fixed_done = [r for r in results if r.run.startswith("fixed ") and r.finished]
    best_fixed = min(fixed_done, key=lambda r: r.time_s or math.inf) if fixed_done else None
    frugal = min(fixed_done, key=lambda r: r.energy_j or math.inf) if fixed_done else None
    ratios = {}
    for u in utilities:
        oracle = by[run_name("oracle", u)]
        for m in ("thesis", "ours"):
            r = by[run_name(m, u)]
            if r.finished and oracle.finished:
                ratios[r.run] = {"time": r.time_s / oracle.time_s,  # type: ignore[operator]
                                 "energy": r.energy_j / oracle.energy_j}  # type: ignore[operator]
    oracle_gaits = {u: {tr: OraclePolicy(u).gait(tr, first) for tr in terrains}
                    for u in utilities}
    t.meta.update({"vs_oracle": ratios,
                   "best_fixed": best_fixed.run if best_fixed else None,
                   "most_frugal_fixed": frugal.run if frugal else None,
                   "oracle_gaits": oracle_gaits,
                   "notes": "Fixed gaits swim in surf and deep water (switched on the true "
                            "terrain, as the thesis's operator did by hand); elsewhere they "
                            "keep their gait. Adaptive runs start in the gait of the first "
                            "patch. Column utility: what the value of switch of the row "
                            "optimises (speed = ground speed, energy = energy per metre, "
                            "tradeoff = speed^w (1/energy per metre)^(1-w), w = 0.5); each "
                            "oracle knows the true terrain and walks the best gait on it by "
                            "its utility, and each adaptive row is compared with the oracle "
                            "of its own utility (fixed gaits with the speed oracle). "
                            "wrong_gait_fraction and the latency compare each run with its "
                            "switching rule fed the true terrain (identification errors "
                            "only); off_oracle_fraction with its oracle's gait. "
                            "Oracle gaits per terrain: " + "; ".join(
                                f"{u}: " + ", ".join(f"{tr} {g}" for tr, g in m.items())
                                for u, m in oracle_gaits.items()) + "."})
    return t
