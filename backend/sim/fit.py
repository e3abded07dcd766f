"""Fit the simulator's calibration tables: ``python -m backend.sim.fit [--seeds N]``.

Iterates simulate -> measure -> correct on seeds 100.. (never the seeds 0..4 the tests and
``gaitwise calibrate`` use), against facts.json's calibration tables:

- slip: ``(1 - slip)`` is scaled by target speed / measured speed;
- drive loss (battery power per unit motor power): solved from J/m = (P_el + loss * P_motor)
  / v. The stance currents were fitted to J/m first, then frozen, so that energy calibration
  no longer moves the signals the classifier sees;
- separability: irregularity and signature gains per terrain and fc (``fit_separability``).

It prints the tables in ``params.py`` syntax to paste. Development tool: not used at run time.
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.stats import norm

from backend.sim import params as P
from backend.sim import targets as T
from backend.sim.calibrate import FC_HZ
from backend.sim.separability import lda_accuracy, lda_dprime, terrain_packets
from backend.sim.terrains import THESIS_TERRAINS
from backend.sim.trials import mean_metrics, speed_gait


def load_targets() -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """facts.json's calibration tables (the copy in ``backend.sim.targets``)."""
    return ({t: list(T.GROUND_SPEED_MPS[t]) for t in THESIS_TERRAINS},
            {t: list(T.ENERGY_PER_METRE_J[t]) for t in THESIS_TERRAINS})


def fit_speed_energy(seeds: list[int], iters: int = 4, verbose: bool = True) -> float:
    """Adjust ``P.SLIP`` and ``P.DRIVE_LOSS`` in place; returns the worst rel. error.

    The stance currents (what the classifier sees) stay as they are.
    """
    tv, te = load_targets()
    worst = 1.0
    for it in range(iters):
        worst = 0.0
        for t in THESIS_TERRAINS:
            slip = list(P.SLIP[t])
            loss = list(P.DRIVE_LOSS[t])
            for j, fc in enumerate(FC_HZ):
                v, e = mean_metrics(t, speed_gait(fc), seeds=seeds)
                worst = max(worst, abs(v / tv[t][j] - 1), abs(e / te[t][j] - 1))
                slip[j] = 1.0 - (1.0 - slip[j]) * tv[t][j] / v
                # J/m = (P_electronics + loss * P_motor) / v: solve for the loss.
                p_el = P.ELECTRONICS_POWER_W / v
                loss[j] = max(loss[j] * (te[t][j] - p_el) / max(e - p_el, 1e-6), 0.2)
            P.SLIP[t] = tuple(round(x, 4) for x in slip)
            P.DRIVE_LOSS[t] = tuple(round(x, 4) for x in loss)
        if verbose:
            print(f"iteration {it}: worst relative error before correction {worst:.4f}")
    return worst


# Target pairwise accuracies per fc (FC_HZ order), read off the thesis's Fig 5-6 story:
# 1.332 Hz separates most pairs best, dry sand vs grass is best at 2.05 Hz and grass vs
# concrete at 1.187 Hz; the two-class success at the best fc is about 90 % or better and
# the four-terrain success at 1.332 Hz is 92.11 % (facts.json classification).
_MOST = (0.90, 0.90, 0.99, 0.90, 0.90)
PAIR_TARGETS: dict[str, tuple[float, ...]] = {
    "concrete|grass": (0.88, 0.99, 0.965, 0.88, 0.86),
    "concrete|dry_sand": _MOST,
    "concrete|wet_sand": _MOST,
    "grass|dry_sand": (0.86, 0.86, 0.965, 0.90, 0.99),
    "grass|wet_sand": _MOST,
    "dry_sand|wet_sand": _MOST,
}
FOUR_TERRAIN_TARGET = 0.93  # at 1.332 Hz (thesis 92.11 %; centre of the accepted 90-96 %)


KNOBS: tuple[tuple[str, str], ...] = tuple(("IRREGULARITY", t) for t in THESIS_TERRAINS) + (
    ("HARDNESS_GAIN", "concrete"), ("HARDNESS_GAIN", "grass"), ("HARDNESS_GAIN", "wet_sand"),
    ("DAMPING_GAIN", "grass"), ("SINKAGE_GAIN", "dry_sand"), ("SINKAGE_GAIN", "wet_sand"),
)
# Bounds keep the terrains physical (and the energy floor below the targets).
KNOB_RANGE = {"IRREGULARITY": (0.02, 0.7), "HARDNESS_GAIN": (0.5, 2.0),
              "SINKAGE_GAIN": (0.6, 2.5), "DAMPING_GAIN": (0.6, 2.5),
              "STANCE_CURRENT_A": (0.3, 3.0)}


def _get(table: str, terrain: str, j: int) -> float:
    return float(getattr(P, table)[terrain][j])


def _set(table: str, terrain: str, j: int, value: float) -> None:
    row = list(getattr(P, table)[terrain])
    row[j] = round(float(np.clip(value, *KNOB_RANGE[table])), 4)
    getattr(P, table)[terrain] = tuple(row)


def evaluate_fc(fc: float, seeds: list[int], cache: dict) -> dict[str, tuple[float, float]]:
    """(d', accuracy) per pair, and at 1.332 Hz the four-terrain accuracy as ("four")."""

    j = FC_HZ.index(fc)
    data = {}
    for t in THESIS_TERRAINS:
        key = (t, fc) + tuple(_get(tab, t, j) for tab in
                              ("IRREGULARITY", "HARDNESS_GAIN", "SINKAGE_GAIN", "DAMPING_GAIN"))
        if key not in cache:
            cache[key] = terrain_packets(t, fc, seeds)
        data[t] = cache[key]
    out: dict[str, tuple[float, float]] = {}
    for pair in PAIR_TARGETS:
        a, b = pair.split("|")
        (xa, ga), (xb, gb) = data[a], data[b]
        out[pair] = lda_dprime(np.concatenate([xa, xb]),
                               np.r_[np.zeros(len(xa)), np.ones(len(xb))].astype(int),
                               np.r_[ga, gb])
    if fc == 1.332:
        x = np.concatenate([data[t][0] for t in THESIS_TERRAINS])
        y = np.concatenate([np.full(len(data[t][0]), i) for i, t in enumerate(THESIS_TERRAINS)])
        g = np.concatenate([data[t][1] for t in THESIS_TERRAINS])
        four = lda_accuracy(x, y, g)
        out["four"] = (four, four)
    return out


def _residuals(ev: dict[str, tuple[float, float]], fc: float) -> NDArray[np.float64]:
    """Misfit per pair in d' units (target d' = 2 Phi^-1(target accuracy)), and four-terrain."""

    j = FC_HZ.index(fc)
    r = [ev[p][0] - 2.0 * norm.ppf(t[j]) for p, t in PAIR_TARGETS.items()]
    if "four" in ev:
        r.append(30.0 * (ev["four"][0] - FOUR_TERRAIN_TARGET))
    return np.asarray(r)


def fit_separability(seeds: list[int], passes: int = 3, verbose: bool = True,
                     fcs: tuple[float, ...] = FC_HZ) -> None:
    """Levenberg-Marquardt on the log of the irregularity and signature gains, per fc.

    Only a knot's own values matter at a knot fc, so each fc is fitted on its own.
    """
    h = math.log(1.25)
    for fc in fcs:
        j = FC_HZ.index(fc)
        cache: dict = {}
        lam = 1.0
        ev = evaluate_fc(fc, seeds, cache)
        r = _residuals(ev, fc)
        for it in range(passes):
            base = np.array([_get(tab, t, j) for tab, t in KNOBS])
            jac = np.empty((len(r), len(KNOBS)))
            for k, (tab, t) in enumerate(KNOBS):
                _set(tab, t, j, base[k] * math.exp(h))
                jac[:, k] = (_residuals(evaluate_fc(fc, seeds, cache), fc) - r) / h
                _set(tab, t, j, base[k])
            for _ in range(4):
                a = jac.T @ jac + lam * np.eye(len(KNOBS))
                step = np.clip(np.linalg.solve(a, -jac.T @ r), -0.7, 0.7)
                for k, (tab, t) in enumerate(KNOBS):
                    _set(tab, t, j, base[k] * math.exp(step[k]))
                ev_new = evaluate_fc(fc, seeds, cache)
                r_new = _residuals(ev_new, fc)
                if r_new @ r_new < r @ r:
                    ev, r, lam = ev_new, r_new, lam * 0.5
                    break
                lam *= 4.0
                for k, (tab, t) in enumerate(KNOBS):
                    _set(tab, t, j, base[k])
            if verbose:
                print(f"fc {fc} it {it}: |r|^2 {r @ r:.3f} " + " ".join(
                    f"{k}={v[1]:.3f}" for k, v in ev.items()), flush=True)


def write_params(path: Path | None = None) -> None:
    """Rewrite the fitted tables in params.py (the frozen constants)."""

    path = path or Path(P.__file__)
    text = path.read_text()
    for name in ("SLIP", "STANCE_CURRENT_A", "DRIVE_LOSS", "IRREGULARITY", "HARDNESS_GAIN",
                 "SINKAGE_GAIN", "DAMPING_GAIN"):
        text, n = re.subn(rf"^{name}: dict\[str, tuple\[float, \.\.\.\]\] = \{{.*?^\}}",
                          _fmt(name, getattr(P, name)), text, flags=re.S | re.M)
        if n != 1:
            raise RuntimeError(f"could not find table {name} in {path}")
    path.write_text(text)


def _fmt(name: str, table: dict[str, tuple[float, ...]]) -> str:
    rows = "\n".join(f"    {k!r}: {tuple(float(x) for x in v)}," for k, v in table.items())
    return f"{name}: dict[str, tuple[float, ...]] = {{\n{rows}\n}}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m backend.sim.fit", description=__doc__)
    ap.add_argument("--seeds", type=int, default=10, help="fit trials per setting")
    ap.add_argument("--iters", type=int, default=4)
    ap.add_argument("--sep-passes", type=int, default=0, help="separability passes")
    ap.add_argument("--write", action="store_true", help="rewrite the tables in params.py")
    ap.add_argument("--sep-seeds", type=int, default=5)
    ap.add_argument("--fc", type=float, action="append", help="fit separability at this fc")
    args = ap.parse_args(argv)
    seeds = list(range(100, 100 + args.seeds))
    if args.sep_passes:
        fit_separability(list(range(100, 100 + args.sep_seeds)), args.sep_passes,
                         fcs=tuple(args.fc) if args.fc else FC_HZ)
        for name in ("IRREGULARITY", "HARDNESS_GAIN", "SINKAGE_GAIN", "DAMPING_GAIN"):
            print(_fmt(name, getattr(P, name)))
    if args.iters:
        fit_speed_energy(seeds, args.iters)
    if args.write:
        write_params()
    print(_fmt("SLIP", P.SLIP))
    print(_fmt("STANCE_CURRENT_A", P.STANCE_CURRENT_A))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
