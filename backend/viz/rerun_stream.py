"""Rerun streams of a run, as a runtime sink: live in the browser and saved as .rrd.

``RerunStream`` logs to an explicit ``rr.RecordingStream`` with two sinks at once: a
``FileSink`` (the .rrd beside the run's MCAP) and, when serving, a ``GrpcSink`` to a
``rerun --serve-web`` child bound to ``settings.host`` (``RerunServer``). The layout is the
declared blueprint of ``backend/viz/blueprint.py`` (entity paths listed there).

The live viewer gets what a person can see, the .rrd everything. Measured (``python -m bench
rerun``): the old full-rate stream sent the viewer 384 rows/s in ~30 chunks/s (17 entities, a
chunk each per batch) but only 6.6 kB/s of payload; the web viewer in headless software
rendering drew 0.1-0.2 frames/s at 1280x800 on this loaded machine and takes data in only at
the start of a frame, about one chunk a frame once a chunk costs more than its 10 ms budget
(re_viewer ``App::receive_messages``): the viewer, counted in chunks and frames, is the
bottleneck, not the bytes. So when serving, a second ``RecordingStream`` (same application
and recording id) goes to the viewer alone, with its own layout
(``blueprint.build_live_blueprint``): its four plots all read one entity (``LIVE_ENTITY``, a
component per plot), a row every 1/``live_rate_hz`` s with each series' latest value (held
briefly: a value that stops coming leaves a gap), sent every ``live_flush_s`` of run time as
one chunk; no feature space; text logs batched, and of the per-cycle gait decisions only the
switches. Frames cost in proportion to pixels there, so the viewer page draws at half
resolution on a software rasterizer (``rerun_front._RENDER_SCALE``). ``live_rate_hz=None``
is the old single stream (viewer and file from one stream, full rate): the bench's baseline.

Bulk data (sensors-rate power, truth, fc, packets) is buffered per entity and sent with
``send_columns`` by a flush thread every ``flush_interval_s`` of run time (and after that
much wall time without a batch), so ``handle`` costs microseconds inside the runtime's loop;
rare, human-read entries (gait decisions, operator commands and events, gait changes) are logged at
once so they show up without delay. Time line ``time`` is the runtime's ``t_ns``: a duration
since the run's start for simulated and replayed runs, a timestamp when ``t_ns`` is Unix time
(a live robot). Packets also carry a ``cycle`` sequence.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from pydantic import BaseModel

from backend.core.settings import Settings
from backend.sim.terrains import TERRAINS
from backend.viz.blueprint import (
    LIVE_ARCHETYPE,
    LIVE_ENTITY,
    LIVE_SERIES,
    TIMELINE,
    build_blueprint,
    build_live_blueprint,
)
from backend.viz.hexapod_geometry import TERRAIN_COLORS, UNKNOWN_COLOR
from backend.viz.rerun_server import RerunServer

log = logging.getLogger(__name__)

APPLICATION_ID = "gaitwise"
# t_ns above this (1973 in Unix ns) is wall-clock time, below it time since the run started.
_EPOCH_NS = 10**17
_LEVEL = {"info": "INFO", "warning": "WARN", "error": "ERROR"}
# The live viewer ingests one chunk (one entity's batch) per frame once a chunk takes more
# than its 10 ms budget (re_viewer ``App::receive_messages``), and draws few frames in software
# rendering: its plots all read one entity (``LIVE_ENTITY``, a component per plot), a row per
# live period holding every series' latest value (``RerunStream._sample``), sent once a
# ``live_flush_s``: one chunk a batch.
# How long a value stands for "now" in the live rows: sensor-rate values a few of their
# periods, leg-cycle values (estimate, confidence, posteriors) a few cycles; older = a gap.
_HOLD_SENSOR_NS = 500_000_000
_HOLD_CYCLE_NS = 3_000_000_000
_CYCLE_KEYS = frozenset({"estimate", "confidence"})
_POWER_SERIES = {
    "/power/voltage_v": ("battery V", (80, 160, 255)),
    "/power/current_a": ("battery A", (255, 160, 60)),
    "/power/power_w": ("power W", (230, 80, 80)),
    "/power/energy_per_metre_jpm": ("energy per metre J/m", (140, 220, 120)),
}


def _known_terrains() -> list[str]:
    try:

        return list(TERRAINS)
    except ImportError:
        return list(TERRAIN_COLORS)


class _Buffer:
    """Rows waiting for one ``send_columns`` call on one entity."""

    __slots__ = ("t_ns", "values", "cycles")

    def __init__(self) -> None:
        self.t_ns: list[int] = []
        self.values: list[Any] = []
        self.cycles: list[int] = []


class _Lane:
    """One ``RecordingStream`` and what waits to be sent on it (the file, or the viewer).

    ``stats`` counts per entity [rows, payload bytes, chunks] sent.
    """

    def __init__(self, name: str, rec: rr.RecordingStream, *, flush_ns: int) -> None:
        self.name = name
        self.rec = rec
        self.on = False  # has a sink: log to it (else rerun would buffer in memory)
        self.flush_ns = flush_ns
        self.buffers: dict[str, _Buffer] = defaultdict(_Buffer)
        self.texts: dict[str, _Buffer] = defaultdict(_Buffer)  # batched TextLog (live only)
        self.buffered = 0
        self.last_flush_ns: int | None = None
        self.sent_at = 0.0  # time.monotonic() of the last flush (the idle flush's clock)
        self.due = False
        self.stats: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])

    def tick(self, t_ns: int) -> None:
        """Mark a batch due once ``flush_ns`` of run time passed (or many rows wait)."""
        if self.last_flush_ns is None or t_ns < self.last_flush_ns:
            self.last_flush_ns = t_ns  # first row, or a replay seek backwards
        if t_ns - self.last_flush_ns >= self.flush_ns or self.buffered >= 20_000:
            self.last_flush_ns = t_ns
            self.due = True


class RerunStream:
    """A runtime sink that streams the run to rerun and saves it as .rrd.

    Parameters
    ----------
    settings : Settings
        ``host``, ``rerun_port`` (gRPC proxy) and ``rerun_web_port`` (web viewer); 0 = free.
    rrd_path : Path or None
        Where to save the .rrd (beside the run's MCAP); None = do not save.
    serve : bool
        Start the rerun web viewer child process and stream to it live.
    recording_id : str, optional
        Rerun recording id (defaults to the .rrd's stem, else a random one).
    flush_interval_s : float
        Run time between two ``send_columns`` batches to the .rrd, s. Each batch costs a
        chunk per entity, so this sets the .rrd size (measured on a synthetic 50 Hz run:
        3.2 MB/min at 0.25 s, 1.3 MB/min at 1 s).
    live_rate_hz : float or None
        Rows per second of each live view's entity (the latest value of each of its series);
        None = the viewer gets the .rrd's own full-rate stream and layout (the old
        behaviour; the bench baseline).
    live_flush_s : float
        Run time between two batches to the live viewer, s: a chunk per live entity each.
        How far the viewer lags at most, plus its own ingestion.
    flush_in_thread : bool
        Send batches from a thread of the sink's own (default) or inside ``handle``.
    follow_recordings : bool
        Save a new .rrd beside each MCAP the runtime starts (state ``recording``), in
        ``settings.recordings_dir``, and stop saving when recording stops.
    """

    name = "rerun"

    def __init__(self, settings: Settings, *, rrd_path: Path | str | None, serve: bool = True,
                 recording_id: str | None = None, flush_interval_s: float = 1.0,
                 live_rate_hz: float | None = 10.0, live_flush_s: float = 0.5,
                 follow_recordings: bool = True, flush_in_thread: bool = True) -> None:
        if rrd_path is None and not serve and not follow_recordings:
            raise ValueError("RerunStream needs rrd_path, serve=True or follow_recordings=True "
                             "(it would log nowhere)")
        for what, value in (("flush_interval_s", flush_interval_s),
                            ("live_flush_s", live_flush_s), ("live_rate_hz", live_rate_hz)):
            if value is not None and not value > 0:
                raise ValueError(f"{what} must be > 0, got {value}")
        self.rrd_path = None if rrd_path is None else Path(rrd_path)
        rid = recording_id or (self.rrd_path.stem if self.rrd_path else uuid.uuid4().hex)
        self._file = _Lane("file", rr.RecordingStream(APPLICATION_ID, recording_id=rid),
                           flush_ns=int(flush_interval_s * 1e9))
        self._rec = self._file.rec
        self._live: _Lane | None = None
        self.server: RerunServer | None = None
        if serve:
            web_port = getattr(settings, "rerun_web_port", 0)
            self.server = RerunServer(settings.host, grpc_port=settings.rerun_port,
                                      web_port=web_port).start()
            if live_rate_hz is not None:
                self._live = _Lane("live", rr.RecordingStream(APPLICATION_ID, recording_id=rid),
                                   flush_ns=int(live_flush_s * 1e9))
                self._live.rec.set_sinks(rr.GrpcSink(self.server.grpc_url),
                                         default_blueprint=build_live_blueprint(
                                             _known_terrains()))
                self._live.on = True
            else:
                self._file.name = "viewer+file"
        self._lock = threading.Lock()  # the buffers (handle's thread vs the flush thread)
        self._send_lock = threading.Lock()  # one sender at a time; sink switches wait for it
        self._recordings_dir = Path(settings.recordings_dir) if follow_recordings else None
        self._recording_name: str | None = None
        self.saved: list[Path] = []
        self.finished: list[Path] = []  # .rrd files written to the end and closed
        self._open_sinks(self.rrd_path)
        self._timestamp: bool | None = None
        self._terrains = _known_terrains()
        # The live rows (_sample): series key -> (t_ns, latest value); one row per period.
        self._latest: dict[str, tuple[int, float]] = {}
        self._sample_period_ns = int(1e9 / live_rate_hz) if live_rate_hz else 0
        self._last_sample_ns: int | None = None
        self._gait: str | None = None
        self._closed = False
        self.rows_sent = 0
        self._log_static()
        self._due = threading.Event()
        self._worker: threading.Thread | None = None
        if flush_in_thread:
            # send_columns of a batch takes a few ms: keep that out of the runtime's loop.
            self._worker = threading.Thread(target=self._flush_loop, name="rerun-flush",
                                            daemon=True)
            self._worker.start()

    @property
    def _lanes(self) -> list[_Lane]:
        return [self._file] if self._live is None else [self._file, self._live]

    # -- public ----------------------------------------------------------------------------

    @property
    def url(self) -> str | None:
        """The web viewer's URL (None when not serving)."""
        return None if self.server is None else self.server.viewer_url

    @property
    def ports(self) -> dict[str, int | None]:
        """``{"grpc": ..., "web": ...}`` of the serving child (console builds its own URL)."""
        if self.server is None:
            return {"grpc": None, "web": None}
        return {"grpc": self.server.grpc_port, "web": self.server.web_port}

    def stats(self) -> dict[str, dict[str, tuple[int, int, int]]]:
        """Per sink (``file``, ``live``; ``viewer+file`` for the single full-rate stream) and
        entity: (rows, payload bytes, chunks) sent so far. Payload bytes are the Arrow
        columns' (values and time columns), before rerun's own framing and metadata."""
        with self._lock:
            return {lane.name: {e: (v[0], v[1], v[2]) for e, v in lane.stats.items()}
                    for lane in self._lanes}

    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        """Buffer or log one runtime message (see the module docstring)."""
        if self._closed:
            return
        t = int(getattr(msg, "t_ns", t_ns))
        if self._timestamp is None:
            self._timestamp = t >= _EPOCH_NS
        handler = _HANDLERS.get(topic)
        if handler is not None and (any(lane.on for lane in self._lanes) or topic == "state"):
            handler(self, msg, t)
        if self._live is not None and self._live.on:
            self._sample(t)
        due = False
        for lane in self._lanes:
            lane.tick(t)
            due = due or lane.due
        if due:
            if self._worker is not None:
                self._due.set()
            else:
                self.flush(due_only=True)

    def _flush_loop(self) -> None:
        """Flush the lanes whose batch is due when ``handle`` says so, and a lane whose last
        batch is older than its period in wall time too (so a paused or stalled source still
        shows what it sent; not sooner: each batch is a chunk per entity for the viewer)."""
        while not self._closed:
            woken = self._due.wait(0.5)
            self._due.clear()
            if self._closed:
                return
            try:
                self.flush(due_only=True, idle_after=not woken)
            except Exception:  # never let the thread die silently; close() flushes again
                log.exception("rerun flush failed")

    def flush(self, *, due_only: bool = False, idle_after: bool = False) -> None:
        """Send every buffered entity with one ``send_columns`` call each (``due_only``:
        only on the lanes whose batch is due, or with ``idle_after`` whose last batch went
        out longer ago than their period of run time, in wall time)."""
        now = time.monotonic()
        with self._send_lock:
            for lane in self._lanes:
                idle = idle_after and now - lane.sent_at >= max(lane.flush_ns / 1e9, 0.5)
                if lane.due or idle or not due_only:
                    self._flush_lane(lane)

    def _flush_lane(self, lane: _Lane) -> None:
        lane.sent_at = time.monotonic()
        with self._lock:
            buffers, lane.buffers, lane.buffered, lane.due = lane.buffers, defaultdict(
                _Buffer), 0, False
            texts, lane.texts = lane.texts, defaultdict(_Buffer)
        for entity, buf in texts.items():
            rr.send_columns(entity, indexes=[self._time_column(buf.t_ns)],
                            columns=rr.TextLog.columns(text=[v[0] for v in buf.values],
                                                       level=[v[1] for v in buf.values]),
                            recording=lane.rec)
            with self._lock:
                counted = lane.stats[entity]
                counted[0] += len(buf.t_ns)
                counted[1] += sum(len(v[0].encode()) + 8 for v in buf.values)
                counted[2] += 1
        for entity, buf in buffers.items():
            if not buf.t_ns:
                continue
            indexes = [self._time_column(buf.t_ns)]
            if buf.cycles:
                indexes.append(rr.TimeColumn("cycle", sequence=buf.cycles))
            n = len(buf.t_ns)
            columns: Iterable[rr.ComponentColumn]
            if entity.startswith("/features/"):
                pos = np.asarray([v[0] for v in buf.values], dtype=np.float32)
                ids = np.asarray([v[1] for v in buf.values], dtype=np.uint16)
                # Colour says the class (legend in the annotation context); a label on every
                # point would bury the scatter.
                columns = rr.Points2D.columns(positions=pos, class_ids=ids,
                                              radii=np.full(len(ids), 0.5, np.float32),
                                              show_labels=[False] * len(ids))
                nbytes = pos.nbytes + ids.nbytes + 5 * n
            elif entity == LIVE_ENTITY:  # rows of {component: a scalar per series}
                columns, nbytes = _live_columns(buf.values)
            else:
                values = np.asarray(buf.values, dtype=np.float64)
                columns = rr.Scalars.columns(scalars=values)
                nbytes = values.nbytes
            rr.send_columns(entity, indexes=indexes, columns=columns, recording=lane.rec)
            with self._lock:
                counted = lane.stats[entity]
                counted[0] += n
                counted[1] += nbytes + 8 * n * len(indexes)
                counted[2] += 1
            if lane is self._file:
                self.rows_sent += n

    def close(self) -> None:
        """Send what is buffered, finish the .rrd and stop the viewer child (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._due.set()
        if self._worker is not None:
            self._worker.join(timeout=5.0)
        try:
            self.flush()
            for lane in self._lanes:
                lane.rec.flush(timeout_sec=5.0)
                lane.rec.disconnect()
            if self.rrd_path is not None:
                self.finished.append(self.rrd_path)
        finally:
            if self.server is not None:
                self.server.stop()

    def __enter__(self) -> RerunStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers ---------------------------------------------------------------------------

    def _open_sinks(self, rrd_path: Path | None) -> None:
        """(Re)point the file stream: the .rrd file (if any) and, with the single full-rate
        stream, the live viewer too."""
        sinks: list[Any] = []
        if self.server is not None and self._live is None:
            sinks.append(rr.GrpcSink(self.server.grpc_url))
        if rrd_path is not None:
            rrd_path.parent.mkdir(parents=True, exist_ok=True)
            # No footer: a footer's manifest keeps metadata of every chunk in memory until the
            # file is finished, ~1 kB a chunk: with ~20 entities flushed every second that
            # grew an idle console by 2.7 MB/min (bench/bench_soak.py). Without it the .rrd is
            # still a complete RRD stream (the viewer and RrdReader read it; `rerun rrd
            # optimize run.rrd -o out.rrd` compacts it and adds the manifest).
            sinks.append(rr.FileSink(str(rrd_path), write_footer=False))
            self.saved.append(rrd_path)
        self.rrd_path = rrd_path
        # With nowhere to send (not serving, between recordings) the stream would buffer in
        # memory without bound: drop messages instead until a recording starts.
        self._file.on = bool(sinks)
        if sinks:
            self._rec.set_sinks(*sinks, default_blueprint=build_blueprint())
        else:
            self._rec.disconnect()

    def _follow_recording(self, name: str | None) -> None:
        """A new MCAP recording started (state ``recording``): save the .rrd beside it."""
        if self._recordings_dir is None or name == self._recording_name:
            return
        self._recording_name = name
        target = (None if name is None
                  else self._recordings_dir / Path(name).with_suffix(".rrd").name)
        if target == self.rrd_path:
            return
        # The MCAP stopped or a new one started: finish this .rrd (a new sink replaces the
        # file sink, which closes it) and start the next one beside its MCAP.
        with self._send_lock:
            self._flush_lane(self._file)
            previous = self.rrd_path
            if previous is not None:
                # Everything logged so far must reach this file before its sink is replaced.
                self._rec.flush(timeout_sec=2.0)
            self._open_sinks(target)
            if previous is not None:
                self.finished.append(previous)
            if self._file.on:
                self._log_static(lanes=[self._file])  # a new file needs the legend and styles

    def _time_column(self, t_ns: list[int]) -> rr.TimeColumn:
        arr = np.asarray(t_ns, dtype=np.int64)
        if self._timestamp:
            return rr.TimeColumn(TIMELINE, timestamp=arr.astype("datetime64[ns]"))
        return rr.TimeColumn(TIMELINE, duration=arr.astype("timedelta64[ns]"))

    def _set_time(self, rec: rr.RecordingStream, t_ns: int) -> None:
        if self._timestamp:
            rec.set_time(TIMELINE, timestamp=np.datetime64(t_ns, "ns"))
        else:
            rec.set_time(TIMELINE, duration=np.timedelta64(t_ns, "ns"))

    def _push(self, entity: str, t_ns: int, value: Any, *, cycle: int | None = None) -> None:
        """A row for the file lane (the .rrd at full rate; the viewer too without a live
        lane). The live lane gets rows from ``_sample`` instead."""
        lane = self._file
        if not lane.on:
            return
        with self._lock:
            buf = lane.buffers[entity]
            buf.t_ns.append(t_ns)
            buf.values.append(value)
            if cycle is not None:
                buf.cycles.append(cycle)
            lane.buffered += 1

    def _note(self, t_ns: int, values: dict[str, float | None]) -> None:
        """The latest value of live series (``LIVE_SERIES`` keys; ``p:<terrain>``)."""
        if self._live is None or not self._live.on:
            return
        with self._lock:
            for key, value in values.items():
                if value is not None and math.isfinite(value):
                    self._latest[key] = (t_ns, float(value))

    def _held(self, key: str, t_ns: int) -> float:
        """A series' value "now" for a live row: its latest, unless too old (NaN: a gap)."""
        got = self._latest.get(key)
        if got is None:
            return math.nan
        hold = _HOLD_CYCLE_NS if key in _CYCLE_KEYS or key.startswith("p:") else _HOLD_SENSOR_NS
        age = t_ns - got[0]
        return got[1] if 0 <= age <= hold else math.nan

    def _sample(self, t_ns: int) -> None:
        """Once a live period: a row of ``LIVE_ENTITY`` with every plot's series' latest
        values (none while no series has a value)."""
        last = self._last_sample_ns
        if last is not None and 0 <= t_ns - last < self._sample_period_ns:
            return
        self._last_sample_ns = t_ns
        lane = self._live
        assert lane is not None
        with self._lock:
            row = {component: [self._held(key, t_ns) for key, _, _ in series]
                   for component, series in LIVE_SERIES.items()}
            row["classifier"] = [self._held("confidence", t_ns)] + [
                self._held(f"p:{terrain}", t_ns) for terrain in self._terrains]
            if all(math.isnan(v) for values in row.values() for v in values):
                return
            buf = lane.buffers[LIVE_ENTITY]
            buf.t_ns.append(t_ns)
            buf.values.append(row)
            lane.buffered += 1

    def _class_id(self, terrain: str | None) -> int:
        """Class id of a terrain (1-based; 0 = no label); new names extend the legend."""
        if terrain is None:
            return 0
        if terrain not in self._terrains:
            self._terrains.append(terrain)
            self._log_classes(self._lanes)
        return self._terrains.index(terrain) + 1

    def _log_classes(self, lanes: list[_Lane]) -> None:
        classes = [rr.ClassDescription(info=(0, "unlabelled", UNKNOWN_COLOR))]
        classes += [rr.ClassDescription(info=(i + 1, t, TERRAIN_COLORS.get(t, UNKNOWN_COLOR)))
                    for i, t in enumerate(self._terrains)]
        legend = "  \n".join(f"{i + 1} {t}" for i, t in enumerate(self._terrains))
        for lane in lanes:
            if not lane.on:
                continue
            if lane is not self._live:  # the live layout has no feature space
                lane.rec.log("/features", rr.AnnotationContext(classes), static=True)
            lane.rec.log("/terrain/classes", rr.TextDocument(
                "**y = class**  \n" + legend, media_type="text/markdown"), static=True)

    def _log_static(self, lanes: list[_Lane] | None = None) -> None:
        lanes = self._lanes if lanes is None else lanes
        self._log_classes(lanes)
        for lane in lanes:
            if not lane.on or lane is self._live:
                continue
            rec = lane.rec
            rec.log("/terrain/estimate", rr.SeriesLines(names="estimate", colors=(255, 200, 0),
                                                         widths=2.0), static=True)
            rec.log("/terrain/truth", rr.SeriesLines(names="truth", colors=(120, 200, 255),
                                                      widths=1.0), static=True)
            rec.log("/terrain/confidence", rr.SeriesLines(names="confidence"), static=True)
            rec.log("/gait/fc_hz", rr.SeriesLines(names="fc Hz"), static=True)
            rec.log("/robot/speed_mps", rr.SeriesLines(names="speed m/s"), static=True)
            rec.log("/robot/heave_m", rr.SeriesLines(names="heave m"), static=True)
            for entity, (label, color) in _POWER_SERIES.items():
                rec.log(entity, rr.SeriesLines(names=label, colors=color), static=True)
            for terrain in self._terrains:
                rec.log(f"/classifier/posterior/{terrain}",
                        rr.SeriesLines(names=terrain,
                                       colors=TERRAIN_COLORS.get(terrain, UNKNOWN_COLOR)),
                        static=True)

    def _text(self, entity: str, t_ns: int, text: str, level: str, *,
              live: bool = True) -> None:
        """A text log entry: at once to the file lane; batched with the live lane's next
        flush (fewer chunks), unless ``live`` is False (the .rrd only)."""
        for lane in self._lanes:
            if not lane.on:
                continue
            if lane is self._live:
                if live:
                    with self._lock:
                        buf = lane.texts[entity]
                        buf.t_ns.append(t_ns)
                        buf.values.append((text, level))
                continue
            self._set_time(lane.rec, t_ns)
            lane.rec.log(entity, rr.TextLog(text, level=level))
            with self._lock:
                counted = lane.stats[entity]
                counted[0] += 1
                counted[1] += len(text.encode()) + 8
                counted[2] += 1

    # -- per topic -------------------------------------------------------------------------

    def _on_sensors(self, msg: Any, t: int) -> None:
        if msg.gait != self._gait:
            prev, self._gait = self._gait, msg.gait
            self._text("/gait/changes", t, f"gait {prev or '-'} -> {msg.gait}", "INFO")

    def _on_truth(self, msg: Any, t: int) -> None:
        truth = float(self._class_id(msg.terrain))
        self._push("/terrain/truth", t, truth)
        for entity, value in (("/robot/speed_mps", msg.speed_mps),
                              ("/robot/heave_m", msg.heave_m)):
            if value is not None:
                self._push(entity, t, value)
        self._note(t, {"truth": truth, "speed": msg.speed_mps, "heave": msg.heave_m})

    def _on_power(self, msg: Any, t: int) -> None:
        values = {"volt": msg.battery_v, "amp": msg.battery_a, "power": msg.power_w,
                  "energy": msg.energy_per_metre_j}
        for entity, key in (("/power/voltage_v", "volt"), ("/power/current_a", "amp"),
                            ("/power/power_w", "power"),
                            ("/power/energy_per_metre_jpm", "energy")):
            if values[key] is not None:
                self._push(entity, t, values[key])
        self._note(t, values)

    def _on_packet(self, msg: Any, t: int) -> None:
        if msg.usable and len(msg.features) >= 2:
            self._push(f"/features/{msg.gait}", t,
                       ((msg.features[0], msg.features[1]), self._class_id(msg.label)),
                       cycle=msg.cycle_index)
        for terrain in msg.posteriors:
            self._class_id(terrain)
        for terrain, prob in msg.posteriors.items():
            self._push(f"/classifier/posterior/{terrain}", t, float(prob),
                       cycle=msg.cycle_index)
        self._note(t, {f"p:{k}": float(p) for k, p in msg.posteriors.items()})

    def _on_terrain(self, msg: Any, t: int) -> None:
        estimate = float(self._class_id(msg.terrain))
        self._push("/terrain/estimate", t, estimate)
        self._push("/terrain/confidence", t, msg.confidence)
        self._note(t, {"estimate": estimate, "confidence": msg.confidence})

    def _on_gait(self, msg: Any, t: int) -> None:
        e = msg.explanation
        verb = "switch" if msg.switched else "stay"
        text = (f"{msg.current_gait} -> {msg.chosen_gait} ({verb}): {e.rule}; {e.utility} "
                f"value {e.value:.3f} vs threshold {e.threshold:.3f} on {e.terrain} "
                f"({e.confidence:.0%}, {e.strategy}, {e.packets_used} packets). {e.reason}")
        # Every leg cycle's "stay" is in the .rrd; the live viewer shows the switches.
        self._text("/gait/decisions", t, text, "INFO" if msg.switched else "DEBUG",
                   live=msg.switched)

    def _on_command(self, msg: Any, t: int) -> None:
        result = "accepted" if msg.accepted else f"REFUSED ({msg.http_status}): {msg.refusal}"
        change = f" {msg.from_state} -> {msg.to_state}" if msg.from_state or msg.to_state else ""
        reason = f" reason: {msg.reason!r}" if msg.reason else ""
        self._text("/operator/commands", t,
                   f"{msg.operator}: {msg.command}{change}{reason} — {result}",
                   "INFO" if msg.accepted else "WARN")

    def _on_event(self, msg: Any, t: int) -> None:
        self._text("/operator/events", t, f"[{msg.kind}] {msg.message}",
                   _LEVEL.get(msg.severity, "INFO"))

    def _on_state(self, msg: Any, t: int) -> None:
        self._push("/gait/fc_hz", t, msg.fc_hz)
        self._note(t, {"fc": msg.fc_hz})
        self._follow_recording(msg.recording)


def _live_columns(rows: list[dict[str, list[float]]]) -> tuple[list[rr.ComponentColumn], int]:
    """``LIVE_ENTITY``'s rows as a column per component (``LIVE_ARCHETYPE:<component>``,
    Scalar batches; a row's batch may grow with new terrains); and their payload bytes."""
    columns: list[rr.ComponentColumn] = []
    nbytes = 0
    for component in rows[0]:
        batches = [row[component] for row in rows]
        flat = np.asarray([v for batch in batches for v in batch], dtype=np.float64)
        descriptor = rr.ComponentDescriptor(f"{LIVE_ARCHETYPE}:{component}",
                                            archetype=LIVE_ARCHETYPE,
                                            component_type="rerun.components.Scalar")
        columns.append(rr.ComponentColumn(descriptor, rr.components.ScalarBatch(flat),
                                       lengths=np.asarray([len(b) for b in batches])))
        nbytes += flat.nbytes
    return columns, nbytes


_HANDLERS = {
    "/robot/sensors": RerunStream._on_sensors,
    "/robot/truth": RerunStream._on_truth,
    "/power": RerunStream._on_power,
    "/pipeline/packet": RerunStream._on_packet,
    "/pipeline/terrain": RerunStream._on_terrain,
    "/pipeline/gait": RerunStream._on_gait,
    "/operator/command": RerunStream._on_command,
    "/operator/event": RerunStream._on_event,
    "state": RerunStream._on_state,
}


def make_sink(settings: Settings, *, runtime_info: Any) -> RerunStream | None:
    """Factory used by ``backend/api/app.py``: serve live and save ``<recording>.rrd``.

    The .rrd goes beside the run's MCAP (same stem); without a recording it is not saved.
    Returns None when rerun is disabled in the settings.
    """
    if not settings.rerun:
        return None
    mcap = getattr(runtime_info, "recording_path", None)
    rrd = Path(mcap).with_suffix(".rrd") if mcap is not None else None
    return RerunStream(settings, rrd_path=rrd, serve=True)
