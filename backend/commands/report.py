"""``gaitwise report``: the thesis figures side by side with ours, as PNG + report.md."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "report",
        help="write the thesis figures reproduced (PNG) and report.md",
        description="Run every experiment and write one PNG per thesis figure plus report.md, "
        "which puts the thesis's value beside each of ours. Every decision figure shows the "
        "thesis's rule (maximum appearance, DPs = 3) and ours (Bayesian terrain filter) on "
        "the same data.",
    )
    p.add_argument("-o", "--output", type=Path, default=Path("report"),
                   help="output folder (default: report/)")
    p.add_argument("--quick", action="store_true", help="reduced sizes (faster, noisier)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    from backend.experiments.report import write_report

    path = write_report(Path(args.output), seed=args.seed, quick=args.quick, progress=True)
    print(f"wrote {path}")
    return 0
