"""``gaitwise robot-sim``: the simulator as a robot process on the far end of the live link."""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, zenoh, rosbags...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "robot-sim", help="the simulated robot as its own process, over Zenoh (ROS 2 CDR)",
        description="Run the calibrated simulator as a robot: it publishes sensor_msgs Imu, "
        "JointState and BatteryState at their native rates with its own clock, listens for "
        "gaitwise GaitCommand messages, reports GaitStatus and applies the dead-man rule, on "
        "Zenoh keys as zenoh-bridge-ros2dds maps them. Then run `gaitwise serve --source "
        "robot` in another terminal. Listens on tcp/127.0.0.1:7447 unless told otherwise.")
    p.add_argument("--course", default="beach", help="course (beach, thesis-trials, ...)")
    p.add_argument("--seed", type=int, default=0, help="simulator seed")
    p.add_argument("--gait", default="A", help="initial gait")
    p.add_argument("--leg-type", choices=("rhex", "ninja"), default="rhex")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447; "
                   "tcp/0.0.0.0:7447 opens it to the network)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to instead (repeatable)")
    p.add_argument("--robot-profile", default=None, metavar="FILE",
                   help="robot profile TOML (topics, rates, dead-man; default: Aqua/RHex)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh config file (json5: access control, TLS)")
    p.add_argument("--clock-offset-s", type=float, default=0.0,
                   help="the robot clock's offset from this machine's wall clock, s")
    p.add_argument("--drift-ppm", type=float, default=0.0,
                   help="the robot clock runs this many parts per million fast (negative: slow)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="drop each outgoing message with probability P (simulated WiFi)")
    p.add_argument("--delay-ms", type=float, default=0.0, metavar="D",
                   help="deliver each outgoing message D ms late (simulated WiFi)")
    p.add_argument("--pause-after", type=float, default=None, metavar="S",
                   help="cut the link (both ways) after S seconds (simulates a link cut)")
    p.add_argument("--pause-for", type=float, default=None, metavar="S",
                   help="restore the link after S seconds of cut (default: never)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds of simulated time")
    p.add_argument("--json", action="store_true",
                   help="print one JSON line when ready (robot clock epoch t0_ns, endpoints)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from backend.sources.robot_profile import load_profile
    from backend.sources.robot_sim import RobotSim

    robot = RobotSim(course=args.course, seed=args.seed, gait=args.gait,
                     leg_type=args.leg_type, profile=load_profile(args.robot_profile),
                     listen=args.listen or (), connect=args.connect or (),
                     zenoh_config=args.zenoh_config, offset_s=args.clock_offset_s,
                     drift_ppm=args.drift_ppm, loss=args.loss, delay_ms=args.delay_ms,
                     pause_after_s=args.pause_after, pause_for_s=args.pause_for,
                     duration_s=args.duration)

    def _stop(_sig: int, _frame: Any) -> None:
        robot.stop()

    signal.signal(signal.SIGTERM, _stop)
    if not args.json:
        where = ", ".join(robot.listen and [f"listening on {e}" for e in robot.listen]
                          or [f"connecting to {e}" for e in robot.connect])
        print(f"gaitwise robot-sim: {args.course} seed {args.seed}, {where}; "
              "Ctrl-C stops it", file=sys.stderr, flush=True)
    try:
        frames = robot.run(announce=args.json)
    except KeyboardInterrupt:
        frames = robot.frames
    if not args.json:
        print(f"gaitwise robot-sim: stopped after {frames} frames", file=sys.stderr)
    return 0
