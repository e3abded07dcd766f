"""Fit the simulator to the thesis's speed and energy tables: ``python -m backend.sim.fit``.

The fit targets are facts.json's ``calibration_ground_speed_mps`` and
``calibration_energy_per_metre_j`` (which carry Table 3-1 and Table 5-2), and nothing else:
no classification accuracy is a target, and the ground irregularity and the terrains'
signatures are hand-set constants (``params.IRREGULARITY``, ``terrains.py``).

Iterates simulate -> measure -> correct on seeds 100.. (never the seeds 0..4 the tests, the
experiments and ``gaitwise calibrate`` use), per terrain and fc:

- slip: ``(1 - slip)`` is scaled by target speed / measured speed;
- drive loss (battery power per unit motor power, >= 1): solved from
  J/m = (P_electronics + loss * P_motor) / v;
- stance current: only where the energy target needs less than the motor power itself
  (a drive loss below 1 would be a battery giving back more than the motors draw), the
  stance current of that terrain and fc is scaled down instead, with the loss at 1.

``--write`` rewrites the fitted tables in ``params.py``; the worst relative error on the fit
seeds is printed each iteration. Development tool: not used at run time.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from backend.sim import params as P
from backend.sim import targets as T
from backend.sim.calibrate import FC_HZ
from backend.sim.terrains import THESIS_TERRAINS
from backend.sim.trials import mean_metrics, speed_gait

FIT_FIRST_SEED = 100  # the fit's seeds start here; tests and experiments use 0..4
FITTED_TABLES: tuple[str, ...] = ("SLIP", "DRIVE_LOSS", "STANCE_CURRENT_A")
MIN_DRIVE_LOSS = 1.0


def load_targets() -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """facts.json's calibration tables (the copy in ``backend.sim.targets``)."""
    return ({t: list(T.GROUND_SPEED_MPS[t]) for t in THESIS_TERRAINS},
            {t: list(T.ENERGY_PER_METRE_J[t]) for t in THESIS_TERRAINS})


def measure_errors(seeds: list[int]) -> dict[str, list[tuple[float, float]]]:
    """Relative (speed, J/m) error per terrain and fc on ``seeds``: measured / target - 1."""
    tv, te = load_targets()
    out: dict[str, list[tuple[float, float]]] = {}
    for t in THESIS_TERRAINS:
        out[t] = []
        for j, fc in enumerate(FC_HZ):
            v, e = mean_metrics(t, speed_gait(fc), seeds=seeds)
            out[t].append((v / tv[t][j] - 1.0, e / te[t][j] - 1.0))
    return out


def fit_speed_energy(seeds: list[int], iters: int = 4, verbose: bool = True) -> float:
    """Adjust ``P.SLIP``, ``P.DRIVE_LOSS`` (and where needed ``P.STANCE_CURRENT_A``) in place.

    Returns
    -------
    float
        Worst relative error (speed or J/m, any terrain and fc) measured in the last
        iteration, before its correction.
    """
    tv, te = load_targets()
    worst = 1.0
    for it in range(iters):
        worst = 0.0
        for t in THESIS_TERRAINS:
            slip = list(P.SLIP[t])
            loss = list(P.DRIVE_LOSS[t])
            stance = list(P.STANCE_CURRENT_A[t])
            for j, fc in enumerate(FC_HZ):
                v, e = mean_metrics(t, speed_gait(fc), seeds=seeds)
                worst = max(worst, abs(v / tv[t][j] - 1), abs(e / te[t][j] - 1))
                slip[j] = 1.0 - (1.0 - slip[j]) * tv[t][j] / v
                # J/m = (P_electronics + loss * P_motor) / v: the motors' share must scale by
                # ``ratio``; the electronics' share (J/m at this speed) is fixed.
                el_j_per_m = P.ELECTRONICS_POWER_W / v
                ratio = (te[t][j] - el_j_per_m) / max(e - el_j_per_m, 1e-6)
                needed = loss[j] * ratio
                if needed >= MIN_DRIVE_LOSS:
                    loss[j] = needed
                else:
                    # Motor power grows about linearly with the stance current at these
                    # loads (back-EMF dominates I^2 R); the iteration absorbs the rest.
                    stance[j] *= needed / MIN_DRIVE_LOSS
                    loss[j] = MIN_DRIVE_LOSS
            P.SLIP[t] = tuple(round(x, 4) for x in slip)
            P.DRIVE_LOSS[t] = tuple(round(x, 4) for x in loss)
            P.STANCE_CURRENT_A[t] = tuple(round(x, 4) for x in stance)
        if verbose:
            print(f"iteration {it}: worst relative error before correction {worst:.4f}",
                  flush=True)
    return worst


def write_params(path: Path | None = None) -> None:
    """Rewrite the fitted tables (``FITTED_TABLES``) in params.py."""

    path = path or Path(P.__file__)
    text = path.read_text()
    for name in FITTED_TABLES:
        text, n = re.subn(rf"^{name}: dict\[str, tuple\[float, \.\.\.\]\] = \{{.*?^\}}",
                          _fmt(name, getattr(P, name)), text, flags=re.S | re.M)
        if n != 1:
            raise RuntimeError(f"could not find table {name} in {path}")
    path.write_text(text)


def _fmt(name: str, table: dict[str, tuple[float, ...]]) -> str:
    rows = "\n".join(f"    {k!r}: {tuple(float(x) for x in v)}," for k, v in table.items())
    return f"{name}: dict[str, tuple[float, ...]] = {{\n{rows}\n}}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m backend.sim.fit", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10,
                    help=f"fit trials per setting (seeds {FIT_FIRST_SEED}..)")
    ap.add_argument("--iters", type=int, default=4)
    ap.add_argument("--write", action="store_true", help="rewrite the tables in params.py")
    args = ap.parse_args(argv)
    seeds = list(range(FIT_FIRST_SEED, FIT_FIRST_SEED + args.seeds))
    if args.iters:
        fit_speed_energy(seeds, args.iters)
    errors = measure_errors(seeds)
    worst_v = max(abs(ev) for rows in errors.values() for ev, _ in rows)
    worst_e = max(abs(ee) for rows in errors.values() for _, ee in rows)
    print(f"after the fit, on the fit seeds: worst speed error {100 * worst_v:.2f} %, "
          f"worst J/m error {100 * worst_e:.2f} %")
    if args.write:
        write_params()
    for name in FITTED_TABLES:
        print(_fmt(name, getattr(P, name)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
