"""The one loop that owns time: source -> pipeline -> sinks, gait commands back to the source.

::

      reader thread                      runtime thread (this loop)
    ┌──────────────┐  Sample   ┌─────────────────────────────────────────────────────────┐
    │ for s in src ├─▶ queue ─▶│ engine.step(frame, gait) -> events                       │
    └──────▲───────┘ (bounded) │ emit: sensors, truth, power, events ─▶ every Sink        │
           │                   │ auto decision ─▶ Control ─▶ source.command_gait          │
           │                   │ heave trough ─▶ armed surf switch                        │
           │                   │ no frame for stall_timeout_s ─▶ stalled, safe halt       │
           │                   │ every 1/state_rate_hz ─▶ StateMsg                        │
           │                   └─────────────────────────────────────────────────────────┘
           └── command_gait / halt / resume ◀── Control ◀── REST (event-loop thread)

A reader thread only pulls samples (a paced source sleeps there; a stalled one blocks there),
so this loop always wakes in time to publish state and to notice a stall. Operator commands
run on the caller's thread under ``Control``'s lock: they tell the source at once (it applies
the gait from its next frame), queue the gait for the engine (applied by this loop before its
next step, so the engine is only touched from here) and publish a fresh state immediately.
Sink calls are serialised by one lock; a sink that raises is logged, reported and dropped.

Locks, always taken in this order: Control's lock (commands, state publishing) ->
``_engine_lock`` (stepping, seek, source switch) -> ``_emit_lock`` (sink calls). The loop
releases the engine lock before it calls Control or publishes state.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from backend.control import Control
from backend.heave import HeaveTracker
from backend.schemas import (
    OperatorCommandMsg,
    OperatorEventMsg,
    PowerMsg,
    StateMsg,
    from_event,
    sensors_msg,
    truth_msg,
)
from backend.settings import Settings
from backend.sinks import STATE_TOPIC, RecorderSink, Sink
from backend.sources.replay import PipelineRewinder
from pipeline.events import GaitDecision, TerrainEstimate
from pipeline.frames import FRAME_PERIOD_NS
from pipeline.gaits import CATALOGUE, Gait

log = logging.getLogger(__name__)

_END = object()
# What the console's event log shows when it (re)connects: GET /api/v1/log.
_LOGGED = {"/operator/command": "command", "/operator/event": "event"}


class LoopStats:
    """How late frames are handled: from the reader handing a frame over to all its sinks
    and the pipeline being done with it. Later than one frame period is a missed deadline."""

    def __init__(self, *, keep: int = 3000) -> None:
        self.latencies_ns: deque[int] = deque(maxlen=keep)
        self.frames = 0
        self.deadline_misses = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        self.frames += 1
        self.latencies_ns.append(latency_ns)
        self.max_ns = max(self.max_ns, latency_ns)
        if latency_ns > FRAME_PERIOD_NS:
            self.deadline_misses += 1

    def summary(self) -> dict[str, Any]:
        lat = sorted(self.latencies_ns)
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] / 1e6 if lat else None
        return {"frames": self.frames, "deadline_misses": self.deadline_misses,
                "frame_period_ms": FRAME_PERIOD_NS / 1e6, "p99_frame_latency_ms": p99,
                "max_frame_latency_ms": self.max_ns / 1e6}


class Runtime:
    """Runs a source through the pipeline and fans everything out to sinks.

    Parameters
    ----------
    settings : Settings
        ``stall_timeout_s``, ``state_rate_hz``, ``lease_timeout_s`` are used here.
    source : SensorSource
        Entered by ``start`` and exited by ``stop``; may have ``halt()``/``resume()`` and, for
        a replay, ``paused`` (a paused replay is not a stall).
    engine : GaitAdaptation or None
        ``step(frame, gait) -> events`` and ``set_gait(name)``; None runs without a pipeline.
    token : str
        The operator token.
    source_name : str
        Shown in the state, e.g. ``"sim:beach"``.
    clock : callable () -> int
        Monotonic ns of the loop (stall detection, state rate).
    control_clock : callable () -> int, optional
        Monotonic ns for lease and override expiry (default ``clock``; tests drive it).
    """

    def __init__(self, settings: Settings, source: Any, *, engine: Any = None, token: str,
                 source_name: str = "sim", sinks: tuple[Sink, ...] = (),
                 clock: Callable[[], int] = time.monotonic_ns,
                 control_clock: Callable[[], int] | None = None) -> None:
        self.settings = settings
        self.engine = engine
        self.source_name = source_name
        self._source = source
        self._clock = clock
        self.control = Control(self, token=token, lease_timeout_s=settings.lease_timeout_s,
                               clock=control_clock or clock)
        self._sinks: list[Sink] = list(sinks)
        self._emit_lock = threading.RLock()
        # Held while the engine steps or is rebuilt (seek, source switch). Lock order:
        # Control's lock -> _engine_lock -> _emit_lock; the loop calls Control only after
        # releasing _engine_lock.
        self._engine_lock = threading.RLock()
        self._epoch = 0  # bumped by a seek: samples read before it are dropped
        self._seek_floor = 0  # a replay's seek_count after our last seek (see _stale)
        self._queue: queue.Queue[tuple[int, Any]] = queue.Queue(maxsize=64)
        self._gen = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._reader: threading.Thread | None = None
        self.recorder_sink: RecorderSink | None = None
        self._rewinder: PipelineRewinder | None = None  # replay seek (one per track x engine)
        self.heave = HeaveTracker()
        self.loop_stats = LoopStats()
        self.sink_stats: dict[str, list[int]] = {}
        self.recent: deque[tuple[str, BaseModel]] = deque(maxlen=500)
        self._seq = 0  # state sequence number: never restarts, so clients can spot gaps
        self._reset_run()
        self._gait = str(getattr(getattr(source, "gait", None), "name", "") or "A")
        # (gait, "operator" | "command") to hand to the engine before its next step.
        self._engine_gait: tuple[str, str] | None = None

    def _reset_run(self) -> None:
        self.running = False
        self.ended = False
        self.stalled = False
        self.frames = 0
        self._last_frame_ns: int | None = None
        self._last_frame_mono: int | None = None
        self._last_t_ns = 0
        self._last_sample: Any = None
        self._terrain: tuple[str, float] | None = None
        self._auto_gait: str | None = None
        self._energy_j = 0.0
        self._distance_m = 0.0
        self.heave.reset()

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> None:
        """Enter the source and start the reader and loop threads."""
        self._source.__enter__()
        self._start_reader()
        self._thread = threading.Thread(target=self._run, name="gaitwise-runtime", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop, exit the source, close every sink (finishing the recording)."""
        self._stop.set()
        self._gen += 1
        with contextlib.suppress(Exception):
            self._source.__exit__(None, None, None)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._emit_lock:
            sinks, self._sinks = self._sinks, []
        for sink in sinks:
            try:
                sink.close()
            except Exception:
                log.exception("sink %s failed to close", getattr(sink, "name", sink))
        self.recorder_sink = None

    def __enter__(self) -> Runtime:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def source(self) -> Any:
        return self._source

    def switch_source(self, source: Any, *, source_name: str) -> None:
        """Replace the source (e.g. load a replay): the old one is exited, the run restarts."""
        with self._engine_lock:
            old, self._gen = self._source, self._gen + 1
            with contextlib.suppress(Exception):
                old.__exit__(None, None, None)
            source.__enter__()
            self._source, self.source_name = source, source_name
            self._seek_floor = 0
            self._reset_run()
            self._gait = str(getattr(getattr(source, "gait", None), "name", "") or self._gait)
            self._engine_gait = (self._gait, "command")
            reset = getattr(self.engine, "reset", None)
            if callable(reset):
                reset()
            self._start_reader()
        self.notify("source_changed", "info", f"now playing {source_name}", {})
        self.publish_state()

    def replace_engine(self, engine: Any) -> None:
        """Run a new pipeline engine from the next frame (e.g. a freshly trained model)."""
        with self._engine_lock:
            self.engine = engine
            self._rewinder = None
            self._engine_gait = (self._gait, "command")
        self.publish_state()

    def seek_replay(self, t_ns: int) -> int:
        """Seek a replay to ``t_ns`` (since its start) and rebuild the pipeline there.

        Samples already read are dropped; the engine is re-run over the recorded frames up to
        that point (from the nearest earlier snapshot), so its estimates after the jump are
        the ones it made live.
        """
        source = self._source
        with self._engine_lock:
            index = int(source.seek(t_ns))
            self._epoch += 1
            self._seek_floor = int(getattr(source, "seek_count", 0))
            with contextlib.suppress(queue.Empty):
                while True:
                    self._queue.get_nowait()
            self._terrain, self._auto_gait = None, None
            self._last_frame_ns = None
            self.heave.reset()
            if self.engine is not None and hasattr(source, "track"):
                self._rewind(source.track, index)
        self.publish_state()
        return index

    def _rewind(self, track: Any, index: int) -> None:
        """Put the engine in its state just before frame ``index`` of ``track``.

        One mechanism for every replay seek: ``PipelineRewinder`` (snapshots every 30 s of
        recording, kept while the track and the engine stay the same).
        """
        rewinder = self._rewinder
        if rewinder is None or rewinder.track is not track or rewinder.engine is not self.engine:
            rewinder = self._rewinder = PipelineRewinder(track, self.engine)
        events = rewinder.state_at(index)
        engine = self.engine
        if hasattr(engine, "last_estimate"):
            # The engine's latest estimate and decision survive a snapshot restore, while the
            # catch-up events only cover the frames after that snapshot.
            estimate, decision = engine.last_estimate, getattr(engine, "last_decision", None)
        else:
            estimate = next((e for e in reversed(events) if isinstance(e, TerrainEstimate)), None)
            decision = next((e for e in reversed(events) if isinstance(e, GaitDecision)), None)
        if estimate is not None:
            self._terrain = (estimate.terrain, float(estimate.confidence))
        if decision is not None:
            self._auto_gait = decision.chosen_gait

    def _start_reader(self) -> None:
        gen, source = self._gen, self._source
        self._reader = threading.Thread(target=self._read, args=(gen, source),
                                        name=f"gaitwise-reader-{gen}", daemon=True)
        self._reader.start()

    def _read(self, gen: int, source: Any) -> None:
        try:
            it = iter(source)
            while True:
                # The epoch is taken before the sample is read: one read across a seek is
                # dropped rather than a pre-seek frame slipping through.
                epoch = self._epoch
                try:
                    sample = next(it)
                except StopIteration:
                    break
                # A replay says after which of its seeks this frame was chosen: exact, where
                # the epoch alone would also drop the first frame after a seek made while
                # this thread waited inside next().
                tag = getattr(source, "delivered_seek_count", None)
                while gen == self._gen and not self._stop.is_set():
                    try:
                        self._queue.put((gen, (epoch, tag, sample, time.monotonic_ns())),
                                        timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if gen != self._gen or self._stop.is_set():
                    return
        except Exception as exc:  # a source that fails ends the run, visibly
            if gen == self._gen:
                log.exception("source failed")
                self.notify("source_failed", "error", f"the source failed: {exc}", {})
        if gen == self._gen and not self._stop.is_set():
            with contextlib.suppress(queue.Full):
                self._queue.put((gen, _END), timeout=1.0)

    # -- the loop -------------------------------------------------------------------------------

    def _run(self) -> None:
        period_ns = int(1e9 / self.settings.state_rate_hz)
        stall_ns = int(self.settings.stall_timeout_s * 1e9)
        next_state = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            wait_ns = max(0, next_state - now)
            if self._last_frame_mono is not None and not self.stalled:
                wait_ns = min(wait_ns, max(0, self._last_frame_mono + stall_ns - now))
            try:
                gen, item = self._queue.get(timeout=max(wait_ns / 1e9, 0.0005))
            except queue.Empty:
                gen, item = -1, None
            try:
                if gen == self._gen and item is _END:
                    self.running, self.ended = False, True
                    self.notify("source_ended", "info", f"{self.source_name} ended", {})
                    self.publish_state()
                elif gen == self._gen and item is not None:
                    self._on_sample(gen, *item)
                self._check_stall(stall_ns)
                self.control.tick()
            except Exception:  # the loop must survive a bad frame or a pipeline bug
                log.exception("runtime step failed")
                self.notify("runtime_error", "error", "a runtime step failed (see the log)", {})
            now = self._clock()
            if now >= next_state:
                self.publish_state()
                next_state = max(next_state + period_ns, now)

    def _stale(self, gen: int, epoch: int, tag: int | None) -> bool:
        """Whether a sample was read before a source switch or chosen before a seek."""
        if gen != self._gen:
            return True
        if isinstance(tag, int):
            return tag < self._seek_floor
        return epoch != self._epoch

    def _on_sample(self, gen: int, epoch: int, tag: int | None, sample: Any,
                   read_ns: int) -> None:
        if self.stalled and not self._stale(gen, epoch, tag):
            self._end_stall(self._clock())  # publishes state: not under the engine lock
        with self._engine_lock:
            if self._stale(gen, epoch, tag):
                return
            decisions, trough = self._step(sample)
        self.loop_stats.add(time.monotonic_ns() - read_ns)
        # Control is called only after the engine lock is released (lock order).
        for gait in decisions:
            self.control.auto_decision(gait)
        if trough:
            self.control.on_wave_trough()

    def _step(self, sample: Any) -> tuple[list[str], bool]:
        frame, truth = sample.frame, sample.truth
        walked = sample.gait if isinstance(sample.gait, str) else sample.gait.name
        now = self._clock()
        last = self._last_frame_ns
        dt_s = 0.0 if last is None else max(0.0, (frame.t_ns - last) / 1e9)
        self._last_frame_ns, self._last_frame_mono = int(frame.t_ns), now
        self._last_t_ns = int(frame.t_ns)
        self._last_sample = sample
        self.running = True
        self.frames += 1
        t = int(frame.t_ns)
        self.emit("/robot/sensors", sensors_msg(frame, walked), t)
        if truth is not None:
            self.emit("/robot/truth", truth_msg(truth), t)
            self._distance_m += abs(float(truth.speed_mps)) * min(dt_s, 0.5)
        power_w = float(frame.battery_v) * float(frame.battery_a)
        self._energy_j += power_w * min(dt_s, 0.5)
        self.emit("/power", PowerMsg(
            t_ns=t, battery_v=float(frame.battery_v), battery_a=float(frame.battery_a),
            power_w=power_w, energy_j=self._energy_j, distance_m=self._distance_m,
            energy_per_metre_j=self._energy_per_metre()), t)
        decisions: list[str] = []
        if self.engine is not None:
            self._sync_engine()
            for event in self.engine.step(frame, walked):
                topic, msg = from_event(event)
                self.emit(topic, msg, int(event.t_ns))
                if isinstance(event, TerrainEstimate):
                    self._terrain = (event.terrain, float(event.confidence))
                elif isinstance(event, GaitDecision):
                    self._auto_gait = event.chosen_gait
                    if event.chosen_gait != self._gait:
                        decisions.append(event.chosen_gait)
        heave_truth = float(truth.heave_m) if truth is not None else None
        trough = self.heave.update(t, float(frame.accel_mps2[2]), heave_truth)
        return decisions, trough

    def _sync_engine(self) -> None:
        """Hand the engine the gait commanded since its last step, and whether it decides."""
        engine = self.engine
        pending, self._engine_gait = self._engine_gait, None
        if pending is not None and hasattr(engine, "set_gait"):
            name, by = pending
            try:
                engine.set_gait(name, source=by)
            except TypeError:  # an engine without the source keyword
                engine.set_gait(name)
        if hasattr(engine, "auto"):
            engine.auto = self.control.control == "auto"

    def _energy_per_metre(self) -> float | None:
        return self._energy_j / self._distance_m if self._distance_m > 0.1 else None

    def _check_stall(self, stall_ns: int) -> None:
        if (self.stalled or self._last_frame_mono is None or self.ended
                or getattr(self._source, "paused", False)):
            return
        if self._clock() - self._last_frame_mono <= stall_ns:
            return
        self.stalled = True
        self._call_source("halt")
        self.notify("stall", "error", f"sensor stall: no frame for "
                    f"{self.settings.stall_timeout_s:.2f} s; safe halt commanded",
                    {"stall_timeout_s": self.settings.stall_timeout_s, "halt_commanded": True})
        self.publish_state()

    def _end_stall(self, now: int) -> None:
        gap_s = (now - (self._last_frame_mono or now)) / 1e9
        self.stalled = False
        if self.control.control != "halted":
            self._call_source("resume")
        self.notify("stall_cleared", "info", f"frames are back after {gap_s:.2f} s; resumed",
                    {"gap_s": gap_s})
        self.publish_state()

    def _call_source(self, name: str) -> None:
        fn = getattr(self._source, name, None)
        if callable(fn):
            try:
                fn()
            except Exception as exc:
                log.exception("source.%s failed", name)
                self.notify("source_command_failed", "error", f"source {name} failed: {exc}", {})

    # -- sinks ----------------------------------------------------------------------------------

    def add_sink(self, sink: Sink) -> None:
        with self._emit_lock:
            self._sinks.append(sink)

    def remove_sink(self, sink: Sink) -> None:
        with self._emit_lock:
            if sink in self._sinks:
                self._sinks.remove(sink)
        sink.close()

    @property
    def sinks(self) -> list[Sink]:
        return list(self._sinks)

    def emit(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        """Hand one message to every sink; a sink that raises is reported and dropped."""
        failed: list[tuple[Sink, Exception]] = []
        with self._emit_lock:
            if topic in _LOGGED:
                self.recent.append((_LOGGED[topic], msg))
            for sink in tuple(self._sinks):
                t0 = time.perf_counter_ns()
                try:
                    sink.handle(topic, msg, t_ns)
                    self._sink_time(sink, time.perf_counter_ns() - t0)
                except Exception as exc:
                    log.exception("sink %s failed; dropping it", getattr(sink, "name", sink))
                    self._sinks.remove(sink)
                    failed.append((sink, exc))
            for sink, error in failed:
                with contextlib.suppress(Exception):
                    sink.close()
                if sink is self.recorder_sink:
                    self.recorder_sink = None
                self.notify("sink_failed", "error",
                            f"sink {getattr(sink, 'name', '?')} failed and was dropped: {error}",
                            {"sink": getattr(sink, "name", "?"), "error": repr(error)})

    def _sink_time(self, sink: Sink, dt_ns: int) -> None:
        # [calls, total ns, max ns] per sink: which renderer or writer costs the loop time.
        st = self.sink_stats.setdefault(getattr(sink, "name", "?"), [0, 0, 0])
        st[0] += 1
        st[1] += dt_ns
        if dt_ns > st[2]:
            st[2] = dt_ns

    # -- Plant (what Control acts on) -------------------------------------------------------------

    def now_ns(self) -> int:
        """The runtime's time base: the latest frame's time plus wall time since it arrived."""
        if self._last_frame_mono is None:
            return self._last_t_ns
        return self._last_t_ns + max(0, self._clock() - self._last_frame_mono)

    def current_gait(self) -> str:
        return self._gait

    def terrain_estimate(self) -> str | None:
        return self._terrain[0] if self._terrain else None

    def auto_gait(self) -> str | None:
        return self._auto_gait

    def apply_gait(self, gait: Gait) -> None:
        # Control sets its mode before acting: in auto this applies a pipeline decision.
        by = "command" if self.control.control == "auto" else "operator"
        self._gait = gait.name
        self._engine_gait = (gait.name, by)
        try:
            self._source.command_gait(gait)
        except Exception as exc:
            log.exception("source.command_gait failed")
            self.notify("source_command_failed", "error", f"gait command failed: {exc}", {})

    def apply_halt(self) -> None:
        # A replay cannot stop a robot: halting it pauses the playback.
        self._call_source("halt" if hasattr(self._source, "halt") else "pause")

    def apply_resume(self) -> None:
        if not self.stalled:  # a stalled robot stays halted until frames return
            self._call_source("resume")

    def audit(self, msg: OperatorCommandMsg) -> None:
        self.emit("/operator/command", msg, msg.t_ns)

    def notify(self, kind: str, severity: str, message: str,
               details: dict[str, Any] | None = None) -> None:
        t = self.now_ns()
        self.emit("/operator/event", OperatorEventMsg(
            t_ns=t, kind=kind, severity=severity, message=message,  # type: ignore[arg-type]
            details=details or {}), t)

    # -- state ----------------------------------------------------------------------------------

    def state(self) -> StateMsg:
        """The console state now (GET /api/v1/state and the /ws ``state`` message)."""
        control = self.control
        sample = self._last_sample
        frame, truth = (sample.frame, sample.truth) if sample is not None else (None, None)
        gait = CATALOGUE.get(self._gait)
        armed = control.armed
        recorder = self.recorder_sink
        power = float(frame.battery_v) * float(frame.battery_a) if frame is not None else 0.0
        return StateMsg(
            t_ns=self.now_ns(), source=self.source_name, running=self.running,
            stalled=self.stalled, gait=self._gait, mode=gait.mode if gait else "walk",
            fc_hz=gait.fc_hz if gait else 0.0, control=control.control,  # type: ignore[arg-type]
            override_expires_ns=control.override_expires_wall_ns(),
            terrain=self._terrain[0] if self._terrain else None,
            terrain_confidence=self._terrain[1] if self._terrain else None,
            truth_terrain=truth.terrain if truth is not None else None,
            speed_mps=float(truth.speed_mps) if truth is not None else None,
            distance_m=self._distance_m, power_w=power, energy_j=self._energy_j,
            energy_per_metre_j=self._energy_per_metre(),
            battery_v=float(frame.battery_v) if frame is not None else 0.0,
            battery_a=float(frame.battery_a) if frame is not None else 0.0,
            heave_m=self.heave.heave_m,
            wave_switch_armed=f"{armed.mode}:{armed.gait}" if armed else None,
            lease=control.lease_info(),
            recording=recorder.path.name if recorder and recorder.path else None,
            replay=self._replay_info(),
            override_remaining_s=control.override_remaining_s(),
            auto_gait=self._auto_gait, frames=self.frames, seq=self._seq,
            wall_ns=time.time_ns(),
        )

    def _replay_info(self) -> dict[str, Any] | None:
        info = getattr(self._source, "info", None)
        if callable(info):
            with contextlib.suppress(Exception):
                return dict(info())
        return None

    def publish_state(self) -> StateMsg:
        """Build the state and send it to every sink now.

        Under Control's lock, so states from the loop and from commands reach the sinks in
        the order of their ``seq`` and always show a settled command.
        """
        with self.control.lock:
            self._seq += 1
            msg = self.state()
            self.emit(STATE_TOPIC, msg, msg.t_ns)
        return msg

    # -- recording ------------------------------------------------------------------------------

    def start_recording(self, path: Path, metadata: dict[str, Any]) -> RecorderSink:
        """Record from now on to ``path`` (a new MCAP file); refuses if already recording."""
        from backend.recording.writer import Recorder

        if self.recorder_sink is not None:
            raise RuntimeError(f"already recording to {self.recorder_sink.path}")
        recorder = Recorder(path, metadata=metadata, on_error=lambda m: self.notify(
            "recording_failed", "error", f"recording stopped: {m}", {"path": str(path)}))
        recorder.open()
        if recorder.error:
            raise OSError(recorder.error)
        sink = RecorderSink(recorder, path=Path(path))
        self.recorder_sink = sink
        self.add_sink(sink)
        return sink

    def stop_recording(self) -> Path | None:
        """Finish the current recording; its path, or None if none was running."""
        sink, self.recorder_sink = self.recorder_sink, None
        if sink is None:
            return None
        self.remove_sink(sink)
        return sink.path

