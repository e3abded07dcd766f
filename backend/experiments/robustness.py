"""Does adapting pay on the simulator, seed after seed, nominal and in a rougher world?

For each seed and each world (nominal; sensor noise and ground irregularity both x1.5) the
beach course is walked by every fixed gait and by our engine (Bayesian filter) with the
speed utility and with the energy utility. Each adaptive run is judged at what it
optimises: the speed run's time against the fastest fixed gait's, the energy run's energy
against the most frugal fixed gait's. Issue 10 sec. 4's target: the adaptive run beats the
best fixed gait on >= 4 of 5 seeds and never loses by more than 1 %.

The engine is trained on the nominal simulated training set (other seeds) in both worlds:
the rougher world is unseen ground, not retrained on. Every number is held-out simulation.

``python -m backend.experiments.robustness [--seeds 5] [--quick]`` prints the table.

Measured at bcd6f36 (full beach, seeds 0..4, ``co.closed_loop`` with ``co.train_engine(seed)``
as here, run seed by seed; margin = ours / fixed - 1 against fixed D for speed and fixed B
for energy, the best fixed gaits of the calibration table; A and C were not re-run). Main
before (ec60e4f: Table 5-1's map, unknown terrain holds the gait) -> now (ours with
``decision="expected"``):

- nominal, speed: +0.63 -0.87 -0.37 -0.82 +1.00 % (3/5) -> -2.95 -2.62 -1.31 -2.70 -0.56 %
  (5/5, met). The map sent the robot to C on dry sand, where D is 12 % faster (+1.8 s a
  pass on seed 0), and after a split posterior to the arg-max terrain's gait.
- nominal, energy: -0.41 +0.56 -1.31 -0.04 -0.98 % (4/5) -> -0.41 -0.76 -1.31 -0.48 -0.98 %
  (5/5, met).
- x1.5, speed: +19.5 +940 +135 +43 +414 % (0/5) -> +3.20 -0.19 +0.68 +0.13 +1.12 % (1/5,
  NOT met, worst seed 0). Before, the unknown-terrain test (calibrated on nominal ground)
  flagged the rougher world as unknown, and holding the gait left the robot swimming on
  the wet sand after the surf (seed 0: 75 s). Now walk or swim follows the nearest
  terrain and an unknown stretch walks the best gait over a flat belief; what is still
  lost is the identification the unknown test discards on known, rougher ground (seed 0:
  B kept over dry and wet sand, +6 s).
- x1.5, energy: +62 +305 +148 +55 +62 % (0/5) -> +1.31 +1.77 +1.10 +1.14 +0.85 % (0/5, NOT
  met), for the same reason.
- x1.5 with ``unknown_test=False`` (the same engine otherwise): speed -2.95 -2.68 -1.37 -3.08
  -0.81 %, energy -0.44 -1.06 -1.33 -0.94 -1.88 %: 5/5 each, both met. The rougher world
  needs an unknown-terrain test that does not call known ground under more noise unknown
  (pipeline/identify/unknown.py's calibration), not another decision rule.

Measured at bf9499d and again at 9683e80, identical (the same driver:
``adaptive_vs_fixed(seeds=(s,))`` per seed, full beach, 2 seeds at a time under nice):
``unknown_rule="shift"``, the stretch test of pipeline/identify/unknown.py, now the default;
on unknown terrain the gait is held (walk or swim still follows the nearest terrain):

- nominal, speed: -2.95 -2.62 -1.31 -3.08 -0.94 % (5/5, met); energy: -0.41 -0.96 -1.37
  -0.93 -0.92 % (5/5, met).
- x1.5, speed: -3.26 -2.00 -1.12 -2.77 -0.81 % (5/5, met); energy: -0.44 -1.05 -1.09 -0.95
  -1.76 % (5/5, met). Still trained on the nominal world only.
- Why: the per-packet score grows with the noise's variance (gait B's known terrains, a
  patchwork walk: 3.1 % of nominal packets vs 91 % of x1.5 packets above the nominal
  threshold); the stretch test of 5 packets (their mean's shift over their own spread)
  does not, and a packet is judged against the level of the known ground walked.
- Steps on the way (seeds 0-4, same driver): the stretch test alone, a forced switch held
  on a flagged packet (walking into the surf: seed 1 nominal energy +0.19 %, 3528 J vs
  3495 J once passed) -> fixed; the expected rule's flat-belief walk on unknown terrain vs
  holding the gait: same speed, nominal energy -0.63 -0.74 -1.23 -0.66 -0.73 % (flat) vs
  -0.63 -0.96 -1.37 -0.70 -0.98 % (hold), so it holds; x1.5 speed seed 4 was a tie (0.00 %)
  until stretches the classifiers name differently (a change of terrain) were no longer
  tested and packets stopped being excused by the level of not-yet-known ground.

Measured again on main 2544bf3 (the merged stop: the stretch rule scored in one score of the
stretch's mean, the bank's terrain order independent of PYTHONHASHSEED, the exact per-packet
score, the class-major TDC objective: trained models differ in the last bits, so the runs
differ), 2026-12-17 18:05-18:11, the same driver (``adaptive_vs_fixed(seeds=
(s,))`` for s in 0..4, two processes at a time):

- nominal, speed: -0.44 -2.62 -2.30 -3.77 -0.94 % (5/5, met, worst -0.44 %); energy: -1.41
  -0.96 -1.40 -2.28 -0.92 % (5/5, met).
- x1.5, speed: -1.88 -2.56 -2.11 -3.08 -0.56 % (5/5, met); energy: -1.02 -0.87 -1.34 -2.28
  -0.91 % (5/5, met).

- ``--quick --seeds 1`` (half beach, small training set), seed 0, main -> now: speed x1
  -0.87 -> -0.87 %, x1.5 +90.4 -> +2.25 %; energy x1 +2.54 -> +3.17 % (worse, not yet
  understood), x1.5 +95.5 -> +3.26 %.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from backend.experiments import courses as co
from backend.experiments.tables import Table, to_plain

SCALES: tuple[float, ...] = (1.0, 1.5)
WIN_SEEDS_NEEDED = 4  # of 5
MAX_LOSS = 0.01


def adaptive_vs_fixed(*, seeds: tuple[int, ...] = (0, 1, 2, 3, 4), scales: tuple[float, ...]
                      = SCALES, course: str = "beach", quick: bool = False) -> Table:
    """One row per (scale, seed, utility): ours and the best fixed gait at that utility.

    Returns
    -------
    Table ``robustness``: columns scale, seed, utility ("speed" -> time_s, "energy" ->
    energy_j), ours, best_fixed (value), best_fixed_gait, margin (ours / best fixed - 1;
    negative = adaptive better). meta: per (scale, utility) wins, seeds, worst_margin,
    mean_margin, std_margin, met (the issue's target).
    """
    cols: dict[str, list[object]] = {k: [] for k in (
        "scale", "seed", "utility", "ours", "best_fixed", "best_fixed_gait", "margin")}
    for seed in seeds:
        trained = co.train_engine(seed=seed, quick=quick)
        c = co._course(course, seed=seed, quick=quick)
        gmap = co._gait_map()
        terrains = tuple(dict.fromkeys(t for t, _ in c.patches))
        walking = sorted({gmap[t] for t in terrains if t in gmap and t not in co.WATER})
        first = gmap.get(terrains[0], "A")
        for scale in scales:
            kw = {"seed": seed, "noise_scale": scale, "irregularity_scale": scale}
            fixed = [co.closed_loop(c, f"fixed {g}", **kw) for g in walking]  # type: ignore[arg-type]
            fixed = [r for r in fixed if r.finished]
            for utility, attr in (("speed", "time_s"), ("energy", "energy_j")):
                ours = co.closed_loop(c, co.run_name("ours", utility), initial_gait=first,
                                      utility=utility, engine=co._engine(
                                          trained, "bayes", first, utility=utility,
                                          decision=co.OURS_DECISION),
                                      **kw)  # type: ignore[arg-type]
                best = min(fixed, key=lambda r: getattr(r, attr))
                v, b = getattr(ours, attr), getattr(best, attr)
                cols["scale"].append(scale)
                cols["seed"].append(seed)
                cols["utility"].append(utility)
                cols["ours"].append(v)
                cols["best_fixed"].append(b)
                cols["best_fixed_gait"].append(best.run)
                cols["margin"].append(None if v is None else v / b - 1.0)
    t = Table("robustness", cols, {"course": course, "quick": quick, "seeds": list(seeds)})
    summary = {}
    for scale in scales:
        for utility in ("speed", "energy"):
            sub = t.where(scale=scale, utility=utility)
            m = np.array([np.inf if x is None else x for x in sub.columns["margin"]], float)
            wins = int(np.sum(m < 0))
            summary[f"x{scale:g} {utility}"] = {
                "wins": wins, "seeds": len(m), "worst_margin": float(m.max()),
                "mean_margin": float(m.mean()), "std_margin": float(m.std(ddof=1))
                if len(m) > 1 else 0.0,
                "met": bool(wins >= min(WIN_SEEDS_NEEDED, len(m)) and m.max() <= MAX_LOSS)}
    t.meta["summary"] = summary
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m backend.experiments.robustness",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.seeds < 1:
        ap.error("--seeds must be >= 1")
    t = adaptive_vs_fixed(seeds=tuple(range(a.seeds)), quick=a.quick)
    if a.json:
        print(json.dumps(to_plain(t.to_dict()), indent=1))
    else:
        print(t.to_markdown())
        for k, v in t.meta["summary"].items():
            print(f"{k}: wins {v['wins']}/{v['seeds']}, margin mean {100 * v['mean_margin']:+.2f} %"
                  f" (sd {100 * v['std_margin']:.2f}), worst {100 * v['worst_margin']:+.2f} %,"
                  f" target {'met' if v['met'] else 'NOT MET'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
