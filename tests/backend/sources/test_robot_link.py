"""The live robot link with two real processes on loopback: robot-sim and a RobotSource.

Zenoh on 127.0.0.1 only, multicast scouting off, a free port per test; every wait is on a
condition with a bounded timeout, never on the clock.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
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
from backend.sources.robot import RobotSource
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
    with RobotSource(connect=[f"tcp/127.0.0.1:{r.port}"]) as src:
        samples = _take(src, 70)[10:]  # from when the link is settled
    t = np.array([s.frame.t_ns for s in samples])
    assert np.all(np.diff(t) == FRAME_PERIOD_NS)  # one frame per grid point, in order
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


def test_gait_command_is_acknowledged(robot: Callable[..., RobotProc]) -> None:
    r = robot()
    with RobotSource(connect=[f"tcp/127.0.0.1:{r.port}"]) as src:
        _wait(lambda: src.link_up, "the link")
        src.command_gait("B")
        info = _wait(lambda: (i := src.link_info()).command.acknowledged and i, "ack")
        assert info.command.seq == 1 and (info.command.ack_latency_ms or 0) > 0
        _wait(lambda: (r := src.link_info().robot) is not None and r.gait == "B",
              "robot walks B")


def test_killed_robot_link_lost_only_halt_then_back(robot: Callable[..., RobotProc]) -> None:
    r = robot()
    src = RobotSource(connect=[f"tcp/127.0.0.1:{r.port}"])
    settings = Settings(stall_timeout_s=0.5)
    with Runtime(settings, src, token="t") as rt:
        _wait(lambda: rt.frames > 5 and _link(rt).up, "frames")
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


def test_malformed_cdr_is_counted_with_one_warning(robot: Callable[..., RobotProc]) -> None:
    from backend.sources.zenoh_link import open_session

    r = robot()
    side = _free_port()  # a second endpoint on the console for the hostile publisher
    with RobotSource(connect=[f"tcp/127.0.0.1:{r.port}"],
                     listen=[f"tcp/127.0.0.1:{side}"]) as src:
        _wait(lambda: src.link_up, "the link")
        bad = open_session(connect=[f"tcp/127.0.0.1:{side}"])
        try:
            pub = bad.declare_publisher("imu/data")

            def sent_garbage() -> bool:
                pub.put(b"\x00\x01garbage")
                return src.malformed.get("/imu/data", 0) >= 3

            _wait(sent_garbage, "malformed counted")
        finally:
            bad.close()
        warnings = src.take_warnings()
        assert len([w for w in warnings if "/imu/data" in w]) == 1
        assert src.link_up
        n = len(_take(src, 10))
        assert n == 10  # frames still flow


def test_robot_sigstopped_resumes(robot: Callable[..., RobotProc]) -> None:
    r = robot()
    with RobotSource(connect=[f"tcp/127.0.0.1:{r.port}"]) as src:
        _wait(lambda: src.link_up, "the link")
        assert r.proc is not None
        os.kill(r.proc.pid, signal.SIGSTOP)
        try:
            _wait(lambda: not src.link_up, "link lost")
        finally:
            os.kill(r.proc.pid, signal.SIGCONT)
        _wait(lambda: src.link_up, "link back")
        got = _take(src, 5)
        assert len(got) == 5
