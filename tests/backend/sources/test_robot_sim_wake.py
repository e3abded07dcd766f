"""robot-sim answers a command between its frames (issue 11 sec. 6: command -> ack p99), in
process and without Zenoh: the command subscriber wakes the loop's idle wait, which applies
the command and puts the status at once instead of on the next 50 Hz tick."""

from __future__ import annotations

import threading
import time
from typing import Any

from backend.sources import rosmsg
from backend.sources.robot_sim import RobotSim


class _Pub:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.sent.append(data)


class _Sample:
    def __init__(self, data: bytes) -> None:
        self.payload = type("P", (), {"to_bytes": lambda _self: data})()


def _command(seq: int, gait: str, hb: int) -> _Sample:
    msg = rosmsg.msg_class(rosmsg.COMMAND_TYPE)(
        stamp=rosmsg.time_msg(time.time_ns()), seq=seq, kind=rosmsg.KIND_GAIT, gait=gait,
        fc_hz=1.0, mode="walk", reason="test", heartbeat=False, heartbeat_seq=hb)
    return _Sample(rosmsg.encode(msg))


def _idle_in_thread(robot: RobotSim, pubs: dict[str, Any]) -> threading.Thread:
    # due an hour away: only the command (or stop) ends the wait
    th = threading.Thread(target=robot._idle_until,
                          args=(time.monotonic() + 3600.0, pubs, time.monotonic()), daemon=True)
    th.start()
    return th


def test_a_command_is_applied_and_acked_before_the_next_frame() -> None:
    robot = RobotSim(gait="A")
    status = _Pub()
    pubs: dict[str, Any] = {"status": status}
    th = _idle_in_thread(robot, pubs)
    robot._on_command(_command(1, "B", 1))
    end = time.monotonic() + 10.0
    while not status.sent and time.monotonic() < end:
        time.sleep(0.005)
    robot.stop()
    th.join(timeout=10.0)
    assert not th.is_alive()
    assert status.sent, "no status put while the loop idled before its next frame"
    st = rosmsg.decode(status.sent[0], rosmsg.STATUS_TYPE)
    assert st.ack_seq == 1 and st.gait == "B"
    assert robot.sim.gait.name == "B"


def test_a_repeated_heartbeat_wakes_the_loop_but_sends_no_extra_status() -> None:
    robot = RobotSim(gait="A")
    robot._on_command(_command(1, "B", 1))
    assert robot._commands(time.monotonic_ns())  # applied on a tick
    status = _Pub()
    th = _idle_in_thread(robot, {"status": status})
    robot._on_command(_command(1, "B", 2))  # the heartbeat repeating it: nothing new
    end = time.monotonic() + 10.0
    while robot._wake.is_set() and time.monotonic() < end:  # the loop took the wake-up
        time.sleep(0.005)
    robot.stop()
    th.join(timeout=10.0)
    assert not th.is_alive()
    assert status.sent == []
