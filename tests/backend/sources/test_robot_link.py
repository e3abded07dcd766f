"""The live robot link with two real processes on loopback: robot-sim and a RobotSource.

Zenoh on 127.0.0.1 only, multicast scouting off, free ports; every wait is on a condition
with a bounded timeout, never on the clock. Tests that leave the robot as they found it share
one robot-sim (``shared_robot``, module scope); the ones that kill, stop or slow it, or need
its first frames, start their own.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.core.errors import Refused
from backend.core.schemas import LinkMsg
from backend.core.settings import Settings
from backend.live.runtime import Runtime
from backend.sim.simulate import Simulator
from backend.sources import rosmsg
from backend.sources.robot import RobotSource
from backend.sources.robot_profile import RobotProfile
from backend.sources.zenoh_link import open_session
from pipeline.frames import FRAME_PERIOD_NS

ROOT = Path(__file__).resolve().parents[3]
TIMEOUT_S = 30.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(cond: Callable[[], Any], what: str, timeout_s: float = TIMEOUT_S) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


class RobotProc:
    def __init__(self, port: int, *extra: str) -> None:
        self.port = port
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.args = ["--listen", f"tcp/127.0.0.1:{port}", "--json", *extra]
        self.proc: subprocess.Popen[str] | None = None
        self.t0_ns = 0

    def start(self) -> RobotProc:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", "robot-sim", *self.args], cwd=ROOT,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line, "robot-sim did not start"
        self.t0_ns = int(json.loads(line)["t0_ns"])
        return self

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def shared_robot() -> Iterator[RobotProc]:
    r = RobotProc(_free_port()).start()
    yield r
    r.kill()


@pytest.fixture
def robot() -> Iterator[Callable[..., RobotProc]]:
    made: list[RobotProc] = []

    def make(*extra: str, port: int | None = None) -> RobotProc:
        r = RobotProc(port or _free_port(), *extra).start()
        made.append(r)
        return r

    yield make
    for r in made:
        r.kill()


def _patient_profile() -> RobotProfile:
    p = RobotProfile()
    return p.model_copy(update={"link": p.link.model_copy(update={"late_after_s": 30.0})})


def _link(rt: Runtime) -> LinkMsg:
    link = rt.state().link
    assert link is not None
    return link


def _take(src: RobotSource, n: int) -> list[Any]:
    out = []
    for s in src:
        out.append(s)
        if len(out) == n:
            break
    return out


def test_link_delivers_the_simulators_frames(robot: Callable[..., RobotProc]) -> None:
    r = robot("--course", "beach", "--seed", "3")
    # The lateness rule is not under test here: on a loaded machine robot-sim catches up on
    # its schedule by publishing the missed frames late, which the default 0.25 s would drop.
    with RobotSource(_patient_profile(), connect=[r.endpoint]) as src:
        samples = _take(src, 70)[10:]  # from when the link is settled
        info = src.link_info()
    assert info.dropped == {"out_of_order": 0, "duplicate": 0, "late": 0}
    t = np.array([s.frame.t_ns for s in samples])
    steps = np.diff(t) // FRAME_PERIOD_NS
    # One frame per grid point, in order (the link's counters say why if not); a grid point
    # is missing only where the link counted a gap: robot-sim stalled past the gap limit on
    # a loaded machine (once in CI: one such point in 60), and no frame is made across it.
    assert np.all(steps >= 1), (steps[steps < 1], info.received)
    assert int(np.sum(steps - 1)) <= info.gap_frames, (steps[steps != 1], info.received,
                                                       info.gap_frames)
    # The same course and seed in-process: frame k is the one stamped t0 + k * 20 ms, unless
    # robot-sim fell behind (a loaded machine) and skipped schedule slots: then find the
    # shift from the first frame and hold every later one to it.
    k = (t - r.t0_ns) // FRAME_PERIOD_NS
    frames, _ = Simulator("beach", "A", seed=3).advance(int(k[-1]) + 1)
    err = [np.abs(frames.accel_mps2[j] - samples[0].frame.accel_mps2).max()
           for j in range(int(k[0]) + 1)]
    k = k - (int(k[0]) - int(np.argmin(err)))
    for s, i in zip(samples, k, strict=True):
        want = frames.frame(int(i))
        np.testing.assert_allclose(s.frame.accel_mps2, want.accel_mps2, atol=1e-9)
        np.testing.assert_allclose(s.frame.gyro_radps, want.gyro_radps, atol=1e-9)
        np.testing.assert_allclose(np.cos(s.frame.leg_angle_rad - want.leg_angle_rad), 1.0,
                                   atol=1e-12)
        np.testing.assert_allclose(s.frame.motor_current_a, want.motor_current_a, atol=1e-9)
        # The battery comes at 1 Hz (float32) and is held between messages: it is one of the
        # simulator's frames of the last second.
        recent = frames.battery_v[max(0, int(i) - 50):int(i) + 1]
        assert np.min(np.abs(recent - s.frame.battery_v)) < 1e-5
    assert s.gait == "A"


def test_a_profile_puts_the_link_on_a_faster_grid(robot: Callable[..., RobotProc]) -> None:
    """``link.grid_hz = 100``: frames every 10 ms, as ``import-ros2`` of the robot's 100 Hz
    IMU makes them (a window model trained on those is refused on a 50 Hz link). robot-sim's
    IMU runs at 100 Hz, its odd messages halfway between the simulator's 50 Hz frames: the
    frames on the 20 ms points are the simulator's, the ones between their IMU midpoints."""
    r = robot("--course", "beach", "--seed", "3")
    p = _patient_profile()
    p = p.model_copy(update={"link": p.link.model_copy(update={"grid_hz": 100.0})})
    with RobotSource(p, connect=[r.endpoint]) as src:
        samples = _take(src, 140)[20:]
        info = src.link_info()
    assert info.dropped == {"out_of_order": 0, "duplicate": 0, "late": 0}
    t = np.array([s.frame.t_ns for s in samples])
    period = FRAME_PERIOD_NS // 2
    steps = np.diff(t) // period
    assert np.all(steps >= 1) and np.all(np.diff(t) % period == 0), np.diff(t)[:10]
    assert int(np.sum(steps - 1)) <= info.gap_frames, (steps[steps != 1], info.gap_frames)
    acc = np.stack([s.frame.accel_mps2 for s in samples])
    on = (t - r.t0_ns) % FRAME_PERIOD_NS == 0
    # On the 20 ms points: the simulator's frames (robot-sim's schedule shift found from the
    # first one, as the 50 Hz test does).
    k = (t[on] - r.t0_ns) // FRAME_PERIOD_NS
    frames, _ = Simulator("beach", "A", seed=3).advance(int(k[-1]) + 1)
    err = [np.abs(frames.accel_mps2[j] - acc[on][0]).max() for j in range(int(k[0]) + 1)]
    k = k - (int(k[0]) - int(np.argmin(err)))
    np.testing.assert_allclose(acc[on], frames.accel_mps2[k], atol=1e-6)
    # Between them: the midpoint of the two received neighbours 10 ms either side.
    mid = [i for i in range(1, len(t) - 1)
           if not on[i] and t[i] - t[i - 1] == period and t[i + 1] - t[i] == period]
    assert len(mid) > 20 and int(on.sum()) > 20
    np.testing.assert_allclose(acc[mid], 0.5 * (acc[[i - 1 for i in mid]]
                                                + acc[[i + 1 for i in mid]]), atol=1e-6)


def test_gait_command_is_acknowledged(shared_robot: RobotProc) -> None:
    with RobotSource(connect=[shared_robot.endpoint]) as src:
        _wait(lambda: src.link_up, "the link")
        src.command_gait("B")
        info = _wait(lambda: (i := src.link_info()).command.acknowledged and i, "ack")
        assert info.command.seq == 1 and (info.command.ack_latency_ms or 0) > 0
        _wait(lambda: (r := src.link_info().robot) is not None and r.gait == "B",
              "robot walks B")


def test_stopped_and_killed_robot_link_lost_only_halt_then_back(
        robot: Callable[..., RobotProc]) -> None:
    r = robot()
    src = RobotSource(connect=[r.endpoint])
    settings = Settings(stall_timeout_s=0.5)
    with Runtime(settings, src, token="t") as rt:
        _wait(lambda: rt.frames > 5 and _link(rt).up, "frames")
        # SIGSTOPped: lost, then back by itself on SIGCONT.
        assert r.proc is not None
        os.kill(r.proc.pid, signal.SIGSTOP)
        try:
            _wait(lambda: not _link(rt).up, "link lost (SIGSTOP)")
        finally:
            os.kill(r.proc.pid, signal.SIGCONT)
        _wait(lambda: _link(rt).up, "link back (SIGCONT)")
        frames = rt.frames
        _wait(lambda: rt.frames >= frames + 5, "frames after SIGCONT")
        # Killed: lost; only HALT is accepted, and stays unacknowledged.
        r.kill()
        _wait(lambda: not _link(rt).up, "link lost")
        ctl = rt.control
        lease = ctl.execute("lease", lambda: ctl.take_lease("op", lease_id=None, force=False,
                                                            reason=""),
                            token="t", lease_id=None, needs_lease=False)[1]
        with pytest.raises(Refused) as err:
            ctl.execute("override", lambda: ctl.modes.override("B", expires_s=None,
                                                               confirm=False),
                        token="t", lease_id=lease.lease_id)
        assert err.value.code == "link_lost"
        ctl.execute("halt", ctl.modes.halt, token="t", lease_id=None, needs_lease=False)
        info = _link(rt).command
        assert info.kind == "halt" and not info.acknowledged  # queued, undelivered
        # The loop, not the source, announces the loss: wait for its event.
        _wait(lambda: "link_lost" in [getattr(m, "kind", None) for _, m in rt.recent],
              "the link_lost event")
        # The robot comes back on the same port: the link resumes without a restart.
        robot(port=r.port)
        _wait(lambda: _link(rt).up, "link back")
        _wait(lambda: _link(rt).command.acknowledged, "the halt acked")
        assert (robot_view := _link(rt).robot) is not None and robot_view.halted
        kinds = [m.kind for _, m in rt.recent if hasattr(m, "kind")]
        assert "link_back" in kinds


def test_malformed_cdr_and_a_wrong_type_are_counted_with_one_warning(
        shared_robot: RobotProc) -> None:
    side = _free_port()  # a second endpoint on the console for the hostile publisher
    status = rosmsg.msg_class(rosmsg.STATUS_TYPE)(
        stamp=rosmsg.time_msg(1), ack_seq=0, gait="A", fc_hz=1.0, mode="walk", halted=False,
        deadman=False, heard_age_s=0.0, heartbeats=0)
    with RobotSource(connect=[shared_robot.endpoint], listen=[f"tcp/127.0.0.1:{side}"]) as src:
        _wait(lambda: src.link_up, "the link")
        bad = open_session(connect=[f"tcp/127.0.0.1:{side}"])
        try:
            garbage = bad.declare_publisher("imu/data")
            wrong = bad.declare_publisher("joint_states")  # a GaitStatus, not a JointState

            def sent_bad() -> bool:
                garbage.put(b"\x00\x01garbage")
                wrong.put(rosmsg.encode(status))
                return (src.malformed.get("/imu/data", 0) >= 3
                        and src.malformed.get("/joint_states", 0) >= 3)

            _wait(sent_bad, "malformed and wrong-type messages counted")
        finally:
            bad.close()
        warnings = src.take_warnings()
        assert len([w for w in warnings if "/imu/data" in w]) == 1
        assert len([w for w in warnings if "/joint_states" in w]) == 1
        assert "JointState" in next(w for w in warnings if "/joint_states" in w)
        assert src.link_up
        n = len(_take(src, 10))
        assert n == 10  # frames still flow


def test_ten_percent_loss_and_50_ms_delay_still_deliver_and_ack(
        robot: Callable[..., RobotProc]) -> None:
    r = robot("--loss", "0.1", "--delay-ms", "50")
    with RobotSource(connect=[r.endpoint]) as src:
        got = _take(src, 100)
        t = np.array([s.frame.t_ns for s in got])
        assert np.all(np.diff(t) > 0) and np.all(np.diff(t) % FRAME_PERIOD_NS == 0)
        for gait in ("B", "C"):
            src.command_gait(gait)
            _wait(lambda: src.link_info().command.acknowledged, f"{gait} acked despite loss")
            _wait(lambda g=gait: (v := src.link_info().robot) is not None and v.gait == g,
                  f"robot walks {gait}")
        assert sum(src.received.values()) > 0 and src.link_up


def _sensors(path: Path) -> dict[int, dict[str, Any]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return {int(row["t_ns"]): row for row in
                (json.loads(m.data) for _, _, m in
                 make_reader(f).iter_messages(topics=["/robot/sensors"]))}


def test_recording_keeps_the_raw_ros2_messages_and_import_ros2_gives_the_same_frames(
        shared_robot: RobotProc, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from backend.sources.ros2 import import_ros2

    run, again = tmp_path / "link.mcap", tmp_path / "reimported.mcap"
    src = RobotSource(_patient_profile(), connect=[shared_robot.endpoint])
    with Runtime(Settings(stall_timeout_s=2.0), src, token="t") as rt:
        _wait(lambda: rt.frames > 5, "frames")
        rt.start_recording(run, {"source": "robot"})
        start = rt.frames
        gaps0 = src.link_info().gap_frames
        bat = src.profile.topics.battery
        b0 = src.received.get(bat, 0)
        # The import spans the recording's first to last battery message (1 Hz): 3 s of
        # frames alone could put them 1 s apart (51 frames in common, once in CI); three
        # battery messages after the start put the first and the last >= 2 s apart.
        _wait(lambda: rt.frames >= start + 150 and src.received.get(bat, 0) >= b0 + 3,
              "3 s of frames and three battery messages")
        rt.stop_recording()
        gaps = src.link_info().gap_frames - gaps0
    with run.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        kinds = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].encoding,
                           summary.schemas[c.schema_id].name)
                 for c in summary.channels.values()}
        assert kinds["/imu/data"] == ("cdr", "ros2msg", rosmsg.IMU_TYPE)
        assert kinds["/joint_states"] == ("cdr", "ros2msg", rosmsg.JOINT_TYPE)
        assert kinds["/gaitwise/status"] == ("cdr", "ros2msg", rosmsg.STATUS_TYPE)
        imu = [m for _, _, m in reader.iter_messages(topics=["/imu/data"])]
        bat_topic = next(t for t, k in kinds.items() if k[2] == rosmsg.BATTERY_TYPE)
        bats = [rosmsg.decode(m.data, rosmsg.BATTERY_TYPE)
                for _, _, m in reader.iter_messages(topics=[bat_topic])]
    bat_t = np.array([rosmsg.stamp_ns(b.header.stamp) for b in bats])
    bat_v = np.array([b.voltage for b in bats], dtype=np.float64)
    # Publish time is the robot's stamp, log time the receipt on this machine's wall clock.
    for m in imu[:20]:
        stamp = rosmsg.stamp_ns(rosmsg.decode(m.data, rosmsg.IMU_TYPE).header.stamp)
        assert m.publish_time == stamp and m.log_time != stamp
    # on the link's 50 Hz grid: the import's own default is the IMU's rate (100 Hz here)
    import_ros2(run, again, gait="A", rate_hz=50.0)
    live, imported = _sensors(run), _sensors(again)
    common = sorted(set(live) & set(imported))
    # The import starts at the first battery message (1 Hz: up to 50 frames in) and ends at
    # the last message of every stream; every frame it makes is one the link made, except
    # across a gap the link counted (robot-sim stalled past the link's 0.2 s gap limit on a
    # loaded CI machine once: 4 grid points the link skipped and the import, which has no
    # gap limit, interpolated).
    assert len(common) >= 90 and len(common) >= len(imported) - 2 - gaps, (
        len(common), len(imported), gaps)
    for t in common:
        a, b = live[t], imported[t]
        for key in ("accel_mps2", "gyro_radps", "motor_current_a"):
            np.testing.assert_allclose(a[key], b[key], atol=1e-9, err_msg=key)
        np.testing.assert_allclose(np.cos(np.subtract(a["leg_angle_rad"], b["leg_angle_rad"])),
                                   1.0, atol=1e-12)
        # The 1 Hz battery is held live (a frame cannot wait a second for the next message)
        # and interpolated by the import: both from the recorded messages around t.
        # Live holds the last one received when the frame was made: the newest stamped at or
        # before t, or (it arrived after the frame, on a loaded machine) the one before it.
        # Before the second recorded message the held one may predate the recording.
        i = int(np.searchsorted(bat_t, t, side="right"))
        if i >= 2:
            assert a["battery_v"] in bat_v[i - 2:i]
        around = bat_v[i - 1:i + 1]
        assert around.min() - 1e-6 <= b["battery_v"] <= around.max() + 1e-6


def test_the_robot_dead_man_fires_when_the_console_is_killed(shared_robot: RobotProc) -> None:
    """Last of the shared robot's tests: it leaves the robot holding its safe gait."""
    heard: list[Any] = []
    watch = open_session(connect=[shared_robot.endpoint])  # listens only: no heartbeat
    sub = watch.declare_subscriber("gaitwise/status", lambda s: heard.append(
        rosmsg.decode(s.payload.to_bytes(), rosmsg.STATUS_TYPE)))
    console = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\n"
         "from backend.sources.robot import RobotSource\n"
         f"s = RobotSource(connect=['{shared_robot.endpoint}']).__enter__()\n"
         "print('ready', flush=True)\ntime.sleep(120)\n"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert console.stdout is not None and console.stdout.readline().strip() == "ready"
        n = len(heard)
        _wait(lambda: any(not m.deadman and 0 <= m.heard_age_s < 0.5 for m in heard[n:]),
              "the robot hearing the console's heartbeat")
        console.kill()
        console.wait(timeout=10)
        n = len(heard)
        fired = _wait(lambda: next((m for m in heard[n:] if m.deadman), None),
                      "the robot's dead-man")
        # It fired on the robot's own measure of silence: not before its 1 s timeout.
        assert fired.heard_age_s >= 1.0 and fired.halted  # deadman_action "stop"
    finally:
        if console.poll() is None:
            console.kill()
            console.wait(timeout=10)
        sub.undeclare()
        watch.close()


class ServeProc:
    """``gaitwise serve --source robot`` as its own process, driven over REST."""

    def __init__(self, robot: RobotProc) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", "serve", "--source", "robot", "--connect",
             robot.endpoint, "--host", "127.0.0.1", "--port", "0", "--no-viser", "--no-rerun",
             "--no-record", "--token", "t"], cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert self.proc.stdout is not None
        self.url = ""
        for line in self.proc.stdout:  # until it prints its URL (or exits: the loop ends)
            m = re.search(r"(http://127\.0\.0\.1:\d+)/\?token=t", line)
            if m:
                self.url = m.group(1)
                break
        assert self.url, "serve did not start"
        self.lease = ""

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        req = urllib.request.Request(
            self.url + "/api/v1" + path, method=method,
            data=None if body is None else json.dumps(body).encode(),
            headers={"Authorization": "Bearer t", "X-Lease-Id": self.lease,
                     "X-Operator": "test", "Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=10) as r:
            return json.loads(r.read())

    def link(self) -> dict[str, Any]:
        return dict(self.call("GET", "/state")["link"])

    def override(self, gait: str) -> int:
        """Override to ``gait``; waits for the robot to walk it. Returns the command's seq."""
        if not self.lease:
            took = self.call("POST", "/control/lease", {"operator": "test"})
            self.lease = took["result"]["lease_id"]
        self.call("POST", "/control/override", {"gait": gait})
        link = _wait(lambda: (k := self.link())["command"]["gait"] == gait
                     and k["command"]["acknowledged"] and (k.get("robot") or {}).get("gait")
                     == gait and k, f"the robot walking {gait}, acknowledged")
        return int(link["command"]["seq"])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.mark.slow
def test_commands_still_work_after_the_console_restarts(
        robot: Callable[..., RobotProc]) -> None:
    """serve killed and started again against the same robot-sim: the new console counts its
    heartbeats and command seqs from 1 again, and the robot must take them as new."""
    r = robot()
    first = ServeProc(r)
    try:
        _wait(lambda: first.link()["up"], "the first console's link")
        seqs = [first.override(g) for g in ("B", "C", "D")]
        assert seqs == sorted(seqs) and seqs[-1] >= 3  # the robot has applied seq >= 3
    finally:
        first.kill()
    second = ServeProc(r)
    try:
        _wait(lambda: second.link()["up"], "the second console's link")
        seq = second.override("B")  # a gait the robot is not walking (it was left on D)
        assert seq < seqs[-1]  # a fresh count: an older robot would ignore it as stale
        link = second.link()
        assert link["command"]["status"] == "acknowledged"
        assert link["command"]["acked_seq"] == seq and link["command"]["ack_latency_ms"] > 0
        assert not link["robot"]["deadman"]  # the robot hears the new console's heartbeat
    finally:
        second.kill()
