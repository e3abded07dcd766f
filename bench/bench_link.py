"""The live robot link (issue 11 sec. 6): decoding + alignment per frame, command -> ack, and
robot publish -> frame out of the link, each beside a baseline measured in the same run.

- decode + align: the RobotSource callback path (CDR decode by ``backend.sources.cdr``,
  clock estimate, aligner, frame hand-out) for one 50 Hz frame's messages (2 Imu, 1
  JointState, a BatteryState every 50th frame); baseline: one rosbags JointState decode
  alone. Below it the decoding alone, against rosbags decoding the same messages.
- command -> ack: ``gaitwise robot-sim`` as its own process on loopback, a RobotSource
  commanding gaits and waiting for each ack (``ack_latency_ms``); baseline: a raw Zenoh
  ping-pong between two sessions of one process.
- publish -> frame: ``time.time_ns() - t_ns`` per frame out of the RobotSource, minus the
  run's smallest (robot-sim's clock epoch is taken before its start-up: a constant offset),
  so it is the delay above the fastest frame; baseline: raw Zenoh pub -> sub one way. Not
  measured here: the /ws leg with 25 console clients.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from backend.sources import rosmsg
from backend.sources.robot import RobotSource
from backend.sources.zenoh_link import open_session
from pipeline.frames import FRAME_PERIOD_NS

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 3000
N_COMMANDS = 60
N_PINGS = 300


class _P:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _S:
    def __init__(self, data: bytes) -> None:
        self.payload = _P(data)


def _payloads(n: int) -> list[list[tuple[str, bytes]]]:
    names = RobotSource().profile.joints.names
    q = rosmsg.msg_class("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0)
    vec = rosmsg.msg_class("geometry_msgs/msg/Vector3")
    imu_cls, joint_cls = rosmsg.msg_class(rosmsg.IMU_TYPE), rosmsg.msg_class(rosmsg.JOINT_TYPE)
    bat_cls = rosmsg.msg_class(rosmsg.BATTERY_TYPE)
    cov = np.zeros(9)
    rng = np.random.default_rng(0)
    out = []
    t0 = 10**18 // FRAME_PERIOD_NS * FRAME_PERIOD_NS
    for k in range(n):
        msgs = []
        t = t0 + k * FRAME_PERIOD_NS
        if k % 50 == 0:
            msgs.append(("bat", rosmsg.encode(bat_cls(
                header=rosmsg.header(t), voltage=24.0, temperature=0.0, current=-2.0,
                charge=0.0, capacity=0.0, design_capacity=0.0, percentage=0.5,
                power_supply_status=2, power_supply_health=1, power_supply_technology=0,
                present=True, cell_voltage=np.zeros(0, dtype=np.float32),
                cell_temperature=np.zeros(0, dtype=np.float32), location="",
                serial_number=""))))
        for h in (FRAME_PERIOD_NS // 2, FRAME_PERIOD_NS):
            a = rng.normal(size=3)
            msgs.append(("imu", rosmsg.encode(imu_cls(
                header=rosmsg.header(t - FRAME_PERIOD_NS + h), orientation=q,
                orientation_covariance=cov, angular_velocity=vec(x=a[0], y=a[1], z=a[2]),
                angular_velocity_covariance=cov, linear_acceleration=vec(x=a[0], y=a[1], z=a[2]),
                linear_acceleration_covariance=cov))))
        msgs.append(("joint", rosmsg.encode(joint_cls(
            header=rosmsg.header(t), name=list(names), position=rng.normal(size=6),
            velocity=np.zeros(0), effort=rng.normal(size=6)))))
        out.append(msgs)
    return out


_TYPES = {"imu": rosmsg.IMU_TYPE, "joint": rosmsg.JOINT_TYPE, "bat": rosmsg.BATTERY_TYPE}


def bench_decode(frames: list[list[tuple[str, bytes]]]) -> tuple[float, float]:
    """Decoding alone, per frame's messages: (median ns with ``rosmsg.decode`` (the fast CDR
    reader), median ns with rosbags alone), interleaved frame by frame."""
    fast = np.empty(len(frames), dtype=np.int64)
    ref = np.empty(len(frames), dtype=np.int64)
    for k, msgs in enumerate(frames):
        s0 = time.perf_counter_ns()
        for kind, data in msgs:
            rosmsg.decode(data, _TYPES[kind])
        fast[k] = time.perf_counter_ns() - s0
        s0 = time.perf_counter_ns()
        for kind, data in msgs:
            rosmsg.decode_rosbags(data, _TYPES[kind])
        ref[k] = time.perf_counter_ns() - s0
    return float(np.median(fast)), float(np.median(ref))


def bench_decode_align() -> tuple[float, float, float]:
    """(median ns per frame: link path, JointState decode by rosbags alone; p99 link path)."""
    frames = _payloads(N_FRAMES)
    clock_t = [0]
    src = RobotSource(clock=lambda: clock_t[0], queue_frames=N_FRAMES + 10)
    p = src.profile.topics
    cb = {"imu": src._callback(p.imu, rosmsg.IMU_TYPE, src._on_imu),
          "joint": src._callback(p.joint_states, rosmsg.JOINT_TYPE, src._on_joints),
          "bat": src._callback(p.battery, rosmsg.BATTERY_TYPE, src._on_battery)}
    per = np.empty(N_FRAMES, dtype=np.int64)
    base = np.empty(N_FRAMES, dtype=np.int64)
    for k, msgs in enumerate(frames):
        clock_t[0] = 10**18 + k * FRAME_PERIOD_NS + 1_000_000  # receipt 1 ms after the stamp
        s0 = time.perf_counter_ns()
        for kind, data in msgs:
            cb[kind](_S(data))
        per[k] = time.perf_counter_ns() - s0
        joint = msgs[-1][1]
        s0 = time.perf_counter_ns()
        rosmsg.decode_rosbags(joint, rosmsg.JOINT_TYPE)
        base[k] = time.perf_counter_ns() - s0
    assert sum(src.malformed.values()) == 0, src.malformed
    assert src._frames.qsize() >= N_FRAMES - 60, src._frames.qsize()  # frames came out
    return float(np.median(per)), float(np.median(base)), float(np.percentile(per, 99))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bench_raw_zenoh() -> tuple[float, float, float, float]:
    """Raw Zenoh on loopback, two sessions of one process: (one-way p50, p99, round trip
    p50, p99) in ms."""
    port = _free_port()
    a = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    b = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    try:
        got: list[int] = []
        back = threading.Event()
        pong = a.declare_publisher("bench/pong")
        b_pub = b.declare_publisher("bench/ping")

        def on_ping(s: Any) -> None:
            got.append(time.perf_counter_ns() - int.from_bytes(s.payload.to_bytes(), "little"))
            pong.put(b"x")

        sub_a = a.declare_subscriber("bench/ping", on_ping)
        sub_b = b.declare_subscriber("bench/pong", lambda s: back.set())
        time.sleep(0.5)  # the sessions find each other (a benchmark, not a test)
        rtt = []
        for _ in range(N_PINGS):
            back.clear()
            t0 = time.perf_counter_ns()
            b_pub.put(t0.to_bytes(8, "little"))
            if back.wait(2.0):
                rtt.append(time.perf_counter_ns() - t0)
            time.sleep(0.005)
        sub_a.undeclare()
        sub_b.undeclare()
    finally:
        b.close()
        a.close()
    one, rt = np.asarray(got) / 1e6, np.asarray(rtt) / 1e6
    return (float(np.median(one)), float(np.percentile(one, 99)), float(np.median(rt)),
            float(np.percentile(rt, 99)))


def bench_link_process() -> tuple[list[float], list[float]]:
    """robot-sim as a process: (command -> ack latencies ms, publish -> frame latencies ms)."""
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "backend.cli", "robot-sim", "--listen",
                             f"tcp/127.0.0.1:{port}", "--json"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        json.loads(proc.stdout.readline())
        acks: list[float] = []
        delivery: list[float] = []
        with RobotSource(connect=[f"tcp/127.0.0.1:{port}"]) as src:
            stop = threading.Event()

            def consume() -> None:
                for s in src:
                    delivery.append((time.time_ns() - int(s.frame.t_ns)) / 1e6)
                    if stop.is_set():
                        return

            th = threading.Thread(target=consume, daemon=True)
            th.start()
            end = time.monotonic() + 30
            while not src.link_up and time.monotonic() < end:
                time.sleep(0.01)
            time.sleep(1.0)  # past the link's first second
            delivery.clear()
            for i in range(N_COMMANDS):
                src.command_gait("B" if i % 2 else "C")
                seq = src.command_seq
                end = time.monotonic() + 5
                while time.monotonic() < end:
                    info = src.link_info().command
                    if info.acked_seq >= seq:
                        if info.ack_latency_ms is not None:
                            acks.append(info.ack_latency_ms)
                        break
                    time.sleep(0.001)
                time.sleep(0.05)
            stop.set()
        return acks, delivery
    finally:
        proc.kill()
        proc.wait(timeout=10)


def main() -> None:
    link_med, base_med, link_p99 = bench_decode_align()
    dec_fast, dec_ref = bench_decode(_payloads(N_FRAMES))
    one50, one99, rt50, rt99 = bench_raw_zenoh()
    acks, delivery = bench_link_process()
    a, d = np.asarray(acks), np.asarray(delivery)
    print(f"{'what':<44} {'measured':>22} {'target':>10} {'baseline (same run)':>32}")
    print(f"{'decode + align, per 50 Hz frame (median)':<44} {link_med / 1e3:>19.1f} µs "
          f"{'<= 100 µs':>10} {'JointState decode ' + f'{base_med / 1e3:.1f} µs':>32} "
          f"({link_med / base_med:.1f}x; p99 {link_p99 / 1e3:.0f} µs)")
    print(f"{'  of it: CDR decode of the frame (median)':<44} {dec_fast / 1e3:>19.1f} µs "
          f"{'':>10} {'rosbags decode ' + f'{dec_ref / 1e3:.1f} µs':>32} "
          f"({dec_fast / dec_ref:.2f}x)")
    a50, a99 = np.median(a), np.percentile(a, 99)
    # robot-sim's clock epoch is taken before its start-up, so stamp -> receipt holds a
    # constant offset: the latency shown is above the fastest frame of the run.
    d = d - d.min()
    print(f"{'command -> ack seen, p50 / p99':<44} {a50:>9.1f} / {a99:>6.1f} ms "
          f"{'<= 30 ms':>10} {'raw Zenoh round trip ' + f'{rt50:.2f} / {rt99:.2f} ms':>32} "
          f"(n={len(a)})")
    print(f"{'publish -> frame, above the fastest, p50/p99':<44} {np.median(d):>9.1f} / "
          f"{np.percentile(d, 99):>6.1f} ms {'<= 25 ms*':>10} "
          f"{'raw Zenoh one way ' + f'{one50:.2f} / {one99:.2f} ms':>32} (n={len(d)})")
    print("* the issue's 25 ms is robot publish -> console state on /ws with 25 clients; "
          "the /ws leg is not measured here")


if __name__ == "__main__":
    main()
