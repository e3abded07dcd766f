"""The link in the console state, driven by hand: no Zenoh, no robot process, a fake clock.

The robot's GaitStatus messages are CDR payloads handed to the source's subscriber callback,
as Zenoh would; commands go nowhere (no session) but get their seq, as on the link.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from backend.core.schemas import LinkMsg, StateMsg
from backend.core.settings import Settings
from backend.live.runtime import Runtime
from backend.sources import rosmsg
from backend.sources.robot import RobotSource

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runtime_doubles
from runtime_doubles import ListSink  # noqa: E402


class FakeClock:
    def __init__(self) -> None:
        self.t = 1_000_000_000

    def __call__(self) -> int:
        return self.t

    def advance(self, s: float) -> None:
        self.t += int(s * 1e9)


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    payload: _Payload


def status(src: RobotSource, *, ack_seq: int, gait: str = "B", halted: bool = False,
           heard_age_s: float = 0.0) -> None:
    """The robot's GaitStatus arriving now (it heard a console ``heard_age_s`` ago)."""
    msg = rosmsg.msg_class(rosmsg.STATUS_TYPE)(
        stamp=rosmsg.time_msg(5_000_000_000), ack_seq=ack_seq, gait=gait, fc_hz=1.0,
        mode="walk", halted=halted, deadman=False, heard_age_s=heard_age_s, heartbeats=7)
    topic = src.profile.topics.status
    src._callback(topic, rosmsg.STATUS_TYPE, src._on_status)(  # as Zenoh calls it
        _Sample(_Payload(rosmsg.encode(msg))))


def make() -> tuple[RobotSource, FakeClock]:
    clock = FakeClock()
    return RobotSource(clock=clock), clock


def test_link_state_is_a_typed_model_with_the_ack() -> None:
    src, clock = make()
    src.command_gait("B")
    info = src.link_info()
    assert isinstance(info, LinkMsg)
    assert (info.command.seq, info.command.gait, info.command.status) == (1, "B", "pending_ack")
    clock.advance(0.6)  # past the 0.5 s ack timeout
    info = src.link_info()
    assert info.command.status == "not_acknowledged" and info.command.not_acknowledged
    status(src, ack_seq=1)
    info = src.link_info()
    assert info.command.status == "acknowledged" and info.command.acknowledged
    assert info.command.ack_latency_ms == 600.0
    assert info.robot is not None and info.robot.gait == "B" and info.robot.heartbeats == 7


def test_the_state_carries_the_link_and_round_trips_as_json() -> None:
    src, clock = make()
    rt = Runtime(Settings(), src, token="t", source_name="robot")
    status(src, ack_seq=0, gait="A", halted=True)
    state = rt.state()
    assert state.link is not None and state.link.robot is not None
    assert state.link.robot.gait == "halt" and state.link.robot.halted
    back = StateMsg.model_validate_json(state.model_dump_json())
    assert back.link == state.link


def test_a_bad_status_payload_is_counted_not_raised() -> None:
    src, _ = make()
    topic = src.profile.topics.status
    src._callback(topic, rosmsg.STATUS_TYPE, src._on_status)(_Sample(_Payload(b"\x00junk")))
    assert src.link_info().malformed == {topic: 1}
    assert len(src.take_warnings()) == 1


def _operator(rt: Runtime) -> str:
    ctl = rt.control
    _, lease = ctl.execute("lease", lambda: ctl.take_lease("ana", lease_id=None, force=False,
                                                           reason=""),
                           token="t", lease_id=None, needs_lease=False)
    return str(lease.lease_id)


def test_override_waits_for_the_ack_and_the_audit_records_it_with_latency() -> None:
    src, clock = make()
    rt = Runtime(Settings(), src, token="t", source_name="robot")
    sink = ListSink()
    rt.add_sink(sink)
    status(src, ack_seq=0, gait="A")  # the link is up
    lease_id = _operator(rt)
    ctl = rt.control
    sent, _ = ctl.execute("override", lambda: ctl.modes.override("B", expires_s=None,
                                                                 confirm=False),
                          token="t", lease_id=lease_id, args={"gait": "B"})
    assert (sent.link_seq, sent.ack) == (1, "pending")
    link = rt.state().link
    assert link is not None and link.command.status == "pending_ack"
    assert (link.command.command, link.command.command_id) == ("override", sent.command_id)
    clock.advance(0.023)
    status(src, ack_seq=1, gait="B")
    rt._check_link()  # what the loop does every turn
    acks = [m for m in sink.of("/operator/command") if m.command == "ack"]
    assert len(acks) == 1
    ack = acks[0]
    assert (ack.operator, ack.ack, ack.link_seq, ack.args["of"]) == (
        "robot", "acknowledged", 1, sent.command_id)
    assert ack.ack_latency_ms == 23.0 and "23 ms" in ack.reason
    assert ctl.audit_log[-1] == ack  # the operator's log has it too
    link = rt.state().link
    assert link is not None and link.command.status == "acknowledged"


def test_no_ack_in_half_a_second_is_audited_as_not_acknowledged_then_the_late_ack() -> None:
    src, clock = make()
    rt = Runtime(Settings(), src, token="t", source_name="robot")
    sink = ListSink()
    rt.add_sink(sink)
    status(src, ack_seq=0, gait="A")
    ctl = rt.control
    halt, _ = ctl.execute("halt", ctl.modes.halt, token="t", lease_id=None, needs_lease=False)
    assert halt.ack == "pending"
    clock.advance(0.3)
    rt._check_link()
    assert not [m for m in sink.of("/operator/command") if m.command == "ack"]
    clock.advance(0.3)
    rt._check_link()
    rt._check_link()  # told once
    acks = [m for m in sink.of("/operator/command") if m.command == "ack"]
    assert [a.ack for a in acks] == ["not_acknowledged"] and "NOT ACKNOWLEDGED" in acks[0].reason
    status(src, ack_seq=1, gait="A", halted=True)
    rt._check_link()
    acks = [m for m in sink.of("/operator/command") if m.command == "ack"]
    assert [a.ack for a in acks] == ["not_acknowledged", "acknowledged"]
    assert acks[1].ack_latency_ms == 600.0


def test_a_command_overtaken_by_the_next_is_superseded() -> None:
    src, _ = make()
    rt = Runtime(Settings(), src, token="t", source_name="robot")
    sink = ListSink()
    rt.add_sink(sink)
    status(src, ack_seq=0, gait="A")
    lease_id = _operator(rt)
    ctl = rt.control
    for gait in ("B", "C"):
        ctl.execute("override", lambda g=gait: ctl.modes.override(g, expires_s=None,
                                                                   confirm=False),
                    token="t", lease_id=lease_id)
    status(src, ack_seq=2, gait="C")
    rt._check_link()
    acks = [(m.link_seq, m.ack) for m in sink.of("/operator/command") if m.command == "ack"]
    assert acks == [(1, "superseded"), (2, "acknowledged")]


def test_a_command_repeated_before_its_ack_is_acknowledged_by_the_repeat_s_ack() -> None:
    # The same gait sent again (seq 2) is acked first: the robot walks what seq 1 asked.
    src, _ = make()
    rt = Runtime(Settings(), src, token="t", source_name="robot")
    sink = ListSink()
    rt.add_sink(sink)
    status(src, ack_seq=0, gait="A")
    lease_id = _operator(rt)
    ctl = rt.control
    ctl.execute("override", lambda: ctl.modes.override("B", expires_s=None, confirm=False),
                token="t", lease_id=lease_id)
    src.command_gait("B")  # e.g. the runtime applying the override's gait once more
    status(src, ack_seq=2, gait="B")
    rt._check_link()
    acks = [(m.link_seq, m.ack) for m in sink.of("/operator/command") if m.command == "ack"]
    assert acks == [(1, "acknowledged")]  # seq 2 was no operator command: not audited


def _joints(src: RobotSource, t_ns: int, names: list[str], position: list[float]) -> None:
    msg = rosmsg.msg_class(rosmsg.JOINT_TYPE)(
        header=rosmsg.header(t_ns), name=names, position=np.array(position),
        velocity=np.zeros(0), effort=np.array(position) * 10)
    topic = src.profile.topics.joint_states
    src._callback(topic, rosmsg.JOINT_TYPE, src._on_joints)(_Sample(_Payload(rosmsg.encode(msg))))


def test_joint_order_is_followed_when_the_robot_changes_it() -> None:
    src, _ = make()
    for t in (0, 20_000_000, 40_000_000):  # the grid waits for the IMU too
        src._aligner.push("imu", t, [0.0] * 6)
    src._aligner.push("battery", 0, [24.0, 1.0])  # every stream once before the grid starts
    names = list(src.profile.joints.names)
    _joints(src, 0, names, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    # the same joints in reverse order: the index into them must follow
    _joints(src, 20_000_000, names[::-1], [0.6, 0.5, 0.4, 0.3, 0.2, 0.1])
    _joints(src, 40_000_000, names[1:], [0.0] * 5)  # one joint missing: malformed
    frames = [src._frames.get_nowait().frame for _ in range(src._frames.qsize())]
    assert [f.t_ns for f in frames] == [0, 20_000_000]
    for f in frames:
        assert list(f.leg_angle_rad) == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
        assert list(f.motor_current_a) == pytest.approx([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert src.link_info().malformed == {src.profile.topics.joint_states: 1}


def test_a_joint_state_dropped_is_counted_once() -> None:
    """Its leg angles and efforts are one message: a duplicate or out-of-order JointState is
    one drop (they were counted as two streams' drops)."""
    src, _ = make()
    names = list(src.profile.joints.names)
    for t in (20_000_000, 20_000_000, 0):  # then a duplicate, then one out of order
        _joints(src, t, names, [0.1] * 6)
    assert src.link_info().dropped == {"out_of_order": 1, "duplicate": 1, "late": 0}


def test_a_payload_the_fast_reader_leaves_alone_gives_the_same_frames() -> None:
    """Big-endian CDR goes the general way (rosbags); the frames are the very same."""
    names = list(RobotSource().profile.joints.names)
    out = []
    for little in (True, False):
        src, _ = make()
        p = src.profile.topics
        ts = rosmsg.typestore()
        on = {rosmsg.IMU_TYPE: src._callback(p.imu, rosmsg.IMU_TYPE, src._on_imu),
              rosmsg.JOINT_TYPE: src._callback(p.joint_states, rosmsg.JOINT_TYPE,
                                               src._on_joints),
              rosmsg.BATTERY_TYPE: src._callback(p.battery, rosmsg.BATTERY_TYPE,
                                                 src._on_battery)}
        vec = rosmsg.msg_class("geometry_msgs/msg/Vector3")
        for k, t in enumerate((0, 20_000_000, 40_000_000)):
            msgs = [rosmsg.msg_class(rosmsg.IMU_TYPE)(
                header=rosmsg.header(t), orientation=rosmsg.msg_class(
                    "geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=vec(x=0.1 * k, y=0.2, z=0.3),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vec(x=1.0, y=2.0 + k, z=9.8),
                linear_acceleration_covariance=np.zeros(9)),
                rosmsg.msg_class(rosmsg.JOINT_TYPE)(
                header=rosmsg.header(t), name=names, position=np.linspace(-3.1, 3.1, 6) + k,
                velocity=np.zeros(0), effort=np.arange(6.0) * k)]
            if k == 0:
                msgs.append(rosmsg.msg_class(rosmsg.BATTERY_TYPE)(
                    header=rosmsg.header(t), voltage=24.5, temperature=0.0, current=-2.0,
                    charge=0.0, capacity=0.0, design_capacity=0.0, percentage=0.5,
                    power_supply_status=2, power_supply_health=1, power_supply_technology=0,
                    present=True, cell_voltage=np.zeros(0, dtype=np.float32),
                    cell_temperature=np.zeros(0, dtype=np.float32), location="",
                    serial_number=""))
            for m in msgs:
                data = bytes(ts.serialize_cdr(m, m.__msgtype__, little_endian=little))
                on[m.__msgtype__](_Sample(_Payload(data)))
        assert not src.link_info().malformed
        out.append([src._frames.get_nowait().frame for _ in range(src._frames.qsize())])
    fast, general = out
    assert [f.t_ns for f in fast] == [f.t_ns for f in general] == [0, 20_000_000, 40_000_000]
    for a, b in zip(fast, general, strict=True):
        for key in ("leg_angle_rad", "motor_current_a", "accel_mps2", "gyro_radps"):
            assert getattr(a, key).tobytes() == getattr(b, key).tobytes(), key
        assert (a.battery_v, a.battery_a) == (b.battery_v, b.battery_a) == (24.5, 2.0)


def test_a_previous_console_s_ack_is_not_taken_for_this_one_s() -> None:
    """serve restarted: the robot still reports the old console's ack_seq until it hears
    the new one, whose seqs start at 1 again."""
    src, clock = make()
    status(src, ack_seq=3, gait="D", heard_age_s=2.0)  # the old console's last, 2 s ago
    src.command_gait("B")  # seq 1
    clock.advance(0.01)
    status(src, ack_seq=3, gait="D", heard_age_s=2.01)  # not heard us yet: seq 3 is not ours
    status(src, ack_seq=1, gait="D", heard_age_s=1.0)  # heard someone before our first send
    assert src.link_info().command.status == "pending_ack"
    assert src.take_acks() == []
    clock.advance(0.01)
    status(src, ack_seq=1, gait="B", heard_age_s=0.005)  # heard us (after our first send)
    info = src.link_info().command
    assert (info.status, info.acked_seq, info.ack_latency_ms) == ("acknowledged", 1, 20.0)
    assert [(a.seq, a.status) for a in src.take_acks()] == [(1, "acknowledged")]
