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
``_engine_lock`` (stepping, seek, source switch) -> the fan-out's lock (sink calls). The loop
releases the engine lock before it calls Control or publishes state.

The reader thread and its staleness rules (source switch, seek) are ``backend/live/feed.py``; the
sink side (fan-out, sink timing, loop latency) is ``backend/live/fanout.py``; the per-frame
sensors/truth/power messages and the energy and distance integrals are ``backend/live/ledger.py``.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from backend.core.errors import Refused
from backend.core.schemas import OperatorCommandMsg, OperatorEventMsg, StateMsg, from_event
from backend.core.settings import Settings
from backend.live.control import Control
from backend.live.fanout import LoopStats, SinkFanout
from backend.live.feed import END, SampleFeed
from backend.live.ledger import RunLedger
from backend.live.sinks import STATE_TOPIC, RecorderSink, Sink
from backend.models.engines import Engine
from backend.recording.writer import Recorder
from backend.replay.rewind import PipelineRewinder
from backend.sources.base import Haltable, Pausable, Seekable, SensorSource
from pipeline.events import GaitDecision, TerrainEstimate
from pipeline.gaits import CATALOGUE, Gait
from pipeline.heave import HeaveTracker

log = logging.getLogger(__name__)



class Runtime:
    """Runs a source through the pipeline and fans everything out to sinks.

    Parameters
    ----------
    settings : Settings
        ``stall_timeout_s``, ``state_rate_hz``, ``lease_timeout_s`` are used here.
    source : SensorSource
        Entered by ``start`` and exited by ``stop``. What else it can do is declared by its
        capability protocols (``backend.sources.base``): ``Haltable`` (halt / resume the legs),
        ``Pausable`` (a paused replay is not a stall), ``Seekable`` (replay seek).
    engine : Engine or None
        ``step(frame, gait) -> events``, ``set_gait``, ``reset``, ``auto``
        (``backend.models.engines.Engine``); None runs without a pipeline.
    token : str
        The operator token.
    source_name : str
        Shown in the state, e.g. ``"sim:beach"``.
    clock : callable () -> int
        Monotonic ns of the loop (stall detection, state rate).
    control_clock : callable () -> int, optional
        Monotonic ns for lease and override expiry (default ``clock``; tests drive it).
    """

    def __init__(self, settings: Settings, source: SensorSource, *, engine: Engine | None = None,
                 token: str,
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
        self._fanout = SinkFanout(sinks, on_drop=self._sink_dropped)
        # Held while the engine steps or is rebuilt (seek, source switch). Lock order:
        # Control's lock -> _engine_lock -> the fan-out's lock; the loop calls Control only
        # after releasing _engine_lock.
        self._engine_lock = threading.RLock()
        self._stop = threading.Event()
        self._feed = SampleFeed(self._stop, on_error=lambda exc: self.notify(
            "source_failed", "error", f"the source failed: {exc}", {}))
        self._thread: threading.Thread | None = None
        self.recorder_sink: RecorderSink | None = None
        self._rewinder: PipelineRewinder | None = None  # replay seek (one per track x engine)
        self.heave = HeaveTracker()
        self.ledger = RunLedger()
        self.loop_stats = LoopStats()
        self._seq = 0  # state sequence number: never restarts, so clients can spot gaps
        self._reset_run()
        self._gait = source.gait.name
        # (gait, "operator" | "command") to hand to the engine before its next step.
        self._engine_gait: tuple[str, str] | None = None

    def _reset_run(self) -> None:
        self.running = False
        self.ended = False
        self.stalled = False
        self.frames = 0
        self._last_frame_mono: int | None = None
        self._last_t_ns = 0
        self._last_sample: Any = None
        self._terrain: tuple[str, float] | None = None
        self._auto_gait: str | None = None
        self.ledger.reset()
        self.heave.reset()

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> None:
        """Enter the source and start the reader and loop threads."""
        self._source.__enter__()
        self._feed.start(self._source)
        self._thread = threading.Thread(target=self._run, name="gaitwise-runtime", daemon=True)
        self._thread.start()
        self._tell_source_notes(self._source)

    def _tell_source_notes(self, source: SensorSource) -> None:
        """A source's notes (e.g. a replay's unusable frames) as warning events."""
        for note in getattr(source, "notes", None) or ():
            self.notify("source_note", "warning", str(note), {})

    def stop(self) -> None:
        """Stop the loop, exit the source, close every sink (finishing the recording)."""
        self._stop.set()
        self._feed.invalidate()
        with contextlib.suppress(Exception):
            self._source.__exit__(None, None, None)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._fanout.close_all()
        self.recorder_sink = None

    def __enter__(self) -> Runtime:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def source(self) -> SensorSource:
        return self._source

    def switch_source(self, source: SensorSource, *, source_name: str) -> None:
        """Replace the source (e.g. load a replay): the old one is exited, the run restarts."""
        with self._engine_lock:
            old = self._source
            self._feed.invalidate()
            with contextlib.suppress(Exception):
                old.__exit__(None, None, None)
            source.__enter__()
            self._source, self.source_name = source, source_name
            self._reset_run()
            self._gait = source.gait.name
            self._engine_gait = (self._gait, "command")
            if self.engine is not None:
                self.engine.reset()
            self._feed.start(source, new_source=True)
        self.notify("source_changed", "info", f"now playing {source_name}", {})
        self._tell_source_notes(source)
        self.publish_state()

    def replace_engine(self, engine: Engine) -> None:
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
        if not isinstance(source, Seekable):
            raise Refused("not_available", f"{self.source_name} cannot seek: only a replay can")
        with self._engine_lock:
            index = int(source.seek(t_ns))
            self._feed.seeked(source.seek_count)
            self._terrain, self._auto_gait = None, None
            self.ledger.gap()
            self.heave.reset()
            if self.engine is not None:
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
        estimate, decision = rewinder.latest_at(index)
        if estimate is not None:
            self._terrain = (estimate.terrain, float(estimate.confidence))
        if decision is not None:
            self._auto_gait = _wanted(decision)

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
            item = self._feed.get(max(wait_ns / 1e9, 0.0005))
            try:
                if item is END:
                    self.running, self.ended = False, True
                    self.notify("source_ended", "info", f"{self.source_name} ended", {})
                    self.publish_state()
                elif item is not None:
                    self._on_sample(*item)
                self._check_stall(stall_ns)
                self.control.tick()
            except Exception:  # the loop must survive a bad frame or a pipeline bug
                log.exception("runtime step failed")
                self.notify("runtime_error", "error", "a runtime step failed (see the log)", {})
            now = self._clock()
            if now >= next_state:
                self.publish_state()
                next_state = max(next_state + period_ns, now)

    def _on_sample(self, gen: int, epoch: int, tag: int | None, sample: Any,
                   read_ns: int) -> None:
        if self.stalled and not self._feed.stale(gen, epoch, tag):
            self._end_stall(self._clock())  # publishes state: not under the engine lock
        with self._engine_lock:
            if self._feed.stale(gen, epoch, tag):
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
        t = int(frame.t_ns)
        self._last_t_ns, self._last_frame_mono = t, self._clock()
        self._last_sample = sample
        self.running = True
        self.frames += 1
        for topic, msg in self.ledger.messages(frame, truth, walked):
            self.emit(topic, msg, t)
        decisions: list[str] = []
        if self.engine is not None:
            self._sync_engine()
            for event in self.engine.step(frame, walked):
                topic, msg = from_event(event)
                self.emit(topic, msg, int(event.t_ns))
                if isinstance(event, TerrainEstimate):
                    self._terrain = (event.terrain, float(event.confidence))
                elif isinstance(event, GaitDecision):
                    self._auto_gait = _wanted(event)
                    if event.chosen_gait != self._gait:
                        decisions.append(event.chosen_gait)
        heave_truth = float(truth.heave_m) if truth is not None else None
        trough = self.heave.update(t, float(frame.accel_mps2[2]), heave_truth)
        return decisions, trough

    def _sync_engine(self) -> None:
        """Hand the engine the gait commanded since its last step, and whether it decides."""
        engine = self.engine
        pending, self._engine_gait = self._engine_gait, None
        assert engine is not None
        if pending is not None:
            name, by = pending
            engine.set_gait(name, source=by)
        engine.auto = self.control.control == "auto"

    def _check_stall(self, stall_ns: int) -> None:
        if (self.stalled or self._last_frame_mono is None or self.ended
                or (isinstance(self._source, Pausable) and self._source.paused)):
            return
        if self._clock() - self._last_frame_mono <= stall_ns:
            return
        self.stalled = True
        source = self._source
        if isinstance(source, Haltable):
            halted = self._source_call("halt", source.halt)
            done = "safe halt commanded" if halted else "the safe halt failed (see the log)"
        else:  # say what really happened: a replay or a log has no legs to stop
            halted = False
            done = (f"{self.source_name} cannot be halted, so nothing was commanded; the "
                    "estimate holds until frames return")
        self.notify("stall", "error", f"sensor stall: no frame for "
                    f"{self.settings.stall_timeout_s:.2f} s; {done}",
                    {"stall_timeout_s": self.settings.stall_timeout_s, "halt_commanded": halted})
        self.publish_state()

    def _end_stall(self, now: int) -> None:
        gap_s = (now - (self._last_frame_mono or now)) / 1e9
        self.stalled = False
        source = self._source
        resumed = ""
        if self.control.control != "halted" and isinstance(source, Haltable):
            resumed = "; resumed" if self._source_call("resume", source.resume) else ""
        self.notify("stall_cleared", "info", f"frames are back after {gap_s:.2f} s{resumed}",
                    {"gap_s": gap_s})
        self.publish_state()

    def _source_call(self, name: str, fn: Callable[[], None]) -> bool:
        """Call a source capability; a failure is logged and reported, never raised."""
        try:
            fn()
        except Exception as exc:
            log.exception("source.%s failed", name)
            self.notify("source_command_failed", "error", f"source {name} failed: {exc}", {})
            return False
        return True

    # -- sinks ----------------------------------------------------------------------------------

    def add_sink(self, sink: Sink) -> None:
        self._fanout.add(sink)

    def remove_sink(self, sink: Sink) -> None:
        """Stop sending to ``sink`` and close it."""
        self._fanout.remove(sink)

    @property
    def sinks(self) -> list[Sink]:
        return self._fanout.sinks

    @property
    def sink_stats(self) -> dict[str, list[int]]:
        """[calls, total ns, max ns] per sink name."""
        return self._fanout.stats

    @property
    def recent(self) -> deque[tuple[str, BaseModel]]:
        """The latest operator commands and events, as (``"command"``|``"event"``, msg)."""
        return self._fanout.recent

    def emit(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        """Hand one message to every sink; a sink that raises is reported and dropped."""
        self._fanout.emit(topic, msg, t_ns)

    def _sink_dropped(self, sink: Sink, error: Exception) -> None:
        if sink is self.recorder_sink:
            self.recorder_sink = None
        self.notify("sink_failed", "error",
                    f"sink {getattr(sink, 'name', '?')} failed and was dropped: {error}",
                    {"sink": getattr(sink, "name", "?"), "error": repr(error)})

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
        source = self._source
        if isinstance(source, Haltable):
            self._source_call("halt", source.halt)
        elif isinstance(source, Pausable):  # a replay cannot stop a robot: it pauses
            self._source_call("pause", source.pause)

    def apply_resume(self) -> None:
        if self.stalled:  # a stalled robot stays halted until frames return
            return
        source = self._source
        if isinstance(source, Haltable | Pausable):
            self._source_call("resume", source.resume)

    def audit(self, msg: OperatorCommandMsg) -> None:
        self.emit("/operator/command", msg, msg.t_ns)

    def audit_refused(self, msg: OperatorCommandMsg) -> None:
        # Recorded, but neither in the operator's log nor on /ws (backend/live/control.py).
        self.emit("/operator/refused", msg, msg.t_ns)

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
            distance_m=self.ledger.distance_m, power_w=power, energy_j=self.ledger.energy_j,
            energy_per_metre_j=self.ledger.energy_per_metre_j,
            battery_v=float(frame.battery_v) if frame is not None else 0.0,
            battery_a=float(frame.battery_a) if frame is not None else 0.0,
            heave_m=self.heave.heave_m,
            wave_switch_armed=f"{armed.mode}:{armed.gait}" if armed else None,
            lease=control.lease_info(),
            recording=recorder.path.name if recorder and recorder.path else None,
            replay=self._replay_info(),
            override_remaining_s=control.override_remaining_s(),
            auto_gait=self._auto_gait, frames=self.frames, seq=self._seq,
            wall_ns=time.time_ns(), refused_unauthenticated=control.refusals.total,
        )

    def _replay_info(self) -> dict[str, Any] | None:
        if isinstance(self._source, Seekable):
            with contextlib.suppress(Exception):
                return dict(self._source.info())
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


def _wanted(decision: GaitDecision) -> str:
    """The gait the pipeline wants (shown as "pipeline wants"), also while the operator holds
    another one: the rule's preference, not only what it switched to."""
    return decision.explanation.wanted_gait or decision.chosen_gait
