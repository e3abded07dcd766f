"""The fast CDR reader (backend.sources.cdr) against rosbags' deserialize_cdr."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from backend.sources import cdr, rosmsg

F64 = st.floats(allow_nan=False, width=64)
F32 = st.floats(allow_nan=False, width=32)
TEXT = st.text(alphabet=st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
NAMES = st.lists(TEXT, max_size=8)


def _same(a: Any, b: Any) -> bool:
    """Field by field, arrays by dtype and value (dataclass == cannot compare arrays)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True)))
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f))
                                          for f in a.__dataclass_fields__)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and a != a:  # a damaged byte can make a NaN
        return isinstance(b, float) and b != b
    return type(a) is type(b) and a == b


def _fast(data: bytes, type_name: str) -> Any:
    return cdr.read(data, type_name, rosmsg._fast_classes())


def _ref(data: bytes, type_name: str) -> Any:
    return rosmsg.typestore().deserialize_cdr(data, type_name)


def _stamp(draw: Any) -> Any:
    return rosmsg.msg_class("builtin_interfaces/msg/Time")(
        sec=draw(st.integers(-2**31, 2**31 - 1)), nanosec=draw(st.integers(0, 2**32 - 1)))


def _header(draw: Any) -> Any:
    return rosmsg.msg_class("std_msgs/msg/Header")(stamp=_stamp(draw), frame_id=draw(TEXT))


@st.composite
def imu(draw: Any) -> bytes:
    c = rosmsg.msg_class
    vec = c("geometry_msgs/msg/Vector3")
    return rosmsg.encode(c(rosmsg.IMU_TYPE)(
        header=_header(draw),
        orientation=c("geometry_msgs/msg/Quaternion")(*draw(st.tuples(F64, F64, F64, F64))),
        orientation_covariance=np.array(draw(st.lists(F64, min_size=9, max_size=9))),
        angular_velocity=vec(*draw(st.tuples(F64, F64, F64))),
        angular_velocity_covariance=np.array(draw(st.lists(F64, min_size=9, max_size=9))),
        linear_acceleration=vec(*draw(st.tuples(F64, F64, F64))),
        linear_acceleration_covariance=np.array(draw(st.lists(F64, min_size=9,
                                                              max_size=9)))))


@st.composite
def joint_state(draw: Any) -> bytes:
    def seq() -> Any:
        return np.array(draw(st.lists(F64, max_size=8)), dtype=np.float64)

    return rosmsg.encode(rosmsg.msg_class(rosmsg.JOINT_TYPE)(
        header=_header(draw), name=draw(NAMES), position=seq(), velocity=seq(),
        effort=seq()))


@st.composite
def battery_state(draw: Any) -> bytes:
    def seq() -> Any:
        return np.array(draw(st.lists(F32, max_size=5)), dtype=np.float32)

    u8 = st.integers(0, 255)
    return rosmsg.encode(rosmsg.msg_class(rosmsg.BATTERY_TYPE)(
        header=_header(draw), voltage=draw(F32), temperature=draw(F32), current=draw(F32),
        charge=draw(F32), capacity=draw(F32), design_capacity=draw(F32),
        percentage=draw(F32), power_supply_status=draw(u8), power_supply_health=draw(u8),
        power_supply_technology=draw(u8), present=draw(st.booleans()), cell_voltage=seq(),
        cell_temperature=seq(), location=draw(TEXT), serial_number=draw(TEXT)))


@st.composite
def gait_status(draw: Any) -> bytes:
    return rosmsg.encode(rosmsg.msg_class(rosmsg.STATUS_TYPE)(
        stamp=_stamp(draw), ack_seq=draw(st.integers(0, 2**32 - 1)),
        gait=draw(TEXT), fc_hz=draw(F32), mode=draw(TEXT), halted=draw(st.booleans()),
        deadman=draw(st.booleans()), heard_age_s=draw(F32),
        heartbeats=draw(st.integers(0, 2**32 - 1))))


MESSAGES = st.one_of(
    imu().map(lambda d: (d, rosmsg.IMU_TYPE)),
    joint_state().map(lambda d: (d, rosmsg.JOINT_TYPE)),
    battery_state().map(lambda d: (d, rosmsg.BATTERY_TYPE)),
    gait_status().map(lambda d: (d, rosmsg.STATUS_TYPE)))


def test_every_fast_type_is_read_here() -> None:
    assert cdr.FAST_TYPES == {rosmsg.IMU_TYPE, rosmsg.JOINT_TYPE, rosmsg.BATTERY_TYPE,
                              rosmsg.STATUS_TYPE}


@given(MESSAGES)
def test_fast_reader_equals_rosbags(msg: tuple[bytes, str]) -> None:
    data, type_name = msg
    fast = _fast(data, type_name)
    assert fast is not None
    assert _same(fast, _ref(data, type_name))
    assert _same(rosmsg.decode(data, type_name), fast)


@given(joint_state(), joint_state())
def test_joint_names_remembered_from_one_message_never_leak_into_the_next(
        a: bytes, b: bytes) -> None:
    for data in (a, b, a, a, b):
        assert _same(_fast(data, rosmsg.JOINT_TYPE), _ref(data, rosmsg.JOINT_TYPE))


def _outcome(fn: Any, data: bytes, type_name: str) -> Any:
    try:
        return fn(data, type_name)
    except Exception as exc:  # which kind, compared below
        return exc


def _damage(raw: bytes, data: st.DataObject) -> bytes:
    how = data.draw(st.sampled_from(["truncate", "flip", "unzero", "append", "garbage"]))
    if how == "truncate":
        return raw[:data.draw(st.integers(0, len(raw) - 1))]
    if how == "flip":
        i = data.draw(st.integers(4, len(raw) - 1))
        return raw[:i] + bytes([data.draw(st.integers(0, 255))]) + raw[i + 1:]
    if how == "unzero":  # a NUL terminator, padding, a zero count or value made nonzero
        zeros = [i for i in range(4, len(raw)) if raw[i] == 0] or [len(raw) - 1]
        i = data.draw(st.sampled_from(zeros))
        return raw[:i] + bytes([data.draw(st.integers(1, 255))]) + raw[i + 1:]
    if how == "append":
        return raw + data.draw(st.binary(min_size=1, max_size=12))
    return b"\x00\x01\x00\x00" + data.draw(st.binary(max_size=80))


@given(MESSAGES, st.data())
def test_damaged_payload_is_accepted_exactly_when_rosbags_accepts_it(
        msg: tuple[bytes, str], data: st.DataObject) -> None:
    raw, type_name = msg
    bad = _damage(raw, data)
    ref = _outcome(_ref, bad, type_name)
    fast = _outcome(_fast, bad, type_name)
    if isinstance(ref, Exception):
        # never a message rosbags would refuse; only the errors rosmsg.decode expects
        assert fast is None or isinstance(fast, ValueError | struct.error), fast
    else:
        assert _same(fast, ref)
    got = _outcome(rosmsg.decode, bad, type_name)
    if isinstance(ref, Exception):
        assert isinstance(got, rosmsg.CdrError), got  # what the link counts as malformed
    else:
        assert _same(got, ref)


@pytest.mark.parametrize("header", [b"\x00\x00", b"\x01\x01", b"\x00\x02"])
def test_other_encapsulations_are_left_to_rosbags(header: bytes) -> None:
    le = rosmsg.encode(rosmsg.msg_class(rosmsg.STATUS_TYPE)(
        stamp=rosmsg.time_msg(5), ack_seq=3, gait="B", fc_hz=1.5, mode="walk", halted=False,
        deadman=False, heard_age_s=0.1, heartbeats=7))
    assert _fast(header + le[2:], rosmsg.STATUS_TYPE) is None
    assert _fast(le, rosmsg.COMMAND_TYPE) is None  # not a type read here


def test_big_endian_message_decodes_through_rosbags() -> None:
    msg = rosmsg.msg_class(rosmsg.JOINT_TYPE)(
        header=rosmsg.header(7, "base"), name=["a", "b"], position=np.array([1.0, 2.0]),
        velocity=np.zeros(0), effort=np.array([3.0, 4.0]))
    be = bytes(rosmsg.typestore().serialize_cdr(msg, rosmsg.JOINT_TYPE, little_endian=False))
    assert be[:2] == b"\x00\x00"
    got = rosmsg.decode(be, rosmsg.JOINT_TYPE)
    assert list(got.name) == ["a", "b"] and list(got.effort) == [3.0, 4.0]


def _samples() -> list[tuple[bytes, str]]:
    c = rosmsg.msg_class
    vec, quat = c("geometry_msgs/msg/Vector3"), c("geometry_msgs/msg/Quaternion")
    cov = np.arange(9.0)
    f32 = np.array([3.5, 3.25], dtype=np.float32)
    return [
        (rosmsg.encode(c(rosmsg.IMU_TYPE)(
            header=rosmsg.header(12_345_678_901, "imu_link"), orientation=quat(0.1, 0.2, 0.3, 0.9),
            orientation_covariance=cov, angular_velocity=vec(1.0, -2.0, 3.0),
            angular_velocity_covariance=cov + 1, linear_acceleration=vec(0.5, 9.8, -0.5),
            linear_acceleration_covariance=cov + 2)), rosmsg.IMU_TYPE),
        (rosmsg.encode(c(rosmsg.JOINT_TYPE)(
            header=rosmsg.header(5, "b"), name=["left_front", "lm", "rear"],
            position=np.array([0.1, 0.2, 0.3]), velocity=np.zeros(0),
            effort=np.array([1.0, -1.0, 2.0]))), rosmsg.JOINT_TYPE),
        (rosmsg.encode(c(rosmsg.BATTERY_TYPE)(
            header=rosmsg.header(9, "bat"), voltage=24.5, temperature=30.0, current=-2.0,
            charge=1.0, capacity=2.0, design_capacity=3.0, percentage=0.5,
            power_supply_status=2, power_supply_health=1, power_supply_technology=3,
            present=True, cell_voltage=f32, cell_temperature=f32[:1], location="bay",
            serial_number="sn-1")), rosmsg.BATTERY_TYPE),
        (rosmsg.encode(c(rosmsg.STATUS_TYPE)(
            stamp=rosmsg.time_msg(77), ack_seq=4, gait="swim", fc_hz=1.25, mode="swim",
            halted=True, deadman=False, heard_age_s=0.5, heartbeats=9)), rosmsg.STATUS_TYPE),
    ]


@pytest.mark.parametrize("sample", _samples(), ids=lambda s: s[1].rsplit("/", 1)[1])
def test_every_single_byte_change_and_truncation_agrees_with_rosbags(
        sample: tuple[bytes, str]) -> None:
    raw, type_name = sample
    damaged = [raw[:n] for n in range(len(raw))] + [raw + b"\x00" * n for n in range(1, 6)]
    for i in range(len(raw)):
        for b in (0x00, 0x01, 0x80, 0xFF):
            if raw[i] != b:
                damaged.append(raw[:i] + bytes([b]) + raw[i + 1:])
    for bad in damaged:
        ref = _outcome(_ref, bad, type_name)
        got = _outcome(rosmsg.decode, bad, type_name)
        if isinstance(ref, Exception):
            assert isinstance(got, rosmsg.CdrError), (bad, got)
            fast = _outcome(_fast, bad, type_name)
            assert fast is None or isinstance(fast, ValueError | struct.error), (bad, fast)
        else:
            assert _same(got, ref), bad
            assert _same(_fast(bad, type_name), ref), bad


def _values_of(msg: Any, type_name: str) -> tuple[Any, ...]:
    """What the link's value readers give, taken from the full message."""
    t = rosmsg.stamp_ns(msg.header.stamp)
    if type_name == rosmsg.IMU_TYPE:
        a, w = msg.linear_acceleration, msg.angular_velocity
        return t, (a.x, a.y, a.z, w.x, w.y, w.z)
    if type_name == rosmsg.JOINT_TYPE:
        return (t, tuple(msg.name), *(tuple(x.tolist())
                                      for x in (msg.position, msg.velocity, msg.effort)))
    return t, msg.voltage, msg.current


VALUE_READERS = {rosmsg.IMU_TYPE: cdr.imu_values, rosmsg.JOINT_TYPE: cdr.joint_values,
                 rosmsg.BATTERY_TYPE: cdr.battery_values}
SENSOR_MESSAGES = st.one_of(
    imu().map(lambda d: (d, rosmsg.IMU_TYPE)),
    joint_state().map(lambda d: (d, rosmsg.JOINT_TYPE)),
    battery_state().map(lambda d: (d, rosmsg.BATTERY_TYPE)))


def _same_values(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    """Equal, NaN included, and every number a Python float (the aligner's input)."""
    flat_a = [x for v in a for x in (v if isinstance(v, tuple) else (v,))]
    flat_b = [x for v in b for x in (v if isinstance(v, tuple) else (v,))]
    return len(flat_a) == len(flat_b) and all(
        type(x) is type(y) and (x == y or (isinstance(x, float) and x != x and y != y))
        for x, y in zip(flat_a, flat_b, strict=True))


@given(SENSOR_MESSAGES, st.data())
def test_value_readers_accept_what_the_reader_accepts_and_give_its_values(
        msg: tuple[bytes, str], data: st.DataObject) -> None:
    raw, type_name = msg
    for payload in (raw, _damage(raw, data)):
        full = _outcome(_fast, payload, type_name)
        got = _outcome(lambda d, _t: VALUE_READERS[type_name](d), payload, type_name)
        if full is None or isinstance(full, Exception):
            assert got is None if full is None else isinstance(got, ValueError | struct.error)
        else:
            assert not isinstance(got, Exception) and got is not None
            assert _same_values(got, _values_of(full, type_name))


def test_value_readers_leave_other_encapsulations_to_the_full_reader() -> None:
    for data, type_name in _samples()[:3]:
        assert VALUE_READERS[type_name](b"\x00\x00" + data[2:]) is None
        assert _same_values(VALUE_READERS[type_name](data),  # type: ignore[arg-type]
                            _values_of(_fast(data, type_name), type_name))


def test_joint_layout_remembered_agrees_on_every_damage_of_the_next_message() -> None:
    """The latest JointState's array layout is read in one unpack: after a good message of
    that layout, every truncation, byte change and appended byte of it is accepted exactly
    when the full reader accepts it, with its values (and a new layout is taken on)."""
    raw = _samples()[1][0]
    other = rosmsg.encode(rosmsg.msg_class(rosmsg.JOINT_TYPE)(  # names the same, arrays not
        header=rosmsg.header(5, "b"), name=["left_front", "lm", "rear"],
        position=np.array([0.1, 0.2]), velocity=np.array([7.0]), effort=np.zeros(0)))
    damaged = [raw[:n] for n in range(len(raw))] + [raw + b"\x00" * n for n in range(1, 6)]
    for i in range(4, len(raw)):
        for b in (0x00, 0x01, 0x02, 0x03, 0x80, 0xFF):
            if raw[i] != b:
                damaged.append(raw[:i] + bytes([b]) + raw[i + 1:])
    for bad in [*damaged, other, raw, other, other]:
        assert cdr.joint_values(raw) is not None  # the layout of raw remembered
        full = _outcome(_fast, bad, rosmsg.JOINT_TYPE)
        got = _outcome(lambda d, _t: cdr.joint_values(d), bad, rosmsg.JOINT_TYPE)
        if full is None or isinstance(full, Exception):
            assert got is None if full is None else isinstance(got, ValueError | struct.error)
        else:
            assert _same_values(got, _values_of(full, rosmsg.JOINT_TYPE)), bad
    # A new layout is taken on: other read after other (its own layout remembered), then raw.
    for msg, counts in ((other, (2, 1, 0)), (other, (2, 1, 0)), (raw, None), (raw, None)):
        full = _outcome(_fast, msg, rosmsg.JOINT_TYPE)
        assert _same_values(cdr.joint_values(msg), _values_of(full, rosmsg.JOINT_TYPE))
        if counts is not None:
            assert cdr._last_arrays[1] == counts
    assert cdr._last_arrays[1] != (2, 1, 0)
