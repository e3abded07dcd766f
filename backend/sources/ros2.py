"""ROS 2 bag import: sensor_msgs Imu, JointState and BatteryState -> a gaitwise recording.

Reads a ROS 2 MCAP bag (CDR, ``ros2msg`` schemas) with mcap-ros2-support — no ROS needed —
and writes /robot/sensors on a grid at the IMU's own rate (50-500 Hz; ``rate_hz`` sets it):

- ``sensor_msgs/msg/Imu``: ``linear_acceleration`` -> accel_mps2, ``angular_velocity`` ->
  gyro_radps;
- ``sensor_msgs/msg/JointState``: ``position`` -> leg_angle_rad, ``effort`` ->
  motor_current_a, six legs picked by joint name (default: the facts.json leg names).
  ``effort`` is a motor current (A) only on some robots; on most it is a torque (N m):
  ``effort="torque"`` with ``torque_constant_nm_per_a`` turns it into amps (I = tau / k_t),
  as the live link's robot profile does (``joints.effort``). Fewer than six names (a
  quadruped's four legs) fill the first legs, the others read 0; ``joint_topic=None`` imports
  an IMU-only robot (wheeled, or legs not logged): every leg angle and current is 0, and the
  recording's sensors say so (a model trained on it is refused on legs and currents);
- ``sensor_msgs/msg/BatteryState``: ``voltage`` -> battery_v, ``current`` -> battery_a. ROS
  reports discharge as negative current; gaitwise's battery_a is positive while the robot
  draws power, so the sign is flipped (``battery_discharge_positive=True`` keeps it).

Streams arrive at their own rates and times (``header.stamp``; the log time when the stamp is
zero). They are aligned onto one grid over the span all streams cover: IMU, currents and
battery are interpolated linearly; leg angles are unwrapped, interpolated and wrapped again,
so a leg passing +-pi does not swing through zero. The grid runs at the IMU's rate (to the
nearest Hz, 50-500 Hz, ``pipeline.windows.grid_rate_for``): sampling a 200 Hz IMU at 50 Hz
folded its vibration above 25 Hz onto lower frequencies (a 70 Hz chatter read as 20 Hz),
and the window statistics of a fast robot need it. Each stream's rate is in the notes.

A bag is a ``.mcap`` file or a ``ros2 bag record -s mcap`` folder, and each stream's topic is
found by its message type unless named (``backend.sources.ros2_bag``). The bag is only read;
the output is a new file (``backend.recording.output``), never the bag by any path.

The bag does not say which gait was walked; ``gait="auto"`` picks, per 2 s window, the Table
5-1 gait (A-D) whose cycle frequency is nearest the legs' mean turning rate, or ``swim`` when
the legs oscillate instead of turning (an RHex leg turns; a quadruped's joints swing, so
they read as swimming: a note says so). Pass a catalogue name to use one gait throughout;
without joints "auto" is gait A, noted.
"""

from __future__ import annotations

import math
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
from backend.recording.writer import Recorder, imported_metadata
from backend.sources.align import ROS_STREAMS, align_arrays
from backend.sources.ros2_bag import (
    AUTO,
    BATTERY_TYPE,
    IMU_TYPE,
    JOINT_TYPE,
    bag_files,
    pick_topics,
    unlisted_files,
)
from pipeline.frames import FrameBlock
from pipeline.gaits import CATALOGUE, LEG_NAMES, TERRAIN_GAITS
from pipeline.packets import SENSOR_NAMES
from pipeline.windows import MAX_GRID_RATE_HZ, grid_rate_for, log_rate_hz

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
# The slowest frame grid --rate accepts: 10 frames a 1 s window (the packetizers' gap limit
# is 0.2 s, and a leg cycle needs frames in it).
MIN_RATE_HZ = 10.0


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
    # How JointState effort became motor current: {"effort": "current" | "torque",
    # "torque_constant_nm_per_a": k or None}.
    effort: dict[str, Any] = field(default_factory=dict)
    rate_hz: float = 50.0  # the frames' grid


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
    if extra := unlisted_files(bag):
        notes.append(f"not read: {', '.join(extra)} in the bag folder, which its metadata.yaml "
                     "does not list (another recording left there?)")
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
    # a bag's folder: the bag itself, or the rosbag2 folder a bag file was given from
    folder = bag if bag.is_dir() else (
        bag.parent if (bag.parent / "metadata.yaml").is_file() else None)
    if folder is not None and out.resolve().parent == folder.resolve():
        raise OutputExistsError(
            f"OUT {out} is inside the bag folder {folder}: import-ros2 never writes into its "
            "input (the file would become part of the bag); give a path outside it")


def _joint_series(msgs: list[tuple[int, Any]], joint_names: Sequence[str], notes: list[str]
                  ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                             bool]:
    """Times, leg angles and efforts (n, 6) of the JointState messages, and whether any
    carries efforts: a robot that logs none (many do not) has no currents, 0 and noted; a
    message without efforts among ones with them is a dropout (NaN)."""
    t = np.empty(len(msgs), dtype=np.int64)
    without = 0
    n_legs = len(joint_names)
    pos = np.zeros((len(msgs), 6))  # legs past the names read 0 (a quadruped has four)
    eff = np.zeros((len(msgs), 6))
    positional_noted = False
    for k, (log_t, m) in enumerate(msgs):
        t[k] = _stamp_ns(m, log_t)
        names = list(m.name)
        if names:
            missing = [j for j in joint_names if j not in names]
            if missing:
                raise RecordingError(
                    f"JointState at t={t[k]} ns lacks joints {missing}; it names "
                    f"{_names_text(names)}. Give the leg joints in leg order with "
                    "--joint-names a,b,c,... (up to six, one per leg: a quadruped's four "
                    "hips or knees), or --joint-topic none for an IMU-only import")
            idx = [names.index(j) for j in joint_names]
        elif len(m.position) == 6 and n_legs == 6:
            idx = list(range(6))
            if not positional_noted:
                notes.append("JointState messages carry no names: took positions in leg order")
                positional_noted = True
        else:
            raise RecordingError(f"JointState at t={t[k]} ns has no names and "
                                 f"{len(m.position)} positions: unnamed joints are read only "
                                 "as six positions in leg order; give a bag whose JointState "
                                 "names its joints, or --joint-topic none (IMU only)")
        pos[k, :n_legs] = [m.position[i] for i in idx]
        if not len(m.effort):
            without += 1
            eff[k, :n_legs] = np.nan
            continue
        if len(m.effort) < len(names or idx):
            raise RecordingError(
                f"JointState at t={t[k]} ns has {len(m.effort)} efforts for "
                f"{len(names or idx)} joints; give one per joint, or none (no currents)")
        eff[k, :n_legs] = [m.effort[i] for i in idx]
    if without == len(msgs):
        notes.append("JointState carries no efforts: every motor current is 0 (the "
                     "recording's sensors leave the currents out)")
        return t, pos, np.zeros_like(eff), False
    if without:
        notes.append(f"{without} of {len(msgs)} JointState messages carry no efforts: their "
                     "currents are NaN (sensor dropouts)")
    return t, pos, eff, True


def _rate_hz(t_ns: NDArray[np.int64]) -> float:
    """A stream's mean rate of distinct stamps over its span (Hz; NaN for one stamp): a
    message repeating a stamp is no new sample (the aligner drops it, and the notes say)."""
    span = int(t_ns.max()) - int(t_ns.min()) if len(t_ns) else 0
    return (len(np.unique(t_ns)) - 1) * 1e9 / span if span > 0 else math.nan


def _names_text(names: Sequence[str]) -> str:
    """A JointState's joint names for a message: the first 12, and how many more."""
    shown = ", ".join(map(str, names[:12]))
    return f"[{shown}{f', ... ({len(names)} in all)' if len(names) > 12 else ''}]"


def estimate_gaits(t_ns: NDArray[np.int64], leg_angle_rad: NDArray[np.float64]) -> list[str]:
    """Per-frame gait names from the legs' turning rate (see module docstring)."""
    n = len(t_ns)
    unwrapped = np.unwrap(leg_angle_rad, axis=0)
    candidates = sorted({TERRAIN_GAITS[k] for k in TERRAIN_GAITS})
    fcs = np.array([CATALOGUE[g].fc_hz for g in candidates])
    step_ns = float(np.median(np.diff(t_ns))) if n > 1 else 1.0
    window = max(2, int(round(_GAIT_WINDOW_S * 1e9 / max(step_ns, 1.0))))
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
                joint_topic: str | None = AUTO, battery_topic: str | None = AUTO,
                joint_names: Sequence[str] = LEG_NAMES, gait: str = "auto",
                battery_discharge_positive: bool = False, force: bool = False,
                effort: str = "current", torque_constant_nm_per_a: float | None = None,
                rate_hz: float | None = None) -> ImportReport:
    """Convert a ROS 2 MCAP bag to a gaitwise recording with /robot/sensors on a grid at the
    IMU's rate.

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
        without battery (battery_v and battery_a are then 0, as when "auto" finds none);
        ``joint_topic=None`` without joints (an IMU-only robot: leg angles and currents 0).
    joint_names : sequence of 1-6 str
        Leg joints in gaitwise leg order (left_front, left_middle, left_rear, right_front,
        right_middle, right_rear); fewer than six fill the first legs (leg 0, the packets'
        reference leg, is the first name), the others read 0.
    gait : str
        "auto" (estimated per 2 s window) or a catalogue gait name.
    effort : {"current", "torque"}
        What JointState ``effort`` holds: motor current (A, taken as is) or joint torque
        (N m, divided by ``torque_constant_nm_per_a`` to give A).
    torque_constant_nm_per_a : float, optional
        The motors' torque constant k_t (N m per A); required, finite and > 0 with
        ``effort="torque"``, refused with ``"current"`` (it would be ignored).
    rate_hz : float, optional
        The frames' grid rate; None: the IMU's own, to the nearest Hz, 50-500 Hz.
    """
    effort_info = check_effort(effort, torque_constant_nm_per_a)
    bag, out = Path(bag), Path(out)
    joint_names = list(joint_names)
    if joint_topic is not None and not (1 <= len(joint_names) <= 6
                                        and len(set(joint_names)) == len(joint_names)):
        raise ValueError(f"joint names must be 1-6 different names, one per leg in leg order "
                         f"{list(LEG_NAMES)} (a quadruped's four legs fill the first four), "
                         f"got {joint_names}")
    if gait != "auto" and gait not in CATALOGUE:
        raise ValueError(f"gait must be 'auto' or one of {sorted(CATALOGUE)}, got {gait!r}")
    if rate_hz is not None and not (math.isfinite(rate_hz)
                                    and MIN_RATE_HZ <= rate_hz <= MAX_GRID_RATE_HZ):
        raise ValueError(f"the frame rate must be a number of Hz in {MIN_RATE_HZ:g}-"
                         f"{MAX_GRID_RATE_HZ:g} (slower, no window or leg cycle has frames "
                         f"enough), got {rate_hz!r}")
    _check_output(out, bag, force=force)
    msgs, found, topics, notes = _read_bag(
        bag, {"imu": imu_topic, "joint": joint_topic, "battery": battery_topic})
    imu_topic = topics["imu"]
    joint_topic, battery_topic = topics.get("joint"), topics.get("battery")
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
    series = {"imu": (t_imu, np.hstack([acc, gyr]))}
    has_effort = False
    rates = {"imu": _rate_hz(t_imu)}
    if joint_topic is not None:
        t_j, pos, eff, has_effort = _joint_series(msgs[joint_topic], joint_names, notes)
        series["leg_angle"], series["effort"] = (t_j, pos), (t_j, eff)
        rates["joint"] = _rate_hz(t_j)
    if battery_topic:
        bat = msgs[battery_topic]
        t_b = np.array([_stamp_ns(m, lt) for lt, m in bat], dtype=np.int64)
        sign = 1.0 if battery_discharge_positive else -1.0
        series["battery"] = (t_b, np.array([[m.voltage, sign * m.current] for _, m in bat],
                                           dtype=np.float64))
        rates["battery"] = _rate_hz(t_b)
    # the IMU's rate with its pauses and repeated stamps left out, as a window grid reads it
    imu_hz = log_rate_hz(t_imu)
    grid_hz = float(rate_hz) if rate_hz is not None else grid_rate_for([imu_hz])
    period_ns = int(round(1e9 / grid_hz))
    spans = {name: (int(t.min()), int(t.max())) for name, (t, _) in series.items()}
    t0, t1 = max(a for a, _ in spans.values()), min(b for _, b in spans.values())
    if t1 - t0 < period_ns:
        raise RecordingError(
            f"the streams of {bag} do not overlap in time (common span "
            f"{max(0, t1 - t0) / 1e9:.3f} s; "
            + ", ".join(f"{k} {a / 1e9:.3f}..{b / 1e9:.3f} s" for k, (a, b) in spans.items())
            + "); check the topics' header stamps (a stamp of 0 takes the bag's record time)")
    why = ("" if rate_hz is not None else " (the IMU's rate)"
           if math.isfinite(imu_hz) and round(imu_hz) == grid_hz
           else f" (the IMU's {imu_hz:.4g} Hz, kept within 50-{MAX_GRID_RATE_HZ:g} Hz)")
    notes.append("streams: " + ", ".join(f"{k} {v:.4g} Hz" for k, v in rates.items())
                 + f"; frames on a {grid_hz:g} Hz grid{why}")
    if imu_hz > 1.05 * grid_hz:
        notes.append(f"the IMU ({imu_hz:.4g} Hz) is faster than the grid: what it "
                     f"holds above {grid_hz / 2:g} Hz folds onto lower frequencies")
    # One aligner for import and the live link (backend/sources/align.py).
    grid, aligned, aligner = align_arrays(series, [s for s in ROS_STREAMS if s.name in series],
                                          period_ns=period_ns)
    dropped = [f"{stream} {n} {reason.replace('_', ' ')}"
               for stream, per in aligner.dropped.items() for reason, n in per.items() if n]
    if dropped:  # the aligner keeps one message a stamp, in time order: the rest, said
        notes.append("messages not used (their time stamp repeats an earlier one, or lies "
                     "before it): " + ", ".join(dropped))
    accel, gyro = aligned["imu"][:, :3], aligned["imu"][:, 3:]
    n = len(grid)
    angles = aligned["leg_angle"] if joint_topic else np.zeros((n, 6))
    currents = aligned["effort"] if joint_topic else np.zeros((n, 6))
    if effort == "torque" and joint_topic:
        assert torque_constant_nm_per_a is not None
        currents = currents / torque_constant_nm_per_a
    battery = aligned["battery"] if battery_topic else np.zeros((n, 2))
    bad_imu = int(np.count_nonzero(~np.isfinite(aligned["imu"]).all(axis=1)))
    if bad_imu:
        notes.append(f"{bad_imu} of {n} frames have a NaN or infinite IMU value (the bag's, "
                     "interpolated): kept as sensor dropouts; a packet holding one is dropped")
    if battery_topic and not np.isfinite(battery).any(axis=0).all():
        notes.append("the battery's voltage or current is NaN throughout: power is not "
                     "measured on this run")
    if gait != "auto":
        gaits = [gait] * n
    elif joint_topic is None:
        gaits = ["A"] * n
        notes.append("no joints: the gait cannot be told from the legs; every frame walks A "
                     "(give --gait)")
    else:
        gaits = estimate_gaits(grid, angles)
        swim = gaits.count("swim") / max(n, 1)
        if swim:
            notes.append(f"the legs oscillate rather than turn in {100 * swim:.0f} % of the "
                         "run, read as swimming (gait swim); a robot whose leg joints swing "
                         "while it walks (not an RHex leg, which turns) should give --gait")
    logged = {"accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"}
    if joint_topic is not None:
        logged.add("leg_angle")
        if has_effort:
            logged |= {f"current_{i}" for i in range(len(joint_names))}
    sensors = [s for s in SENSOR_NAMES if s in logged]
    if joint_topic is not None and len(joint_names) < 6:
        notes.append(f"{len(joint_names)} leg joints: legs {len(joint_names)}-5 read 0 "
                     "(angles and currents)")
    metadata = {"source": "ros2", "course": "imported", "seed": 0, "bag": str(bag),
                "topics": topics, "joint_names": joint_names if joint_topic else [],
                "gait": gait, "effort": effort_info, "sensors": sensors,
                "frame_rate_hz": grid_hz, "stream_rates_hz": rates,
                **imported_metadata(int(grid[0]))}
    block = FrameBlock(t_ns=grid, leg_angle_rad=angles, motor_current_a=currents,
                       accel_mps2=accel, gyro_radps=gyro, battery_v=battery[:, 0],
                       battery_a=battery[:, 1])
    with new_file(out, command="import-ros2", replace=force) as tmp:
        with Recorder(tmp, metadata=metadata, flush_interval_s=5.0) as rec:
            for i in range(n):
                rec.write("/robot/sensors", sensors_msg(block.frame(i), gaits[i]))
        if rec.error:
            raise RecordingError(rec.error)
    unknown = sorted(set(found) - set(topics.values()))
    if unknown:
        notes.append(f"ignored topics: {', '.join(unknown)}")
    return ImportReport(frames=n, start_ns=int(grid[0]), end_ns=int(grid[-1]),
                        topics={t: len(msgs[t]) for t in topics.values()}, roles=topics,
                        gaits=list(dict.fromkeys(gaits)), notes=notes, effort=effort_info,
                        rate_hz=grid_hz)


def check_effort(effort: str, torque_constant_nm_per_a: float | None) -> dict[str, Any]:
    """ValueError (one line) unless ``effort`` and the torque constant go together."""
    if effort not in ("current", "torque"):
        raise ValueError(f"effort must be 'current' (A) or 'torque' (N m), got {effort!r}")
    k = torque_constant_nm_per_a
    if effort == "torque":
        if k is None:
            raise ValueError("effort 'torque' needs the torque constant (--torque-constant "
                             "NM_PER_A) to turn joint torques into motor currents")
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"the torque constant must be a finite number of N m per A "
                             f"> 0, got {k!r}")
        return {"effort": "torque", "torque_constant_nm_per_a": float(k)}
    if k is not None:
        raise ValueError(f"a torque constant ({k!r} N m/A) was given but effort is 'current' "
                         "(taken as amps): give --effort torque, or drop the constant")
    return {"effort": "current", "torque_constant_nm_per_a": None}
