"""``gaitwise recover IN OUT``: make a truncated or unfinished recording a valid file."""

from __future__ import annotations

import argparse
import json
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "recover",
        help="rewrite the readable part of a truncated/unfinished recording into a valid one",
        description="Read IN (never modified) up to its first incomplete or damaged record and "
        "write every complete message, schema, channel and metadata record to OUT as a finished "
        "MCAP file. Prints how many messages were saved and the time span they cover. Use it "
        "after a crash, kill -9 or a full disk. OUT must be a new file: recover never "
        "replaces one (delete it first to redo a recovery) and writes nothing when no "
        "message could be saved.",
    )
    p.add_argument("input", metavar="IN", help="the damaged recording (read only)")
    p.add_argument("output", metavar="OUT",
                   help="the new, valid recording to write (must not exist; never IN)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from backend.recording.recover import recover

    report = recover(args.input, args.output)
    if args.json:
        print(json.dumps({
            "input": args.input, "output": args.output, "messages": report.messages,
            "start_ns": report.start_ns, "end_ns": report.end_ns,
            "duration_s": report.duration_s, "channels": report.channels,
            "was_complete": report.was_complete, "problem": report.problem,
            "bytes_kept": report.bytes_kept, "bytes_total": report.bytes_total,
        }, indent=2))
        return 0
    if report.was_complete:
        print(f"{args.input} was already complete; copied it.")
    else:
        print(f"{args.input}: readable up to byte {report.bytes_kept} of {report.bytes_total} "
              f"({report.problem})")
    assert report.start_ns is not None and report.end_ns is not None  # else recover refused
    print(f"saved {report.messages} messages to {args.output}, covering "
          f"{report.start_ns / 1e9:.3f} s .. {report.end_ns / 1e9:.3f} s "
          f"({report.duration_s:.3f} s)")
    for topic, n in sorted(report.channels.items()):
        print(f"  {topic:<20} {n:>8}")
    return 0
