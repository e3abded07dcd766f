"""``gaitwise experiments``: the thesis experiments' headline numbers (text or ``--json``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "experiments",
        help="run the thesis experiments and print their headline numbers",
        description="Reproduce the thesis's experiments (chapters 3-5) on the simulator and on "
        "semi-synthetic data, and print the headline numbers beside the thesis's: four-terrain "
        "and two-class accuracy, gait-choice error vs Ts, decision latency, and time and energy "
        "on the beach and patchwork courses for every fixed gait, the thesis's rule, ours and "
        "an oracle. The full run takes a few minutes; --quick uses reduced sizes.",
    )
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.add_argument("--quick", action="store_true",
                   help="reduced sizes (seconds instead of minutes; numbers noisier)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    from backend.experiments.parts import OPTIONAL_HELP, PARTS  # plain data: no start-up cost

    p.add_argument("--only", action="append", default=None, metavar="PART",
                   help=f"run only these parts (repeatable): {', '.join(PARTS)}; and "
                   + "; ".join(f"{k} ({v})" for k, v in OPTIONAL_HELP.items()))
    p.add_argument("--data", type=Path, default=None, metavar="FOLDER",
                   help="the real parts (real, unknown) on your robot's runs: FOLDER/<surface>/"
                   "*.csv (CSV logs, read by --columns) or *.mcap (gaitwise recordings, e.g. "
                   "from import-ros2); two runs per surface, two surfaces (three for "
                   "unknown) (default: ../shared/data/dogsurf)")
    p.add_argument("--columns", default="dogsurf", metavar="MAP",
                   help="the column map the runs are read by, as gaitwise import-csv takes it: "
                   "a shipped name, a TOML file or inline (default: dogsurf)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    from backend.experiments.parts import OPTIONAL_PARTS, PARTS
    from backend.experiments.suite import format_headline, headline

    parts = tuple(args.only) if args.only else PARTS
    bad = [p for p in parts if p not in PARTS + OPTIONAL_PARTS]
    if bad:
        raise ValueError(f"--only {bad[0]!r} is not a part; valid parts: "
                         f"{list(PARTS + OPTIONAL_PARTS)}")
    own = args.data is not None or args.columns != "dogsurf"
    if own and not {"real", "unknown"} & set(parts):
        raise ValueError("--data and --columns are read by the real parts only (--only real, "
                         f"--only unknown); the parts asked for are {', '.join(parts)}")
    if args.data is not None and not args.data.is_dir():
        what = "not a folder" if args.data.exists() else "no such folder"
        raise ValueError(f"--data {args.data}: {what}; give the folder of per-surface runs "
                         "(FOLDER/<surface>/*.csv or *.mcap)")
    if "real" in parts and args.data is None:
        from backend.core.shared_data import dogsurf_dir, missing_text

        if not dogsurf_dir().is_dir():
            raise ValueError(f"--only real: {missing_text(dogsurf_dir())} (or give your own "
                             "runs with --data FOLDER)")
    from backend.experiments.real import imu_map, load_windows
    from backend.experiments.suite import RealData
    from backend.experiments.unknown import MIN_SURFACES

    imu_map(args.columns)  # a bad map is said before any part runs
    if args.data is not None:
        # your own runs: what they cannot give is an error up front, not a part skipped
        # after the others ran (read once: the parts read the same windows again from memory)
        found = load_windows(args.data, columns=args.columns)
        if "unknown" in parts and len(found) < MIN_SURFACES:
            raise ValueError(
                f"--data {args.data}: {len(found)} surfaces with two usable runs "
                f"({', '.join(found)}); the unknown part leaves one out and needs at least "
                f"{MIN_SURFACES} (--only real needs 2)")
    result = headline(seed=args.seed, quick=args.quick, parts=parts,
                      progress=not args.json and sys.stderr.isatty(),
                      data=RealData(args.data, args.columns))
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=False))
    else:
        print(format_headline(result))
    return 0
