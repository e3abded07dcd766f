"""``gaitwise calibrate``: the simulator's speed and energy per metre per terrain x fc x leg.

Runs the thesis's flag-post trials in the simulator (5 seeded 20 m runs per setting by
default) and prints the tables next to the thesis's (facts.json), or all of it as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="measure the simulator's ground speed and energy per metre (terrain x fc x leg)",
        description="Run seeded flag-post trials in the simulator, as the thesis did on the "
        "robot, and print ground speed and energy per metre per terrain and cycle frequency, "
        "the re-derived Table 3-1, the RHex vs Ninja leg comparison on tile and the "
        "Buehler vs wheel-mode current spikes.",
    )
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.add_argument("--seeds", type=_positive_int, default=5,
                   help="trials per setting (default 5, like the thesis)")
    p.add_argument("--distance", type=_positive_float, default=20.0, metavar="M",
                   help="trial length in metres (default 20)")
    p.add_argument("--separability", action="store_true",
                   help="also measure terrain separability (PCA 2 + LDA, thesis ch. 5)")
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from backend.sim.calibrate import calibrate

    if args.json:
        result = calibrate(seeds=args.seeds, distance_m=args.distance,
                           separability=args.separability)
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    from rich.console import Console
    from rich.progress import Progress

    console = Console()
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("calibrating", total=None)
        result = calibrate(seeds=args.seeds, distance_m=args.distance,
                           separability=args.separability,
                           progress=lambda label: bar.update(task, description=label))
    _print_tables(console, result)
    return 0


def _thesis() -> dict[str, Any]:
    """The thesis's tables (facts.json copy in ``backend.sim.targets``) in facts.json keys."""
    from backend.sim import targets as T

    return {
        "calibration_ground_speed_mps": {k: list(v) for k, v in T.GROUND_SPEED_MPS.items()},
        "calibration_energy_per_metre_j": {k: list(v) for k, v in
                                           T.ENERGY_PER_METRE_J.items()},
        "table_3_1_optimal_fc": T.TABLE_3_1,
    }


def _print_tables(console: Any, result: dict[str, Any]) -> None:
    from rich.table import Table

    facts = _thesis()
    fcs = result["fc_hz"]
    for key, title, unit in (("ground_speed_mps", "Ground speed", "m/s"),
                             ("energy_per_metre_j", "Energy per metre", "J/m")):
        ref = facts.get(f"calibration_{key}") if facts else None
        table = Table(title=f"{title} ({unit}), mean of {len(result['seeds'])} trials of "
                      f"{result['distance_m']:g} m" + ("  [thesis calibration]" if ref else ""))
        table.add_column("terrain")
        for fc in fcs:
            table.add_column(f"fc {fc}", justify="right")
        for terrain, values in result[key].items():
            cells = []
            for j, v in enumerate(values):
                if ref:
                    r = ref[terrain][j]
                    cells.append(f"{v:.3f} [{r:g}] {100 * (v / r - 1):+.1f}%")
                else:
                    cells.append(f"{v:.3f}")
            table.add_row(terrain, *cells)
        console.print(table)
    t31 = Table(title="Table 3-1 re-derived (thesis in brackets)")
    t31.add_column("terrain")
    t31.add_column("max ground speed fc", justify="right")
    t31.add_column("acceptable power fc", justify="right")
    ref31 = facts.get("table_3_1_optimal_fc", {}) if facts else {}
    for terrain, row in result["table_3_1"].items():
        r = ref31.get(terrain, {})
        t31.add_row(terrain, f"{row['max_ground_speed_fc']} [{r.get('max_ground_speed_fc')}]",
                    f"{row['acceptable_power_fc']} [{r.get('acceptable_power_fc')}]")
    console.print(t31)
    legs = result["legs"]
    tl = Table(title="Legs on tile: speed m/s | J/m per fc")
    tl.add_column("leg")
    for fc in legs["fc_hz"]:
        tl.add_column(f"fc {fc}", justify="right")
    tl.add_column("sit-to-stand peak A", justify="right")
    tl.add_column("idle A", justify="right")
    for leg in ("rhex", "ninja"):
        d = legs[leg]
        tl.add_row(leg, *(f"{v:.2f} | {e:.0f}" for v, e in zip(
            d["ground_speed_mps"], d["energy_per_metre_j"], strict=True)),
            f"{d['sit_to_stand_peak_a']:.2f}", f"{d['idle_current_a']:.2f}")
    console.print(tl)
    sep = result.get("separability")
    if sep:
        ts = Table(title="Separability: PCA 2 + LDA accuracy, leave-one-trial-out "
                   "(thesis: 92.11 % four terrains at 1.332 Hz; Fig 5-6 best fc per pair)")
        ts.add_column("terrains")
        for fc in fcs:
            ts.add_column(f"fc {fc}", justify="right")
        ts.add_column("best fc", justify="right")
        ts.add_row("all four", *(f"{100 * sep['four_terrain_accuracy'][str(fc)]:.1f}%"
                                 for fc in fcs), "")
        for pair, accs in sep["pair_accuracy"].items():
            ts.add_row(pair.replace("|", " vs "), *(f"{100 * a:.1f}%" for a in accs),
                       str(sep["best_fc"][pair]))
        console.print(ts)
    gv = result["gait_variants"]
    console.print(
        f"Touchdown current spikes on {gv['terrain']} at {gv['fc_hz']} Hz: Buehler "
        f"{gv['buehler_tripod']['spike_amplitude_a']:.2f} A vs wheel "
        f"{gv['wheel_tripod']['spike_amplitude_a']:.2f} A (x{gv['ratio']:.2f})")
