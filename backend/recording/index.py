"""A recording's index for the replay timeline: duration, terrain stretches, markers.

``build_index(path)`` reads the file once with the tolerant scanner (``backend.recording.scan``:
raw payloads, damaged stretches skipped and listed) and keeps what a timeline draws for the
whole run, so a replay opened for the first time can show what lies ahead:

- ``truth``: the ground-truth terrain (``/robot/truth``, simulated runs only) as stretches;
- ``estimate``: the terrain the pipeline estimated when the run was recorded
  (``/pipeline/terrain``); a what-if replay may estimate otherwise, the live /ws says that;
- ``markers``: gait switches (``/pipeline/gait`` with ``switched``), operator commands
  (``/operator/command``, without the replay controls, lease keeping and robot acks) and
  operator events (``/operator/event``).

Times are seconds on the replay's own clock: 0 is the first ``/robot/sensors`` frame, as
``ReplaySource.position_ns``. Sizes are bounded: a terrain row with more than ``max_bands``
stretches is thinned to ``max_bands`` equal bins (each the terrain that covers most of it,
then neighbours of one terrain merged), markers beyond ``max_markers`` are thinned evenly per
kind; the result says both (``thinned``, ``*_total``).

Speed: a finished file is read through its own summary (chunk indexes and message indexes,
``_indexed``): only the index's channels' messages are touched, each chunk still passes its
CRC and each message record is checked against its index; an unfinished, damaged or unindexed
file (or any failed check) goes through the tolerant scanner instead, which walks every
record. The truth channel (one message per frame) is not JSON-decoded: its only string field
is the terrain, so one regex over the joined payloads finds them all (checked: one per
message, else it falls back to decoding). The other channels are small and bulk-decoded.
Decompressing the chunks is most of what is left. ``IndexCache`` keeps built indexes by
(path, size, mtime).
"""

from __future__ import annotations

import re
import struct
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.reader import SeekingReader

from backend.recording.errors import MissingChannelError, RecordingError
from backend.recording.reader import (
    _gap_span,
    damage_text,
    decode_json_payloads,
    read_file_bytes,
)
from backend.recording.scan import ChannelData, scan
from backend.recording.writer import META_SUMMARY, decode_metadata

SENSORS = "/robot/sensors"
TRUTH = "/robot/truth"
TERRAIN = "/pipeline/terrain"
GAIT = "/pipeline/gait"
COMMAND = "/operator/command"
EVENT = "/operator/event"
TOPICS = (SENSORS, TRUTH, TERRAIN, GAIT, COMMAND, EVENT)

MAX_BANDS = 2000
MAX_MARKERS = 2000
# Commands that move the replay or keep the lease, and the robot's acks: not events of a run.
_QUIET = re.compile(r"^(replay_|lease$|heartbeat$|release$|ack$|alarm_ack$)")
# Events about the source itself (a console's recording of a replay: "now playing ...", its
# end, its read notes), not a moment of the run: no marker (as the console's timeline).
_SOURCE_EVENTS = re.compile(r"source_(changed|ended|note)$")
# No escapes: a name with one does not match, the count differs and the payloads are decoded.
_TRUTH_TERRAIN = re.compile(rb'"terrain":"([^"\\]*)"')
_T_NS = re.compile(rb'"t_ns":(-?\d+)')
_LABEL_CHARS = 160


@dataclass(frozen=True)
class Stretch:
    """One terrain from ``start_s`` to ``end_s`` (seconds on the replay's clock)."""

    start_s: float
    end_s: float
    terrain: str


@dataclass(frozen=True)
class Marker:
    """A gait switch, command or event at ``t_s``; ``label`` in plain words."""

    t_s: float
    kind: str  # "gait" | "command" | "event"
    label: str
    severity: str = "info"


@dataclass
class RecordingIndex:
    """The whole recording as the timeline draws it (see the module docstring)."""

    name: str
    path: str
    duration_s: float
    start_ns: int
    truth: list[Stretch]
    estimate: list[Stretch]
    markers: list[Marker]
    truth_total: int = 0
    estimate_total: int = 0
    markers_total: int = 0
    thinned: bool = False
    max_bands: int = MAX_BANDS
    complete: bool = True
    problem: str | None = None
    notes: list[str] = field(default_factory=list)
    build_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def stretches_of(times: Sequence[int], names: Sequence[str], origin: int,
                 end_s: float) -> list[Stretch]:
    """Runs of equal ``names`` (in time order) as stretches, in s from ``origin`` up to
    ``end_s``; each lasts to the next one."""
    out: list[Stretch] = []
    cur: str | None = None
    start = 0.0
    for t, name in zip(times, names, strict=True):
        if name == cur:
            continue
        s = min(max((t - origin) / 1e9, 0.0), end_s)
        if cur is not None and s > start:
            out.append(Stretch(start, s, cur))
        if cur is None or s > start:
            start = s
        cur = name  # (a stretch of no length is taken over by the next terrain)
    if cur is not None and end_s > start:
        out.append(Stretch(start, end_s, cur))
    return _merge(out)


def _merge(stretches: list[Stretch]) -> list[Stretch]:
    out: list[Stretch] = []
    for s in stretches:
        if out and out[-1].terrain == s.terrain and abs(out[-1].end_s - s.start_s) < 1e-9:
            out[-1] = Stretch(out[-1].start_s, s.end_s, s.terrain)
        else:
            out.append(s)
    return out


def thin(stretches: list[Stretch], duration_s: float, max_bands: int) -> list[Stretch]:
    """At most ``max_bands`` stretches: equal bins, each the terrain covering most of it."""
    if len(stretches) <= max_bands or duration_s <= 0:
        return stretches
    width = duration_s / max_bands
    bins: list[Stretch] = []
    j = 0
    for b in range(max_bands):
        lo, hi = b * width, (b + 1) * width
        cover: dict[str, float] = {}
        while j < len(stretches) and stretches[j].end_s <= lo:
            j += 1
        k = j
        while k < len(stretches) and stretches[k].start_s < hi:
            s = stretches[k]
            cover[s.terrain] = cover.get(s.terrain, 0.0) + min(s.end_s, hi) - max(s.start_s, lo)
            k += 1
        if cover:
            bins.append(Stretch(lo, hi, max(cover, key=lambda t: cover[t])))
    return _merge(bins)


def _truth_names(payloads: list[bytes]) -> list[str]:
    """The terrain of each truth message: one regex over all (TruthMsg has no other string)."""
    joined = b"\n".join(payloads)
    found = _TRUTH_TERRAIN.findall(joined)
    if len(found) == len(payloads):
        names = {f: f.decode("utf-8", "replace") for f in set(found)}
        return [names[f] for f in found]
    rows = decode_json_payloads(payloads, topic=TRUTH)  # foreign layout: decode them all
    return [str(r.get("terrain", "?")) if isinstance(r, dict) else "?" for r in rows]


def _short(text: Any) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= _LABEL_CHARS else s[:_LABEL_CHARS - 1] + "…"


def _markers(data: dict[str, ChannelData], origin: int, end_s: float) -> list[Marker]:
    out: list[Marker] = []

    def place(t: Any) -> float | None:
        if type(t) is not int:
            return None
        s = (t - origin) / 1e9
        return min(max(s, 0.0), end_s) if -0.05 <= s <= end_s + 0.05 else None

    gait = data[GAIT]
    switched = [p for p in gait.payload if b'"switched":true' in p]
    for d in decode_json_payloads(switched, topic=GAIT):
        t = place(d.get("t_ns")) if isinstance(d, dict) else None
        if t is not None and d.get("switched") is True:
            out.append(Marker(t, "gait", _short(f"gait {d.get('current_gait')} → "
                                                f"{d.get('chosen_gait')}")))
    for d in decode_json_payloads(data[COMMAND].payload, topic=COMMAND):
        if not isinstance(d, dict) or _QUIET.match(str(d.get("command", ""))):
            continue
        t = place(d.get("t_ns"))
        if t is None or d.get("operator") == "robot":
            continue
        what = str(d.get("command", "?")).replace("_", " ")
        sev = "info" if d.get("accepted") else "warning"
        out.append(Marker(t, "command", _short(f"{d.get('operator', '?')}: {what}"), sev))
    for d in decode_json_payloads(data[EVENT].payload, topic=EVENT):
        t = place(d.get("t_ns")) if isinstance(d, dict) else None
        if t is not None and not _SOURCE_EVENTS.match(str(d.get("kind", ""))):
            sev = str(d.get("severity", "info"))
            out.append(Marker(t, "event", _short(d.get("message") or d.get("kind") or "event"),
                              sev if sev in ("info", "warning", "error") else "info"))
    out.sort(key=lambda m: m.t_s)
    return out


def _thin_markers(markers: list[Marker], max_markers: int) -> list[Marker]:
    """Evenly thinned per kind, commands and events kept before gait switches."""
    if len(markers) <= max_markers:
        return markers
    by_kind: dict[str, list[Marker]] = {}
    for m in markers:
        by_kind.setdefault(m.kind, []).append(m)
    budget = max_markers
    kept: list[Marker] = []
    kinds = sorted(by_kind, key=lambda k: len(by_kind[k]))  # the rare kinds first
    for left, kind in zip(range(len(kinds), 0, -1), kinds, strict=True):
        ms, share = by_kind[kind], max(1, budget // left)
        take = ms if len(ms) <= share else [ms[i * len(ms) // share] for i in range(share)]
        kept.extend(take)
        budget -= len(take)
    kept.sort(key=lambda m: m.t_s)
    return kept[:max_markers]


_REC = struct.Struct("<BQ")
_MSG_INDEX = struct.Struct("<HI")  # channel id, length of the (log time, offset) pairs
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len


def _chunk_records(buf: bytes, offset: int, dctx: zstandard.ZstdDecompressor) -> bytes:
    """The uncompressed records of the chunk at ``offset``; ValueError if it fails a check."""
    op, length = _REC.unpack_from(buf, offset)
    if op != 0x06:
        raise ValueError(f"no chunk at byte {offset}")
    body = offset + 9
    _start, _end, size, crc, clen = _CHUNK_HEAD.unpack_from(buf, body)
    p = body + _CHUNK_HEAD.size
    compression = bytes(buf[p:p + clen]).decode()
    (rlen,) = struct.unpack_from("<Q", buf, p + clen)
    p += clen + 8
    if p + rlen > body + length:
        raise ValueError(f"chunk at byte {offset} is cut short")
    if compression == "zstd":
        data = dctx.decompress(buf[p:p + rlen], max_output_size=size)
    elif compression == "":
        data = bytes(buf[p:p + rlen])
    else:  # lz4 and others: the tolerant scan reads them
        raise ValueError(f"chunk compression {compression!r}")
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise ValueError(f"chunk at byte {offset} fails its size/CRC check")
    return data


def _indexed(buf: bytes) -> dict[str, ChannelData] | None:
    """The index's channels of a finished file, read by the file's own message indexes.

    Only the messages of ``TOPICS`` are touched (the scanner walks every record, which is
    most of its time); each chunk still passes its CRC and each message record is checked
    against its index (opcode, channel, bounds). None when the file has no usable summary
    or anything fails a check: then the tolerant scan reads it and says what is wrong.
    """
    try:
        summary = SeekingReader(BytesIO(buf), validate_crcs=False).get_summary()
        if summary is None or not summary.chunk_indexes:
            return None
        want = {cid: ch.topic for cid, ch in summary.channels.items()
                if ch.topic in TOPICS and ch.message_encoding == "json"}
        out = {t: ChannelData() for t in TOPICS}
        dctx = zstandard.ZstdDecompressor()
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            ids = [cid for cid in ci.message_index_offsets if cid in want]
            if not ids:
                continue
            data = _chunk_records(buf, ci.chunk_start_offset, dctx)
            arr = np.frombuffer(data, np.uint8)
            for cid in ids:
                pos = ci.message_index_offsets[cid]
                op, _length = _REC.unpack_from(buf, pos)
                ch, n = _MSG_INDEX.unpack_from(buf, pos + 9)
                if op != 0x07 or ch != cid or n % 16:
                    return None
                offs = np.frombuffer(buf, "<u8", count=n // 8,
                                     offset=pos + 15).reshape(-1, 2)[:, 1].astype(np.int64)
                if not len(offs):
                    continue
                if want[cid] == SENSORS:  # only the first and the last frame are needed
                    offs = offs[[0, -1]]
                if offs.max() + 31 > len(data) or (arr[offs] != 0x05).any():
                    return None
                head = arr[offs[:, None] + np.arange(1, 31)]  # length, channel, seq, times
                lens = head[:, 0:8].copy().view("<u8").ravel().astype(np.int64)
                chans = head[:, 8:10].copy().view("<u2").ravel()
                logs = head[:, 14:22].copy().view("<u8").ravel()
                ends = offs + 9 + lens
                if (chans != cid).any() or (lens < 22).any() or ends.max() > len(data):
                    return None
                d = out[want[cid]]
                d.log_time_ns.extend(logs.tolist())
                d.payload.extend([data[a:b] for a, b in
                                  zip((offs + 31).tolist(), ends.tolist(), strict=True)])
        return out
    except Exception:  # untrusted bytes: the tolerant scan decides what is wrong
        return None


def _summary_metadata(buf: bytes) -> dict[str, str]:
    """The ``gaitwise_summary`` metadata of a finished file (by its index), {} if none."""
    try:
        for meta in SeekingReader(BytesIO(buf), validate_crcs=False).iter_metadata():
            if meta.name == META_SUMMARY:
                return dict(meta.metadata)
    except Exception:  # a damaged summary: no note, the data still counts
        pass
    return {}


def _gaps_note(raw: dict[str, str]) -> str | None:
    """One line on the stretches ``gaitwise recover`` skipped, from the file's summary."""
    try:
        gaps = decode_metadata(raw).get("gaps")
    except Exception:
        return None
    if not gaps or not isinstance(gaps, list):
        return None
    spans = ", ".join(_gap_span(g) for g in gaps[:5] if isinstance(g, dict))
    return (f"recovered recording: {len(gaps)} damaged stretch(es) were skipped, the "
            f"timeline has gaps {spans}")


def _first_t_ns(payload: bytes) -> int:
    m = _T_NS.search(payload)
    if m is None:
        raise RecordingError(f"a {SENSORS} message has no t_ns; expected a SensorsMsg")
    return int(m.group(1))


def build_index(path: Path | str, *, max_bands: int = MAX_BANDS,
                max_markers: int = MAX_MARKERS) -> RecordingIndex:
    """The index of the recording at ``path`` (see the module docstring).

    A damaged or unfinished file is indexed as far as the scan kept it (``complete`` false,
    ``problem`` says what is missing). Raises ``NotMcapError`` for a file that is not MCAP,
    ``MissingChannelError`` when it has no sensor frames (nothing to replay).
    """
    t0 = time.perf_counter()
    p = Path(path)
    buf = read_file_bytes(p)
    data = _indexed(buf)  # a finished file: straight to its messages, by its own index
    complete, problem = True, None
    gaps = _gaps_note(_summary_metadata(buf)) if data is not None else None
    if data is None:  # unfinished, damaged or unindexed: what the tolerant scan keeps
        scanned = scan(buf, topics=TOPICS)
        gaps = _gaps_note(scanned.metadata.get(META_SUMMARY, {}))
        data = {t: scanned.topic_data(t) for t in TOPICS}
        complete = scanned.complete and not scanned.damaged
        problem = scanned.problem
        if scanned.damaged:
            problem = "; ".join([*([problem] if problem else []),
                                 damage_text(scanned.damaged)])
    sensors = data[SENSORS]
    if not sensors.payload:
        raise MissingChannelError(f"recording {p} has no {SENSORS} messages: no replay to index")
    origin = _first_t_ns(sensors.payload[0])
    duration_s = max(0.0, (max(_first_t_ns(sensors.payload[-1]), origin) - origin) / 1e9)
    truth = data[TRUTH]
    truth_all = stretches_of(truth.log_time_ns, _truth_names(truth.payload), origin, duration_s)
    est = decode_json_payloads(data[TERRAIN].payload, topic=TERRAIN)
    est_rows = [(d["t_ns"], str(d.get("terrain"))) for d in est
                if isinstance(d, dict) and type(d.get("t_ns")) is int and d.get("terrain")]
    est_rows.sort(key=lambda r: r[0])
    est_all = stretches_of([r[0] for r in est_rows], [r[1] for r in est_rows], origin,
                           duration_s)
    markers_all = _markers(data, origin, duration_s)
    truth_b = thin(truth_all, duration_s, max_bands)
    est_b = thin(est_all, duration_s, max_bands)
    markers = _thin_markers(markers_all, max_markers)
    notes = [gaps] if gaps else []
    if len(truth_b) < len(truth_all) or len(est_b) < len(est_all):
        notes.append(f"terrain stretches thinned to at most {max_bands} bands of "
                     f"{duration_s / max_bands:.2f} s (truth {len(truth_all)}, estimate "
                     f"{len(est_all)} in the recording)")
    if len(markers) < len(markers_all):
        notes.append(f"{len(markers)} of {len(markers_all)} markers shown (thinned evenly)")
    if not est_all:  # an imported or raw log: nothing estimated it yet
        notes.append("no terrain estimate in the recording (an imported log, or one recorded "
                     "without the pipeline): the estimate row fills as the replay plays")
    if not truth_all:
        notes.append("no ground truth in the recording (a real robot's log): no truth row")
    return RecordingIndex(
        name=p.name, path=str(p), duration_s=duration_s, start_ns=origin,
        truth=truth_b, estimate=est_b, markers=markers,
        truth_total=len(truth_all), estimate_total=len(est_all),
        markers_total=len(markers_all), max_bands=max_bands,
        thinned=len(truth_b) < len(truth_all) or len(est_b) < len(est_all)
        or len(markers) < len(markers_all),
        complete=complete, problem=problem, notes=notes,
        build_s=time.perf_counter() - t0,
    )


class IndexCache:
    """Built indexes by (path, size, mtime): a rewritten file is indexed again.

    At most ``size`` are kept (least recently used dropped); one build at a time.
    """

    def __init__(self, size: int = 4) -> None:
        self._size = size
        self._items: OrderedDict[tuple[str, int, int], RecordingIndex] = OrderedDict()
        self._lock = threading.Lock()
        self.builds = 0

    def get(self, path: Path | str) -> RecordingIndex:
        p = Path(path).resolve()
        st = p.stat()
        key = (str(p), st.st_size, st.st_mtime_ns)
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                return hit
            index = build_index(p)
            self.builds += 1
            self._items[key] = index
            while len(self._items) > self._size:
                self._items.popitem(last=False)
            return index
