"""``gaitwise import-ros2 BAG -o OUT``: a ROS 2 MCAP bag as a gaitwise recording."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pipeline.gaits import LEG_NAMES

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "import-ros2",
        help="convert a ROS 2 MCAP bag (Imu, JointState, BatteryState) to a recording",
        description="Read a ROS 2 bag in MCAP format (no ROS install needed) and write a "
        "gaitwise recording with /robot/sensors: sensor_msgs/msg/Imu "
        "(linear_acceleration, angular_velocity), sensor_msgs/msg/JointState (position = leg "
        "angles, effort = motor currents; up to six legs by joint name; none for an IMU-only "
        "robot) and sensor_msgs/msg/BatteryState (voltage, current; ROS's negative discharge "
        "current becomes positive battery_a). Streams with different rates and timestamps are "
        "interpolated onto one grid at the IMU's rate, 50-500 Hz (leg angles unwrapped "
        "first; --rate sets it). Each topic is found by its message type "
        "when the bag has one topic of that type; name it with --imu-topic, --joint-topic or "
        "--battery-topic when it has several. BAG is read only; OUT is never BAG and an "
        "existing OUT is replaced only with --force.",
    )
    p.add_argument("bag", metavar="BAG",
                   help="ROS 2 bag: a .mcap file or the folder `ros2 bag record -s mcap` wrote")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="recording to write")
    p.add_argument("--force", action="store_true",
                   help="replace OUT if it exists (never the bag itself)")
    p.add_argument("--imu-topic", default="auto",
                   help="sensor_msgs/msg/Imu topic (default auto: the bag's one Imu topic)")
    p.add_argument("--joint-topic", default="auto",
                   help="sensor_msgs/msg/JointState topic (default auto: the one of that "
                   "type); 'none' to import the IMU alone (a wheeled or IMU-only robot: leg "
                   "angles and currents 0)")
    p.add_argument("--battery-topic", default="auto",
                   help="sensor_msgs/msg/BatteryState topic (default auto: the one of that "
                   "type, or none; 'none' to import without battery)")
    p.add_argument("--joint-names", default=None, metavar="a,b,c,d,e,f",
                   help="the leg joints, one per leg, in leg order left_front, left_middle, "
                   "left_rear, right_front, right_middle, right_rear; fewer than six fill the "
                   "first legs, e.g. a quadruped's four hips (default: the robot profile's, "
                   "else those names)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="the frames' grid rate (default: the IMU's own, 50-500 Hz; a lower "
                   "rate folds the IMU's vibration above half of it onto lower frequencies)")
    p.add_argument("--effort", choices=("current", "torque"), default=None,
                   help="what JointState effort holds: motor current in A, or joint torque "
                   "in N m (most robots; needs --torque-constant). Default: the robot "
                   "profile's joints.effort, else current")
    p.add_argument("--torque-constant", type=float, default=None, metavar="NM_PER_A",
                   help="motor torque constant k_t (N m per A): current = torque / k_t "
                   "(default: the robot profile's joints.torque_constant_nm_per_a)")
    p.add_argument("--robot-profile", default=None, metavar="FILE",
                   help="robot profile TOML, the live link's format (see README): its "
                   "joints.names, joints.effort, joints.torque_constant_nm_per_a and "
                   "battery.discharge_positive are used unless a flag says otherwise")
    p.add_argument("--gait", default="auto",
                   help="gait walked: 'auto' (estimated from the legs' turning rate per 2 s) "
                   "or a catalogue name, e.g. A")
    p.add_argument("--battery-discharge-positive", action="store_true",
                   help="the bag reports discharge current as positive (not the ROS sign)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def effort_options(args: argparse.Namespace) -> dict[str, Any]:
    """Joint names, effort kind, torque constant and battery sign from the flags, then the
    robot profile (``--robot-profile``), then the defaults; ``source`` says where the effort
    kind came from."""
    profile = None
    if args.robot_profile is not None:
        from backend.sources.robot_profile import load_profile

        profile = load_profile(args.robot_profile)
    where = f"robot profile {args.robot_profile}"
    names = ([n.strip() for n in args.joint_names.split(",") if n.strip()]
             if args.joint_names is not None
             else list(profile.joints.names) if profile is not None else list(LEG_NAMES))
    effort, source = args.effort, "--effort"
    if effort is None:
        effort, source = (profile.joints.effort, where) if profile else ("current", "default")
    k = args.torque_constant
    if k is None and profile is not None and effort == "torque":
        k = profile.joints.torque_constant_nm_per_a or None
        source += "" if args.effort is None else f"; torque constant from {where}"
    elif k is not None and args.effort is None and profile is None:
        effort, source = "torque", "--torque-constant"  # a constant only means torque
    discharge = args.battery_discharge_positive or bool(
        profile is not None and profile.battery.discharge_positive)
    return {"joint_names": names, "effort": effort, "torque_constant_nm_per_a": k,
            "battery_discharge_positive": discharge, "source": source}


def describe_effort(effort: dict[str, Any], source: str) -> str:
    if effort["effort"] == "torque":
        return (f"JointState effort read as joint torque (N m) and divided by the torque "
                f"constant {effort['torque_constant_nm_per_a']:g} N m/A to give motor "
                f"current (A) (from {source})")
    hint = ("; if your robot reports torque, give --effort torque --torque-constant K"
            if source == "default" else "")
    return f"JointState effort taken as motor current (A) (from {source}){hint}"


def run(args: argparse.Namespace) -> int:
    from backend.sources.ros2 import import_ros2

    opts = effort_options(args)
    source = opts.pop("source")
    battery = None if args.battery_topic.lower() in ("", "none") else args.battery_topic
    joints = None if args.joint_topic.lower() in ("", "none") else args.joint_topic
    report = import_ros2(args.bag, args.output, imu_topic=args.imu_topic,
                         joint_topic=joints, battery_topic=battery,
                         gait=args.gait, force=args.force, rate_hz=args.rate, **opts)
    effort = {**report.effort, "from": source,
              "description": describe_effort(report.effort, source)}
    if args.json:
        print(json.dumps({"output": args.output, "frames": report.frames,
                          "start_ns": report.start_ns, "end_ns": report.end_ns,
                          "rate_hz": report.rate_hz,
                          "topics": report.topics, "roles": report.roles, "gaits": report.gaits,
                          "effort": effort, "notes": report.notes}, indent=2))
        return 0
    span = (report.end_ns - report.start_ns) / 1e9
    print(f"wrote {report.frames} frames ({report.rate_hz:g} Hz, {span:.2f} s) to "
          f"{args.output}")
    for topic, n in report.topics.items():
        print(f"  {topic}: {n} messages")
    print(f"  gaits: {', '.join(report.gaits)}")
    print(f"  effort: {effort['description']}")
    for note in report.notes:
        print(f"  note: {note}")
    return 0
