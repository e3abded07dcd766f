"""``gaitwise train``: train the per-gait classifier bank and save it as the default model."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the per-gait terrain classifiers (from recordings or a simulated set)",
        description="Train one terrain classifier per gait (thesis Fig 5-2, Algorithm 1): "
        "packets of each gait are standardised, reduced by PCA and clustered without labels "
        "by the time-dependent cost; the true terrain labels of the training runs only name "
        "the clusters. The bank, the per-gait trust of the Bayes filter and the model "
        "hash are written to -o (default: the models folder's default.json, which the "
        "console loads). Without --recordings, or with --simulated, the training set is "
        "simulated: patchwork walks over concrete, grass, dry and wet sand for gaits A-D and "
        "a swim ashore.",
    )
    p.add_argument(
        "--recordings",
        nargs="+",
        metavar="MCAP",
        default=None,
        help="recorded runs with ground truth (/robot/truth) to train from",
    )
    p.add_argument(
        "--simulated",
        action="store_true",
        help="train on the simulated training set (the default without --recordings)",
    )
    p.add_argument(
        "--classifier",
        choices=("linear", "knn"),
        default="linear",
        help="per-gait classifier: linear (softmax) or knn (k = 3); default linear",
    )
    p.add_argument(
        "--components",
        type=int,
        default=2,
        metavar="NF",
        help="PCA features per gait (thesis: 2; the default)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the simulated set and the training (default GAITWISE_SEED or 0)",
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        metavar="PATH",
        help="model file to write (default: <models dir>/default.json)",
    )
    p.add_argument(
        "--models-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="models folder (default GAITWISE_MODELS_DIR, else the per-user cache folder)",
    )
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from backend.core.settings import load_settings
    from backend.models.store import default_model_path, save_bank
    from backend.models.training import train_from_recordings, train_simulated

    if args.recordings and args.simulated:
        raise ValueError("give either --recordings or --simulated, not both")
    if args.components < 1:
        raise ValueError(f"--components must be >= 1, got {args.components}")
    settings = load_settings(seed=args.seed, models_dir=args.models_dir)
    if args.recordings:
        missing = [r for r in args.recordings if not Path(r).is_file()]
        if missing:
            raise FileNotFoundError(f"no such recording: {', '.join(missing)}")
    out = args.output if args.output is not None else default_model_path(settings)
    # The bar goes to stderr's terminal; --json keeps stdout clean for the summary.
    show_bar = not args.json and sys.stderr.isatty()
    t0 = time.perf_counter()
    if args.recordings:
        bank = train_from_recordings(
            args.recordings,
            classifier=args.classifier,
            seed=settings.seed,
            progress=show_bar,
            n_components=args.components,
        )
        source = "recordings"
    else:
        bank = train_simulated(
            classifier=args.classifier,
            seed=settings.seed,
            progress=show_bar,
            n_components=args.components,
        )
        source = "simulated"
    elapsed = time.perf_counter() - t0
    digest = save_bank(bank, out)
    trust = getattr(bank, "trust", {})
    summary = {
        "path": str(out),
        "model_hash": digest,
        "source": source,
        "classifier": args.classifier,
        "n_components": args.components,
        "seed": settings.seed,
        "train_s": round(elapsed, 2),
        "gaits": {
            g: {
                "terrains": list(bank.model(g).terrains),
                "n_train": (bank.model(g).info or {}).get("n_train"),
                "train_accuracy": (bank.model(g).info or {}).get("train_accuracy"),
                "temperature": trust[g].temperature if g in trust else None,
            }
            for g in bank.gaits
        },
        "skipped": dict(bank.skipped),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"classifier bank ({args.classifier}, {source}) in {elapsed:.1f} s")
    for col in ("gait", "terrains", "packets", "train accuracy", "temperature"):
        table.add_column(col)
    for g, info in summary["gaits"].items():  # type: ignore[union-attr]
        acc = info["train_accuracy"]
        temp = info["temperature"]
        table.add_row(
            g,
            ", ".join(info["terrains"]),
            str(info["n_train"]),
            "-" if acc is None else f"{100 * acc:.1f} %",
            "-" if temp is None else f"{temp:.2f}",
        )
    console = Console()
    console.print(table)
    for g, why in bank.skipped.items():
        console.print(f"skipped gait {g}: {why}")
    console.print(f"saved {out}  (model hash {digest[:12]})")
    return 0
