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

Speed: the truth channel (one message per frame) is not JSON-decoded: its only string field
is the terrain, so one regex over the joined payloads finds them all (checked: one per
message, else it falls back to decoding). The other channels are small and bulk-decoded.
``IndexCache`` keeps built indexes by (path, size, mtime).
"""

from __future__ import annotations

import re
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from backend.recording.errors import MissingChannelError, RecordingError
from backend.recording.reader import damage_text, decode_json_payloads, read_file_bytes
from backend.recording.scan import scan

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
_TRUTH_TERRAIN = re.compile(rb'"terrain":"((?:[^"\\]|\\.)*)"')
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


def _stretches(times: Sequence[int], names: Sequence[str], origin: int,
               end_s: float) -> list[Stretch]:
    """Runs of equal ``names`` (in time order) as stretches; each lasts to the next one."""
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
    if len(found) == len(payloads) and b'\\' not in b"".join(found):
        return [f.decode("utf-8", "replace") for f in found]
    rows = decode_json_payloads(payloads, topic=TRUTH)  # foreign layout: decode them all
    return [str(r.get("terrain", "?")) if isinstance(r, dict) else "?" for r in rows]


def _short(text: Any) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= _LABEL_CHARS else s[:_LABEL_CHARS - 1] + "…"


def _markers(scanned: Any, origin: int, end_s: float) -> list[Marker]:
    out: list[Marker] = []

    def place(t: Any) -> float | None:
        if type(t) is not int:
            return None
        s = (t - origin) / 1e9
        return min(max(s, 0.0), end_s) if -0.05 <= s <= end_s + 0.05 else None

    gait = scanned.topic_data(GAIT)
    switched = [p for p in gait.payload if b'"switched":true' in p]
    for d in decode_json_payloads(switched, topic=GAIT):
        t = place(d.get("t_ns")) if isinstance(d, dict) else None
        if t is not None and d.get("switched") is True:
            out.append(Marker(t, "gait", _short(f"gait {d.get('current_gait')} → "
                                                f"{d.get('chosen_gait')}")))
    for d in decode_json_payloads(scanned.topic_data(COMMAND).payload, topic=COMMAND):
        if not isinstance(d, dict) or _QUIET.match(str(d.get("command", ""))):
            continue
        t = place(d.get("t_ns"))
        if t is None or d.get("operator") == "robot":
            continue
        what = str(d.get("command", "?")).replace("_", " ")
        sev = "info" if d.get("accepted") else "warning"
        out.append(Marker(t, "command", _short(f"{d.get('operator', '?')}: {what}"), sev))
    for d in decode_json_payloads(scanned.topic_data(EVENT).payload, topic=EVENT):
        t = place(d.get("t_ns")) if isinstance(d, dict) else None
        if t is not None:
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
    scanned = scan(read_file_bytes(p), topics=TOPICS)
    sensors = scanned.topic_data(SENSORS)
    if not sensors.payload:
        raise MissingChannelError(f"recording {p} has no {SENSORS} messages: no replay to index")
    origin = _first_t_ns(sensors.payload[0])
    duration_s = max(0.0, (max(_first_t_ns(sensors.payload[-1]), origin) - origin) / 1e9)
    truth = scanned.topic_data(TRUTH)
    truth_all = _stretches(truth.log_time_ns, _truth_names(truth.payload), origin, duration_s)
    est = decode_json_payloads(scanned.topic_data(TERRAIN).payload, topic=TERRAIN)
    est_rows = [(d["t_ns"], str(d.get("terrain"))) for d in est
                if isinstance(d, dict) and type(d.get("t_ns")) is int and d.get("terrain")]
    est_rows.sort(key=lambda r: r[0])
    est_all = _stretches([r[0] for r in est_rows], [r[1] for r in est_rows], origin,
                         duration_s)
    markers_all = _markers(scanned, origin, duration_s)
    truth_b = thin(truth_all, duration_s, max_bands)
    est_b = thin(est_all, duration_s, max_bands)
    markers = _thin_markers(markers_all, max_markers)
    problem = scanned.problem
    if scanned.damaged:
        problem = "; ".join([*([problem] if problem else []), damage_text(scanned.damaged)])
    notes = []
    if len(truth_b) < len(truth_all) or len(est_b) < len(est_all):
        notes.append(f"terrain stretches thinned to at most {max_bands} bands of "
                     f"{duration_s / max_bands:.2f} s (truth {len(truth_all)}, estimate "
                     f"{len(est_all)} in the recording)")
    if len(markers) < len(markers_all):
        notes.append(f"{len(markers)} of {len(markers_all)} markers shown (thinned evenly)")
    return RecordingIndex(
        name=p.name, path=str(p), duration_s=duration_s, start_ns=origin,
        truth=truth_b, estimate=est_b, markers=markers,
        truth_total=len(truth_all), estimate_total=len(est_all),
        markers_total=len(markers_all), thinned=bool(notes), max_bands=max_bands,
        complete=scanned.complete and not scanned.damaged, problem=problem, notes=notes,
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
