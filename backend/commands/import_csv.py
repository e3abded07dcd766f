"""``gaitwise import-csv FILE --columns MAP -o OUT``: a plain CSV log as a recording."""

from __future__ import annotations

import argparse
import json
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, mcap, pydantic schemas...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "import-csv",
        help="convert a plain CSV log to a recording by a column map",
        description="Read a CSV log and write a gaitwise recording (/robot/sensors at the "
        "log's own times). --columns says which column is which sensor: a shipped map by "
        "name (dogsurf: the DogSurf Go1 IMU logs of ../shared/data/dogsurf), a TOML file "
        "([csv] header, delimiter; [time] column, unit; [columns] field = column or {column, "
        "scale, offset}; [gait] column), or inline 't=9:ms,accel_x=0*0.000598,...' "
        "(field=index[*scale]; fields accel_x/y/z m/s^2, gyro_x/y/z rad/s, leg_angle_0..5 rad, "
        "current_0..5 A, battery_v, battery_a). Unmapped fields are 0: an IMU-only log trains "
        "with PipelineConfig packets = \"window\". FILE is read only; an existing OUT is "
        "replaced only with --force.",
    )
    p.add_argument("file", metavar="FILE", help="the CSV log")
    p.add_argument("--columns", required=True, metavar="MAP",
                   help="column map: shipped name (dogsurf), TOML file, or inline t=I:UNIT,...")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="recording to write")
    p.add_argument("--gait", default="A",
                   help="catalogue gait of every frame unless the map has a [gait] column "
                   "(default A)")
    p.add_argument("--force", action="store_true", help="replace OUT if it exists")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from backend.sources.csv_import import import_csv

    report = import_csv(args.file, args.output, args.columns, gait=args.gait, force=args.force)
    if args.json:
        print(json.dumps({"output": args.output, "frames": report.frames,
                          "start_ns": report.start_ns, "end_ns": report.end_ns,
                          "gaits": report.gaits, "notes": report.notes}, indent=2))
        return 0
    span = (report.end_ns - report.start_ns) / 1e9
    print(f"wrote {report.frames} frames ({span:.2f} s) to {args.output}")
    print(f"  gaits: {', '.join(report.gaits)}")
    for note in report.notes:
        print(f"  note: {note}")
    return 0
