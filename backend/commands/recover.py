"""``gaitwise recover IN OUT``: make a truncated or unfinished recording a valid file."""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "recover",
        help="rewrite the readable part of a truncated/unfinished recording into a valid one",
        description="Read IN (never modified) and write every complete message, schema, "
        "channel and metadata record to OUT as a finished MCAP file. A damaged stretch in the "
        "middle (a chunk that fails its checks) is skipped and the data after it kept; each "
        "skipped stretch is printed with the times it leaves out, and the gaps are written "
        "into OUT's summary. Reading stops where the file's structure itself is lost (a cut). "
        "Prints how many messages were saved and the time span they cover. Use it after a "
        "crash, kill -9, a full disk or a bad card. OUT must be a new file: recover never "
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
            "gaps": [dataclasses.asdict(g) for g in report.gaps],
        }, indent=2))
        return 0
    if report.was_complete:
        print(f"{args.input} was already complete; copied it.")
    elif report.problem:
        print(f"{args.input}: readable up to byte {report.bytes_kept} of {report.bytes_total} "
              f"({report.problem})")
    if report.gaps:
        print(f"{args.input}: skipped {len(report.gaps)} damaged stretch(es); the saved run "
              "has gaps (also noted in its summary):")
        for g in report.gaps:
            print(f"  bytes {g.start_byte}..{g.end_byte} ({g.reason}): nothing saved "
                  f"{_span(g.after_ns, g.before_ns)}")
    assert report.start_ns is not None and report.end_ns is not None  # else recover refused
    print(f"saved {report.messages} messages to {args.output}, covering "
          f"{report.start_ns / 1e9:.3f} s .. {report.end_ns / 1e9:.3f} s "
          f"({report.duration_s:.3f} s)")
    for topic, n in sorted(report.channels.items()):
        print(f"  {topic:<20} {n:>8}")
    return 0


def _span(after_ns: int | None, before_ns: int | None) -> str:
    left = "the start" if after_ns is None else f"{after_ns / 1e9:.3f} s"
    right = "the end" if before_ns is None else f"{before_ns / 1e9:.3f} s"
    return f"between {left} and {right}"
