"""All experiments in one place: which to run, at which sizes, and the headline numbers.

``run_tables`` runs experiments (each a function returning a ``Table``) with an optional
rich progress bar; ``headline`` turns their tables into the numbers ``gaitwise experiments``
prints under fixed keys (issue 3 sec. 5).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from backend.experiments import classification as cl
from backend.experiments import courses as co
from backend.experiments import real as re_
from backend.experiments import robot_data as rd
from backend.experiments import semisynthetic as ss
from backend.experiments import speed_energy as si
from backend.experiments import unknown as uk
from backend.experiments.parts import OPTIONAL_PARTS, PARTS, REPORT_PARTS
from backend.experiments.provenance import LEGEND, NOTES, label_headline
from backend.experiments.semisynthetic import errors_by_method
from backend.experiments.tables import Table, to_plain
from backend.experiments.thesis_values import THESIS


@dataclass(frozen=True, slots=True)
class Experiment:
    """One experiment: its id, the part it belongs to and how to run it."""

    key: str
    part: str
    title: str
    run: Callable[[int, bool], Table]  # (seed, quick) -> Table


@dataclass(frozen=True, slots=True)
class RealData:
    """Where the real parts read their per-surface runs (``<folder>/<surface>/*.csv``) and
    by which column map: None is the DogSurf folder (``dogsurf_dir``)."""

    folder: Path | None = None
    columns: str = re_.DEFAULT_COLUMNS


def _semisynthetic() -> list[Experiment]:

    return [
        Experiment("fig_5_8", "semisynthetic", "Fig 5-8 two Gaussians",
                   lambda seed, quick: ss.scatter(seed=seed, n=150 if quick else 300)),
        Experiment("fig_5_9_12", "semisynthetic", "Figs 5-9..5-12 timelines",
                   lambda seed, quick: ss.timelines(seed=seed)),
        Experiment("fig_5_13", "semisynthetic", "Fig 5-13 gait-choice error vs Ts",
                   lambda seed, quick: ss.gait_choice_error(
                       seed=seed, n=300 if quick else 600, repeats=2 if quick else 5)),
        Experiment("fig_5_14", "semisynthetic", "Fig 5-14 error vs distance",
                   lambda seed, quick: ss.error_vs_distance(
                       seed=seed, n_test=400 if quick else 1000, repeats=1 if quick else 3)),
    ]


def _classification() -> list[Experiment]:

    return [
        Experiment("fig_5_4", "classification", "Fig 5-4/5-5 features vs leg angle and fc",
                   lambda seed, quick: cl.angle_profiles(seed=seed, quick=quick)),
        Experiment("fig_5_6", "classification", "Fig 5-6 pairwise accuracy vs fc",
                   lambda seed, quick: cl.pairwise_accuracy(seed=seed, quick=quick)),
        Experiment("fig_5_7", "classification", "Fig 5-7 four terrains at 1.332 Hz",
                   lambda seed, quick: cl.four_terrains(seed=seed, quick=quick)),
    ]


def _robot_data() -> list[Experiment]:

    return [Experiment("fig_5_16_18", "robot_data", "Figs 5-15..5-18 dry sand / grass, kNN",
                       lambda seed, quick: rd.robot_timelines(seed=seed, quick=quick))]


def _courses() -> list[Experiment]:

    return [Experiment(f"course_{name}", "courses", f"{name} course: fixed gaits vs adaptive",
                       (lambda n: lambda seed, quick: co.course_comparison(
                           n, seed=seed, quick=quick))(name))
            for name in co.COURSES]


def _simulator() -> list[Experiment]:

    return [
        Experiment("fig_3_4_5", "simulator", "Figs 3-4/3-5, Table 3-1 speed and J/m vs fc",
                   lambda seed, quick: si.speed_energy(seed=seed, quick=quick)),
        Experiment("fig_4_7_8", "simulator", "Figs 4-7/4-8 RHex vs Ninja legs on tile",
                   lambda seed, quick: si.legs_on_tile(seed=seed, quick=quick)),
        Experiment("fig_4_10", "simulator", "Fig 4-10 sit to stand current",
                   lambda seed, quick: si.sit_to_stand_currents(seed=seed, quick=quick)),
        Experiment("fig_4_12", "simulator", "Fig 4-12 Buehler vs wheel-mode tripod",
                   lambda seed, quick: si.buehler_vs_wheel(seed=seed, quick=quick)),
    ]


def _unknown(data: RealData) -> list[Experiment]:

    return [
        Experiment("unknown_sim", "unknown", "unknown terrain, leave one out (simulator)",
                   lambda seed, quick: uk.simulator_unknown(seed=seed, quick=quick)),
        Experiment("unknown_real", "unknown", "unknown surface, leave one out (real)",
                   lambda seed, quick: uk.real_unknown_or_skip(
                       seed=seed, quick=quick, root=data.folder, columns=data.columns)),
    ]


def _real(data: RealData) -> list[Experiment]:

    return [Experiment("real_switching", "real",
                       "real switching sequences, 5 seeds (real IMU logs)",
                       lambda seed, quick: re_.real_switching(
                           seeds=tuple(range(seed, seed + 5)), folder=data.folder,
                           columns=data.columns, max_windows=400 if quick else None))]


_BUILDERS: dict[str, Callable[[], list[Experiment]]] = {
    "semisynthetic": _semisynthetic, "classification": _classification,
    "robot_data": _robot_data, "courses": _courses, "simulator": _simulator,
}
# The parts that read real runs (``RealData``).
_REAL_BUILDERS: dict[str, Callable[[RealData], list[Experiment]]] = {
    "unknown": _unknown, "real": _real,
}


def experiments(parts: Sequence[str] = PARTS, *, data: RealData = RealData()
                ) -> list[Experiment]:
    """The experiments of the given parts, in report order; the real parts on ``data``."""
    out: list[Experiment] = []
    for p in parts:
        if p in _REAL_BUILDERS:
            out += _REAL_BUILDERS[p](data)
        elif p in _BUILDERS:
            out += _BUILDERS[p]()
        else:
            raise ValueError(f"unknown experiment part {p!r}; valid parts: "
                             f"{list(REPORT_PARTS + OPTIONAL_PARTS)}")
    return out


def run_tables(parts: Sequence[str] = PARTS, *, seed: int = 0, quick: bool = False,
               progress: bool = False, data: RealData = RealData()) -> dict[str, Table]:
    """Run every experiment of ``parts`` (the real parts on ``data``); returns key -> Table.

    A rich progress bar on stderr shows which experiment runs when ``progress`` is true.
    """
    todo = experiments(parts, data=data)
    tables: dict[str, Table] = {}
    if not progress:
        for e in todo:
            tables[e.key] = e.run(seed, quick)
        return tables

    with Progress(TextColumn("{task.description:<48}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                  console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task("experiments", total=len(todo))
        for e in todo:
            bar.update(task, description=e.title)
            tables[e.key] = e.run(seed, quick)
            bar.advance(task)
        bar.update(task, description="experiments done")
    return tables


def headline_from(tables: dict[str, Table], *, seed: int, quick: bool) -> dict[str, Any]:
    """The headline numbers (issue 3 sec. 5 keys) from experiment tables."""
    out: dict[str, Any] = {"seed": seed, "quick": quick}
    if "fig_5_7" in tables:
        m = tables["fig_5_7"].meta
        out["four_terrain_accuracy"] = m["accuracy"]
        out["four_terrain_baselines"] = m.get("baselines", {})
        out["four_terrain_over_seeds"] = {
            "seeds": m["n_seeds"], "mean": m["accuracy"], "std": m.get("accuracy_std", 0.0),
            "per_seed": m["accuracy_per_seed"], "baselines_std": m.get("baselines_std", {})}
    if "fig_5_6" in tables:
        m = tables["fig_5_6"].meta
        out["two_class_accuracy_best_fc"] = m["best_mean_accuracy"]
        out["two_class_best_fc_hz"] = m["best_fc_hz"]
        out["best_fc_per_pair"] = m["best_fc_per_pair"]
    if "fig_5_13" in tables:

        t = tables["fig_5_13"]
        out["gait_choice_error"] = errors_by_method(t, phase="aligned")
        out["gait_choice_error_random_phase"] = errors_by_method(t, phase="random")
        out["decision_latency_cycles"] = dict(t.meta["decision_latency_cycles"])
        out["classification_error_semisynthetic"] = t.meta["classification_error"]
    if "fig_5_16_18" in tables:
        m = tables["fig_5_16_18"].meta
        out["robot_data_gait_choice_error"] = m["gait_choice_error"]
        out["decision_latency_cycles_robot_data"] = m["decision_latency_cycles"]
    courses = {k.removeprefix("course_"): t for k, t in tables.items()
               if k.startswith("course_")}
    if courses:
        # Each run also names the utility it optimises (None for fixed gaits); "thesis",
        # "ours", "oracle" stay the speed runs, other utilities add e.g. "ours energy".
        out["courses"] = {
            name: {str(r): {"time_s": ts, "energy_j": e, "utility": u}
                   for r, ts, e, u in zip(t.columns["run"], t.columns["time_s"],
                                          t.columns["energy_j"],
                                          t.columns.get("utility", [None] * len(t)),
                                          strict=True)}
            for name, t in courses.items()
        }
        out["courses_vs_oracle"] = {name: t.meta["vs_oracle"] for name, t in courses.items()}
        out["course_switch_latency_cycles"] = {
            name: {str(r): v for r, v in zip(t.columns["run"],
                                             t.columns["median_latency_cycles"], strict=True)
                   if v is not None}
            for name, t in courses.items()
        }
    if "unknown_sim" in tables or "unknown_real" in tables:
        out["unknown_terrain"] = uk.headline(tables.get("unknown_sim"),
                                             tables.get("unknown_real"))
    if "real_switching" in tables:
        m = tables["real_switching"].meta
        out["real"] = {k: m[k] for k in ("summary", "wins", "seeds", "surfaces", "n_train",
                                         "n_test", "window_s", "window_rate_hz",
                                         "segment_windows",
                                         "n_components", "assumed_gait_map",
                                         "gait_error_note", "skipped", "missing",
                                         "sequence_windows", "unknown_detection", "data")}
        out["real"]["columns"] = m.get("columns", re_.DEFAULT_COLUMNS)
        out["real"]["read_notes"] = m.get("read_notes", [])
    out["thesis"] = {k: THESIS[k].value for k in
                     ("four_terrain_accuracy", "two_class_accuracy_best_fc", "dps")}
    out["provenance"] = label_headline(out)
    if "real" in out:  # the runs it was measured on, DogSurf's or the --data folder's
        out["provenance"]["real"]["data"] = out["real"]["data"]
    out["provenance_legend"] = dict(LEGEND)
    out["notes"] = list(NOTES)
    return out


def _le_all(a: dict[Any, float], b: dict[Any, float], slack: float = 0.0) -> bool:
    return all(a[k] <= b[k] + slack for k in a)


def targets(h: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's targets (sec. 5) checked against headline numbers ``h``.

    Returns
    -------
    list of {"target", "measured", "met"}; a target whose numbers were not run is left out.
    """
    out: list[dict[str, Any]] = []

    def add(target: str, measured: str, met: bool | None) -> None:
        # met None: a comparison shown beside the targets, not one of them
        out.append({"target": target, "measured": measured,
                    "met": None if met is None else bool(met)})

    if "four_terrain_accuracy" in h:
        acc, bl = h["four_terrain_accuracy"], h.get("four_terrain_baselines", {})
        add("four-terrain accuracy at 1.332 Hz >= 92 %", _pct(acc), acc >= 0.92)
        if "kmeans" in bl and "gmm" in bl:
            add("four-terrain accuracy not below k-means and GMM",
                f"{_pct(acc)} vs k-means {_pct(bl['kmeans'])}, GMM {_pct(bl['gmm'])}",
                acc >= bl["kmeans"] and acc >= bl["gmm"])
    if "two_class_accuracy_best_fc" in h:
        v = h["two_class_accuracy_best_fc"]
        add("two-class accuracy at the best fc >= 90 %", _pct(v), v >= 0.90)
    if "gait_choice_error" in h:
        e = h["gait_choice_error"]
        tb, th, ours = e["thesis_block"], e["thesis"], e["ours"]
        ts = sorted(tb)
        falls = tb[ts[-1]] < tb[10] < tb[5] if {5, 10} <= set(tb) else False
        fails = all(tb[t] >= 0.3 for t in ts if t < 3)
        add("thesis's rule: error falls with Ts and fails when Ts < DPs",
            f"Ts 1, 2: {_pct(tb.get(1))}, {_pct(tb.get(2))}; Ts 5, 10, {ts[-1]}: "
            f"{_pct(tb.get(5))}, {_pct(tb.get(10))}, {_pct(tb[ts[-1]])}", falls and fails)
        er = h.get("gait_choice_error_random_phase", {})
        # The gait a robot walks: every rule decides from the packets walked so far. The
        # thesis's rule runs either on a sliding window or in blocks as Algorithm 1 walks
        # them (a block's majority holds until the next block is in).
        for key, what in (("thesis", "on line (last DPs packets)"),
                          ("thesis_block_walked", "in blocks of DPs as walked")):
            if key not in e:
                continue
            both = [(e, "aligned")] + ([(er, "random phase")] if key in er else [])
            add(f"ours <= the thesis's rule {what} at every Ts",
                "; ".join(f"{ph}: worst margin "
                          f"{100 * max(d['ours'][t] - d[key][t] for t in ts):+.1f} points"
                          for d, ph in both),
                all(_le_all(d["ours"], d[key]) for d, _ in both))
        # Not a gait choice: the thesis's own figures label each block after all of it was
        # walked (up to DPs - 1 packets of look-ahead). With the changes on its block
        # boundaries (Ts a multiple of DPs) that protocol is told where the terrain changes.
        if er:
            add("ours <= the thesis's published block labelling at every Ts (random phase)",
                f"worst margin {100 * max(er['ours'][t] - er['thesis_block'][t] for t in ts):+.1f}"
                " points", _le_all(er["ours"], er["thesis_block"]))
        worse = [t for t in ts if ours[t] > tb[t]]
        add("the thesis's published block labelling with the changes on its block "
            "boundaries (not a gait choice: it looks up to DPs - 1 packets ahead)",
            ("ours worse at Ts " + ", ".join(f"{t} ({_pct(ours[t])} vs {_pct(tb[t])})"
                                           for t in worse)) if worse else "ours never worse",
            None)
        walked = e.get("thesis_block_walked", tb)
        add("ours <= half the thesis's rule at Ts = 2",
            f"{_pct(ours[2])} vs {_pct(th[2])} (on line) / {_pct(walked[2])} (blocks as "
            f"walked) / {_pct(tb[2])} (published blocks)",
            ours[2] <= 0.5 * tb[2] and ours[2] <= 0.5 * th[2] and ours[2] <= 0.5 * walked[2])
        lat = h["decision_latency_cycles"]
        add("median decision latency: ours <= 1.5 cycles, thesis's rule >= 2",
            f"ours {lat['ours']:g}, thesis {lat['thesis']:g}",
            lat["ours"] <= 1.5 and lat["thesis"] >= 2)
    for target, measured, met in uk.targets(h.get("unknown_terrain", {})):
        add(target, measured, met)
    real = h.get("real")
    if real and real["wins"]:
        n = len(real["seeds"])
        for m, w in real["wins"].items():
            add(f"real switching sequences: {m} beats k-means and GMM on every one of {n} "
                "seeds (held-out accuracy)", f"{w['accuracy']} of {n} seeds",
                w["accuracy"] == n)
            add(f"real switching sequences: {m} beats k-means and GMM on every one of {n} "
                "seeds (accuracy on the sequence it clustered)",
                f"{w['fit_accuracy']} of {n} seeds", w["fit_accuracy"] == n)
    beach = h.get("courses", {}).get("beach")
    ratios = h.get("courses_vs_oracle", {}).get("beach", {})
    if beach and "ours" in ratios:
        r = ratios["ours"]
        add("beach: ours within 10 % of the oracle's time and energy",
            f"time x{r['time']:.3f}, energy x{r['energy']:.3f}",
            r["time"] <= 1.10 and r["energy"] <= 1.10)
        fixed = {k: v for k, v in beach.items() if k.startswith("fixed") and v["time_s"]}
        if fixed:
            t_best = min(fixed, key=lambda k: fixed[k]["time_s"])
            e_best = min(fixed, key=lambda k: fixed[k]["energy_j"])
            o = beach["ours"]
            # "Beat the best fixed gait" at what the run optimises: the speed run against
            # the fastest fixed gait's time, the energy run (below) against the most frugal
            # one's energy. No single run can be both fastest and most frugal here: the
            # speed oracle itself uses more energy than fixed B.
            add("beach: ours (speed utility) is faster than the fastest fixed gait",
                f"ours {o['time_s']:.1f} s / {o['energy_j']:.0f} J; {t_best} "
                f"{fixed[t_best]['time_s']:.1f} s",
                o["time_s"] < fixed[t_best]["time_s"])
            # The same targets for the runs that optimise energy per metre, each against
            # the oracle of its own utility (the energy oracle).
            oe, re_ = beach.get("ours energy"), ratios.get("ours energy")
            if oe and re_ and oe["energy_j"] is not None:
                add("beach, energy utility: ours within 10 % of the energy oracle's time and "
                    "energy", f"time x{re_['time']:.3f}, energy x{re_['energy']:.3f}",
                    re_["time"] <= 1.10 and re_["energy"] <= 1.10)
                add("beach, energy utility: ours uses less energy than the most frugal fixed "
                    "gait", f"ours energy {oe['energy_j']:.0f} J; {e_best} "
                    f"{fixed[e_best]['energy_j']:.0f} J",
                    oe["energy_j"] < fixed[e_best]["energy_j"])
    return out


def headline(*, seed: int = 0, quick: bool = False, parts: Sequence[str] = PARTS,
             progress: bool = False, data: RealData = RealData()) -> dict[str, Any]:
    """Run ``parts`` (the real parts on ``data``) and return the headline numbers (plain
    JSON types)."""

    tables = run_tables(parts, seed=seed, quick=quick, progress=progress, data=data)
    h = headline_from(tables, seed=seed, quick=quick)
    h["targets"] = targets(h)
    return dict(to_plain(h))


def _pct(v: Any) -> str:
    return "-" if v is None else f"{100 * float(v):.1f} %"


def format_real(r: dict[str, Any]) -> list[str]:
    """The real-data table: per method, mean +- spread (min..max) over the seeds."""
    lines = [f"real data: {r['data']}; {len(r['surfaces'])} surfaces, {r['window_s']:g} s "
             f"windows on a {r.get('window_rate_hz', 50.0):g} Hz grid, stretches of "
             f"{r['segment_windows'][0]}-{r['segment_windows'][1]} "
             f"windows; train on each surface's first run ({r['n_train']:.0f} windows, seed "
             f"{r['seeds'][0]}), test on its second ({r['n_test']:.0f}); seeds "
             f"{r['seeds'][0]}..{r['seeds'][-1]}",
             f"    {'method':<11} {'fit acc':>17} {'held-out acc':>17} {'latency (win)':>15} "
             f"{'gait error':>17}"]

    def cell(v: dict[str, float] | None, pct: bool) -> str:
        if v is None:
            return "n/a"
        f = 100.0 if pct else 1.0
        return f"{f * v['mean']:5.1f} ±{f * v['std']:4.1f} ({f * v['min']:.0f}-{f * v['max']:.0f})"

    for m, s in r["summary"].items():
        lines.append(f"    {m:<11} {cell(s['fit_accuracy'], True):>17} "
                     f"{cell(s['accuracy'], True):>17} {cell(s['latency'], False):>15} "
                     f"{cell(s['gait_error'], True):>17}")
    lines.append(f"    unknown-surface detection: {r['unknown_detection']}")
    if r.get("gait_error_note"):
        lines.append(f"    gait error {r['gait_error_note']}")
    else:
        lines.append("    gait error uses an assumed map: " + ", ".join(
            f"{k} {v}" for k, v in r["assumed_gait_map"].items()))
    # What the data could not give (runs left out, surfaces absent from a seed's sequence):
    # a line each, so a number on fewer runs or surfaces than it seems is never silent.
    lines += [f"    note: {s}" for s in
              r.get("skipped", []) + r.get("missing", []) + r.get("read_notes", [])]
    return lines


def format_headline(h: dict[str, Any]) -> str:
    """Plain-text form of ``headline`` for the terminal."""
    lines = [f"gaitwise experiments (seed {h['seed']}{', quick' if h['quick'] else ''})"]
    prov = h.get("provenance", {})

    def tag(key: str) -> str:
        p = prov.get(key)
        return f"  [{p['kind']}: {p['data']}]" if p else ""
    if "four_terrain_accuracy" in h:
        sd = h.get("four_terrain_over_seeds", {})
        lines.append(f"four-terrain accuracy at 1.332 Hz: {_pct(h['four_terrain_accuracy'])}"
                     f" (mean of {sd.get('seeds', 1)} seeds, sd {_pct(sd.get('std', 0.0))})"
                     f"   (thesis {_pct(THESIS['four_terrain_accuracy'].value)}, maybe Garcia "
                     f"Bermudez et al.'s){tag('four_terrain_accuracy')}")
        for k, v in h.get("four_terrain_baselines", {}).items():
            lines.append(f"    baseline {k:<12} {_pct(v)}")
    if "two_class_accuracy_best_fc" in h:
        lines.append(f"two-class accuracy at the best fc ({h['two_class_best_fc_hz']} Hz): "
                     f"{_pct(h['two_class_accuracy_best_fc'])}   (thesis ~90 %)"
                     f"{tag('two_class_accuracy_best_fc')}")
    if "gait_choice_error" in h:
        for label, key in (("aligned changes", "gait_choice_error"),
                           ("random phase", "gait_choice_error_random_phase")):
            lines.append(f"gait-choice error vs Ts ({label}):{tag(key)}")
            for m, per in h[key].items():
                row = "  ".join(f"{ts}:{100 * e:4.1f}" for ts, e in per.items())
                lines.append(f"    {m:<13} {row}")
        lines.append("median decision latency (leg cycles): " + ", ".join(
            f"{m} {v:g}" for m, v in h["decision_latency_cycles"].items()))
    if "robot_data_gait_choice_error" in h:
        lines.append("SIMULATED robot data (dry sand / grass, kNN k=3) gait-choice error:"
                     + tag("robot_data_gait_choice_error"))
        for m, per in h["robot_data_gait_choice_error"].items():
            lines.append(f"    {m:<13} " + "  ".join(f"Ts {ts}: {100 * e:.1f} %"
                                                    for ts, e in per.items()))
    lines += uk.format_lines(h.get("unknown_terrain", {}))
    for course, runs in h.get("courses", {}).items():
        lines.append(f"course {course}: time / energy to cover it{tag('courses')}")
        for r, v in runs.items():
            if v["time_s"] is None:
                lines.append(f"    {r:<16} did not finish")
            else:
                util = v.get("utility")
                lines.append(f"    {r:<16} {v['time_s']:8.1f} s {v['energy_j']:9.0f} J"
                             + (f"   (optimises {util})" if util else ""))
        for m, ratio in h.get("courses_vs_oracle", {}).get(course, {}).items():
            util = runs.get(m, {}).get("utility") or "speed"
            lines.append(f"    {m} vs the {util} oracle: time x{ratio['time']:.3f}, "
                         f"energy x{ratio['energy']:.3f}")
    if "real" in h:
        lines += format_real(h["real"])
    for note in h.get("notes", []):
        lines.append(f"note: {note}")
    for t in h.get("targets", []):
        mark = "reference" if t["met"] is None else "met" if t["met"] else "NOT MET"
        lines.append(f"[{mark}] {t['target']}: {t['measured']}")
    return "\n".join(lines)
