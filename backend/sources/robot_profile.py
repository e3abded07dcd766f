"""The robot profile: what the live link expects of the robot's ROS 2 topics (TOML, validated).

``gaitwise serve --source robot --robot-profile FILE`` and ``gaitwise robot-sim
--robot-profile FILE`` read it; without a file the default below (an Aqua / RHex-like
hexapod) is used. ``DEFAULT_PROFILE_TOML`` is that default written out, with every key
explained: copy it and change what differs on your robot. Zenoh keys follow
zenoh-bridge-ros2dds: ROS topic ``/imu/data`` <-> Zenoh key ``imu/data`` (``key_prefix``
prepended when the bridge runs with a namespace), payload = the CDR bytes, so a robot running
that bridge needs no gaitwise code besides a node for the two gaitwise messages.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from backend.core.errors import GaitwiseError
from pipeline.gaits import LEG_NAMES

DEFAULT_PROFILE_TOML = f"""\
# gaitwise robot profile (an Aqua / RHex-like hexapod running zenoh-bridge-ros2dds)
name = "aqua-rhex"

[topics]                        # ROS 2 topics; Zenoh key = topic without the leading '/'
imu = "/imu/data"               # sensor_msgs/msg/Imu: linear_acceleration, angular_velocity
joint_states = "/joint_states"  # sensor_msgs/msg/JointState: the six leg motors
battery = "/battery"            # sensor_msgs/msg/BatteryState ("" if the robot has none)
command = "/gaitwise/command"   # gaitwise_msgs/msg/GaitCommand, console -> robot
status = "/gaitwise/status"     # gaitwise_msgs/msg/GaitStatus, robot -> console
key_prefix = ""                 # zenoh-bridge-ros2dds namespace, e.g. "aqua1"

[joints]
# The six leg joints in gaitwise leg order: left front, middle, rear; right front, middle, rear.
names = {list(LEG_NAMES)!r}
angle_field = "position"        # the JointState field that holds the leg angle (rad)
effort = "current"              # "current" (A) or "torque" (N m, divided by torque_constant)
torque_constant_nm_per_a = 0.0  # needed when effort = "torque"

[battery]
discharge_positive = false      # ROS reports discharge as negative current

[rates]                         # expected rates, Hz (the link's counters compare against them)
imu_hz = 100.0
joint_states_hz = 50.0
battery_hz = 1.0
status_hz = 10.0
heartbeat_hz = 5.0              # console -> robot dead-man heartbeat

[link]
lost_after_s = 0.5              # no sensor message for this long: "link lost"
ack_timeout_s = 0.5             # a command without ack this long: "NOT ACKNOWLEDGED"
late_after_s = 0.25             # a message this much older than the clock says: late, dropped
max_gap_s = 0.2                 # no interpolation across a gap longer than this
deadman_s = 1.0                 # robot side: nothing heard this long -> safe gait
deadman_action = "stop"         # "stop" (stand) or "keep" (keep walking the last gait)
grid_hz = 50.0                  # the frames' grid, 10-500 Hz: a window model trained on an
                                # import-ros2 of a fast IMU (its rate) needs the link there
"""


class _Part(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Topics(_Part):
    imu: str = "/imu/data"
    joint_states: str = "/joint_states"
    battery: str = "/battery"
    command: str = "/gaitwise/command"
    status: str = "/gaitwise/status"
    key_prefix: str = ""

    @field_validator("imu", "joint_states", "command", "status")
    @classmethod
    def _topic(cls, v: str) -> str:
        return check_topic(v)

    @field_validator("battery")
    @classmethod
    def _battery(cls, v: str) -> str:
        return check_topic(v) if v else v

    @field_validator("key_prefix")
    @classmethod
    def _prefix(cls, v: str) -> str:
        if v and not all(part and _key_chars(part) for part in v.strip("/").split("/")):
            raise ValueError(f"key_prefix {v!r} must be Zenoh key chunks of letters, digits, "
                             "'_' and '-', separated by '/'")
        return v.strip("/")


class Joints(_Part):
    names: list[str] = Field(default_factory=lambda: list(LEG_NAMES))
    angle_field: Literal["position", "velocity", "effort"] = "position"
    effort: Literal["current", "torque"] = "current"
    torque_constant_nm_per_a: float = Field(0.0, ge=0.0)

    @field_validator("names")
    @classmethod
    def _six(cls, v: list[str]) -> list[str]:
        if len(v) != 6 or len(set(v)) != 6 or not all(isinstance(n, str) and n for n in v):
            raise ValueError(f"joints.names must be six different names in leg order "
                             f"{list(LEG_NAMES)}, got {v}")
        return v


class Battery(_Part):
    discharge_positive: bool = False


class Rates(_Part):
    imu_hz: float = Field(100.0, gt=0, le=10_000)
    joint_states_hz: float = Field(50.0, gt=0, le=10_000)
    battery_hz: float = Field(1.0, gt=0, le=10_000)
    status_hz: float = Field(10.0, gt=0, le=1000)
    heartbeat_hz: float = Field(5.0, gt=0, le=1000)


class Link(_Part):
    lost_after_s: float = Field(0.5, gt=0, le=60)
    ack_timeout_s: float = Field(0.5, gt=0, le=60)
    late_after_s: float = Field(0.25, gt=0, le=60)
    max_gap_s: float = Field(0.2, gt=0, le=60)
    deadman_s: float = Field(1.0, gt=0, le=600)
    deadman_action: Literal["stop", "keep"] = "stop"
    # The grid the link's frames are on (as import-ros2's, 10-500 Hz): 50 Hz, the simulator's
    # (leg-cycle models do not mind); a window model learnt from frames at its logs' rate.
    grid_hz: float = Field(50.0, ge=10.0, le=500.0)


class RobotProfile(_Part):
    """A validated robot profile (see ``DEFAULT_PROFILE_TOML`` for every key)."""

    name: str = "aqua-rhex"
    topics: Topics = Field(default_factory=Topics)
    joints: Joints = Field(default_factory=Joints)
    battery: Battery = Field(default_factory=Battery)
    rates: Rates = Field(default_factory=Rates)
    link: Link = Field(default_factory=Link)

    def key(self, topic: str) -> str:
        """The Zenoh key of a ROS topic, as zenoh-bridge-ros2dds maps it."""
        return topic_to_key(topic, self.topics.key_prefix)

    @model_validator(mode="after")
    def _torque_constant(self) -> RobotProfile:
        if self.joints.effort == "torque" and self.joints.torque_constant_nm_per_a <= 0:
            raise ValueError("joints.effort = 'torque' needs joints.torque_constant_nm_per_a "
                             "> 0 (N m per A) to turn torques into motor currents")
        return self


def _key_chars(chunk: str) -> bool:
    return all(c.isalnum() or c in "_-." for c in chunk)


def check_topic(topic: str) -> str:
    if not topic.startswith("/") or not all(
            part and _key_chars(part) for part in topic[1:].split("/")):
        raise ValueError(f"{topic!r} is not a ROS 2 topic: '/name' or '/ns/name' of letters, "
                         "digits and '_'")
    return topic


def topic_to_key(topic: str, prefix: str = "") -> str:
    """ROS topic -> Zenoh key (zenoh-bridge-ros2dds): ``/imu/data`` -> ``imu/data``."""
    key = topic.lstrip("/")
    return f"{prefix}/{key}" if prefix else key


def load_profile(path: Path | str | None) -> RobotProfile:
    """The profile in ``path`` (TOML), or the default when None.

    Raises GaitwiseError naming the file and every bad key.
    """
    if path is None:
        return RobotProfile()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise GaitwiseError(f"cannot read robot profile {path}: {exc.strerror or exc}"
                            ) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GaitwiseError(f"robot profile {path} is not valid TOML: {exc}") from None
    try:
        return RobotProfile.model_validate(data)
    except ValidationError as exc:
        bad = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'profile'}: {e['msg']}"
                        for e in exc.errors())
        raise GaitwiseError(f"bad robot profile {path}: {bad}") from None
    except ValueError as exc:
        raise GaitwiseError(f"bad robot profile {path}: {exc}") from None
