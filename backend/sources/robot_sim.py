"""The calibrated simulator as a robot on the far end of the live link (``gaitwise robot-sim``).

It behaves like the robot: its own clock (wall time, plus ``offset_s``, running
``drift_ppm`` fast or slow), the sensor topics at their native rates (IMU and joint states
above 50 Hz are interpolated linearly between the simulator's 50 Hz frames, so aligning them
back onto the 50 Hz grid gives the simulator's frames; the battery every ``1/battery_hz``
s), commands in (``GaitCommand``, applied when their seq is new), status out
(``GaitStatus`` at ``status_hz`` and at once after a command: the subscriber wakes the
publishing loop, which applies the command and answers between its frames rather than on its
next 50 Hz tick), and the dead-man rule: having
heard the console once, silence for ``deadman_s`` makes it hold its safe gait (``stop``:
stand; ``keep``: keep walking) until the console is heard again, when it applies the
console's latest command.

Simulated WiFi: ``loss`` drops each outgoing message with that probability (seeded),
``delay_ms`` delivers each one that much later; ``pause_after_s`` cuts the link both ways
(for ``pause_for_s``, or for good).
"""

from __future__ import annotations

import heapq
import json
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from backend.sim.simulate import Simulator
from backend.sources import rosmsg
from backend.sources.robot_profile import RobotProfile
from backend.sources.zenoh_link import DEFAULT_ENDPOINT, open_session
from pipeline.frames import FRAME_PERIOD_NS
from pipeline.gaits import CATALOGUE, wrap_angle

_PERIOD_S = FRAME_PERIOD_NS / 1e9
# Behind its schedule by up to this much (a loaded machine), robot-sim publishes every missed
# frame, late, so none is lost; further behind (SIGSTOPped, or starved for seconds) it skips
# the missed slots, as a frozen robot would have no messages for them.
_CATCH_UP_S = 5.0


def _per_frame(rate_hz: float) -> tuple[int, int]:
    """(messages per frame, frames per message) for a stream at ``rate_hz``."""
    if rate_hz >= 50.0:
        return max(1, int(round(rate_hz / 50.0))), 1
    return 1, max(1, int(round(50.0 / rate_hz)))


class _Outbox:
    """Outgoing puts with simulated loss and delay (one thread keeps the order)."""

    def __init__(self, *, loss: float, delay_ms: float, seed: int) -> None:
        self._rng = np.random.default_rng(seed + 7919)
        self.loss = loss
        self.delay_ns = int(delay_ms * 1e6)
        self._heap: list[tuple[int, int, Any, bytes]] = []
        self._n = 0
        self._cv = threading.Condition()
        self._stop = False
        self.sent = self.lost = 0
        self._thread: threading.Thread | None = None
        if self.delay_ns > 0:
            self._thread = threading.Thread(target=self._run, name="robot-sim-delay",
                                            daemon=True)
            self._thread.start()

    def put(self, pub: Any, data: bytes) -> None:
        if self.loss > 0 and self._rng.random() < self.loss:
            self.lost += 1
            return
        self.sent += 1
        if self._thread is None:
            pub.put(data)
            return
        with self._cv:
            self._n += 1
            heapq.heappush(self._heap, (time.monotonic_ns() + self.delay_ns, self._n, pub, data))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (not self._heap or self._heap[0][0] > time.monotonic_ns()):
                    wait = (self._heap[0][0] - time.monotonic_ns()) / 1e9 if self._heap else 0.1
                    self._cv.wait(max(wait, 0.0005))
                if self._stop:
                    return
                _, _, pub, data = heapq.heappop(self._heap)
            try:
                pub.put(data)
            except Exception:  # the session is closing
                return

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()


class RobotSim:
    """See the module docstring. ``run()`` until ``stop()`` (or ``duration_s``)."""

    def __init__(self, *, course: str = "beach", seed: int = 0, gait: str = "A",
                 leg_type: str = "rhex", profile: RobotProfile | None = None,
                 listen: Sequence[str] = (), connect: Sequence[str] = (),
                 zenoh_config: Path | str | None = None, offset_s: float = 0.0,
                 drift_ppm: float = 0.0, loss: float = 0.0, delay_ms: float = 0.0,
                 pause_after_s: float | None = None, pause_for_s: float | None = None,
                 duration_s: float | None = None) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"--loss must be in [0, 1), got {loss}")
        if not 0.0 <= delay_ms <= 10_000:
            raise ValueError(f"--delay-ms must be in [0, 10000], got {delay_ms}")
        if abs(drift_ppm) > 100_000:
            raise ValueError(f"--drift-ppm must be within +-100000, got {drift_ppm}")
        for name, v in (("--pause-after", pause_after_s), ("--pause-for", pause_for_s),
                        ("--duration", duration_s)):
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be > 0 s, got {v}")
        self.profile = profile or RobotProfile()
        self.sim = Simulator(course, gait, seed=seed, leg_type=leg_type)
        self._defaulted = not listen and not connect  # a --zenoh-config file's own win
        self.listen = [DEFAULT_ENDPOINT] if self._defaulted else list(listen)
        self.connect = list(connect)
        self.zenoh_config = zenoh_config
        self.offset_ns = int(round(offset_s * 1e9))
        self.drift = drift_ppm * 1e-6
        self.pause_after_s, self.pause_for_s = pause_after_s, pause_for_s
        self.duration_s = duration_s
        self._outbox = _Outbox(loss=loss, delay_ms=delay_ms, seed=seed)
        self._stop = threading.Event()
        # Set by the command subscriber: the loop, idle until its next frame, wakes at once
        # (the simulator stays on the loop's thread; only the answer is not held to a tick).
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._latest_cmd: Any = None  # the newest GaitCommand heard
        self._applied_seq = 0
        self._heard_mono: int | None = None
        self._heartbeats = 0
        self._deadman = False
        self._cut = False
        # The robot clock's epoch: a multiple of the frame period, so frames sit on the grid.
        self.t0_ns = (time.time_ns() + self.offset_ns) // FRAME_PERIOD_NS * FRAME_PERIOD_NS
        self.frames = 0
        self.skipped_slots = 0  # times it fell more than _CATCH_UP_S behind and skipped

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    # -- commands in --------------------------------------------------------------------------

    def _on_command(self, sample: Any) -> None:
        if self._cut:
            return
        try:
            msg = rosmsg.decode(sample.payload.to_bytes(), rosmsg.COMMAND_TYPE)
        except rosmsg.CdrError as exc:
            print(f"robot-sim: warning: {exc}", file=sys.stderr)
            return
        with self._lock:
            self._heard_mono = time.monotonic_ns()
            self._heartbeats += 1
            last = self._latest_cmd
            if last is not None and msg.heartbeat_seq < last.heartbeat_seq:
                # A console counts from 1 again: a new one (serve restarted). Its seqs start
                # over too; without this the robot would ignore them as old until they
                # passed the last console's.
                self._applied_seq = 0
                self._latest_cmd = msg
            elif last is None or msg.seq >= last.seq:
                self._latest_cmd = msg
        self._wake.set()

    def _apply(self, cmd: Any) -> None:
        gait = CATALOGUE.get(str(cmd.gait))
        if cmd.kind == rosmsg.KIND_HALT:
            self.sim.halt()
        elif cmd.kind == rosmsg.KIND_RESUME:
            if gait is not None and gait != self.sim.gait:
                self.sim.command_gait(gait)
            self.sim.resume()
        elif gait is not None:
            self.sim.command_gait(gait)

    def _commands(self, now: int) -> bool:
        """Apply a new command and the dead-man rule; True if the status should go out now."""
        with self._lock:
            cmd, heard = self._latest_cmd, self._heard_mono
        link = self.profile.link
        if heard is not None and now - heard > link.deadman_s * 1e9:
            if not self._deadman:
                self._deadman = True
                if link.deadman_action == "stop":
                    self.sim.halt()
                print(f"robot-sim: dead-man: nothing heard from the console for "
                      f"{(now - heard) / 1e9:.2f} s; holding the safe gait "
                      f"({link.deadman_action})", file=sys.stderr, flush=True)
                return True
            return False
        changed = False
        if self._deadman and cmd is not None:  # heard again: the console's latest command
            self._deadman = False
            self._apply(cmd)
            self._applied_seq = max(self._applied_seq, int(cmd.seq))
            changed = True
        if cmd is not None and cmd.seq > self._applied_seq:
            self._apply(cmd)
            self._applied_seq = int(cmd.seq)
            changed = True
        return changed

    # -- out ------------------------------------------------------------------------------------

    def _stamp(self, k_sched: float) -> int:
        return self.t0_ns + int(round(k_sched * FRAME_PERIOD_NS * (1.0 + self.drift)))

    def _status(self, pub: Any, stamp: int, now: int) -> None:
        with self._lock:
            heard, hb = self._heard_mono, self._heartbeats
        g = self.sim.gait
        msg = rosmsg.msg_class(rosmsg.STATUS_TYPE)(
            stamp=rosmsg.time_msg(stamp), ack_seq=self._applied_seq, gait=g.name,
            fc_hz=float(g.fc_hz), mode=g.mode, halted=bool(self.sim.halted),
            deadman=self._deadman, heard_age_s=-1.0 if heard is None else (now - heard) / 1e9,
            heartbeats=hb)
        self._outbox.put(pub, rosmsg.encode(msg))

    def run(self, *, announce: bool = False) -> int:
        """Publish until stopped; returns the frames made."""
        p = self.profile
        rosmsg.typestore()  # built before the clock starts (it takes a while)
        session = open_session(connect=self.connect, listen=self.listen,
                               config_file=self.zenoh_config, defaulted=self._defaulted)
        try:
            import zenoh  # start-up time, as in zenoh_link

            # Block, never drop, when Zenoh's queue is full (a burst while catching up on the
            # schedule): the default DROP lost runs of frames on a loaded machine.
            block = zenoh.CongestionControl.BLOCK
            pubs = {name: session.declare_publisher(p.key(topic), congestion_control=block)
                    for name, topic in (
                ("imu", p.topics.imu), ("joint", p.topics.joint_states),
                ("status", p.topics.status)) + ((("battery", p.topics.battery),)
                                                 if p.topics.battery else ())}
            sub = session.declare_subscriber(p.key(p.topics.command), self._on_command)
            if announce:
                print(json.dumps({"ready": True, "t0_ns": self.t0_ns, "listen": self.listen,
                                  "connect": self.connect}), flush=True)
            self._loop(pubs)
            sub.undeclare()
        finally:
            self._outbox.close()
            session.close()
        return self.frames

    def _loop(self, pubs: dict[str, Any]) -> None:
        p = self.profile
        imu_n, _ = _per_frame(p.rates.imu_hz)
        joint_n, _ = _per_frame(p.rates.joint_states_hz)
        _, bat_every = _per_frame(p.rates.battery_hz)
        _, status_every = _per_frame(p.rates.status_hz)
        start = time.monotonic()
        j = 0  # schedule slot (robot-clock frame index)
        prev: tuple[Any, Any] | None = None
        n_max = None if self.duration_s is None else int(round(self.duration_s * 50))
        names = self.profile.joints.names
        self.sim.advance(1)  # warm up (first calls are slow) so the schedule starts on time
        self.sim.rewind(1)
        start = time.monotonic()
        while not self._stop.is_set() and (n_max is None or self.frames < n_max):
            due = start + j * _PERIOD_S
            now_s = time.monotonic()
            if now_s - due > _CATCH_UP_S:  # stopped (SIGSTOP) or starved: skip missed slots
                j = int(np.ceil((now_s - start) / _PERIOD_S))
                self.skipped_slots += 1
                prev = None
                continue
            if due > now_s:
                self._idle_until(due, pubs, start)
            now = time.monotonic_ns()
            elapsed = now / 1e9 - start
            cut = self.pause_after_s is not None and elapsed >= self.pause_after_s and (
                self.pause_for_s is None or elapsed < self.pause_after_s + self.pause_for_s)
            self._cut = cut
            send_status = self._commands(now)
            frames, _truth = self.sim.advance(1)
            f = frames.frame(0)
            stamp = self._stamp(j)
            cur = (np.concatenate([f.accel_mps2, f.gyro_radps]),
                   np.asarray(f.leg_angle_rad, dtype=np.float64))
            if not cut:
                if p.topics.battery and self.frames % bat_every == 0:
                    bat = rosmsg.msg_class(rosmsg.BATTERY_TYPE)(
                        header=rosmsg.header(stamp), voltage=float(f.battery_v),
                        temperature=float("nan"),
                        current=float(f.battery_a) * (1.0 if p.battery.discharge_positive
                                                       else -1.0),
                        charge=float("nan"), capacity=float("nan"),
                        design_capacity=float("nan"), percentage=float("nan"),
                        power_supply_status=2, power_supply_health=1,
                        power_supply_technology=0, present=True,
                        cell_voltage=np.zeros(0, dtype=np.float32),
                        cell_temperature=np.zeros(0, dtype=np.float32), location="",
                        serial_number="")
                    self._outbox.put(pubs["battery"], rosmsg.encode(bat))
                # The battery first: it is then there when the grid point is handed out.
                self._publish(pubs, f, cur, prev, stamp, j, imu_n, joint_n, names)
                if send_status or self.frames % status_every == 0:
                    self._status(pubs["status"], stamp, now)
            prev = (cur, f)
            self.frames += 1
            j += 1

    def _idle_until(self, due: float, pubs: dict[str, Any], start: float) -> None:
        """Wait until ``due`` (monotonic s); a command heard meanwhile is applied and its
        status put at once, stamped with the robot's time now (``start``: slot 0's time)."""
        while not self._stop.is_set():
            left = due - time.monotonic()
            if left <= 0 or not self._wake.wait(left):
                return
            self._wake.clear()
            if self._cut:  # the link is cut: nothing goes out before the next frame
                continue
            now = time.monotonic_ns()
            if self._commands(now):
                self._status(pubs["status"], self._stamp((now / 1e9 - start) / _PERIOD_S), now)

    def _publish(self, pubs: dict[str, Any], f: Any, cur: tuple[Any, Any],
                 prev: tuple[Any, Any] | None, stamp: int, j: int, imu_n: int, joint_n: int,
                 names: list[str]) -> None:
        imu_cls = rosmsg.msg_class(rosmsg.IMU_TYPE)
        vec = rosmsg.msg_class("geometry_msgs/msg/Vector3")
        quat = rosmsg.msg_class("geometry_msgs/msg/Quaternion")
        joint_cls = rosmsg.msg_class(rosmsg.JOINT_TYPE)
        cov = np.zeros(9)
        effort_now = np.asarray(f.motor_current_a, dtype=np.float64)
        for i in range(imu_n):  # the last one is the frame itself; earlier ones interpolated
            w = (i + 1) / imu_n
            v = cur[0] if prev is None or w == 1.0 else prev[0][0] + (cur[0] - prev[0][0]) * w
            msg = imu_cls(header=rosmsg.header(self._stamp(j - 1 + w)),
                          orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0),
                          orientation_covariance=cov, angular_velocity=vec(x=v[3], y=v[4], z=v[5]),
                          angular_velocity_covariance=cov,
                          linear_acceleration=vec(x=v[0], y=v[1], z=v[2]),
                          linear_acceleration_covariance=cov)
            if prev is None and i < imu_n - 1:
                continue
            self._outbox.put(pubs["imu"], rosmsg.encode(msg))
        for i in range(joint_n):
            w = (i + 1) / joint_n
            if prev is None and i < joint_n - 1:
                continue
            if prev is None or w == 1.0:
                ang, eff = cur[1], effort_now
            else:
                a0 = prev[0][1]
                ang = wrap_angle(a0 + wrap_angle(cur[1] - a0) * w)
                e0 = np.asarray(prev[1].motor_current_a, dtype=np.float64)
                eff = e0 + (effort_now - e0) * w
            msg = joint_cls(header=rosmsg.header(self._stamp(j - 1 + w)), name=list(names),
                            position=np.asarray(ang, dtype=np.float64), velocity=np.zeros(0),
                            effort=np.asarray(eff, dtype=np.float64))
            self._outbox.put(pubs["joint"], rosmsg.encode(msg))
