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
        "gaitwise recording with /robot/sensors at 50 Hz: sensor_msgs/msg/Imu "
        "(linear_acceleration, angular_velocity), sensor_msgs/msg/JointState (position = leg "
        "angles, effort = motor currents; six legs by joint name) and sensor_msgs/msg/"
        "BatteryState (voltage, current; ROS's negative discharge current becomes positive "
        "battery_a). Streams with different rates and timestamps are interpolated onto one "
        "50 Hz grid (leg angles unwrapped first). Each topic is found by its message type "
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
                   help="sensor_msgs/msg/JointState topic (default auto: the one of that type)")
    p.add_argument("--battery-topic", default="auto",
                   help="sensor_msgs/msg/BatteryState topic (default auto: the one of that "
                   "type, or none; 'none' to import without battery)")
    p.add_argument("--joint-names", default=",".join(LEG_NAMES), metavar="a,b,c,d,e,f",
                   help="the six leg joints in leg order left_front, left_middle, left_rear, "
                   "right_front, right_middle, right_rear (default: those names)")
    p.add_argument("--gait", default="auto",
                   help="gait walked: 'auto' (estimated from the legs' turning rate per 2 s) "
                   "or a catalogue name, e.g. A")
    p.add_argument("--battery-discharge-positive", action="store_true",
                   help="the bag reports discharge current as positive (not the ROS sign)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from backend.sources.ros2 import import_ros2

    names = [n.strip() for n in args.joint_names.split(",") if n.strip()]
    battery = None if args.battery_topic.lower() in ("", "none") else args.battery_topic
    report = import_ros2(args.bag, args.output, imu_topic=args.imu_topic,
                         joint_topic=args.joint_topic, battery_topic=battery,
                         joint_names=names, gait=args.gait,
                         battery_discharge_positive=args.battery_discharge_positive,
                         force=args.force)
    if args.json:
        print(json.dumps({"output": args.output, "frames": report.frames,
                          "start_ns": report.start_ns, "end_ns": report.end_ns,
                          "topics": report.topics, "roles": report.roles, "gaits": report.gaits,
                          "notes": report.notes}, indent=2))
        return 0
    span = (report.end_ns - report.start_ns) / 1e9
    print(f"wrote {report.frames} frames (50 Hz, {span:.2f} s) to {args.output}")
    for topic, n in report.topics.items():
        print(f"  {topic}: {n} messages")
    print(f"  gaits: {', '.join(report.gaits)}")
    for note in report.notes:
        print(f"  note: {note}")
    return 0
