"""ROS 2 messages (CDR) without ROS: the rosbags type store plus gaitwise's own two types.

``gaitwise_msgs/msg/GaitCommand`` and ``gaitwise_msgs/msg/GaitStatus`` ship as ``.msg`` text
in ``backend/sources/msg/`` (a robot-side node can be generated from them) and are
registered with ``rosbags.typesys.get_types_from_msg``.
"""

from __future__ import annotations

import functools
from importlib import resources
from typing import Any

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from backend.sources import cdr

IMU_TYPE = "sensor_msgs/msg/Imu"
JOINT_TYPE = "sensor_msgs/msg/JointState"
BATTERY_TYPE = "sensor_msgs/msg/BatteryState"
COMMAND_TYPE = "gaitwise_msgs/msg/GaitCommand"
STATUS_TYPE = "gaitwise_msgs/msg/GaitStatus"
KIND_GAIT, KIND_HALT, KIND_RESUME = 1, 2, 3

__all__ = ["COMMAND_TYPE", "STATUS_TYPE", "CdrError", "decode", "decode_rosbags", "encode",
           "msg_text", "msgdef", "stamp_ns", "time_msg", "typestore"]


class CdrError(ValueError):
    """A payload that is not a valid CDR message of the expected type."""


def msg_text(name: str) -> str:
    """The shipped ``.msg`` text of ``GaitCommand`` or ``GaitStatus``."""
    return resources.files("backend.sources").joinpath("msg", f"{name}.msg").read_text()


@functools.cache
def typestore() -> Any:
    """The ROS 2 Jazzy type store with the gaitwise types registered (built once)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for full in (COMMAND_TYPE, STATUS_TYPE):
        types.update(get_types_from_msg(msg_text(full.rsplit("/", 1)[1]), full))
    ts.register(types)
    return ts


_TIME_DEF = "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"


@functools.cache
def msgdef(type_name: str) -> str:
    """The full ``ros2msg`` definition of a link message type (dependencies appended), as an
    MCAP schema record holds it."""
    if type_name in (COMMAND_TYPE, STATUS_TYPE):
        return msg_text(type_name.rsplit("/", 1)[1]).rstrip("\n") + "\n" + _TIME_DEF
    from backend.sources.ros2 import MSGDEFS  # the import's definitions of the sensor types

    if type_name not in MSGDEFS:
        raise ValueError(f"no message definition for {type_name!r}; known: "
                         f"{sorted([*MSGDEFS, COMMAND_TYPE, STATUS_TYPE])}")
    return MSGDEFS[type_name]


def msg_class(type_name: str) -> Any:
    return typestore().types[type_name]


def time_msg(t_ns: int) -> Any:
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return msg_class("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(t_ns: int, frame_id: str = "") -> Any:
    return msg_class("std_msgs/msg/Header")(stamp=time_msg(t_ns), frame_id=frame_id)


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def encode(msg: Any) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


@functools.cache
def _fast_classes() -> dict[str, Any]:
    return cdr.classes(typestore().types)


def decode(data: bytes, type_name: str) -> Any:
    """Raises CdrError (never anything else) for a payload that is not a ``type_name``.

    The link's own types are read by ``backend.sources.cdr`` (a few times faster); whatever
    it does not handle or cannot read goes to rosbags, which decides (and words the error).
    """
    if type_name in cdr.FAST_TYPES:
        try:
            msg = cdr.read(data, type_name, _fast_classes())
        except Exception:  # never decided here: rosbags reads it again and words the error
            msg = None
        if msg is not None:
            return msg
    return decode_rosbags(data, type_name)


def decode_rosbags(data: bytes, type_name: str) -> Any:
    """``decode`` by rosbags alone (the reference the fast reader is tested and benched
    against); raises CdrError likewise."""
    try:
        return typestore().deserialize_cdr(data, type_name)
    except (SerdeError, ValueError, TypeError, IndexError, KeyError, UnicodeDecodeError,
            AssertionError) as exc:
        raise CdrError(f"not a valid {type_name} CDR payload ({len(data)} bytes): {exc}"
                       ) from None
