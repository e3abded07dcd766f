"""Beyond the thesis: closed-loop runs over the ``beach`` and ``patchwork`` courses.

Each run drives the stepwise simulator and, for the adaptive runs, a ``GaitAdaptation``
engine that classifies every leg cycle and commands the gait back into the simulator (a
decision applies from the next chunk of ``CHUNK_FRAMES`` frames, 0.1 s). Compared on the
same course and seed:

- ``fixed <gait>``: one walking gait all the way. Where only swimming moves the robot (surf,
  deep water) it swims, switched on the true terrain as the operator does by hand in the
  thesis (sec. 4.1), so a fixed gait can finish a course with water at all.
- ``thesis``: the engine with the thesis's rule (maximum appearance over DPs = 3 packets).
- ``ours``: the engine with the Bayesian terrain filter (``PipelineConfig`` defaults).
- ``oracle``: knows the true terrain at every chunk and walks its mapped gait.

Both engines share one classifier bank trained on the project's simulated training set
(``backend.training.simulated_training_runs``, other seeds), labels used only for naming.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.experiments.tables import Table
from backend.sim.courses import Course
from pipeline.engine import GaitAdaptation
from pipeline.frames import FRAME_PERIOD_NS

COURSES: tuple[str, ...] = ("beach", "patchwork")
TRAIN_SEED_OFFSET = 7919  # training walks never share a seed with the scored course
CHUNK_FRAMES = 5  # a decision applies from the next chunk: 0.1 s, well below a leg cycle
DT_S = FRAME_PERIOD_NS / 1e9
WATER = frozenset({"surf", "water"})


@dataclass(frozen=True, slots=True)
class RunResult:
    """One closed-loop run: time and energy to cover the course (None if not finished)."""

    run: str
    finished: bool
    time_s: float | None
    energy_j: float | None
    distance_m: float
    switches: int
    wrong_gait_fraction: float  # fraction of frames not on the oracle's gait
    median_latency_cycles: float | None  # leg cycles from a terrain change to its gait


def _course(name: str, *, seed: int, quick: bool) -> Course:
    """The course; ``quick`` keeps the terrain sequence and halves every patch (beach) or
    walks fewer patches (patchwork)."""
    from backend.sim.courses import get_course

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
    from pipeline.config import PipelineConfig

    return dict(PipelineConfig().gait_map)


def train_engine(*, seed: int, quick: bool) -> GaitAdaptation:
    """An engine trained on the project's simulated training set (``backend.training``).

    The walks (patchworks of the four thesis terrains per walking gait, a wade into the sea,
    a swim ashore) use seeds offset from the evaluation's, so no training walk is the course
    being scored; true terrains only name the clusters.
    """
    from backend.training import simulated_training_runs

    runs = simulated_training_runs(seed=seed + TRAIN_SEED_OFFSET,
                                   n_patches=6 if quick else None)
    return GaitAdaptation.train(runs, random_state=seed)


def _engine(trained: GaitAdaptation, strategy: str, initial_gait: str) -> GaitAdaptation:
    """An engine with ``trained``'s bank and calibration and the given decision strategy."""
    from pipeline.config import PipelineConfig

    cfg = PipelineConfig(strategy=strategy)
    return GaitAdaptation(trained.bank, cfg, initial_gait=initial_gait,
                          calibration=trained.calibration)


def closed_loop(course: Course, run: str, *, seed: int, initial_gait: str = "A",
                engine: GaitAdaptation | None = None, max_time_s: float = 1800.0
                ) -> RunResult:
    """Drive one run over ``course`` until its end (or ``max_time_s`` of simulated time).

    Parameters
    ----------
    run : str
        ``"fixed <gait>"``, ``"oracle"``, or an adaptive run's name (then ``engine`` is the
        ``GaitAdaptation`` that commands the gait).
    """
    from backend.sim.simulate import Simulator
    from pipeline.events import GaitDecision

    gmap = _gait_map()
    length = float(course.length_m)
    fixed = run.removeprefix("fixed ") if run.startswith("fixed ") else None
    sim = Simulator(course, fixed or initial_gait, seed=seed)
    energy, frames, switches, wrong = 0.0, 0, 0, 0
    max_frames = int(max_time_s / DT_S)
    x = 0.0
    lat = _LatencyMeter(gmap)
    while frames < max_frames:
        fb, tb = sim.advance(CHUNK_FRAMES)
        energy += float(np.sum(fb.battery_v * fb.battery_a)) * DT_S
        frames += len(fb)
        terrain = str(tb.terrain[-1])
        want = gmap.get(terrain, sim.gait.name)
        wrong += int(sum(g != gmap.get(str(t), g) for t, g in zip(tb.terrain, tb.gait,
                                                                  strict=True)))
        lat.feed(tb.terrain.tolist(), tb.gait.tolist())
        x = float(tb.x_m[-1])
        if x >= length:
            break
        new: str | None = None
        if fixed is not None:
            new = "swim" if terrain in WATER else fixed
        elif run == "oracle":
            new = want
        elif engine is not None:
            for ev in engine.step_block(fb, tb.gait.tolist()):
                if isinstance(ev, GaitDecision) and ev.switched:
                    new = ev.chosen_gait
        if new is not None and new != sim.gait.name:
            sim.command_gait(new)
            switches += 1
            if engine is not None and fixed is None and run != "oracle":
                engine.set_gait(new, source="command")
    done = x >= length
    return RunResult(run=run, finished=done, time_s=frames * DT_S if done else None,
                     energy_j=energy if done else None, distance_m=x, switches=switches,
                     wrong_gait_fraction=wrong / max(frames, 1),
                     median_latency_cycles=lat.median() if fixed is None else None)


class _LatencyMeter:
    """Leg cycles walked from each change of the wanted gait until the robot walks it.

    A change whose gait is never reached before the next change counts its full length
    (censored), so a method that misses patches is not flattered.
    """

    def __init__(self, gait_map: dict[str, str]) -> None:
        from pipeline.gaits import CATALOGUE

        self._map = gait_map
        self._fc = {name: g.fc_hz for name, g in CATALOGUE.items()}
        self._want: str | None = None
        self._open = False
        self._cycles = 0.0
        self.samples: list[float] = []

    def feed(self, terrains: list[str], gaits: list[str]) -> None:
        for terrain, gait in zip(terrains, gaits, strict=True):
            want = self._map.get(terrain, gait)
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


def course_comparison(name: str, *, seed: int = 0, quick: bool = False) -> Table:
    """Time and energy over course ``name`` of every fixed gait, the thesis's rule, ours and
    the oracle (same course, same seed).

    Returns
    -------
    Table ``course_<name>``: one row per run with run, finished, time_s, energy_j (None if
    not finished), distance_m, switches, wrong_gait_fraction (frames off the mapped gait of
    the true terrain), median_latency_cycles, time_vs_oracle, energy_vs_oracle. meta:
    vs_oracle (adaptive run -> time and energy ratios), best_fixed (fastest fixed gait).
    """
    if name not in COURSES:
        raise ValueError(f"unknown course {name!r}; valid: {list(COURSES)}")
    course = _course(name, seed=seed, quick=quick)
    terrains = tuple(dict.fromkeys(t for t, _ in course.patches))
    trained = train_engine(seed=seed, quick=quick)
    gmap = _gait_map()
    walking = sorted({gmap[t] for t in terrains if t in gmap and t not in WATER})
    first = gmap.get(terrains[0], "A")
    results = [closed_loop(course, f"fixed {g}", seed=seed) for g in walking]
    for strategy, label in (("max_appearance", "thesis"), ("bayes", "ours")):
        results.append(closed_loop(course, label, seed=seed, initial_gait=first,
                                   engine=_engine(trained, strategy, first)))
    results.append(closed_loop(course, "oracle", seed=seed, initial_gait=first))
    cols: dict[str, list[object]] = {k: [getattr(r, k) for r in results] for k in (
        "run", "finished", "time_s", "energy_j", "distance_m", "switches",
        "wrong_gait_fraction", "median_latency_cycles")}
    oracle_run = results[-1]
    for key, attr in (("time_vs_oracle", "time_s"), ("energy_vs_oracle", "energy_j")):
        ref = getattr(oracle_run, attr)
        cols[key] = [None if getattr(r, attr) is None or not ref else getattr(r, attr) / ref
                     for r in results]
    t = Table(f"course_{name}", cols, {"seed": seed, "course_length_m": course.length_m,
                                       "terrains": list(terrains), "chunk_frames": CHUNK_FRAMES})
    by = {r.run: r for r in results}
    oracle = by["oracle"]
    fixed_done = [r for r in results if r.run.startswith("fixed ") and r.finished]
    best_fixed = min(fixed_done, key=lambda r: r.time_s or math.inf) if fixed_done else None
    ratios = {}
    for m in ("thesis", "ours"):
        r = by[m]
        if r.finished and oracle.finished:
            ratios[m] = {"time": r.time_s / oracle.time_s,  # type: ignore[operator]
                         "energy": r.energy_j / oracle.energy_j}  # type: ignore[operator]
    t.meta.update({"vs_oracle": ratios,
                   "best_fixed": best_fixed.run if best_fixed else None,
                   "notes": "Fixed gaits swim in surf and deep water (switched on the true "
                            "terrain, as the thesis's operator did by hand); elsewhere they "
                            "keep their gait. Adaptive runs start in the gait of the first "
                            "patch."})
    return t
