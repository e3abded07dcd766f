"""The catalogue of recordings: what each run holds, from summaries only.

For a finished file only the footer, the summary section (statistics: message counts per
channel, time span) and the two metadata records are read — never the messages — so listing a
folder of hour-long runs is instant. An unfinished file is listed as ``unfinished`` (with the
run metadata from its first kilobytes and a hint to recover it); a file that is not MCAP at all
is listed as ``broken``. Listing never raises for a bad file and never modifies one.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from mcap.reader import make_reader

from backend.recording.scan import MAGIC, scan
from backend.recording.writer import META_RUN, META_SUMMARY, decode_metadata

Status = Literal["ok", "unfinished", "broken"]
_HEAD_BYTES = 256 * 1024  # header + run metadata come first; this is plenty
_LIVE_S = 10.0  # an unfinished file modified this recently is probably still being written


@dataclass
class RecordingInfo:
    """One catalogue row (times in ns; sizes in bytes)."""

    path: str
    name: str
    size_bytes: int
    status: Status
    problem: str | None = None
    started_utc: str | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    course: str | None = None
    seed: int | None = None
    leg_type: str | None = None
    source: str | None = None
    messages: int | None = None
    channels: dict[str, int] = field(default_factory=dict)
    terrains: list[str] = field(default_factory=list)
    estimated_terrains: list[str] = field(default_factory=list)
    gaits: list[str] = field(default_factory=list)
    gait_switches: int | None = None
    operator_commands: int | None = None

    @property
    def duration_s(self) -> float | None:
        if self.start_ns is None or self.end_ns is None:
            return None
        return (self.end_ns - self.start_ns) / 1e9

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["duration_s"] = self.duration_s
        return d


def _apply_run_metadata(info: RecordingInfo, raw: dict[str, str]) -> None:
    # Strings stay as written (a course called "null" is a course), numbers come back.
    meta = decode_metadata(raw)
    info.started_utc = raw.get("started_utc")
    info.course = raw.get("course")
    seed = meta.get("seed")
    info.seed = seed if isinstance(seed, int) else None
    info.leg_type = raw.get("leg_type")
    info.source = raw.get("source")


def _apply_summary(info: RecordingInfo, raw: dict[str, str]) -> None:
    meta = decode_metadata(raw)
    info.terrains = list(meta.get("terrains", []))
    info.estimated_terrains = list(meta.get("estimated_terrains", []))
    info.gaits = list(meta.get("gaits", []))
    switches = meta.get("gait_switches")
    info.gait_switches = switches if isinstance(switches, int) else None
    commands = meta.get("operator_commands")
    info.operator_commands = commands if isinstance(commands, int) else None


def describe(path: Path | str) -> RecordingInfo:
    """The catalogue row of one file; a bad file gives status ``broken`` or ``unfinished``."""
    p = Path(path)
    info = RecordingInfo(path=str(p), name=p.name, size_bytes=0, status="broken")
    try:
        info.size_bytes = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(_HEAD_BYTES)
            if head[:8] != MAGIC:
                info.problem = f"not an MCAP file (starts with {head[:8]!r})"
                return info
            f.seek(max(0, info.size_bytes - 8))
            finished = f.read(8) == MAGIC and info.size_bytes > 16
            if finished:
                f.seek(0)
                reader = make_reader(f)
                summary = reader.get_summary()
                metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            else:
                summary, metadata = None, {}
    except Exception as exc:  # any failure in a foreign or damaged file is a "broken" row
        info.problem = f"unreadable: {type(exc).__name__}: {exc}"
        return info
    if summary is None or summary.statistics is None:
        info.status = "unfinished"
        fix = f"`gaitwise recover {p} {p.with_name(p.stem + '-recovered.mcap')}`"
        age_s = time.time() - p.stat().st_mtime
        if age_s < _LIVE_S:  # the recorder pushes at least every second while it runs
            info.problem = (f"being recorded now (written {age_s:.0f} s ago); if nothing is "
                            f"recording it, it was not finished: recover it with {fix}")
        else:
            info.problem = f"not finished (crash, kill or full disk): recover it with {fix}"
        _apply_run_metadata(info, scan(head).metadata.get(META_RUN, {}))
        return info
    info.status = "ok"
    stats = summary.statistics
    info.messages = stats.message_count
    if stats.message_count:
        info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
    for cid, n in stats.channel_message_counts.items():
        ch = summary.channels.get(cid)
        if ch is not None:
            info.channels[ch.topic] = info.channels.get(ch.topic, 0) + n
    _apply_run_metadata(info, metadata.get(META_RUN, {}))
    _apply_summary(info, metadata.get(META_SUMMARY, {}))
    if info.operator_commands is None:
        info.operator_commands = info.channels.get("/operator/command", 0)
    return info


def list_recordings(folder: Path | str) -> list[RecordingInfo]:
    """Rows for every ``*.mcap`` in ``folder`` and its direct subfolders, sorted by name.

    Names from ``recording_path`` start with the UTC start time, so this is start order.
    Raises ValueError when ``folder`` is not a directory.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"recordings folder {d} does not exist or is not a directory; "
                         "pass --recordings-dir or set GAITWISE_RECORDINGS_DIR")
    files = sorted({*d.glob("*.mcap"), *d.glob("*/*.mcap")}, key=lambda q: (q.name, str(q)))
    return [describe(f) for f in files if f.is_file()]
