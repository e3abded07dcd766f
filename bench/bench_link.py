"""The live robot link (issue 11 sec. 6): decoding + alignment per frame, command -> ack, and
robot publish -> frame out of the link, each beside a baseline measured in the same run.

- decode + align: the RobotSource callback path (the values read by ``backend.sources.cdr``,
  clock estimate, aligner, frame hand-out) for one 50 Hz frame's messages (2 Imu, 1
  JointState, a BatteryState every 50th frame); baseline: one rosbags JointState decode
  alone. Below it the reading alone, against rosbags decoding the same messages.
  ``--align-only`` runs just these rows (a few seconds, in this process). The numbers
  measured are in the README's performance table. What it took: the interpolation as
  straight-line code per stream (``backend.sources.align._kernels``), a JointState's angles
  and efforts one stream, its arrays one ``struct`` run, the frame built by slot stores.
- command -> ack: ``gaitwise robot-sim`` as its own process on loopback, a RobotSource
  commanding gaits and waiting for each ack (``ack_latency_ms``); baseline: a raw Zenoh
  ping-pong between two sessions of one process.
- publish -> frame: ``time.time_ns() - t_ns`` per frame out of the RobotSource, minus the
  run's smallest (robot-sim's clock epoch is taken before its start-up: a constant offset),
  so it is the delay above the fastest frame; baseline: raw Zenoh pub -> sub one way.
- publish -> /ws with 25 console clients (``bench_ws_clients``): robot-sim and a real
  ``gaitwise serve --source robot`` (recording on, viser and rerun off) as two processes,
  and a third with 25 websocket clients reading ``/ws?types=state,sensors`` plus a raw Zenoh
  subscriber on the robot's joint_states. A frame's time on /ws is the client's receipt
  (wall clock, one machine) minus the raw subscriber's receipt of the JointState that
  completes that frame (robot-sim publishes it last), i.e. above a raw Zenoh hop; the raw
  pub -> sub one way of the same run is the baseline, and their p99s added bound the
  publish -> /ws p99. The per-frame message on /ws is ``sensors`` (the state message goes
  out at 10 Hz and carries the newest of them). Lost: grid points the raw subscriber saw
  that a client did not get, per client. ``--minutes M`` (default 0.5): ``python -m bench
  link --minutes 10`` is the issue's 10-minute zero-loss run. ``--before TREE`` runs the same
  /ws leg first with the console of the code in TREE (``git archive main | tar -x -C TREE``;
  robot-sim and the clients stay this tree's), the named baseline of the same run; each /ws
  row says the load average (1 min) at its start and end and the hub's flushes a second.
- the hub alone (``bench_hub_deferral``, in this process, ``--hub-only`` for just it): a
  thread publishing like the runtime (``sensors`` at 50 Hz, the state with every 5th) to N
  clients of ``state,sensors`` (no sockets: what the hub hands each client's send, stamped),
  sensors publish -> send p50 / p99 and flushes a second, with 25 readers (the /ws leg's) and
  70 (issue 9's 40 readers + 30 stalled); baseline: main's policy in the same run, every raw
  message waiting for the state or 0.1 s (``Hub(raw_writes_per_s=1e-9)``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

from backend.api.hub import Hub
from backend.sources import cdr, rosmsg
from backend.sources.robot import RobotSource
from backend.sources.zenoh_link import open_session
from pipeline.frames import FRAME_PERIOD_NS

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 3000
N_COMMANDS = 200  # p99 then lies between the 2nd and 3rd worst, not at the worst alone
N_PINGS = 300


class _P:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _S:
    def __init__(self, data: bytes) -> None:
        self.payload = _P(data)


def _payloads(n: int, skew_ns: int = 0) -> list[list[tuple[str, bytes]]]:
    """``n`` frames' messages; ``skew_ns`` > 0 puts every stamp that far after the 50 Hz
    grid (the IMU another 1/3 of it), so each grid point is interpolated, not hit exactly,
    as on a robot whose clock is not the grid's."""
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
        t = t0 + k * FRAME_PERIOD_NS + skew_ns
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
                header=rosmsg.header(t - FRAME_PERIOD_NS + h + skew_ns // 3), orientation=q,
                orientation_covariance=cov, angular_velocity=vec(x=a[0], y=a[1], z=a[2]),
                angular_velocity_covariance=cov, linear_acceleration=vec(x=a[0], y=a[1], z=a[2]),
                linear_acceleration_covariance=cov))))
        msgs.append(("joint", rosmsg.encode(joint_cls(
            header=rosmsg.header(t), name=list(names), position=rng.normal(size=6),
            velocity=np.zeros(0), effort=rng.normal(size=6)))))
        out.append(msgs)
    return out


_TYPES = {"imu": rosmsg.IMU_TYPE, "joint": rosmsg.JOINT_TYPE, "bat": rosmsg.BATTERY_TYPE}


_VALUES = {"imu": cdr.imu_values, "joint": cdr.joint_values, "bat": cdr.battery_values}


def bench_decode(frames: list[list[tuple[str, bytes]]]) -> tuple[float, float]:
    """Decoding alone, per frame's messages: (median ns with the link's value readers
    (``cdr.imu_values`` ...: the values the frame needs, no message objects), median ns with
    rosbags alone), interleaved frame by frame."""
    fast = np.empty(len(frames), dtype=np.int64)
    ref = np.empty(len(frames), dtype=np.int64)
    for k, msgs in enumerate(frames):
        s0 = time.perf_counter_ns()
        for kind, data in msgs:
            _VALUES[kind](data)
        fast[k] = time.perf_counter_ns() - s0
        s0 = time.perf_counter_ns()
        for kind, data in msgs:
            rosmsg.decode_rosbags(data, _TYPES[kind])
        ref[k] = time.perf_counter_ns() - s0
    return float(np.median(fast)), float(np.median(ref))


def bench_decode_align(skew_ns: int = 0) -> tuple[float, float, float]:
    """(median ns per frame: link path, JointState decode by rosbags alone; p99 link path)."""
    frames = _payloads(N_FRAMES, skew_ns)
    clock_t = [0]
    src = RobotSource(clock=lambda: clock_t[0], queue_frames=N_FRAMES + 10)
    p = src.profile.topics
    cb = {"imu": src._callback(p.imu, rosmsg.IMU_TYPE, src._on_imu),
          "joint": src._callback(p.joint_states, rosmsg.JOINT_TYPE, src._on_joints),
          "bat": src._callback(p.battery, rosmsg.BATTERY_TYPE, src._on_battery)}
    per = np.empty(N_FRAMES, dtype=np.int64)
    base = np.empty(N_FRAMES, dtype=np.int64)
    # The stand-ins for Zenoh's samples made beforehand: their two Python objects a message
    # are the bench's, not the link's (Zenoh hands the callback a sample it made in Rust).
    samples = [[(cb[kind], _S(data)) for kind, data in msgs] for msgs in frames]
    for k, msgs in enumerate(frames):
        clock_t[0] = 10**18 + k * FRAME_PERIOD_NS + 1_000_000  # receipt 1 ms after the stamp
        todo = samples[k]
        s0 = time.perf_counter_ns()
        for call, sample in todo:
            call(sample)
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


N_CLIENTS = 25
HUB_S = 8.0  # per policy and client count


class _Sink:
    """A hub client's websocket without a socket: stamps what it is handed."""

    def __init__(self, lat: list[float]) -> None:
        self.lat, self.scope = lat, {}
        self.closed = asyncio.Event()

    async def send_text(self, text: str) -> None:
        if text.startswith('{"type":"sensors"'):
            self.lat.append((time.perf_counter_ns() - int(text[30:-2])) / 1e6)

    async def receive(self) -> dict[str, Any]:
        await self.closed.wait()
        return {"type": "websocket.disconnect"}

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.closed.set()


def bench_hub_deferral(n_clients: int, writes_per_s: float | None) -> tuple[float, float,
                                                                            float]:
    """(sensors publish -> send p50, p99 ms; flushes a second) for ``n_clients`` readers of
    ``state,sensors``; ``writes_per_s`` None: the hub's own policy."""
    lat: list[float] = []

    async def run() -> float:
        hub = Hub() if writes_per_s is None else Hub(raw_writes_per_s=writes_per_s)
        hub.attach(asyncio.get_running_loop())
        sinks = [_Sink(lat) for _ in range(n_clients)]
        tasks = [asyncio.create_task(hub.serve(w, types=frozenset({"state", "sensors"})))
                 for w in sinks]  # type: ignore[arg-type]
        while hub.client_count() < n_clients:
            await asyncio.sleep(0.01)
        stop = threading.Event()

        def publisher() -> None:
            nxt, k = time.perf_counter(), 0
            while not stop.is_set():
                hub.publish("sensors", '{"type":"sensors","data":{"t":'
                            f'{time.perf_counter_ns():019d}' + "}}")
                if k % 5 == 0:
                    hub.publish("state", '{"type":"state","data":{}}')
                k += 1
                nxt += FRAME_PERIOD_NS / 1e9
                time.sleep(max(0.0, nxt - time.perf_counter()))

        th = threading.Thread(target=publisher, daemon=True)
        f0, t0 = hub.flushes, time.monotonic()
        th.start()
        await asyncio.sleep(HUB_S)
        stop.set()
        th.join()
        rate = (hub.flushes - f0) / (time.monotonic() - t0)
        await asyncio.sleep(0.2)
        for w in sinks:
            await w.close()
        await asyncio.gather(*tasks)
        return rate

    rate = asyncio.run(run())
    a = np.asarray(lat)
    return float(np.median(a)), float(np.percentile(a, 99)), rate


def report_hub() -> None:
    print(f"-- the hub alone, in this process, {HUB_S:g} s each; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for n in (N_CLIENTS, 70):
        b50, b99, brate = bench_hub_deferral(n, 1e-9)
        o50, o99, orate = bench_hub_deferral(n, None)
        print(f"{f'hub: sensors publish -> send, {n} readers':<44} {o50:>9.1f} / {o99:>6.1f} ms "
              f"{'':>10} {'main policy ' + f'{b50:.1f} / {b99:.1f} ms':>32} "
              f"(p99 {o99 / b99:.2f}x; flushes/s {orate:.1f} vs {brate:.1f})")


def ws_clients(port: int, robot_port: int, seconds: float, settle_s: float) -> None:
    """Child: ``N_CLIENTS`` /ws readers and a raw Zenoh subscriber of joint_states for
    ``seconds`` (the first ``settle_s`` not counted); prints one JSON line: latencies (ms,
    every frame of every client), and per client the frames the raw subscriber saw that the
    client did not get."""
    from websockets.asyncio.client import connect

    raw: dict[int, int] = {}  # joint stamp (= grid time) -> raw receipt, wall ns
    session = open_session(connect=[f"tcp/127.0.0.1:{robot_port}"])

    def on_joint(sample: Any) -> None:
        got = cdr.joint_values(sample.payload.to_bytes())
        if got is not None:
            raw[got[0]] = time.time_ns()

    sub = session.declare_subscriber("joint_states", on_joint)
    seen: list[dict[int, int]] = [{} for _ in range(N_CLIENTS)]
    errors = [0]

    async def client(i: int, start: float, end: float) -> None:
        url = f"ws://127.0.0.1:{port}/ws?types=state,sensors"
        while time.monotonic() < end:
            try:
                async with connect(url, open_timeout=20, max_size=None) as ws:
                    while time.monotonic() < end:
                        try:
                            text = await asyncio.wait_for(ws.recv(), timeout=1.0)
                        except TimeoutError:
                            continue
                        now = time.time_ns()
                        if time.monotonic() >= start and isinstance(text, str) \
                                and text.startswith('{"type":"sensors"'):
                            seen[i][int(json.loads(text)["data"]["t_ns"])] = now
            except Exception:  # counted: a client that lost its connection reconnects
                errors[0] += 1
                await asyncio.sleep(0.2)

    async def run() -> None:
        t0 = time.monotonic()
        await asyncio.gather(*(client(i, t0 + settle_s, t0 + seconds)
                               for i in range(N_CLIENTS)))

    w0 = time.time_ns() + int(settle_s * 1e9)
    asyncio.run(run())
    sub.undeclare()
    session.close()
    # Count only what the raw subscriber saw well inside the window: a frame at the very end
    # may still be on its way to /ws when the clients stop.
    window = sorted(t for t, r in raw.items() if w0 + 1_000_000_000 <= r
                    <= w0 + int((seconds - settle_s - 1.0) * 1e9))
    lat: list[float] = []
    lost: list[int] = []
    for got in seen:
        missing = 0
        for t in window:
            r = got.get(t)
            if r is None:
                missing += 1
            else:
                lat.append((r - raw[t]) / 1e6)
        lost.append(missing)
    print(json.dumps({"latency_ms": lat, "lost": lost, "frames": len(window),
                      "client_errors": errors[0]}), flush=True)


def _wait_port(port: int, proc: subprocess.Popen[Any], timeout_s: float = 120.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"serve exited with {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"serve did not listen on {port} within {timeout_s} s")


def _stop(proc: subprocess.Popen[Any]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _ws_stats(port: int) -> dict[str, Any]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/health", timeout=30) as r:
        return dict(json.loads(r.read())["ws"])


def bench_ws_clients(minutes: float, root: Path = ROOT) -> dict[str, Any]:
    """robot-sim + serve --source robot (the code in ``root``) + the clients' process
    (``ws_clients``)."""
    robot_port, port = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    serve_env = {**os.environ, "PYTHONPATH": str(root)}
    robot = subprocess.Popen([sys.executable, "-m", "backend.cli", "robot-sim", "--listen",
                              f"tcp/127.0.0.1:{robot_port}", "--json"], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    with tempfile.TemporaryDirectory() as rec:
        try:
            assert robot.stdout is not None
            json.loads(robot.stdout.readline())
            serve = subprocess.Popen(
                [sys.executable, "-m", "backend.cli", "serve", "--source", "robot",
                 "--connect", f"tcp/127.0.0.1:{robot_port}", "--port", str(port),
                 "--no-viser", "--no-rerun", "--recordings-dir", rec, "--token", "bench"],
                cwd=root, env=serve_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                _wait_port(port, serve)
                settle = 5.0
                load0, ws0, t0 = os.getloadavg()[0], _ws_stats(port), time.monotonic()
                cpu0 = _cpu_s(serve.pid)
                code = (f"from bench.bench_link import ws_clients; ws_clients({port}, "
                        f"{robot_port}, {minutes * 60 + settle}, {settle})")
                out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                                     capture_output=True, text=True, check=True,
                                     timeout=minutes * 60 + 300)
                result = dict(json.loads(out.stdout.strip().splitlines()[-1]))
                ws1, t1, cpu1 = _ws_stats(port), time.monotonic(), _cpu_s(serve.pid)
                result["serve_cores"] = (cpu1 - cpu0) / (t1 - t0)
                result["load"] = (load0, os.getloadavg()[0])
                result["flushes_per_s"] = ((ws1.get("flushes", 0) - ws0.get("flushes", 0))
                                           / (t1 - t0))
                # Where lost frames went, by the console's own counters.
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/state",
                                            timeout=30) as r:
                    link = json.loads(r.read())["link"]
                result["console"] = {k: link[k] for k in ("dropped", "gap_frames",
                                                          "queue_dropped", "malformed")}
                return result
            finally:
                _stop(serve)
        finally:
            robot.kill()
            robot.wait(timeout=10)


def report_align() -> None:
    """The decode + align rows: stamps on the grid, off it, and the reading alone."""
    link_med, base_med, link_p99 = bench_decode_align()
    skew_med, skew_base, _ = bench_decode_align(skew_ns=7_300_000)
    dec_fast, dec_ref = bench_decode(_payloads(N_FRAMES))
    print(f"{'decode + align, per 50 Hz frame (median)':<44} {link_med / 1e3:>19.1f} µs "
          f"{'<= 100 µs':>10} {'JointState decode ' + f'{base_med / 1e3:.1f} µs':>32} "
          f"({link_med / base_med:.2f}x; p99 {link_p99 / 1e3:.0f} µs)")
    print(f"{'  the same, stamps off the grid (interpolated)':<44} "
          f"{skew_med / 1e3:>19.1f} µs {'<= 100 µs':>10} "
          f"{'JointState decode ' + f'{skew_base / 1e3:.1f} µs':>32} "
          f"({skew_med / skew_base:.2f}x)")
    print(f"{'  of it: reading the CDR values (median)':<44} {dec_fast / 1e3:>19.1f} µs "
          f"{'':>10} {'rosbags decode ' + f'{dec_ref / 1e3:.1f} µs':>32} "
          f"({dec_fast / dec_ref:.2f}x)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench link")
    ap.add_argument("--minutes", type=float, default=0.5,
                    help="length of the /ws run with 25 clients (10 for the issue's run)")
    ap.add_argument("--only-ws", action="store_true", help="only the /ws run")
    ap.add_argument("--hub-only", action="store_true", help="only the hub alone")
    ap.add_argument("--before", type=Path, default=None, metavar="TREE",
                    help="first the same /ws run on the console of the code in TREE "
                    "(`git archive main | tar -x -C TREE`): the baseline of this run")
    ap.add_argument("--align-only", action="store_true",
                    help="only decode + align (in this process, no Zenoh, a few seconds)")
    args = ap.parse_args(argv or [])
    print(f"{'what':<44} {'measured':>22} {'target':>10} {'baseline (same run)':>32}")
    if args.align_only:
        report_align()
        return
    report_hub()
    if args.hub_only:
        return
    one50, one99, rt50, rt99 = bench_raw_zenoh()
    if not args.only_ws:
        report_align()
        acks, delivery = bench_link_process()
        a, d = np.asarray(acks), np.asarray(delivery)
        a50, a99 = np.median(a), np.percentile(a, 99)
        # robot-sim's clock epoch is taken before its start-up, so stamp -> receipt holds a
        # constant offset: the latency shown is above the fastest frame of the run.
        d = d - d.min()
        print(f"{'command -> ack seen, p50 / p99':<44} {a50:>9.1f} / {a99:>6.1f} ms "
              f"{'<= 30 ms':>10} {'raw Zenoh round trip ' + f'{rt50:.2f} / {rt99:.2f} ms':>32} "
              f"(n={len(a)})")
        print(f"{'publish -> frame, above the fastest, p50/p99':<44} {np.median(d):>9.1f} / "
              f"{np.percentile(d, 99):>6.1f} ms {'':>10} "
              f"{'raw Zenoh one way ' + f'{one50:.2f} / {one99:.2f} ms':>32} (n={len(d)})")
    runs = [("before", args.before)] if args.before is not None else []
    for label, root in [*runs, ("this tree", ROOT)]:
        _report_ws(label, bench_ws_clients(args.minutes, root), args.minutes, one50, one99)


def _report_ws(label: str, ws: dict[str, Any], minutes: float, one50: float,
               one99: float) -> None:
    print(f"-- /ws leg, {label}: load average {ws['load'][0]:.1f} -> {ws['load'][1]:.1f} on "
          f"{os.cpu_count()} cores; hub flushes {ws['flushes_per_s']:.1f} / s; serve "
          f"process {ws['serve_cores']:.2f} cores busy")
    lat = np.asarray(ws["latency_ms"])
    w50, w99 = (np.median(lat), np.percentile(lat, 99)) if len(lat) else (np.nan, np.nan)
    print(f"{'raw sub -> /ws, 25 clients, p50 / p99':<44} {w50:>9.1f} / {w99:>6.1f} ms "
          f"{'<= 25 ms':>10} {'raw Zenoh one way ' + f'{one50:.2f} / {one99:.2f} ms':>32} "
          f"(bound publish -> /ws p99 {w99 + one99:.1f} ms; max {lat.max():.1f} ms; "
          f"n={len(lat)})")
    lost = ws["lost"]
    print(f"{'frames lost per client over ' + f'{minutes:g} min':<44} "
          f"{max(lost):>19d} max {'0':>10} {'':>32} ({ws['frames']} frames each, "
          f"{N_CLIENTS} clients, total lost {sum(lost)}, client reconnects "
          f"{ws['client_errors']}; the console's own count since its start: "
          f"{ws['console']})")


if __name__ == "__main__":
    main(sys.argv[1:])
