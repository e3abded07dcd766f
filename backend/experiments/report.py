"""``gaitwise report``: run every experiment, draw its figures, write report.md.

report.md puts the thesis's value beside each of ours (thesis numbers from
``thesis_values.THESIS``) and embeds the PNGs. Each section is written by a small function
from the experiment's Table, so a part that is missing (not run) is simply skipped.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from backend.experiments import figures as fig
from backend.experiments import figures_sim as fs
from backend.experiments.decide import LABELS
from backend.experiments.provenance import LEGEND, NOTES
from backend.experiments.semisynthetic import TERRAIN_NAMES, errors_by_method
from backend.experiments.suite import REPORT_PARTS, headline_from, run_tables, targets
from backend.experiments.tables import Table, to_plain
from backend.experiments.thesis_values import THESIS, thesis_text


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def _img(name: str, caption: str) -> str:
    return f"![{caption}]({name})\n\n*{caption}*\n"


def _semi(tables: dict[str, Table], out: Path) -> list[str]:
    if "fig_5_13" not in tables:
        return []
    md = ["## Semi-synthetic data (thesis sec. 5.3.3, Figs 5-8 .. 5-14)", ""]

    names = ("dry sand", "grass")
    if "fig_5_8" in tables:
        fig.fig_scatter(tables["fig_5_8"], out / "fig_5_8.png", names=list(TERRAIN_NAMES),
                        title="Fig 5-8: two Gaussians (dry sand / grass features)")
        md.append(_img("fig_5_8.png", "Fig 5-8: the two Gaussians"))
    if "fig_5_9_12" in tables:
        fig.fig_timelines(tables["fig_5_9_12"], out / "fig_5_9_12.png", names=names,
                          title="semi-synthetic")
        md.append(_img("fig_5_9_12.png", "Figs 5-9 .. 5-12: truth, classifier output and "
                       "gait chosen by the thesis's rule and ours (red x = wrong gait)"))
    t = tables["fig_5_13"]
    fig.fig_error_vs_ts(t, out / "fig_5_13.png")
    md.append(_img("fig_5_13.png", "Fig 5-13: gait-choice error vs Ts"))
    m = t.meta
    md += [f"Linear separator learnt without labels (TimeDependentClustering), per-packet "
           f"classification error {_pct(m['classification_error'])}; "
           f"{m['repeats']} sequences of {m['n']} packets per Ts, DPs = {m['dps']}.", "",
           f"Thesis: {thesis_text('fig_5_13_trend')}.", ""]
    for phase in ("aligned", "random"):
        errs = errors_by_method(t, phase=phase)
        ts_values = sorted(next(iter(errs.values())))
        md.append(f"Gait-choice error, terrain changes {phase}:")
        md.append("")
        md.append("| method | " + " | ".join(f"Ts={v}" for v in ts_values) + " |")
        md.append("|---|" + "---|" * len(ts_values))
        for meth, per in errs.items():
            md.append(f"| {LABELS.get(meth, meth)} | "
                      + " | ".join(_pct(per[v]) for v in ts_values) + " |")
        md.append("")
    lat = m["decision_latency_cycles"]
    md += ["Median decision latency after a terrain change (leg cycles walked on the new "
           "terrain until the decision names it; Ts = 20, random phase): "
           + ", ".join(f"{LABELS.get(k, k)} **{v:g}**" for k, v in lat.items())
           + ". Target: ours <= 1.5, the thesis's rule >= 2.", ""]
    if "fig_5_14" in tables:
        fig.fig_error_vs_distance(tables["fig_5_14"], out / "fig_5_14.png")
        md.append(_img("fig_5_14.png", "Fig 5-14: classification error vs distance of means"))
        md.append(f"Thesis: {thesis_text('fig_5_14_trend')}.")
        md.append("")
        md.append(tables["fig_5_14"].to_markdown())
        md.append("")
    return md


def _sim(tables: dict[str, Table], out: Path) -> list[str]:

    md: list[str] = []
    if "fig_3_4_5" in tables:
        t = tables["fig_3_4_5"]
        fs.fig_speed_energy(t, out / "fig_3_4_5.png")
        md += ["## Chapter 3: speed and energy vs cycle frequency (simulator)", "",
               _img("fig_3_4_5.png", "Figs 3-4 / 3-5: simulator (solid, mean +- sd of "
                    f"{t.meta['trials']} trials of {t.meta['trial_m']:g} m) vs the thesis "
                    "(dashed: facts.json calibration read off the figures)"),
               "Table 3-1 (fc of the highest ground speed / of the lowest energy per metre):",
               "", "| terrain | thesis max speed fc | ours | thesis acceptable power fc | ours |",
               "|---|---|---|---|---|"]
        ref = THESIS["table_3_1"].value
        for terrain, row in t.meta["table_3_1"].items():
            md.append(f"| {terrain} | {ref[terrain]['max_ground_speed_fc']} | "
                      f"{row['max_ground_speed_fc']} | {ref[terrain]['acceptable_power_fc']} | "
                      f"{row['acceptable_power_fc']} |")
        md += ["", t.to_markdown(), ""]
    if "fig_4_7_8" in tables:
        t = tables["fig_4_7_8"]
        fs.fig_legs(t, out / "fig_4_7_8.png")
        md += ["## Chapter 4: legs and tripod variants (simulator)", "",
               _img("fig_4_7_8.png", "Figs 4-7 / 4-8: RHex vs Ninja legs on tile"),
               f"Thesis: {thesis_text('legs_on_tile')}. Ours: Ninja faster at the highest fc: "
               f"{t.meta['ninja_faster_at_top_fc']}; Ninja costlier per metre on average: "
               f"{t.meta['ninja_costlier_per_m']}.", ""]
    if "fig_4_10" in tables:
        t = tables["fig_4_10"]
        fs.fig_sit_to_stand(t, out / "fig_4_10.png")
        pk = t.meta["peak_current_a"]
        md += [_img("fig_4_10.png", "Fig 4-10: sit-to-stand current"),
               "| sit-to-stand peak current | thesis | ours |", "|---|---|---|",
               f"| RHex | {thesis_text('rhex_sit_to_stand_current_a')} | {pk['rhex']:.2f} A |",
               f"| Ninja | {thesis_text('ninja_sit_to_stand_current_a')} | "
               f"{pk['ninja']:.2f} A |", ""]
    if "fig_4_12" in tables:
        t = tables["fig_4_12"]
        fs.fig_buehler_wheel(t, out / "fig_4_12.png")
        pk, sp = t.meta["peak_abs_current_a"], t.meta["spike_amplitude_a"]
        md += [_img("fig_4_12.png", "Fig 4-12: Buehler-clock vs wheel-mode tripod"),
               f"Peak |current|: Buehler {pk['buehler_tripod']:.1f} A (thesis "
               f"{thesis_text('buehler_current_peak_a')}), wheel mode "
               f"{pk['wheel_tripod']:.1f} A; touchdown spike (current minus its 100 ms "
               f"running median): Buehler {sp['buehler_tripod']:.2f} A, wheel mode "
               f"{sp['wheel_tripod']:.2f} A. Thesis: {thesis_text('wheel_vs_buehler')}.", ""]
    return md


def _classification(tables: dict[str, Table], out: Path) -> list[str]:

    md: list[str] = []
    if "fig_5_4" in tables:
        t = tables["fig_5_4"]
        fs.fig_angle_profiles(t, out / "fig_5_4_5.png")
        md += ["## Terrain differentiability and classification (sec. 5.3.1-5.3.2)", "",
               _img("fig_5_4_5.png", "Figs 5-4 / 5-5: I0 and Az vs leg angle, class distance, "
                    "and (I0, Az) at the best angle for each fc"),
               f"Best sampling angle: ours **{t.meta['best_angle_rad']:.2f} rad**, thesis "
               f"{thesis_text('best_sampling_angle_rad')}. Class separation at that angle "
               "per fc: " + ", ".join(f"{fc} Hz {v:.2f}" for fc, v in
                                     t.meta["separation_per_fc"].items()) + ".", ""]
    if "fig_5_6" in tables:
        t = tables["fig_5_6"]
        fs.fig_pairwise(t, out / "fig_5_6.png")
        md += [_img("fig_5_6.png", "Fig 5-6: pairwise unsupervised accuracy vs fc"),
               "| quantity | thesis | ours |", "|---|---|---|",
               f"| two-class accuracy at the best fc | {thesis_text('two_class_accuracy_best_fc')}"
               f" | {_pct(t.meta['best_mean_accuracy'])} (mean over pairs at "
               f"{t.meta['best_fc_hz']} Hz) |",
               f"| best fc for most pairs | {thesis_text('best_fc_most_pairs_hz')} | "
               f"{t.meta['best_fc_hz']} Hz |",
               f"| best fc dry sand / grass | {thesis_text('best_fc_dry_sand_vs_grass_hz')} | "
               f"{t.meta['best_fc_per_pair'].get('grass/dry_sand')} Hz |",
               f"| best fc grass / concrete | {thesis_text('best_fc_grass_vs_concrete_hz')} | "
               f"{t.meta['best_fc_per_pair'].get('concrete/grass')} Hz |", ""]
    if "fig_5_7" in tables:
        t = tables["fig_5_7"]
        fs.fig_four_terrains(t, out / "fig_5_7.png")
        m = t.meta
        seeds = m.get("n_seeds", 1)
        md += [_img("fig_5_7.png", "Fig 5-7: four terrains at 1.332 Hz, top-2 PCA features"),
               f"| four terrains at 1.332 Hz (held-out walk; mean of {seeds} seed(s)) | "
               "accuracy | per seed |", "|---|---|---|",
               f"| thesis | {thesis_text('four_terrain_accuracy')} | |",
               f"| ours: TimeDependentClustering (linear), unsupervised | "
               f"**{_pct(m['accuracy'])}** | "
               + ", ".join(_pct(v) for v in m.get("accuracy_per_seed", [])) + " |"]
        per = m.get("baselines_per_seed", [])
        md += [f"| baseline: {k} | {_pct(v)} | " + ", ".join(_pct(b[k]) for b in per) + " |"
               for k, v in m["baselines"].items()]
        md.append("")
    return md


def _robot(tables: dict[str, Table], out: Path) -> list[str]:
    if "fig_5_16_18" not in tables:
        return []
    t = tables["fig_5_16_18"]
    m = t.meta
    fig.fig_scatter(Table("fig_5_15", m["scatter"]), out / "fig_5_15.png",
                    names=list(m["pair"]), title="Fig 5-15: simulated dry sand / grass packets")
    fig.fig_timelines(t, out / "fig_5_16_18.png", names=("dry sand", "grass"),
                      title="simulated robot data, kNN k = 3,")
    md = ["## SIMULATED \"robot data\": dry sand / grass, kNN k = 3 (Figs 5-15 .. 5-18)", "",
          "The thesis ran this on its robot's logs, which are not available: these are "
          "simulated walks (kind: held-out).", "",
          _img("fig_5_15.png", "Fig 5-15: PCA features of the two terrains"),
          _img("fig_5_16_18.png", "Figs 5-16 .. 5-18: Ts = 22, 3, 2 (first 40 packets)"),
          f"Per-packet classification error {_pct(m['classification_error'])}; gait "
          f"{m['gait']}; {m['repeats']} stitched sequences of {m['n_sequence']} packets per Ts.",
          f"Thesis: {thesis_text('robot_data_trend')}.", "",
          "| method | " + " | ".join(f"Ts={ts}" for ts in
                                   next(iter(m["gait_choice_error"].values()))) + " |",
          "|---|" + "---|" * len(next(iter(m["gait_choice_error"].values())))]
    for meth, per in m["gait_choice_error"].items():
        md.append(f"| {LABELS.get(meth, meth)} | " + " | ".join(_pct(v) for v in per.values())
                  + " |")
    md += ["", "Median decision latency (Ts = 22): " + ", ".join(
        f"{LABELS.get(k, k)} {v:g} cycles" for k, v in m["decision_latency_cycles"].items()),
        ""]
    return md


def _courses(tables: dict[str, Table], out: Path) -> list[str]:

    courses = {k.removeprefix("course_"): t for k, t in tables.items()
               if k.startswith("course_")}
    if not courses:
        return []
    fs.fig_courses(courses, out / "courses.png")
    md = ["## Beyond the thesis: closed-loop courses", "",
          _img("courses.png", "Time and energy to cover each course"), ""]
    for name, t in courses.items():
        shown = t
        if "utility" in t.columns:
            # Say what each row optimises; a fixed gait optimises nothing.
            cols = dict(t.columns)
            cols["utility"] = [u if u is not None else "- (fixed gait)"
                               for u in t.columns["utility"]]
            shown = Table(t.name, cols, dict(t.meta))
        md += [f"### {name}", "", "Column `utility`: what the row's value of switch "
               "optimises (speed, energy per metre, or their trade-off); each adaptive row "
               "is compared with the oracle of the same utility.", "",
               shown.to_markdown(), ""]
        notes = t.meta.get("notes")
        if notes:
            md += [notes, ""]
    return md


_SECTIONS: list[Callable[[dict[str, Table], Path], list[str]]] = [
    _sim, _classification, _semi, _robot, _courses]



def _kind(h: dict[str, Any], key: str) -> str:
    p = h.get("provenance", {}).get(key)
    return p["kind"] if p else "held-out"


def _provenance_md(h: dict[str, Any]) -> list[str]:
    md = ["## What each number is", "",
          "Every number below is one of (column *kind*):", ""]
    md += [f"- **{k}**: {v}" for k, v in h.get("provenance_legend", LEGEND).items()]
    md += ["", "No number in this report is *independent* unless marked so: the simulator "
           "and the semi-synthetic data are this project's own.", ""]
    md += [f"- {n}" for n in h.get("notes", NOTES)]
    return md + [""]


def _headline_md(h: dict[str, Any]) -> list[str]:
    rows = [("four-terrain accuracy at 1.332 Hz (unsupervised)", "four_terrain_accuracy",
             THESIS["four_terrain_accuracy"]),
            ("two-class accuracy at the best fc", "two_class_accuracy_best_fc",
             THESIS["two_class_accuracy_best_fc"])]
    md = ["## Headline numbers", "", "| quantity | kind | thesis | ours |", "|---|---|---|---|"]
    for label, key, tv in rows:
        if key in h:
            extra = " (may be Garcia Bermudez et al.'s rate)" if key == (
                "four_terrain_accuracy") else ""
            md.append(f"| {label} | {_kind(h, key)} | {_pct(tv.value)} ({tv.where}){extra} | "
                      f"{_pct(h[key])} |")
    if "gait_choice_error" in h:
        e = h["gait_choice_error"]
        raw = f"raw {_pct(e['raw'][2])} / " if "raw" in e else ""
        who = "raw per-packet / " if raw else ""
        md.append(f"| gait-choice error at Ts = 2 (semi-synthetic): {who}thesis's rule "
                  f"/ ours | {_kind(h, 'gait_choice_error')} | "
                  f"fails when Ts < DPs (Fig 5-13) | {raw}{_pct(e['thesis_block'][2])} / "
                  f"{_pct(e['ours'][2])} |")
    for course, ratios in h.get("courses_vs_oracle", {}).items():
        runs = h.get("courses", {}).get(course, {})
        for meth, r in ratios.items():
            util = runs.get(meth, {}).get("utility") or "speed"
            base = meth.split()[0]
            md.append(f"| {course}: {LABELS.get(base, base)}, optimising {util}, time / "
                      f"energy vs the {util} oracle | {_kind(h, 'courses_vs_oracle')} | "
                      f"(beyond the thesis) | x{r['time']:.3f} / x{r['energy']:.3f} |")
    if "decision_latency_cycles" in h:
        for meth, v in h["decision_latency_cycles"].items():
            md.append(f"| median decision latency (semi-synthetic), {LABELS.get(meth, meth)} | "
                      f"{_kind(h, 'decision_latency_cycles')} | "
                      f"thesis rule needs >= 2 cycles (DPs = 3 majority) | {v:g} cycles |")
    for course, per in h.get("course_switch_latency_cycles", {}).items():
        for run, v in per.items():
            if run.split()[0] in ("thesis", "ours"):
                md.append(f"| median decision latency in closed loop, {course}: {run} | "
                          f"{_kind(h, 'course_switch_latency_cycles')} | (beyond the thesis) | "
                          f"{v:g} cycles |")
    md.append("")
    return md


def _targets_md(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    md = ["## Targets (issue 3 sec. 5), as measured", "", "| target | measured | met |",
          "|---|---|---|"]
    marks = {None: "(reference)", True: "yes", False: "**no**"}
    md += [f"| {r['target']} | {r['measured']} | {marks[r['met']]} |" for r in rows]
    return md + [""]


METHOD_MD: list[str] = [
    "## How the decision numbers are measured", "",
    "- A packet is one leg cycle. Each method gives one decided terrain (hence gait) per "
    "packet; the gait-choice error is the fraction of packets whose decided gait is not the "
    "true terrain's gait (undecided counts as wrong).",
    "- *thesis rule, thesis's protocol*: the packets are cut into consecutive blocks of "
    "DPs = 3 and each block's maximum-appearance class is the gait of all its packets, as "
    "the thesis's Figs 5-9 .. 5-13 do. It is not causal: a packet's label can depend on up "
    "to two later packets. With terrain changes at multiples of Ts (*aligned*, the thesis's "
    "setup) and Ts a multiple of 3 every block is pure, hence the thesis's dip at Ts = DPs: "
    "the protocol is in effect told where the terrain changes. It labels walked packets; "
    "it is not a gait a robot could have chosen, so it is shown as a reference.",
    "- *thesis rule in blocks as walked*: the same blocks as Algorithm 1 walks them — a "
    "block's majority is known once its last packet is in and is the gait until the next "
    "block is complete. With aligned changes at Ts = 3 it is wrong on two packets of every "
    "block.",
    "- *thesis rule on line*: maximum appearance over the last 3 packets, decided after each "
    "packet (what a robot can run).",
    "- *ours*: the Bayesian terrain filter (`pipeline.identify.bayes.BayesTerrainFilter`, "
    "`PipelineConfig` defaults) decided after each packet, with the classifier's temperature "
    "and class prior measured on the labelled training walk as `GaitAdaptation.train` does.",
    "- *random phase*: the first change falls at a random packet, so changes do not line up "
    "with the block grid.",
    "- Decision latency: leg cycles walked on a new terrain until the decision first names it "
    "(1 = decided right after the first packet on it); medians over all changes of "
    "sequences with Ts = 20 (semi-synthetic) or 22 (robot data).",
    "- Courses: closed loop on the stepwise simulator; the engine's gait decision is applied "
    "from the next 0.1 s. Each oracle walks, on the true terrain, the best of Table 5-1's "
    "gaits by its utility (swim in surf and water). The speed runs use Table 5-1's map; the "
    "energy and trade-off runs the map of their utility (`pipeline.config.default_gait_map`).",
    ""]


def write_report(out: Path, *, seed: int = 0, quick: bool = False, progress: bool = False,
                 parts: tuple[str, ...] = REPORT_PARTS) -> Path:
    """Run the experiments of ``parts`` and write PNGs + report.md + results.json to ``out``.

    Returns
    -------
    Path of report.md.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"report output {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    tables = run_tables(parts, seed=seed, quick=quick, progress=progress)
    h = headline_from(tables, seed=seed, quick=quick)
    h["targets"] = targets(h)
    md = ["# gaitwise: the thesis's experiments reproduced", "",
          "S. Manjanna, *Efficient Robotic Walking by Learning Gaits and Terrain Properties*, "
          "McGill 2013, beside this implementation, on its simulator (not a robot). Thesis "
          "values read off a plot are marked ~. Every decision figure shows the thesis's rule "
          "(maximum appearance over DPs = 3 packets) and ours (Bayesian terrain filter) on "
          "the same data.", "",
          f"Generated by `gaitwise report --seed {seed}{' --quick' if quick else ''}`.", ""]
    md += _provenance_md(h)
    md += _headline_md(h)
    md += _targets_md(h["targets"])
    md += METHOD_MD
    for section in _SECTIONS:
        md += section(tables, out)
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n", encoding="utf-8")
    (out / "results.json").write_text(json.dumps(
        {"headline": to_plain(h), "tables": {k: t.to_dict() for k, t in tables.items()}},
        indent=1), encoding="utf-8")
    return path
