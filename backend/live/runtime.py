"""The one loop that owns time: source -> pipeline -> sinks, gait commands back to the source.

::

      reader thread                      runtime thread (this loop)
    ┌──────────────┐  Sample   ┌─────────────────────────────────────────────────────────┐
    │ for s in src ├─▶ queue ─▶│ engine.step(frame, gait) -> events                       │
    └──────▲───────┘ (bounded) │ emit: sensors, truth, power, events ─▶ every Sink        │
           │                   │ auto decision ─▶ Control ─▶ source.command_gait          │
           │                   │ heave trough ─▶ armed surf switch                        │
           │                   │ no frame for stall_timeout_s ─▶ stalled, safe halt       │
           │                   │   (a replay: says where the recording stalled; no halt)  │
           │                   │ every 1/state_rate_hz ─▶ StateMsg                        │
           │                   └─────────────────────────────────────────────────────────┘
           └── command_gait / halt / resume ◀── Control ◀── REST (event-loop thread)

A reader thread only pulls samples (a paced source sleeps there; a stalled one blocks there),
so this loop always wakes in time to publish state and to notice a stall. Operator commands
run on the caller's thread under ``Control``'s lock: they tell the source at once (it applies
the gait from its next frame), queue the gait for the engine (applied by this loop before its
next step, so the engine is only touched from here) and publish a fresh state immediately.
Sink calls are serialised by one lock; a message a sink cannot take is skipped and counted, a
sink that keeps failing is reported and dropped.

Locks, always taken in this order: Control's lock (commands, state publishing) ->
``_engine_lock`` (stepping, seek, source switch) -> the fan-out's lock (sink calls). The loop
releases the engine lock before it calls Control or publishes state.

The reader thread and its staleness rules (source switch, seek) are ``backend/live/feed.py``; the
sink side (fan-out, sink timing, loop latency) is ``backend/live/fanout.py``; the per-frame
sensors/truth/power messages and the energy and distance integrals are ``backend/live/ledger.py``.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from backend.core.errors import Refused
from backend.core.schemas import (
    LinkMsg,
    OperatorCommandMsg,
    OperatorEventMsg,
    PresenceMsg,
    StateMsg,
    from_event,
)
from backend.core.settings import Settings
from backend.live.control import Control
from backend.live.fanout import BROKEN_AFTER_S, LoopStats, SinkFailures, SinkFanout
from backend.live.feed import END, SampleFeed
from backend.live.history import HistoryRing
from backend.live.ledger import RunLedger
from backend.live.logtext import LogBook
from backend.live.sensor_health import SensorChange, SensorHealth, cycle_ns
from backend.live.sinks import STATE_TOPIC, RecorderSink, Sink
from backend.live.warnfilter import WarningFilter
from backend.models.engines import Engine
from backend.models.training_sets import robot_profile
from backend.recording.writer import Recorder, describe_outcome
from backend.replay.rewind import PipelineRewinder
from backend.sources.base import (
    Describable,
    Haltable,
    Linked,
    Pausable,
    Seekable,
    SensorSource,
)
from pipeline.events import GaitDecision, TerrainEstimate
from pipeline.frames import FRAME_PERIOD_NS
from pipeline.gaits import CATALOGUE, Gait
from pipeline.heave import HeaveTracker

log = logging.getLogger(__name__)

# Waves count as detected while the heave tracker found a trough this recently (frame time);
# surf waves come every few seconds.
WAVE_FRESH_S = 20.0


def source_period_ns(source: SensorSource) -> int:
    """The period a source's frames come at, for the loop's deadline: the live link's grid
    (``frame_period_ns``, its robot profile's ``link.grid_hz``), else the 50 Hz frames'."""
    period = getattr(source, "frame_period_ns", None)
    return int(period) if isinstance(period, int) and period > 0 else FRAME_PERIOD_NS


def _listed(values: Any) -> list[str] | None:
    return None if values is None else list(values)


def source_robot_profile(source: SensorSource) -> dict[str, Any]:
    """The robot profile (``training_sets.robot_profile``: sensors and joint names) of a
    source's data: a recording's from its metadata (an IMU-only log's six IMU axes; no
    ``sensors`` when an old CSV import does not say), the live link's from its robot
    profile's joint names, the simulator's gaitwise's own (all 13 sensors)."""
    if isinstance(source, Describable):
        return robot_profile(source.metadata)
    names = getattr(getattr(getattr(source, "profile", None), "joints", None), "names", None)
    return robot_profile(None if names is None else {"joint_names": list(names)})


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
        # what the source logs: the state's ``sensors``, a new recording's metadata
        self.profile = source_robot_profile(source)
        self._clock = clock
        self.control = Control(self, token=token, lease_timeout_s=settings.lease_timeout_s,
                               clock=control_clock or clock, link_check=self.link_refusal,
                               link=self)
        # The last minutes of /ws messages, for a page that opens mid-run (GET /api/v1/history).
        self.history = HistoryRing()
        self.logbook = LogBook()  # commands and events with their wall time (GET /api/v1/log)
        # Names this runtime (GET /api/v1/history says it: a page that reconnects knows a
        # restarted server, whose run time starts again, from the same one). Event ids: a
        # count (atomic under the GIL: events come from several threads) and this tag, so a
        # restarted server never reuses an earlier one's ids.
        self.instance_id = secrets.token_hex(6)
        self._event_seq = itertools.count(1)
        self._fanout = SinkFanout((*sinks, self.history), on_drop=self._sink_dropped,
                                  on_skip=self._sink_skipped)
        # Held while the engine steps or is rebuilt (seek, source switch). Lock order:
        # Control's lock -> _engine_lock -> the fan-out's lock; the loop calls Control only
        # after releasing _engine_lock.
        self._engine_lock = threading.RLock()
        self._stop = threading.Event()
        self._feed = SampleFeed(self._stop, on_error=lambda exc: self.notify(
            "source_failed", "error", f"the source failed: {exc}", {}))
        self._thread: threading.Thread | None = None
        self.recorder_sink: RecorderSink | None = None
        # Recording failures: a recorder's on_error only sets this flag (it is called under the
        # recorder's lock, from the loop or the recorder's flush thread: taking the fan-out's
        # lock there could deadlock); the loop, or the next start, detaches the recorder.
        self._recorder_failed = threading.Event()
        self._recording_lock = threading.Lock()  # recorder_sink changes; before the fan-out's
        self.failed_recording: dict[str, Any] | None = None  # until a new recording starts
        self.recorders: list[Recorder] = []  # every recording of this run, oldest first
        self._finished_at_stop: Recorder | None = None
        self._rewinder: PipelineRewinder | None = None  # replay seek (one per track x engine)
        self.heave = HeaveTracker()
        self.ledger = RunLedger()
        self.sensor_health = SensorHealth()
        self._warnings = WarningFilter()  # which pipeline warnings are news (bug 8)
        self.loop_stats = LoopStats(period_ns=source_period_ns(source))
        # /ws connections now, for the state's presence (the app sets the hub's count).
        self.client_count: Callable[[], int] = lambda: 0
        self._seq = 0  # state sequence number: never restarts, so clients can spot gaps
        self._reset_run()
        self._gait = source.gait.name
        # (gait, "operator" | "command") to hand to the engine before its next step.
        self._engine_gait: tuple[str, str] | None = None

    def _reset_run(self) -> None:
        self.running = False
        self.ended = False
        self.stalled = False
        self.stall_message: str | None = None
        self._link_was_up = False
        self._raw_warned = False
        self.frames = 0
        self._last_frame_mono: int | None = None
        self._last_t_ns = 0
        # now_ns never steps back between frames: extrapolating past a late frame overshoots
        # the next frame's stamp (~30 ms under load), and clients reset their plots when the
        # state's time goes back. A seek or a new run (> 1 s back) resets it.
        self._now_floor_ns = 0
        self._last_sample: Any = None
        self._terrain: tuple[str, float] | None = None
        # On "unknown" terrain: (what the classifiers would name, why it is unknown).
        self._terrain_unknown: tuple[str | None, str | None] | None = None
        self._auto_gait: str | None = None
        self.ledger.reset()
        self.heave.reset()
        self.sensor_health.reset()
        self._warnings.reset()
        self._troughs: deque[int] = deque(maxlen=4)  # frame times of the latest wave troughs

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
        sink = self.recorder_sink
        self._finished_at_stop = sink.recorder if sink is not None else None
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
        profile = source_robot_profile(source)  # before anything changes (its metadata)
        # Control's lock first (the lock order; a command's switch holds it already): the
        # loop applies a decision only under it, and only if its sample is still current.
        with self.control.lock, self._engine_lock:
            old = self._source
            self._feed.invalidate()
            with contextlib.suppress(Exception):
                old.__exit__(None, None, None)
            source.__enter__()
            self._source, self.source_name = source, source_name
            self.profile = profile
            self.loop_stats.period_ns = source_period_ns(source)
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
        with self.control.lock, self._engine_lock:  # (Control's first: see switch_source)
            index = int(source.seek(t_ns))
            self._feed.seeked(source.seek_count)
            if getattr(source, "last_seek_revived", False):
                # The replay had reached its end and its reader is gone: read it again. The
                # old reader's END (maybe not queued yet) belongs to an older generation.
                self._feed.invalidate()
                self._feed.start(source)
                self.ended, self._last_frame_mono = False, None
            self._now_floor_ns = 0  # a seek may go back in time
            self._terrain, self._auto_gait = None, None
            self._terrain_unknown = None
            self.ledger.gap()
            self.heave.reset()
            self._troughs.clear()
            self.sensor_health.reset()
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
            self._set_terrain(estimate)
        if decision is not None:
            self._auto_gait = _wanted(decision)

    def _set_terrain(self, estimate: TerrainEstimate) -> None:
        self._terrain = (estimate.terrain, float(estimate.confidence))
        self._terrain_unknown = ((estimate.nearest, estimate.unknown_reason)
                                 if estimate.unknown else None)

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
                self._reap_failed_recorder()
                self._check_link()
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
        if not decisions and not trough:
            return
        # Control is called only after the engine lock is released (lock order), under its
        # own lock, which a source switch and a seek hold: a decision of a pipeline that was
        # replaced meanwhile is not applied to the new run. (It was: a replay just loaded on
        # the simulator's console was switched to the gait the simulator's pipeline chose,
        # at 0 s, a gait marker the recording does not have.)
        with self.control.lock:
            if self._feed.stale(gen, epoch, tag):
                return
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
        for change in self.sensor_health.update(frame, cycle_ns(walked)):
            self._sensor_changed(change, walked)
        decisions: list[str] = []
        if self.engine is not None:
            self._sync_engine()
            quiet = self._warnings
            quiet.walked(walked)
            halted = self.control.control == "halted"
            for raw in self.engine.step(frame, walked):
                event = quiet.admit(raw, gait=walked, halted=halted)
                if event is None:  # not news (a halt's cut cycle, a repeated warning)
                    continue
                topic, msg = from_event(event)
                self.emit(topic, msg, int(event.t_ns))
                if isinstance(event, TerrainEstimate):
                    self._set_terrain(event)
                elif isinstance(event, GaitDecision):
                    self._auto_gait = _wanted(event)
                    if event.chosen_gait != self._gait:
                        decisions.append(event.chosen_gait)
        heave_truth = float(truth.heave_m) if truth is not None else None
        trough = self.heave.update(t, float(frame.accel_mps2[2]), heave_truth)
        if trough:
            self._troughs.append(t)
        return decisions, trough

    def waves_detected(self) -> bool:
        """Whether the heave tracker found a wave trough in the last ``WAVE_FRESH_S``."""
        troughs = self._troughs
        return bool(troughs) and self._last_t_ns - troughs[-1] <= WAVE_FRESH_S * 1e9

    def next_trough_in_s(self) -> float | None:
        """Seconds (frame time) to the next wave trough, from the period of the latest
        troughs; None until two troughs were seen or when the waves stopped."""
        troughs = tuple(self._troughs)
        if len(troughs) < 2 or not self.waves_detected():
            return None
        period = (troughs[-1] - troughs[0]) / (len(troughs) - 1)
        if period <= 0:
            return None
        since = self._last_t_ns - troughs[-1]
        return (period - since % period) / 1e9

    def _sync_engine(self) -> None:
        """Hand the engine the gait commanded since its last step, and whether it decides."""
        engine = self.engine
        pending, self._engine_gait = self._engine_gait, None
        assert engine is not None
        if pending is not None:
            name, by = pending
            engine.set_gait(name, source=by)
        engine.auto = self.control.control == "auto"

    def _sensor_changed(self, change: SensorChange, walked: str) -> None:
        names = ", ".join(change.sensors)
        several = len(change.sensors) > 1
        details = {"sensors": list(change.sensors), "bad_s": round(change.bad_s, 3)}
        if change.failed:
            frozen = (f"the terrain estimate ({self._terrain[0]}) is frozen" if self._terrain
                      else "no terrain estimate can be made")
            self.notify("sensor_failed", "warning",
                        f"sensor{'s' if several else ''} {names} read {change.value} for "
                        f"{change.bad_s:.2f} s, longer than one leg cycle of gait {walked} "
                        f"({cycle_ns(walked) / 1e9:.2f} s): marked failed; the pipeline cannot "
                        f"close a leg cycle, so {frozen} until "
                        f"{'they read' if several else 'it reads'} finite values again",
                        {**details, "value": change.value, "cycle_s": cycle_ns(walked) / 1e9})
        else:
            self.notify("sensor_recovered", "info",
                        f"sensor{'s' if several else ''} {names} read{'' if several else 's'} "
                        f"finite values again after {change.bad_s:.2f} s; the pipeline goes on "
                        "from the next leg cycle", details)

    def _check_stall(self, stall_ns: int) -> None:
        if (self.stalled or self._last_frame_mono is None or self.ended
                or (isinstance(self._source, Pausable) and self._source.paused)):
            return
        if self._clock() - self._last_frame_mono <= stall_ns:
            return
        self.stalled = True
        source = self._source
        details: dict[str, Any] = {"stall_timeout_s": self.settings.stall_timeout_s}
        if isinstance(source, Haltable):
            self._warnings.halted()
            halted = self._source_call("halt", source.halt)
            done = "safe halt commanded" if halted else "the safe halt failed (see the log)"
            message = f"sensor stall: no frame for {self.settings.stall_timeout_s:.2f} s; {done}"
        elif isinstance(source, Seekable):  # a replay: no robot to halt, nothing was
            halted = False
            message = self._replay_stall(source, details)
        else:  # say what really happened: a log has no legs to stop
            halted = False
            message = (f"sensor stall: no frame for {self.settings.stall_timeout_s:.2f} s; "
                       f"{self.source_name} cannot be halted, so nothing was commanded; the "
                       "estimate holds until frames return")
        self.stall_message = message
        self.notify("stall", "error", message, {**details, "halt_commanded": halted})
        self.publish_state()

    def _replay_stall(self, source: Seekable, details: dict[str, Any]) -> str:
        """What a stall during a replay really is: a gap in the recording (its robot's sensors
        stalled then), or a replay that could not keep up; either way nothing is halted."""
        at_s: float | None = None
        gap_s: float | None = None
        with contextlib.suppress(Exception):  # an odd track: say less, never fail the loop
            info = source.info()
            at_s = int(info["position_ns"]) / 1e9
            t = source.track.block.t_ns
            i = int(info["next_index"])  # the frame the replay waits to deliver
            if 0 < i < len(t):
                gap_s = (int(t[i]) - int(t[i - 1])) / 1e9
        details.update(replay_t_s=at_s, recorded_gap_s=gap_s)
        at = f"t={at_s:.2f} s" if at_s is not None else "an unknown time"
        if at_s is not None and gap_s is not None and gap_s > 2 * FRAME_PERIOD_NS / 1e9:
            return (f"sensor stall in the recording at {at}: it has no frame for {gap_s:.2f} s "
                    f"(the recorded run's sensors stalled); replay goes on at "
                    f"t={at_s + gap_s:.2f} s (nothing to halt)")
        return (f"replay stalled at {at}: no frame for {self.settings.stall_timeout_s:.2f} s, "
                "though the recording has its next frame right after (the replay cannot keep "
                "up: is this machine overloaded?); nothing to halt")

    def _check_link(self) -> None:
        """Link lost / back and the link's warnings, into the event log (a live robot)."""
        source = self._source
        if not isinstance(source, Linked):
            return
        for text in source.take_warnings():
            self.notify("link_warning", "warning", text, {})
        self._record_raw(source)
        acks = source.take_acks()
        for ack in acks:
            audited = self.control.link_ack(ack.seq, ack.status, ack.latency_ms)
            if audited is None and ack.status == "not_acknowledged":  # a pipeline decision
                self.notify("command_not_acknowledged", "warning",
                            f"NOT ACKNOWLEDGED: gait command seq {ack.seq} has no ack from "
                            "the robot", {"seq": ack.seq})
        if acks:
            self.publish_state()
        up = bool(source.link_up)
        if up == self._link_was_up:
            return
        self._link_was_up = up
        if up:
            self.notify("link_back", "info", f"the robot link is back ({self.source_name})", {})
        else:
            self.notify("link_lost", "error", f"robot link lost: nothing heard for "
                        f"{source.link_info().last_message_age_s or 0:.2f} s; gait "
                        "commands are refused, HALT is queued until the robot acks it", {})
        self.publish_state()

    def _record_raw(self, source: Linked) -> None:
        """The link's ROS 2 messages as received into the recording (CDR, ``ros2msg``
        schemas; publish time = robot stamp, log time = receipt)."""
        raw = source.take_raw()
        sink = self.recorder_sink
        if sink is None or not raw:
            return
        recorder = sink.recorder
        for m in raw:
            try:
                if not recorder.write_ros2(m.topic, m.type_name, m.msgdef, m.data,
                                           log_time_ns=m.received_wall_ns,
                                           publish_time_ns=m.stamp_ns):
                    return
            except ValueError as exc:  # a robot stamp MCAP cannot hold: say so once, go on
                if not self._raw_warned:
                    self._raw_warned = True
                    self.notify("link_warning", "warning", f"a ROS 2 message was not "
                                f"recorded: {exc}; further ones are skipped silently", {})

    def link_command_seq(self) -> int | None:
        """The seq of the latest command sent to the robot; None without a link."""
        source = self._source
        return int(source.command_seq) if isinstance(source, Linked) else None

    def label_link_command(self, seq: int, command: str, command_id: str) -> None:
        source = self._source
        if isinstance(source, Linked):
            source.label_command(seq, command, command_id)

    def link_refusal(self) -> str | None:
        """Why gait commands are refused now (the robot link is down), or None."""
        source = self._source
        if isinstance(source, Linked) and not source.link_up:
            return "robot link down (nothing heard from the robot)"
        return None

    def _end_stall(self, now: int) -> None:
        gap_s = (now - (self._last_frame_mono or now)) / 1e9
        self.stalled = False
        self.stall_message = None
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
        """Hand one message to every sink; one a sink cannot take is skipped and counted, a
        sink that keeps failing is reported and dropped (``backend/live/fanout.py``). An
        operator event gets its ``event_id`` here (every sink sees the same one)."""
        if isinstance(msg, OperatorEventMsg) and msg.event_id is None:
            msg = msg.model_copy(update={"event_id": f"e{next(self._event_seq):06d}-"
                                                     f"{self.instance_id}"})
        self.logbook.add(topic, msg)
        self._fanout.emit(topic, msg, t_ns)

    @property
    def sink_failures(self) -> dict[str, SinkFailures]:
        """Messages each sink could not take (skipped), by sink name."""
        return self._fanout.failures

    @property
    def dropped_sinks(self) -> list[dict[str, Any]]:
        """Sinks dropped because they kept failing: name, messages failed, last error."""
        return list(self._fanout.dropped)

    def _sink_skipped(self, sink: Sink, failures: SinkFailures) -> None:
        self.notify("sink_skipped", "warning",
                    f"sink {failures.name} could not take a {failures.last_topic} message: "
                    f"skipped it and goes on (GET /api/v1/health counts them): "
                    f"{failures.last_error}",
                    {"sink": failures.name, "topic": failures.last_topic,
                     "error": failures.last_error})

    def _sink_dropped(self, sink: Sink, failures: SinkFailures) -> None:
        if sink is self.recorder_sink:
            self.recorder_sink = None
        self.notify("sink_failed", "error",
                    f"sink {failures.name} failed on every message for {BROKEN_AFTER_S:.0f} s "
                    f"({failures.consecutive} in a row) and was dropped: {failures.last_error}",
                    {"sink": failures.name, "error": failures.last_error,
                     "failed": failures.failed})

    # -- Plant (what Control acts on) -------------------------------------------------------------

    def now_ns(self) -> int:
        """The runtime's time base: the latest frame's time plus wall time since it arrived."""
        if self._last_frame_mono is None:
            return self._last_t_ns
        now = self._last_t_ns + max(0, self._clock() - self._last_frame_mono)
        if now >= self._now_floor_ns or now < self._now_floor_ns - 1_000_000_000:
            self._now_floor_ns = now
        return self._now_floor_ns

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
            self._warnings.halted()  # the cycle this cuts is not a sensor fault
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
        lease = control.lease_info()
        recorder = self.recorder_sink
        power = float(frame.battery_v) * float(frame.battery_a) if frame is not None else 0.0
        return StateMsg(
            t_ns=self.now_ns(), source=self.source_name, running=self.running,
            stalled=self.stalled, gait=self._gait, mode=gait.mode if gait else "walk",
            fc_hz=gait.fc_hz if gait else 0.0, control=control.control,  # type: ignore[arg-type]
            override_expires_ns=control.override_expires_wall_ns(),
            terrain=self._terrain[0] if self._terrain else None,
            terrain_confidence=self._terrain[1] if self._terrain else None,
            terrain_nearest=self._terrain_unknown[0] if self._terrain_unknown else None,
            terrain_unknown_reason=self._terrain_unknown[1] if self._terrain_unknown else None,
            truth_terrain=truth.terrain if truth is not None else None,
            speed_mps=float(truth.speed_mps) if truth is not None else None,
            distance_m=self.ledger.distance_m, power_w=power, energy_j=self.ledger.energy_j,
            energy_per_metre_j=self.ledger.energy_per_metre_j,
            battery_v=float(frame.battery_v) if frame is not None else 0.0,
            battery_a=float(frame.battery_a) if frame is not None else 0.0,
            heave_m=self.heave.heave_m, sensors=_listed(self.profile.get("sensors")),
            wave_switch_armed=f"{armed.mode}:{armed.gait}" if armed else None,
            wave_switch_eta_s=self.next_trough_in_s() if armed else None,
            lease=lease,
            # Only a recording that is writing: a failed one is None at once, not only after
            # the loop's next turn detaches it (``recorder`` says what became of it).
            recording=(recorder.path.name if recorder and recorder.path
                       and recorder.recorder.error is None else None),
            recorder=self.recorder_status(), failed_sensors=self.sensor_health.failed,
            stall_message=self.stall_message if self.stalled else None,
            replay=self._replay_info(),
            override_remaining_s=control.override_remaining_s(),
            auto_gait=self._auto_gait, frames=self.frames, seq=self._seq,
            wall_ns=time.time_ns(), refused_unauthenticated=control.refusals.total,
            link=self._link_info(), presence=self._presence(lease),
        )

    def _presence(self, lease: Any) -> PresenceMsg:
        try:
            clients = max(0, int(self.client_count()))
        except Exception:  # a presence count must never cost the state
            clients = 0
        holder = lease.holder if lease is not None else None
        return PresenceMsg(holder=holder, clients=clients,
                           watchers=max(0, clients - (1 if holder else 0)))

    def _link_info(self) -> LinkMsg | None:
        if isinstance(self._source, Linked):
            with contextlib.suppress(Exception):
                return self._source.link_info()
        return None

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
        """Record from now on to ``path`` (a new MCAP file); refuses if already recording.

        A recording that failed (disk full...) does not count as one running: it is detached
        first, so a new one can start at once (to another folder if the disk is full).
        """
        self._reap_failed_recorder()
        with self._recording_lock:
            if self.recorder_sink is not None:
                raise RuntimeError(f"already recording to {self.recorder_sink.path}")
            recorder = Recorder(path, metadata=metadata, on_error=self._on_recorder_error)
            recorder.open()
            if recorder.error:
                raise OSError(recorder.error)
            sink = RecorderSink(recorder, path=Path(path))
            self.recorder_sink, self.failed_recording = sink, None
            self.recorders.append(recorder)
            self.add_sink(sink)
        return sink

    def stop_recording(self) -> Path | None:
        """Finish the current recording; its path, or None if none was running."""
        with self._recording_lock:
            sink, self.recorder_sink = self.recorder_sink, None
        if sink is None:
            return None
        self.remove_sink(sink)
        if sink.recorder.error is not None:  # the disk filled up while finishing it
            self._recording_failed(sink)
        return sink.path

    def recorder_status(self) -> dict[str, Any] | None:
        """The recording now (``Recorder.status()``), else the last one that failed."""
        sink = self.recorder_sink
        if sink is not None:
            return dict(sink.recorder.status())
        return self.failed_recording

    def recording_outcomes(self) -> list[dict[str, Any]]:
        """After ``stop``: what became of the recordings the operator may not know about —
        each one that failed, and the one finished by the stop (``Recorder.status()``)."""
        return [r.status() for r in self.recorders
                if r.error is not None or r is self._finished_at_stop]

    def _on_recorder_error(self, message: str) -> None:
        self._recorder_failed.set()

    def _reap_failed_recorder(self) -> None:
        """Detach a recorder that stopped writing, tell the operator what the file holds."""
        if not self._recorder_failed.is_set():
            return
        with self._recording_lock:
            self._recorder_failed.clear()
            sink = self.recorder_sink
            if sink is None or sink.recorder.error is None:
                return
            self.recorder_sink = None
        self.remove_sink(sink)
        self._recording_failed(sink)

    def _recording_failed(self, sink: RecorderSink) -> None:
        status = dict(sink.recorder.status())
        self.failed_recording = status
        self.notify("recording_failed", "error",
                    f"{describe_outcome(status)}. The run goes on unrecorded; "
                    "Start records to a new file", status)
        self.publish_state()


def _wanted(decision: GaitDecision) -> str:
    """The gait the pipeline wants (shown as "pipeline wants"), also while the operator holds
    another one: the rule's preference, not only what it switched to."""
    return decision.explanation.wanted_gait or decision.chosen_gait
