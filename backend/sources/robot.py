"""The live robot as a ``SensorSource``: ROS 2 messages over Zenoh, gait commands with ack.

::

    robot (ROS 2 + zenoh-bridge-ros2dds, or gaitwise robot-sim)            this process
    imu/data, joint_states, battery ──CDR──▶ Zenoh callbacks ─▶ decode ─▶ GridAligner ─▶ frames
    gaitwise/status ──────────────────CDR──▶ ack, executing gait, the robot's view of the link
    gaitwise/command ◀──CDR── command_gait / halt / resume, and every 1/heartbeat_hz repeated

Messages carry the robot's stamps; ``ClockEstimate`` follows receipt (console monotonic) minus
stamp: its minimum over the last seconds is the clock offset (plus the smallest transport
delay), the spread above it is the jitter. A message older than ``late_after_s`` by that
estimate is dropped as ``late``; the aligner drops out-of-order and duplicate stamps. The
frames are on the robot's clock (``t_ns`` = robot time), so recording publish time = robot
stamp; the runtime logs receipt.

Commands carry a sequence number; every heartbeat repeats the latest command, so one lost on
the way arrives with the next heartbeat. The robot acks on its status topic (``ack_seq``); a
command without ack after ``ack_timeout_s`` is shown NOT ACKNOWLEDGED.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import numpy as np

from backend.core.errors import SourceError
from backend.core.samples import Sample
from backend.core.schemas import LinkCommandMsg, LinkMsg, LinkRobotMsg
from backend.sources import cdr, rosmsg
from backend.sources.align import GridAligner, live_streams
from backend.sources.robot_profile import RobotProfile
from backend.sources.zenoh_link import DEFAULT_ENDPOINT, open_session
from pipeline.frames import SensorFrame
from pipeline.gaits import CATALOGUE, Gait

log = logging.getLogger(__name__)
_RESTART_NS = 2_000_000_000
HALT = "halt"  # the gait name reported while the legs stand (as backend.sim.simulate)


def link_period_ns(profile: RobotProfile) -> int:
    """The link's frame period (ns) on the profile's ``link.grid_hz``."""
    return int(round(1e9 / float(profile.link.grid_hz)))


class ClockEstimate:
    """Robot clock vs console clock from (receipt - stamp) over a sliding window."""

    def __init__(self, window: int = 400) -> None:
        self._window = window
        self._d: deque[int] = deque(maxlen=window)
        self._offset: int | None = None
        self._n = 0  # messages seen
        self._at = 0  # which one the offset (the window's minimum) came from

    def add(self, delta_ns: int) -> None:
        self.late_then_add(delta_ns, 0)

    def late_then_add(self, delta_ns: int, late_after_ns: int) -> bool:
        """Whether ``delta_ns`` is more than ``late_after_ns`` above the offset as it was;
        then add it to the window (one call on the link's hot path)."""
        off = self._offset
        d = self._d
        d.append(delta_ns)
        n = self._n = self._n + 1
        if off is None or delta_ns <= off:
            self._offset, self._at = delta_ns, n  # the (latest) minimum is never late
            return False
        if n - self._at >= self._window:
            # The minimum has left the window: the window's new one, its latest occurrence
            # (rarely: a minimum stays for up to ``window`` messages; ``min`` over them all
            # every time cost more than the rest of the link's work on a message).
            m = min(d)
            back = 0
            for x in reversed(d):
                if x == m:
                    break
                back += 1
            self._offset, self._at = m, n - back
        return delta_ns - off > late_after_ns

    @property
    def offset_ns(self) -> int | None:
        return self._offset

    def lateness_ns(self, delta_ns: int) -> int:
        return 0 if self._offset is None else delta_ns - self._offset

    def info(self) -> dict[str, float | None]:
        if not self._d:
            return {"clock_offset_ms": None, "jitter_ms": None}
        d = np.asarray(self._d, dtype=np.float64)
        lo = float(d.min())
        return {"clock_offset_ms": lo / 1e6,
                "jitter_ms": float(np.percentile(d, 95) - np.percentile(d, 5)) / 1e6}


class RobotSource:
    """Sensor source over the Zenoh link (``Haltable``; see the module docstring).

    Parameters
    ----------
    profile : RobotProfile
    connect, listen : sequence of str
        Zenoh endpoints; neither given: connect to ``tcp/127.0.0.1:7447``.
    zenoh_config : path, optional
        A Zenoh config file (access control, TLS), applied before the endpoints.
    initial_gait : str
        The gait assumed (and commanded once the link is up) before the robot reports one.
    clock : callable () -> int
        Monotonic ns (receipt times, link timeouts).
    queue_frames : int, optional
        Frames held for a consumer that fell behind, then dropped (``queue_dropped``);
        None: 10 s of them on the profile's grid.
    """

    def __init__(self, profile: RobotProfile | None = None, *, connect: Sequence[str] = (),
                 listen: Sequence[str] = (), zenoh_config: Path | str | None = None,
                 initial_gait: str = "A", clock: Callable[[], int] = time.monotonic_ns,
                 queue_frames: int | None = None, raw_queue: int = 5000) -> None:
        self.profile = profile or RobotProfile()
        self._defaulted = not connect and not listen  # a --zenoh-config file's own win
        if self._defaulted:
            connect = [DEFAULT_ENDPOINT]
        self.connect, self.listen = list(connect), list(listen)
        self.zenoh_config = zenoh_config
        if initial_gait not in CATALOGUE:
            raise ValueError(f"unknown gait {initial_gait!r}; valid: {sorted(CATALOGUE)}")
        self._clock = clock
        p = self.profile
        self._lost_ns = int(p.link.lost_after_s * 1e9)
        self._ack_ns = int(p.link.ack_timeout_s * 1e9)
        self._late_ns = int(p.link.late_after_s * 1e9)
        self._lock = threading.Lock()
        self._aligner = GridAligner(live_streams(battery=bool(p.topics.battery)),
                                    period_ns=link_period_ns(p), anchor="period",
                                    max_gap_ns=int(p.link.max_gap_s * 1e9))
        self._clock_est = ClockEstimate()
        # SimpleQueue (C, no Condition): the put is on Zenoh's thread for every frame.
        self._frames: queue.SimpleQueue[Sample] = queue.SimpleQueue()
        # frames held for a consumer that fell behind: 10 s of them (500 on the 50 Hz grid)
        self._queue_max = (queue_frames if queue_frames is not None
                           else int(round(10.0 * p.link.grid_hz)))
        self._stop = threading.Event()
        self._session: Any = None
        self._decl: list[Any] = []
        self._pub: Any = None
        self._hb_thread: threading.Thread | None = None
        self._iterating = False
        # Commands: the latest one is repeated by every heartbeat.
        self._gait: Gait = CATALOGUE[initial_gait]
        self._halted = False
        self._seq = 0
        self._hb_seq = 0
        self._latest: dict[str, Any] = {"kind": rosmsg.KIND_GAIT, "gait": initial_gait,
                                        "reason": "initial gait"}
        self._sent_ns: dict[int, int] = {}
        self._sent_what: dict[int, tuple[int, str]] = {}  # seq -> (kind, gait)
        self._labels: dict[int, tuple[str, str]] = {}  # seq -> (operator command, its id)
        self._acked_seq = 0
        # When this console first sent: a status whose robot last heard a console before
        # then acks a previous console's seqs (serve restarted), never ours.
        self._first_sent_mono: int | None = None
        self._acks: list[Ack] = []  # for take_acks
        self._overdue_told: set[int] = set()
        self._ack_latency_ms: float | None = None
        self._status: Any = None
        self._status_mono: int | None = None
        # Counters and the link.
        self._last_msg_mono: int | None = None
        self.received: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self.queue_dropped = 0
        self._warnings: list[str] = []
        self._ever_up = False
        # Raw messages as received, for the recording (take_raw); bounded: without a
        # recorder to drain them the oldest go.
        self._raw: deque[RawMessage] = deque(maxlen=raw_queue)
        self._wall_minus_mono = time.time_ns() - time.monotonic_ns()
        # The latest JointState's names and where the profile's joints are among them.
        self._joint_idx: tuple[tuple[str, ...] | None, tuple[int, ...] | None] = (None, ())

    # -- protocol -------------------------------------------------------------------------------

    @property
    def frame_period_ns(self) -> int:
        """The period of the frames this link makes (its profile's ``link.grid_hz``)."""
        return self._aligner.period_ns

    def __enter__(self) -> RobotSource:
        if self._session is not None:
            return self
        p = self.profile
        # Build the type store now: built inside the first Zenoh callback, it would hold the
        # callbacks back for seconds and every message queued meanwhile would arrive late.
        rosmsg.typestore()
        self._session = open_session(connect=self.connect, listen=self.listen,
                                     config_file=self.zenoh_config, defaulted=self._defaulted)
        subs: list[tuple[str, str, Callable[[str, Any, int], None]]] = [
            (p.topics.imu, rosmsg.IMU_TYPE, self._on_imu),
            (p.topics.joint_states, rosmsg.JOINT_TYPE, self._on_joints),
            (p.topics.status, rosmsg.STATUS_TYPE, self._on_status),
        ]
        if p.topics.battery:
            subs.append((p.topics.battery, rosmsg.BATTERY_TYPE, self._on_battery))
        for topic, type_name, handler in subs:
            self._decl.append(self._session.declare_subscriber(
                p.key(topic), self._callback(topic, type_name, handler)))
        self._pub = self._session.declare_publisher(p.key(p.topics.command))
        self._hb_thread = threading.Thread(target=self._heartbeat, name="gaitwise-heartbeat",
                                           daemon=True)
        self._hb_thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        session, self._session = self._session, None
        if session is not None:
            for d in self._decl:
                try:
                    d.undeclare()
                except Exception:  # closing anyway
                    log.debug("undeclare failed", exc_info=True)
            self._decl = []
            try:
                session.close()
            except Exception:
                log.debug("zenoh close failed", exc_info=True)

    def __iter__(self) -> Iterator[Sample]:
        if self._iterating:
            raise SourceError("RobotSource can be iterated only once; make a new source")
        self._iterating = True
        return self._run()

    def _run(self) -> Iterator[Sample]:
        while not self._stop.is_set():
            try:
                yield self._frames.get(timeout=0.1)
            except queue.Empty:
                continue

    @property
    def gait(self) -> Gait:
        with self._lock:
            return self._gait

    @property
    def halted(self) -> bool:
        with self._lock:
            return self._halted

    @property
    def command_seq(self) -> int:
        """The seq of the latest command sent (0: none yet)."""
        with self._lock:
            return self._seq

    def label_command(self, seq: int, command: str, command_id: str) -> None:
        """Say which operator command (and its audit record) sent ``seq``."""
        with self._lock:
            if seq in self._sent_ns:
                self._labels[seq] = (command, command_id)

    def take_acks(self) -> list[Ack]:
        """Acks seen since the last call, and commands overdue (each handed out once):
        ``acknowledged`` (with latency), ``superseded`` (a later command was acked first),
        ``not_acknowledged`` (no ack after the ack timeout; an ack may still follow)."""
        now = self._clock()
        with self._lock:
            for seq, sent in self._sent_ns.items():
                if (seq > self._acked_seq and seq not in self._overdue_told
                        and now - sent > self._ack_ns):
                    self._overdue_told.add(seq)
                    self._acks.append(Ack(seq, "not_acknowledged", None))
            out, self._acks = self._acks, []
        return out

    def command_gait(self, gait: Gait | str | None) -> None:
        if gait is None:
            self.halt()
            return
        g = gait if isinstance(gait, Gait) else CATALOGUE.get(gait)
        if g is None:
            raise ValueError(f"unknown gait {gait!r}; valid: {sorted(CATALOGUE)}")
        with self._lock:
            self._gait, self._halted = g, False
        self._command(rosmsg.KIND_GAIT, g.name, "gait command")

    def halt(self) -> None:
        with self._lock:
            self._halted = True
        self._command(rosmsg.KIND_HALT, self.gait.name, "halt")

    def resume(self) -> None:
        with self._lock:
            self._halted = False
        self._command(rosmsg.KIND_RESUME, self.gait.name, "resume")

    # -- what the console shows ---------------------------------------------------------------

    @property
    def link_up(self) -> bool:
        last = self._last_msg_mono
        return last is not None and self._clock() - last <= self._lost_ns

    def take_raw(self) -> list[RawMessage]:
        """The ROS 2 messages received since the last call (valid ones, as received)."""
        out = []
        raw = self._raw
        while raw:
            out.append(raw.popleft())
        return out

    def take_warnings(self) -> list[str]:
        with self._lock:
            out, self._warnings = self._warnings, []
        return out

    def link_info(self) -> LinkMsg:
        """The link for the console state: up/lost, clock, counters, the command and its ack."""
        now = self._clock()
        with self._lock:
            seq, acked = self._seq, self._acked_seq
            sent = self._sent_ns.get(seq)
            pending = seq > acked
            overdue = bool(pending and sent is not None and now - sent > self._ack_ns)
            label = self._labels.get(seq)
            st = self._status
            command = LinkCommandMsg(
                seq=seq, kind=_KIND_NAMES[self._latest["kind"]],  # type: ignore[arg-type]
                gait=self._latest["gait"], command=label[0] if label else None,
                command_id=label[1] if label else None, acked_seq=acked,
                status="not_acknowledged" if overdue else "pending_ack" if pending
                else "acknowledged",
                acknowledged=not pending, not_acknowledged=overdue,
                ack_latency_ms=self._ack_latency_ms,
                sent_age_s=None if sent is None else (now - sent) / 1e9)
            robot = None if st is None else LinkRobotMsg(
                gait=HALT if st.halted else str(st.gait), mode=str(st.mode),
                halted=bool(st.halted), deadman=bool(st.deadman),
                heard_age_s=float(st.heard_age_s), heartbeats=int(st.heartbeats),
                status_age_s=(now - (self._status_mono or now)) / 1e9)
            return LinkMsg(
                up=self.link_up, ever_up=self._ever_up,
                last_message_age_s=None if self._last_msg_mono is None
                else (now - self._last_msg_mono) / 1e9,
                **self._clock_est.info(),
                received=dict(self.received), malformed=dict(self.malformed),
                dropped=self._aligner.dropped_total(), gap_frames=self._aligner.gap_frames,
                queue_dropped=self.queue_dropped, command=command, robot=robot)

    # -- commands -----------------------------------------------------------------------------

    def _command(self, kind: int, gait: str, reason: str) -> None:
        with self._lock:
            self._seq += 1
            self._latest = {"kind": kind, "gait": gait, "reason": reason}
            self._sent_ns[self._seq] = self._clock()
            self._sent_what[self._seq] = (kind, gait)
            for old in [s for s in self._sent_ns if s < self._seq - 100]:
                del self._sent_ns[old]
                self._sent_what.pop(old, None)
                self._labels.pop(old, None)
                self._overdue_told.discard(old)
        self._send(heartbeat=False)

    def _send(self, *, heartbeat: bool) -> None:
        if self._first_sent_mono is None:
            self._first_sent_mono = self._clock()
        pub = self._pub
        if pub is None:
            return
        with self._lock:
            self._hb_seq += 1
            latest, seq, hb = dict(self._latest), self._seq, self._hb_seq
        g = CATALOGUE.get(latest["gait"])
        msg = rosmsg.msg_class(rosmsg.COMMAND_TYPE)(
            stamp=rosmsg.time_msg(time.time_ns()), seq=seq, kind=latest["kind"],
            gait=latest["gait"], fc_hz=float(g.fc_hz) if g else 0.0,
            mode=g.mode if g else "walk", reason=latest["reason"][:200], heartbeat=heartbeat,
            heartbeat_seq=hb)
        try:
            pub.put(rosmsg.encode(msg))
        except Exception:  # a closing session; the next heartbeat repeats it
            log.debug("command put failed", exc_info=True)

    def _heartbeat(self) -> None:
        period = 1.0 / self.profile.rates.heartbeat_hz
        while not self._stop.wait(period):
            self._send(heartbeat=True)

    # -- incoming -----------------------------------------------------------------------------

    def _callback(self, topic: str, type_name: str, handler: Callable[[str, Any, int], None]
                  ) -> Callable[[Any], None]:
        fast = self._fast_paths().get(handler.__name__)
        if fast is not None:
            return self._sensor_callback(topic, type_name, handler, *fast)

        def on_sample(sample: Any) -> None:
            recv = self._clock()
            wall = time.time_ns()
            try:
                data = sample.payload.to_bytes()
                msg = rosmsg.decode(data, type_name)
                handler(topic, msg, recv)
            except Exception as exc:  # hostile or broken payload: count it, warn once
                self._malformed(topic, type_name, exc)
                return
            header = getattr(msg, "header", None)
            stamp = rosmsg.stamp_ns(header.stamp if header is not None else msg.stamp)
            self._raw.append(RawMessage(topic, type_name, rosmsg.msgdef(type_name), data,
                                        stamp, wall))
        return on_sample

    def _fast_paths(self) -> dict[str, tuple[Callable[[bytes], Any], Callable[..., int]]]:
        """Per sensor handler: the CDR reader of only the values it needs, and what takes
        them (returns the stamp)."""
        return {"_on_imu": (cdr.imu_values, self._imu_values),
                "_on_joints": (cdr.joint_values, self._joint_values),
                "_on_battery": (cdr.battery_values, self._battery_values)}

    def _sensor_callback(self, topic: str, type_name: str,
                         handler: Callable[[str, Any, int], None],
                         read: Callable[[bytes], Any], take: Callable[..., int]
                         ) -> Callable[[Any], None]:
        """The hot path (a sensor message, hundreds a second): ``read`` takes out only the
        values the frame needs, without message objects; a payload it does not handle or
        cannot read goes the general way (rosbags decides and words the error)."""
        msgdef = rosmsg.msgdef(type_name)
        clock, raw, wall_ns = self._clock, self._raw, time.time_ns
        new_raw = tuple.__new__  # RawMessage(...) without the namedtuple's Python __new__

        # the IMU's values need no more checks: to ``_sensor`` at once (a Python call less
        # for the link's most frequent message)
        imu = take == self._imu_values
        sensor = self._sensor

        def on_sample(sample: Any) -> None:
            recv = clock()
            wall = wall_ns()
            data = sample.payload.to_bytes()
            try:
                got = read(data)
            except Exception:  # never decided here: the general path reads it again
                got = None
            try:
                if got is None:
                    msg = rosmsg.decode(data, type_name)
                    handler(topic, msg, recv)
                    stamp = rosmsg.stamp_ns(msg.header.stamp)
                elif imu:
                    stamp = got[0]
                    sensor(topic, "imu", stamp, recv, got[1])
                else:
                    stamp = take(topic, recv, *got)
            except Exception as exc:  # hostile or broken payload: count it, warn once
                self._malformed(topic, type_name, exc)
                return
            raw.append(new_raw(RawMessage, (topic, type_name, msgdef, data, stamp, wall)))
        return on_sample

    def _malformed(self, topic: str, type_name: str, exc: Exception) -> None:
        with self._lock:
            n = self.malformed.get(topic, 0) + 1
            self.malformed[topic] = n
            if n == 1:
                self._warnings.append(f"malformed message on {topic} (expected {type_name}): "
                                      f"{exc}; further ones are only counted")

    def _seen(self, topic: str, recv: int) -> None:
        self.received[topic] = self.received.get(topic, 0) + 1
        self._last_msg_mono = recv
        self._ever_up = True

    def _sensor(self, topic: str, stream: str, stamp: int, recv: int,
                values: tuple[float, ...]) -> None:
        """One sensor message's values to the clock estimate and the aligner; the frames it
        completes go out."""
        with self._lock:
            received = self.received
            received[topic] = received.get(topic, 0) + 1
            self._last_msg_mono = recv
            self._ever_up = True
            aligner = self._aligner
            last = aligner.last_grid_ns
            if last is not None and stamp < last - _RESTART_NS:
                # The robot's clock went back by seconds: it restarted. Start a new grid.
                self._warnings.append(f"the robot's clock went back {(last - stamp) / 1e9:.1f} s "
                                      "(robot restarted?): re-aligning from now")
                aligner = self._aligner = GridAligner(aligner.specs,
                                                      period_ns=aligner.period_ns,
                                                      anchor="period",
                                                      max_gap_ns=aligner.max_gap_ns)
                self._clock_est = ClockEstimate()
            if self._clock_est.late_then_add(recv - stamp, self._late_ns):
                aligner.dropped[stream]["late"] += 1
                return
            aligner.push_floats(stream, stamp, values)
            g = aligner.next_grid_ns
            if g is not None and stamp < g:
                return  # this stream is still short of the next grid time: no frame yet
            rows = aligner.ready_flat()
            if not rows:  # most messages complete no frame
                return
            executing = self._executing()
            # Under the lock: two Zenoh threads completing frames at once must not put them
            # in the queue out of time order (the put never blocks: a SimpleQueue).
            for t, row in rows:
                self._deliver(t, row, executing)

    def _on_imu(self, topic: str, m: Any, recv: int) -> None:
        a, w = m.linear_acceleration, m.angular_velocity
        self._imu_values(topic, recv, rosmsg.stamp_ns(m.header.stamp),
                         tuple(map(float, (a.x, a.y, a.z, w.x, w.y, w.z))))

    def _imu_values(self, topic: str, recv: int, stamp: int, values: tuple[float, ...]) -> int:
        self._sensor(topic, "imu", stamp, recv, values)
        return stamp

    def _on_joints(self, topic: str, m: Any, recv: int) -> None:
        self._joint_values(topic, recv, rosmsg.stamp_ns(m.header.stamp), tuple(m.name),
                           *(tuple(np.asarray(x, dtype=np.float64).tolist())
                             for x in (m.position, m.velocity, m.effort)))

    def _joint_values(self, topic: str, recv: int, stamp: int, names: tuple[str, ...],
                      position: tuple[float, ...], velocity: tuple[float, ...],
                      effort: tuple[float, ...]) -> int:
        j = self.profile.joints
        # one tuple: read and replaced whole (Zenoh's threads); ``idx`` None: the profile's
        # joints are the message's, in its order (the common case: no reordering copy)
        known, idx = self._joint_idx
        if names is not known and names != known:  # a robot names its joints the same way
            missing = [n for n in j.names if n not in names]
            if missing:
                raise rosmsg.CdrError(f"JointState lacks joints {missing}; it names "
                                      f"{list(names)}")
            order = tuple(names.index(n) for n in j.names)
            idx = None if order == tuple(range(len(names))) else order
            self._joint_idx = (names, idx)
        field = j.angle_field
        angle = (position if field == "position" else
                 velocity if field == "velocity" else effort)
        n = len(names)
        if len(angle) < n or len(effort) < n:
            raise rosmsg.CdrError(f"JointState has {len(angle)} {field} and "
                                  f"{len(effort)} effort values for {n} joints")
        if idx is None:
            if len(angle) > n:
                angle = angle[:n]
            current = effort if len(effort) == n else effort[:n]
        else:
            angle = tuple([angle[i] for i in idx])
            current = tuple([effort[i] for i in idx])
        if j.effort == "torque":
            k = j.torque_constant_nm_per_a
            current = tuple([c / k for c in current])
        self._sensor(topic, "joint_state", stamp, recv, angle + current)
        return stamp

    def _on_battery(self, topic: str, m: Any, recv: int) -> None:
        self._battery_values(topic, recv, rosmsg.stamp_ns(m.header.stamp), float(m.voltage),
                             float(m.current))

    def _battery_values(self, topic: str, recv: int, stamp: int, voltage: float,
                        current: float) -> int:
        sign = 1.0 if self.profile.battery.discharge_positive else -1.0
        self._sensor(topic, "battery", stamp, recv, (voltage, sign * current))
        return stamp

    def _on_status(self, topic: str, m: Any, recv: int) -> None:
        with self._lock:
            self._seen(topic, recv)  # the robot is heard: the link is up
            self._status, self._status_mono = m, recv
            ack = int(m.ack_seq)
            # The robot's ack_seq counts the commands of the console it last heard. Until
            # that is this one (it heard something after our first send), or for a seq we
            # never sent, the ack is a previous console's: a new console counts from 1 again
            # and would take it for its own.
            first, heard_s = self._first_sent_mono, float(m.heard_age_s)
            ours = (first is not None and heard_s >= 0.0 and ack <= self._seq
                    and recv - int(heard_s * 1e9) >= first)
            if ours and ack > self._acked_seq:
                sent = self._sent_ns.get(ack)
                latency = None if sent is None else (recv - sent) / 1e6
                if latency is not None:
                    self._ack_latency_ms = latency
                for s in sorted(x for x in self._sent_ns if self._acked_seq < x < ack):
                    # A later command asking the same (the same gait again) was acked: the
                    # robot does what this one asked, so it is acknowledged, not superseded.
                    same = self._sent_what.get(s) == self._sent_what.get(ack)
                    self._acks.append(Ack(s, "acknowledged", (recv - self._sent_ns[s]) / 1e6)
                                      if same else Ack(s, "superseded", None))
                if sent is not None:
                    self._acks.append(Ack(ack, "acknowledged", latency))
                self._acked_seq = ack

    def _executing(self) -> str:
        st = self._status
        if st is not None:
            return HALT if st.halted else str(st.gait)
        return HALT if self._halted else self._gait.name

    def _deliver(self, t: int, row: list[float], executing: str) -> None:
        """One frame from the aligner's ``ready_flat`` row: imu (accel, gyro), leg angles,
        effort, then the battery if the profile has one (``live_streams``' order)."""
        if self._frames.qsize() >= self._queue_max:
            self.queue_dropped += 1  # the consumer is gone or stuck: never block Zenoh's thread
            return
        volts, amps = (row[18], row[19]) if len(row) >= 20 else (0.0, 0.0)
        # One array for the frame's numbers, the four fields views of it: one numpy call
        # per frame instead of one per stream (its overhead, not the copying, is the cost).
        a = np.array(row, dtype=np.float64)
        frame = _new_frame(t, a[_LEG], a[_EFFORT], a[_ACCEL], a[_GYRO], volts, amps)
        self._frames.put(_new_sample(frame, None, executing))


# where the frame's fields are in a ``ready_flat`` row (slice objects made once)
_ACCEL, _GYRO, _LEG, _EFFORT = slice(0, 3), slice(3, 6), slice(6, 12), slice(12, 18)
_T = TypeVar("_T")


def _slot_builder(cls: type[_T]) -> Callable[..., _T]:
    """``cls(*values)`` of a frozen slots dataclass without its ``__init__``.

    A frozen dataclass's ``__init__`` sets each field with ``object.__setattr__`` (its own
    ``__setattr__`` refuses): for the frame and the sample that was a tenth of the link's
    per-frame cost. The builder fills an instance of a plain class with the very same slots
    (a plain attribute store a field, the interpreter's fastest) and then makes it a ``cls``
    (``__class__`` assignment, allowed between classes of the same slots): the very same
    object as ``cls(...)`` gives (``tests/backend/sources/test_robot_fast_path.py`` compares
    them) for a sixth of the cost of ``cls(...)``. The fields are taken positionally, in
    declaration order, no defaults, no validation: for the classes here, whose ``__init__``
    does nothing else (no ``__post_init__``); a class that stops being one fails here, at
    import. Generated code: only the dataclass's field names go into the text.
    """
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    names = [f.name for f in fields]
    slots = list(getattr(cls, "__slots__", ()))
    if (getattr(cls, "__post_init__", None) is not None or slots != names
            or any(f.kw_only for f in fields) or not all(n.isidentifier() for n in names)):
        raise TypeError(f"{cls.__name__} is not a plain frozen slots dataclass")
    twin = type(f"_{cls.__name__}Slots", (), {"__slots__": tuple(names)})
    stores = "".join(f"    o.{n} = {n}\n" for n in names)
    src = (f"def build({', '.join(names)}):\n    o = new(twin)\n{stores}"
           "    set_class(o, '__class__', cls)\n    return o\n")
    space: dict[str, Any] = {"new": object.__new__, "twin": twin, "cls": cls,
                             "set_class": object.__setattr__}
    exec(compile(src, f"<{cls.__name__} builder>", "exec"), space)
    build: Callable[..., _T] = space["build"]
    return build


_new_frame = _slot_builder(SensorFrame)
_new_sample = _slot_builder(Sample)


class RawMessage(NamedTuple):
    """One ROS 2 message as received: CDR bytes, its stamp (robot clock) and receipt (this
    machine's wall clock), ns."""

    topic: str
    type_name: str
    msgdef: str
    data: bytes
    stamp_ns: int
    received_wall_ns: int


class Ack(NamedTuple):
    """What became of one command sent: ``acknowledged`` (``latency_ms`` send -> ack seen),
    ``superseded`` or ``not_acknowledged``."""

    seq: int
    status: str
    latency_ms: float | None


_KIND_NAMES = {rosmsg.KIND_GAIT: "gait", rosmsg.KIND_HALT: "halt", rosmsg.KIND_RESUME: "resume"}
