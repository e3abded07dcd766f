"""A fast CDR reader for the few fixed message types the live link receives.

rosbags' generated deserialisers spend most of the link's per-frame budget (issue 11 sec. 6)
on one ``struct`` call per field and a type-store lookup per nested message. The layouts of
``sensor_msgs/Imu``, ``JointState``, ``BatteryState`` and ``gaitwise_msgs/GaitStatus`` are
fixed, so this module reads each with a few precompiled ``struct`` runs and one
``numpy.frombuffer`` per array, and builds the very same rosbags message classes.

CDR as read here (little-endian only, encapsulation header ``0x00 0x01``): every primitive is
aligned to its size relative to the start after the 4-byte header; a string is a uint32 length
counting its NUL, then the bytes and the NUL; a sequence is a uint32 count, then the items.
The checks are rosbags' own (string length >= 1 and NUL-terminated, UTF-8, a sequence count
that fits the bytes left, at most 3 bytes of padding after the message), so a payload is
accepted here exactly when rosbags accepts it.

``read`` returns None for anything it does not handle (another type, a big-endian or unknown
header) and raises ``ValueError`` / ``struct.error`` for a payload it cannot read; the caller
(``backend.sources.rosmsg.decode``) then asks rosbags, so correctness never rests on this path.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["FAST_TYPES", "battery_values", "classes", "imu_values", "joint_values", "read"]

_U32 = struct.Struct("<I").unpack_from
_HEADER = struct.Struct("<iII").unpack_from  # stamp sec, nanosec, frame_id length
_IMU_BODY = struct.Struct("<37d")  # quaternion 4, covariance 9, vector 3, 9, 3, 9
_IMU_BODY_UNPACK = _IMU_BODY.unpack_from
_IMU_BODY_N = _IMU_BODY.size
_BATTERY_BODY = struct.Struct("<7f3B?")
_BATTERY_BODY_UNPACK = _BATTERY_BODY.unpack_from
_STATUS_HEAD = struct.Struct("<iII").unpack_from  # stamp sec, nanosec, ack_seq
_F32 = struct.Struct("<f").unpack_from
_BOOL2 = struct.Struct("<??").unpack_from
_STATUS_TAIL = struct.Struct("<fI").unpack_from  # heard_age_s, heartbeats
_F64 = np.dtype("<f8")
_F32_DT = np.dtype("<f4")


_TYPE_NAMES = {"Time": "builtin_interfaces/msg/Time", "Header": "std_msgs/msg/Header",
               "Quaternion": "geometry_msgs/msg/Quaternion", "Vector3": "geometry_msgs/msg/Vector3",
               "Imu": "sensor_msgs/msg/Imu", "JointState": "sensor_msgs/msg/JointState",
               "BatteryState": "sensor_msgs/msg/BatteryState",
               "GaitStatus": "gaitwise_msgs/msg/GaitStatus"}


def classes(types: Mapping[str, Any]) -> dict[str, Any]:
    """The message classes the readers build, by short name, from a type store's ``types``."""
    return {short: types[full] for short, full in _TYPE_NAMES.items() if full in types}


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    """The string at ``pos`` (aligned to 4 first): (text, position after its NUL)."""
    pos = (pos + 3) & -4
    size = _U32(buf, pos)[0]
    end = pos + 4 + size
    if size < 1 or end > len(buf):
        raise ValueError(f"invalid string length {size} at offset {pos}")
    if buf[end - 1] != 0:
        raise ValueError(f"missing string terminator at offset {end - 1}")
    return bytes(buf[pos + 4:end - 1]).decode(), end


def _header_raw(buf: memoryview) -> tuple[int, int, str, int]:
    """std_msgs/Header at 0: (sec, nanosec, frame_id, position after it); ``_string``
    inlined: every message has one."""
    sec, nanosec, size = _HEADER(buf, 0)
    end = 12 + size
    if size < 1 or end > len(buf):
        raise ValueError(f"invalid string length {size} at offset 8")
    if buf[end - 1] != 0:
        raise ValueError(f"missing string terminator at offset {end - 1}")
    frame_id = "" if size == 1 else bytes(buf[12:end - 1]).decode()
    return sec, nanosec, frame_id, end


def _header(buf: memoryview, c: dict[str, Any]) -> tuple[Any, int]:
    sec, nanosec, frame_id, end = _header_raw(buf)
    return c["Header"](c["Time"](sec, nanosec), frame_id), end


def _f64_seq(buf: memoryview, pos: int) -> tuple[Any, int]:
    pos = (pos + 3) & -4
    size = _U32(buf, pos)[0]
    pos += 4
    if pos + size * 8 > len(buf):
        raise ValueError(f"invalid sequence length {size} at offset {pos}")
    if size:
        pos = (pos + 7) & -8
    return np.frombuffer(buf, dtype=_F64, count=size, offset=pos), pos + size * 8


def _f32_seq(buf: memoryview, pos: int) -> tuple[Any, int]:
    pos = (pos + 3) & -4
    size = _U32(buf, pos)[0]
    pos += 4
    if pos + size * 4 > len(buf):
        raise ValueError(f"invalid sequence length {size} at offset {pos}")
    return np.frombuffer(buf, dtype=_F32_DT, count=size, offset=pos), pos + size * 4


def _imu(buf: memoryview, c: dict[str, Any]) -> tuple[Any, int]:
    header, pos = _header(buf, c)
    pos = (pos + 7) & -8
    v = _IMU_BODY_UNPACK(buf, pos)
    arr = np.frombuffer(buf, dtype=_F64, count=37, offset=pos)
    vec = c["Vector3"]
    msg = c["Imu"](header, c["Quaternion"](v[0], v[1], v[2], v[3]), arr[4:13],
                   vec(v[13], v[14], v[15]), arr[16:25], vec(v[25], v[26], v[27]), arr[28:37])
    return msg, pos + _IMU_BODY_N


# The joint names of the latest JointState: (where they start, their bytes, the names, where
# they end). A robot sends the same names every time; bytes equal at the same offset parse
# to the same names, so a match skips parsing them (rosbags' checks hold for those bytes).
_last_names: tuple[int, bytes, tuple[str, ...], int] = (-1, b"", (), 0)


def _joint_state(buf: memoryview, c: dict[str, Any]) -> tuple[Any, int]:
    sec, nanosec, frame_id, start = _header_raw(buf)
    names, position, velocity, effort, pos = _joint_body(buf, start)
    return c["JointState"](c["Header"](c["Time"](sec, nanosec), frame_id), list(names),
                           position, velocity, effort), pos


def _joint_body(buf: memoryview, start: int) -> tuple[tuple[str, ...], Any, Any, Any, int]:
    """JointState after its header: (names, position, velocity, effort, position after)."""
    names, pos = _cached_names(buf, start)
    position, pos = _f64_seq(buf, pos)
    velocity, pos = _f64_seq(buf, pos)
    effort, pos = _f64_seq(buf, pos)
    return names, position, velocity, effort, pos


def _cached_names(buf: memoryview, start: int) -> tuple[tuple[str, ...], int]:
    """The JointState names at ``start`` (``_last_names`` when the bytes are the same)."""
    global _last_names
    last_start, block, cached, end = _last_names
    if start == last_start and buf[start:end] == block:
        return cached, end
    listed, pos = _names(buf, start)
    names = tuple(listed)
    _last_names = (start, bytes(buf[start:pos]), names, pos)
    return names, pos


def _names(buf: memoryview, pos: int) -> tuple[list[str], int]:
    """A sequence of strings at ``pos``: (the strings, position after the last)."""
    pos = (pos + 3) & -4
    size = _U32(buf, pos)[0]
    pos += 4
    if pos + size * 5 > len(buf):
        raise ValueError(f"invalid sequence length {size} at offset {pos}")
    names = []
    for _ in range(size):
        name, pos = _string(buf, pos)
        names.append(name)
    return names, pos


def _battery_state(buf: memoryview, c: dict[str, Any]) -> tuple[Any, int]:
    header, pos = _header(buf, c)
    body, cell_voltage, cell_temperature, location, serial, pos = _battery_body(buf, pos)
    return c["BatteryState"](header, *body, cell_voltage, cell_temperature, location,
                             serial), pos


def _battery_body(buf: memoryview, pos: int) -> tuple[tuple[Any, ...], Any, Any, str, str, int]:
    pos = (pos + 3) & -4
    body = _BATTERY_BODY_UNPACK(buf, pos)
    cell_voltage, pos = _f32_seq(buf, pos + 32)
    cell_temperature, pos = _f32_seq(buf, pos)
    location, pos = _string(buf, pos)
    serial, pos = _string(buf, pos)
    return body, cell_voltage, cell_temperature, location, serial, pos


def _gait_status(buf: memoryview, c: dict[str, Any]) -> tuple[Any, int]:
    sec, nanosec, ack_seq = _STATUS_HEAD(buf, 0)
    gait, pos = _string(buf, 12)
    pos = (pos + 3) & -4
    fc_hz = _F32(buf, pos)[0]
    mode, pos = _string(buf, pos + 4)
    halted, deadman = _BOOL2(buf, pos)
    pos = (pos + 2 + 3) & -4
    heard_age_s, heartbeats = _STATUS_TAIL(buf, pos)
    return c["GaitStatus"](c["Time"](sec, nanosec), ack_seq, gait, fc_hz, mode, halted,
                           deadman, heard_age_s, heartbeats), pos + 8


_READERS: dict[str, Callable[[memoryview, dict[str, Any]], tuple[Any, int]]] = {
    "sensor_msgs/msg/Imu": _imu,
    "sensor_msgs/msg/JointState": _joint_state,
    "sensor_msgs/msg/BatteryState": _battery_state,
    "gaitwise_msgs/msg/GaitStatus": _gait_status,
}
FAST_TYPES = frozenset(_READERS)


def read(data: bytes, type_name: str, cls: dict[str, Any]) -> Any | None:
    """The message in ``data`` as rosbags' class of ``type_name`` (``cls``: ``classes(...)``
    of the type store), or None when this reader does not handle it (another type, not
    little-endian CDR).

    Raises ValueError or struct.error for a payload that is not a valid ``type_name``.
    """
    reader = _READERS.get(type_name)
    if reader is None or data[:2] != b"\x00\x01":
        return None
    buf = memoryview(data)[4:]
    msg, pos = reader(buf, cls)
    if pos + 3 < len(buf):
        raise ValueError(f"{len(buf) - pos} bytes after the message")
    return msg


# -- the link's hot path: only the values it aligns, no message objects ---------------------
# Each accepts exactly the payloads ``read`` accepts (the same checks, in the same order)
# and returns None where ``read`` would; the values are the very ones of ``read``'s message,
# as tuples of Python floats (a ``struct`` run is cheaper than ``numpy.frombuffer`` for a
# handful of numbers, and the aligner works in floats).

_F64_RUNS: dict[int, Callable[[memoryview | bytes, int], tuple[float, ...]]] = {}


def _f64_run(buf: memoryview, pos: int) -> tuple[tuple[float, ...], int]:
    """``_f64_seq`` as a tuple of floats."""
    pos = (pos + 3) & -4
    size = _U32(buf, pos)[0]
    pos += 4
    if pos + size * 8 > len(buf):
        raise ValueError(f"invalid sequence length {size} at offset {pos}")
    if not size:
        return (), pos
    pos = (pos + 7) & -8
    unpack = _F64_RUNS.get(size)
    if unpack is None:
        unpack = struct.Struct(f"<{size}d").unpack_from
        if len(_F64_RUNS) < 64:  # a hostile robot could send every size
            _F64_RUNS[size] = unpack
    return unpack(buf, pos), pos + size * 8


def _checked(data: bytes) -> memoryview | None:
    return memoryview(data)[4:] if data[:2] == b"\x00\x01" else None


def _end(buf: memoryview, pos: int) -> None:
    if pos + 3 < len(buf):
        raise ValueError(f"{len(buf) - pos} bytes after the message")


# The Imu body with only the six values the link takes unpacked, the rest skipped as pad
# bytes (any 8 bytes are a double, so skipping them accepts exactly what unpacking did):
# quaternion 4 + covariance 9, gyro 3, covariance 9, accel 3, covariance 9.
_IMU_SIX = struct.Struct("<104x3d72x3d72x").unpack_from
assert struct.calcsize("<104x3d72x3d72x") == _IMU_BODY_N


def imu_values(data: bytes) -> tuple[int, tuple[float, ...]] | None:
    """sensor_msgs/Imu: (stamp ns, (accel x y z, gyro x y z)). ``_header_raw`` and
    ``_end`` inlined on the bytes at offset 4, no memoryview (two a call cost more than
    the rest of the header): the IMU is the link's most frequent message."""
    if data[:2] != b"\x00\x01":
        return None
    n = len(data) - 4
    sec, nanosec, size = _HEADER(data, 4)
    end = 12 + size
    if size < 1 or end > n:
        raise ValueError(f"invalid string length {size} at offset 8")
    if data[3 + end] != 0:
        raise ValueError(f"missing string terminator at offset {end - 1}")
    if size > 1:
        data[16:3 + end].decode()  # frame_id: not used, but it must be UTF-8 (rosbags)
    pos = (end + 7) & -8
    wx, wy, wz, ax, ay, az = _IMU_SIX(data, 4 + pos)
    if pos + _IMU_BODY_N + 3 < n:
        raise ValueError(f"{n - pos - _IMU_BODY_N} bytes after the message")
    return sec * 1_000_000_000 + nanosec, (ax, ay, az, wx, wy, wz)


def joint_values(data: bytes) -> tuple[int, tuple[str, ...], tuple[float, ...],
                                        tuple[float, ...], tuple[float, ...]] | None:
    """sensor_msgs/JointState: (stamp ns, names, position, velocity, effort); the names are
    the very tuple of the previous call when the robot sent the same ones."""
    if data[:2] != b"\x00\x01":
        return None
    # as imu_values: on the bytes at offset 4 (positions are the message's, after the
    # encapsulation header), no memoryview unless the names changed
    n = len(data) - 4
    sec, nanosec, size = _HEADER(data, 4)
    start = 12 + size
    if size < 1 or start > n:
        raise ValueError(f"invalid string length {size} at offset 8")
    if data[3 + start] != 0:
        raise ValueError(f"missing string terminator at offset {start - 1}")
    if size > 1:
        data[16:3 + start].decode()  # frame_id: not used, but it must be UTF-8 (rosbags)
    last_start, block, names, pos = _last_names
    if start != last_start or not data.startswith(block, 4 + start):  # no slice copied
        names, pos = _cached_names(memoryview(data)[4:], start)
    at, counts, unpack, end = _last_arrays
    got = None
    if at == pos:
        try:
            v = unpack(data, 4 + pos)
        except struct.error:  # too short for the latest layout: read step by step
            v = ()
        n_p, n_v, n_e = counts
        # the counts read are the layout's: the values are where the steps would read them
        if v and v[0] == n_p and v[1 + n_p] == n_v and v[2 + n_p + n_v] == n_e:
            got = v[1:1 + n_p], v[2 + n_p:2 + n_p + n_v], v[3 + n_p + n_v:]
            pos = end
    if got is None:
        start_arrays = pos
        position, pos = _f64_run_at4(data, pos, n)
        velocity, pos = _f64_run_at4(data, pos, n)
        effort, pos = _f64_run_at4(data, pos, n)
        got = position, velocity, effort
        _remember_arrays(start_arrays, (len(position), len(velocity), len(effort)), pos)
    if pos + 3 < n:
        raise ValueError(f"{n - pos} bytes after the message")
    return (sec * 1_000_000_000 + nanosec, names, *got)


# The layout of the latest JointState's three float64 sequences (position, velocity,
# effort): (where they start, their counts, one ``struct`` run reading the three counts and
# all the values with the alignment padding between them skipped, where they end). A robot
# sends the same layout every time, so one unpack replaces three counted steps; the counts
# it reads are checked against the layout's, and anything else (another layout, a payload
# too short) takes the steps, which also check the bounds and then remember the new layout.
_last_arrays: tuple[int, tuple[int, int, int], Callable[[bytes, int], tuple[Any, ...]], int] = (
    -1, (0, 0, 0), struct.Struct("<").unpack_from, 0)


def _remember_arrays(start: int, counts: tuple[int, int, int], end: int) -> None:
    global _last_arrays
    if sum(counts) > 256:  # a hostile robot's huge arrays: no struct format that long
        return
    fmt, pos = "<", start
    for size in counts:
        pad = ((pos + 3) & -4) - pos
        fmt += f"{pad}xI"
        pos += pad + 4
        if size:
            pad = ((pos + 7) & -8) - pos
            fmt += f"{pad}x{size}d"
            pos += pad + 8 * size
    assert pos == end, (pos, end)  # the steps' own arithmetic
    _last_arrays = (start, counts, struct.Struct(fmt).unpack_from, end)


def _f64_run_at4(data: bytes, pos: int, n: int) -> tuple[tuple[float, ...], int]:
    """``_f64_run`` on the whole payload (``n`` bytes after its 4-byte header)."""
    pos = (pos + 3) & -4
    size = _U32(data, 4 + pos)[0]
    pos += 4
    if pos + size * 8 > n:
        raise ValueError(f"invalid sequence length {size} at offset {pos}")
    if not size:
        return (), pos
    pos = (pos + 7) & -8
    unpack = _F64_RUNS.get(size)
    if unpack is None:
        unpack = struct.Struct(f"<{size}d").unpack_from
        if len(_F64_RUNS) < 64:  # a hostile robot could send every size
            _F64_RUNS[size] = unpack
    return unpack(data, 4 + pos), pos + size * 8


def battery_values(data: bytes) -> tuple[int, float, float] | None:
    """sensor_msgs/BatteryState: (stamp ns, voltage V, current A as sent)."""
    buf = _checked(data)
    if buf is None:
        return None
    sec, nanosec, _frame, pos = _header_raw(buf)
    body, *_rest, pos = _battery_body(buf, pos)
    _end(buf, pos)
    return sec * 1_000_000_000 + nanosec, body[0], body[2]
