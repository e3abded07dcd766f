"""``gaitwise recordings``: list recorded runs from their MCAP summaries (never whole files)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "recordings",
        help="list recorded runs (start, duration, course, terrains, gait switches, size)",
        description="List the MCAP recordings in the recordings folder and its direct "
        "subfolders (e.g. sample/): start time, duration, course, seed, terrains visited, gait "
        "switches, operator commands, message counts and size. Only each file's summary and "
        "metadata are read. A file that was not finished (crash, kill, full disk) is listed "
        "as 'unfinished' (fix it with `gaitwise recover IN OUT`); a file that is not MCAP as "
        "'broken'.",
    )
    p.add_argument("--recordings-dir", default=None, metavar="DIR",
                   help="folder to list (default: GAITWISE_RECORDINGS_DIR or ./recordings)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000  # type: ignore[assignment]
    return f"{n} B"


def _shown_name(path: str, folder: Path) -> str:
    """A row's file name, with its subfolder when it is in one (two runs can share a name)."""
    try:
        return Path(path).resolve().relative_to(Path(folder).resolve()).as_posix()
    except ValueError:
        return Path(path).name


def run(args: argparse.Namespace) -> int:
    from backend.core.settings import load_settings
    from backend.recording.catalogue import list_recordings

    folder = load_settings(recordings_dir=args.recordings_dir).recordings_dir
    rows = list_recordings(folder)
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], indent=2))
        return 0
    if not rows:
        print(f"no recordings in {folder}")
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"recordings in {folder}")
    for col in ("name", "status", "start (UTC)", "duration", "course", "seed", "terrains",
                "gait switches", "operator cmds", "messages", "size"):
        table.add_column(col, no_wrap=col == "name", overflow="fold")
    for r in rows:
        dur = f"{r.duration_s:.1f} s" if r.duration_s is not None else "-"
        table.add_row(
            _shown_name(r.path, folder), r.status,
            r.started_utc or "-", dur, r.course or "-", "-" if r.seed is None else str(r.seed),
            ", ".join(r.terrains or r.estimated_terrains) or "-",
            "-" if r.gait_switches is None else str(r.gait_switches),
            "-" if r.operator_commands is None else str(r.operator_commands),
            "-" if r.messages is None else str(r.messages), _size(r.size_bytes),
        )
    console = Console(width=200)
    console.print(table)
    for r in rows:
        if r.problem:
            console.print(f"{r.name}: {r.status}: {r.problem}", highlight=False, soft_wrap=True)
    return 0
