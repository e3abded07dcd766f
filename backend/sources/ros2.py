"""ROS 2 bag import: sensor_msgs Imu, JointState and BatteryState -> a gaitwise recording.

Reads a ROS 2 MCAP bag (CDR, ``ros2msg`` schemas) with mcap-ros2-support — no ROS needed —
and writes /robot/sensors at 50 Hz:

- ``sensor_msgs/msg/Imu``: ``linear_acceleration`` -> accel_mps2, ``angular_velocity`` ->
  gyro_radps;
- ``sensor_msgs/msg/JointState``: ``position`` -> leg_angle_rad, ``effort`` ->
  motor_current_a, six legs picked by joint name (default: the facts.json leg names);
- ``sensor_msgs/msg/BatteryState``: ``voltage`` -> battery_v, ``current`` -> battery_a. ROS
  reports discharge as negative current; gaitwise's battery_a is positive while the robot
  draws power, so the sign is flipped (``battery_discharge_positive=True`` keeps it).

Streams arrive at their own rates and times (``header.stamp``; the log time when the stamp is
zero). They are aligned onto one 50 Hz grid over the span all streams cover: IMU, currents and
battery are interpolated linearly; leg angles are unwrapped, interpolated and wrapped again,
so a leg passing +-pi does not swing through zero.

A bag is a ``.mcap`` file or a ``ros2 bag record -s mcap`` folder, and each stream's topic is
found by its message type unless named (``backend.sources.ros2_bag``). The bag is only read;
the output is a new file (``backend.recording.output``), never the bag by any path.

The bag does not say which gait was walked; ``gait="auto"`` picks, per 2 s window, the Table
5-1 gait (A-D) whose cycle frequency is nearest the legs' mean turning rate, or ``swim`` when
the legs oscillate instead of turning. Pass a catalogue name to use one gait throughout.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from numpy.typing import NDArray

from backend.core.schemas import sensors_msg
from backend.recording.errors import NotMcapError, OutputExistsError, RecordingError
from backend.recording.output import check_new_output, new_file
from backend.recording.reader import read_file_bytes
from backend.recording.writer import Recorder
from backend.sources.align import ROS_STREAMS, align_arrays
from backend.sources.ros2_bag import (
    AUTO,
    BATTERY_TYPE,
    IMU_TYPE,
    JOINT_TYPE,
    bag_files,
    pick_topics,
)
from pipeline.frames import FRAME_PERIOD_NS, FrameBlock
from pipeline.gaits import CATALOGUE, LEG_NAMES, TERRAIN_GAITS

__all__ = ["AUTO", "BATTERY_TYPE", "IMU_TYPE", "JOINT_TYPE", "MSGDEFS", "ImportReport",
           "estimate_gaits", "import_ros2"]

_SEP = "=" * 80
_HEADER = f"""{_SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec"""
_VECTOR3 = f"""{_SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z"""
_QUATERNION = f"""{_SEP}
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1"""

# ROS 2 message definitions in the concatenated form rosbag2 stores in MCAP schema records.
MSGDEFS: dict[str, str] = {
    IMU_TYPE: f"""std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
{_HEADER}
{_QUATERNION}
{_VECTOR3}""",
    JOINT_TYPE: f"""std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{_HEADER}""",
    BATTERY_TYPE: f"""std_msgs/Header header
float32 voltage
float32 temperature
float32 current
float32 charge
float32 capacity
float32 design_capacity
float32 percentage
uint8 power_supply_status
uint8 power_supply_health
uint8 power_supply_technology
bool present
float32[] cell_voltage
float32[] cell_temperature
string location
string serial_number
{_HEADER}""",
}

_GAIT_WINDOW_S = 2.0


@dataclass
class ImportReport:
    """What ``import_ros2`` wrote: frames, span, per-topic message counts, the topic taken
    for each role ("imu", "joint", "battery") and notes."""

    frames: int
    start_ns: int
    end_ns: int
    topics: dict[str, int] = field(default_factory=dict)
    roles: dict[str, str] = field(default_factory=dict)
    gaits: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _stamp_ns(msg: Any, log_time: int) -> int:
    stamp = msg.header.stamp
    t = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return t if t > 0 else int(log_time)


def _read_bag(bag: Path, wanted: dict[str, str | None]
              ) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, str], dict[str, str],
                         list[str]]:
    """Decoded messages per picked topic, every topic with its type, role -> topic, notes."""
    readers = []
    found: dict[str, str] = {}
    for path in bag_files(bag):
        buf = read_file_bytes(path, what="ROS 2 bag")
        try:
            reader = make_reader(BytesIO(buf), decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError) as exc:
            raise NotMcapError(f"cannot read ROS 2 bag {path}: {exc}") from None
        if summary is None:
            raise RecordingError(f"ROS 2 bag {path} has no summary (unfinished?); finish or "
                                 "`gaitwise recover` it first")
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            found.setdefault(ch.topic, schema.name if schema is not None else "?")
        readers.append((path, reader))
    picked, notes = pick_topics(found, wanted, bag=bag)
    out: dict[str, list[tuple[int, Any]]] = {t: [] for t in picked.values()}
    for path, reader in readers:
        try:
            for _schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=list(picked.values()), log_time_order=True):
                out[channel.topic].append((int(message.log_time), decoded))
        except Exception as exc:  # untrusted bytes: any decoder failure is a bad bag
            raise RecordingError(
                f"cannot decode ROS 2 bag {path}: {type(exc).__name__}: {exc}") from None
    return out, found, picked, notes


def _check_output(out: Path, bag: Path, *, force: bool) -> None:
    """Refuse an OUT that is the bag or one of its files, lies in its folder, or (without
    ``force``) exists: an import must never cost the bag, and never silently a recording."""
    inputs = bag_files(bag) if bag.is_dir() else [bag]
    check_new_output(out, bag, *inputs, command="import-ros2", replace=force)
    if bag.is_dir() and out.resolve().parent == bag.resolve():
        raise OutputExistsError(
            f"OUT {out} is inside the bag folder {bag}: import-ros2 never writes into its "
            "input (the file would become part of the bag); give a path outside it")


def _joint_series(msgs: list[tuple[int, Any]], joint_names: Sequence[str], notes: list[str]
                  ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    t = np.empty(len(msgs), dtype=np.int64)
    pos = np.empty((len(msgs), 6))
    eff = np.empty((len(msgs), 6))
    positional_noted = False
    for k, (log_t, m) in enumerate(msgs):
        t[k] = _stamp_ns(m, log_t)
        names = list(m.name)
        if names:
            missing = [j for j in joint_names if j not in names]
            if missing:
                raise RecordingError(
                    f"JointState at t={t[k]} ns lacks joints {missing}; it names {names}. "
                    "Give the six leg joints in leg order with --joint-names a,b,c,d,e,f")
            idx = [names.index(j) for j in joint_names]
        elif len(m.position) == 6:
            idx = list(range(6))
            if not positional_noted:
                notes.append("JointState messages carry no names: took positions in leg order")
                positional_noted = True
        else:
            raise RecordingError(f"JointState at t={t[k]} ns has no names and "
                                 f"{len(m.position)} positions; expected six named joints")
        if len(m.effort) < len(names or idx) or not len(m.effort):
            raise RecordingError(
                f"JointState at t={t[k]} ns has {len(m.effort)} efforts for "
                f"{len(names or idx)} joints; motor currents (effort) are required")
        pos[k] = [m.position[i] for i in idx]
        eff[k] = [m.effort[i] for i in idx]
    return t, pos, eff


def estimate_gaits(t_ns: NDArray[np.int64], leg_angle_rad: NDArray[np.float64]) -> list[str]:
    """Per-frame gait names from the legs' turning rate (see module docstring)."""
    n = len(t_ns)
    unwrapped = np.unwrap(leg_angle_rad, axis=0)
    candidates = sorted({TERRAIN_GAITS[k] for k in TERRAIN_GAITS})
    fcs = np.array([CATALOGUE[g].fc_hz for g in candidates])
    window = max(2, int(round(_GAIT_WINDOW_S * 1e9 / FRAME_PERIOD_NS)))
    out: list[str] = []
    for start in range(0, n, window):
        stop = min(n, start + window)
        if stop - start < 2:
            out.extend(out[-1:] * (stop - start) or ["A"] * (stop - start))
            continue
        dt_s = (t_ns[stop - 1] - t_ns[start]) / 1e9
        turns = (unwrapped[stop - 1] - unwrapped[start]) / (2 * np.pi)
        rate_hz = float(np.median(turns) / dt_s) if dt_s > 0 else 0.0
        if rate_hz < 0.25:  # legs oscillate (or rest) rather than turn: flippers
            name = "swim"
        else:
            name = candidates[int(np.argmin(np.abs(fcs - rate_hz)))]
        out.extend([name] * (stop - start))
    return out


def import_ros2(bag: Path | str, out: Path | str, *, imu_topic: str = AUTO,
                joint_topic: str = AUTO, battery_topic: str | None = AUTO,
                joint_names: Sequence[str] = LEG_NAMES, gait: str = "auto",
                battery_discharge_positive: bool = False, force: bool = False) -> ImportReport:
    """Convert a ROS 2 MCAP bag to a gaitwise recording with /robot/sensors at 50 Hz.

    Parameters
    ----------
    bag : Path or str
        A ROS 2 bag, read only: one ``.mcap`` file, or the folder ``ros2 bag record -s
        mcap`` wrote (metadata.yaml beside the .mcap files of a split bag).
    out : Path or str
        The recording to write. Never the bag (by any path) nor inside its folder; an
        existing file is replaced only with ``force`` (and only once the new one is whole).
    imu_topic, joint_topic, battery_topic : str
        Topics of the three message types; ``"auto"`` takes the one topic of that type
        (an error naming them when several share it); ``battery_topic=None`` imports
        without battery (battery_v and battery_a are then 0, as when "auto" finds none).
    joint_names : sequence of 6 str
        Leg joints in gaitwise leg order (left_front, left_middle, left_rear, right_front,
        right_middle, right_rear).
    gait : str
        "auto" (estimated per 2 s window) or a catalogue gait name.
    """
    bag, out = Path(bag), Path(out)
    joint_names = list(joint_names)
    if len(joint_names) != 6 or len(set(joint_names)) != 6:
        raise ValueError(f"joint names must be six different names in leg order "
                         f"{list(LEG_NAMES)}, got {joint_names}")
    if gait != "auto" and gait not in CATALOGUE:
        raise ValueError(f"gait must be 'auto' or one of {sorted(CATALOGUE)}, got {gait!r}")
    _check_output(out, bag, force=force)
    msgs, found, topics, notes = _read_bag(
        bag, {"imu": imu_topic, "joint": joint_topic, "battery": battery_topic})
    imu_topic, joint_topic = topics["imu"], topics["joint"]
    battery_topic = topics.get("battery")
    for role, topic in topics.items():
        if len(msgs[topic]) < 2:
            raise RecordingError(f"{role} topic {topic} has {len(msgs[topic])} messages in "
                                 f"{bag}; at least 2 are needed to align streams")
    imu = msgs[imu_topic]
    t_imu = np.array([_stamp_ns(m, lt) for lt, m in imu], dtype=np.int64)
    acc = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                    for _, m in imu])
    gyr = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                    for _, m in imu])
    t_j, pos, eff = _joint_series(msgs[joint_topic], joint_names, notes)
    spans = [(t_imu.min(), t_imu.max()), (t_j.min(), t_j.max())]
    if battery_topic:
        bat = msgs[battery_topic]
        t_b = np.array([_stamp_ns(m, lt) for lt, m in bat], dtype=np.int64)
        sign = 1.0 if battery_discharge_positive else -1.0
        vb = np.array([[m.voltage, sign * m.current] for _, m in bat], dtype=np.float64)
        spans.append((t_b.min(), t_b.max()))
    t0, t1 = max(s[0] for s in spans), min(s[1] for s in spans)
    if t1 - t0 < FRAME_PERIOD_NS:
        raise RecordingError(
            f"the streams of {bag} do not overlap in time (common span "
            f"{max(0, t1 - t0) / 1e9:.3f} s); check the topics' header stamps")
    # One aligner for import and the live link (backend/sources/align.py).
    series = {"imu": (t_imu, np.hstack([acc, gyr])), "leg_angle": (t_j, pos),
              "effort": (t_j, eff)}
    if battery_topic:
        series["battery"] = (t_b, vb)
    grid, aligned, _ = align_arrays(series, [s for s in ROS_STREAMS if s.name in series])
    accel, gyro = aligned["imu"][:, :3], aligned["imu"][:, 3:]
    angles, currents = aligned["leg_angle"], aligned["effort"]
    battery = aligned["battery"] if battery_topic else np.zeros((len(grid), 2))
    gaits = estimate_gaits(grid, angles) if gait == "auto" else [gait] * len(grid)
    metadata = {"source": "ros2", "course": "imported", "seed": 0, "bag": str(bag),
                "topics": topics, "joint_names": joint_names, "gait": gait}
    block = FrameBlock(t_ns=grid, leg_angle_rad=angles, motor_current_a=currents,
                       accel_mps2=accel, gyro_radps=gyro, battery_v=battery[:, 0],
                       battery_a=battery[:, 1])
    with new_file(out, command="import-ros2", replace=force) as tmp:
        with Recorder(tmp, metadata=metadata, flush_interval_s=5.0) as rec:
            for i in range(len(grid)):
                rec.write("/robot/sensors", sensors_msg(block.frame(i), gaits[i]))
        if rec.error:
            raise RecordingError(rec.error)
    unknown = sorted(set(found) - set(topics.values()))
    if unknown:
        notes.append(f"ignored topics: {', '.join(unknown)}")
    return ImportReport(frames=len(grid), start_ns=int(grid[0]), end_ns=int(grid[-1]),
                        topics={t: len(msgs[t]) for t in topics.values()}, roles=topics,
                        gaits=list(dict.fromkeys(gaits)), notes=notes)
