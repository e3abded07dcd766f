"""/ws back-pressure under hostile clients (issue 9 §2), against a baseline in the same run.

The real console (``gaitwise serve``'s code path: uvicorn on 127.0.0.1, the paced simulator,
the pipeline if a model is cached, recording on, viser and rerun off) runs in a child process.
Measured:

1. ``GET /api/v1/health`` latency p50 / p99 / max, probed every 100 ms by another child
   process (so the probe shares no interpreter with the clients), while 100 clients hammer
   /ws for ``LOAD_S`` seconds: 40 readers of ``?types=all``, 30 stalled (a raw socket that
   does the handshake and never reads, with a small receive buffer; re-opened when the
   server drops it), 20 reconnecting in a loop, 10 sending garbage (binary, invalid JSON,
   unknown type, oversized). Baseline: the same probe on the same server with 0 clients,
   before and after the load.
2. How long a stalled client's queue stays full before the server drops it (the hub's own
   ``full_to_drop_ms``), how many were dropped, and what the readers received meanwhile.

Target: health p99 <= 100 ms; a stalled client dropped within 1 s of its queue filling.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import http.client
import json
import os
import random
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

N_READERS, N_STALLED, N_RECONNECT, N_GARBAGE = 40, 30, 20, 10
LOAD_S = float(os.environ.get("BENCH_WS_LOAD_S", "25"))
BASE_S = 8.0
PROBE_PERIOD_S = 0.1
ROOT = Path(__file__).resolve().parents[1]
TCP_ESTABLISHED = 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _p(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


# -- child processes ------------------------------------------------------------------------

def serve_console(port: int, recordings: str) -> None:
    """Child: the console started the way ``gaitwise serve`` starts it."""
    from backend.commands.serve import serve
    from backend.core.settings import Settings

    settings = Settings(host="127.0.0.1", port=port, token="bench", viser=False, rerun=False,
                        record=True, recordings_dir=Path(recordings))
    serve(settings, announce=False)


def probe_health(port: int, seconds: float) -> None:
    """Child: GET /api/v1/health every PROBE_PERIOD_S for ``seconds``; prints the latencies
    (ms) as one JSON list. A request that fails counts as its time to fail."""
    out: list[float] = []
    end = time.monotonic() + seconds
    nxt = time.monotonic()
    while time.monotonic() < end:
        t0 = time.perf_counter()
        try:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
            conn.request("GET", "/api/v1/health")
            conn.getresponse().read()
            conn.close()
        except OSError:
            pass
        out.append((time.perf_counter() - t0) * 1e3)
        nxt += PROBE_PERIOD_S
        time.sleep(max(0.0, nxt - time.monotonic()))
    print(json.dumps(out), flush=True)


def _spawn(code: str, *, stdout: int = subprocess.DEVNULL, stderr: Any = subprocess.DEVNULL,
           root: Path = ROOT) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.Popen([sys.executable, "-c", code], cwd=root, env=env,
                            stdout=stdout, stderr=stderr)


def _wait_port(port: int, proc: subprocess.Popen[bytes], log: Path,
               timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {log.read_text()[-2000:]}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"server on port {port} did not start within {timeout_s} s")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _probe(port: int, seconds: float) -> subprocess.Popen[bytes]:
    return _spawn(f"from bench.bench_ws import probe_health; probe_health({port}, {seconds})",
                  stdout=subprocess.PIPE)


def _probe_result(proc: subprocess.Popen[bytes]) -> list[float]:
    out, _ = proc.communicate(timeout=120)
    return [float(x) for x in json.loads(out.decode().strip().splitlines()[-1])]


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _health(port: int) -> dict[str, Any]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    conn.request("GET", "/api/v1/health")
    data = json.loads(conn.getresponse().read())
    conn.close()
    return data


# -- clients ----------------------------------------------------------------------------------

def _raw_handshake(port: int, *, rcvbuf: int | None = 4096) -> socket.socket:
    """A WebSocket that completed its handshake (nothing past it read): for a client that
    never reads, with a small receive buffer."""
    s = socket.socket()
    if rcvbuf is not None:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(10)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws?types=all HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
               f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(1)  # byte by byte: read nothing past the handshake
        if not chunk:
            raise ConnectionError("closed during the handshake")
        head += chunk
    if b" 101 " not in head.split(b"\r\n", 1)[0]:
        raise ConnectionError(head.split(b"\r\n", 1)[0].decode())
    return s


def tcp_established(s: socket.socket) -> bool:
    """The TCP state of ``s`` (Linux TCP_INFO): still ESTABLISHED, i.e. not closed by the
    peer? Needs no read, so a client that never reads can tell it was dropped."""
    info = s.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 8)
    return bool(struct.unpack("B", info[:1])[0] == TCP_ESTABLISHED)


class Load:
    """Some of the 100 clients, in one process (``run_clients``)."""

    def __init__(self, port: int, seconds: float, counts: dict[str, int], seed: int) -> None:
        self.port, self.seconds, self.counts, self.seed = port, seconds, counts, seed
        self.url = f"ws://127.0.0.1:{port}/ws"
        self.end = 0.0
        self.read = [0] * counts["readers"]
        self.reader_errors = 0
        self.stalled_dropped = 0  # seen by the stalled clients: their socket was closed
        self.reconnects = 0
        self.garbage_sent = 0
        self.garbage_closed: dict[str, int] = {}

    async def reader(self, i: int) -> None:
        """Reads everything, as fast as it comes, without decoding it: the readers' CPU in
        this process must not be what limits them (or what starves the server)."""
        loop = asyncio.get_running_loop()
        while time.monotonic() < self.end:
            try:
                s = await loop.run_in_executor(None, lambda: _raw_handshake(self.port,
                                                                            rcvbuf=None))
            except OSError:
                self.reader_errors += 1
                await asyncio.sleep(0.2)
                continue
            s.setblocking(False)
            try:
                while time.monotonic() < self.end:
                    try:
                        data = await asyncio.wait_for(loop.sock_recv(s, 1 << 16), 1.0)
                    except TimeoutError:
                        continue
                    if not data:
                        raise ConnectionError("closed by the server")
                    self.read[i] += len(data)
            except OSError:
                self.reader_errors += 1
            finally:
                s.close()

    async def stalled(self) -> None:
        loop = asyncio.get_running_loop()
        while time.monotonic() < self.end:
            try:
                s = await loop.run_in_executor(None, _raw_handshake, self.port)
            except OSError:
                await asyncio.sleep(0.2)
                continue
            try:
                while time.monotonic() < self.end:
                    await asyncio.sleep(0.1)
                    if not tcp_established(s):
                        self.stalled_dropped += 1
                        break
            finally:
                s.close()

    async def reconnecting(self) -> None:
        from websockets.asyncio.client import connect

        while time.monotonic() < self.end:
            try:
                async with connect(self.url, open_timeout=10) as ws:
                    for _ in range(3):
                        await asyncio.wait_for(ws.recv(), timeout=5.0)
                self.reconnects += 1
            except Exception:
                await asyncio.sleep(0.1)

    async def garbage(self, rng: random.Random) -> None:
        from websockets.asyncio.client import connect

        frames: list[str | bytes] = [bytes(rng.getrandbits(8) for _ in range(64)),
                                     "{not json", '{"type": "launch_missiles"}', "[1, 2",
                                     "x" * 300_000]
        while time.monotonic() < self.end:
            try:
                async with connect(self.url + "?types=state", max_size=None,
                                   open_timeout=10) as ws:
                    while time.monotonic() < self.end:
                        await ws.send(rng.choice(frames))
                        self.garbage_sent += 1
                        await asyncio.sleep(0.1)
            except Exception as exc:
                code = str(getattr(getattr(exc, "rcvd", None), "code", "none"))
                self.garbage_closed[code] = self.garbage_closed.get(code, 0) + 1
                await asyncio.sleep(0.1)

    async def run(self) -> None:
        self.end = time.monotonic() + self.seconds
        rng = random.Random(self.seed)
        c = self.counts
        tasks = [*(self.reader(i) for i in range(c["readers"])),
                 *(self.stalled() for _ in range(c["stalled"])),
                 *(self.reconnecting() for _ in range(c["reconnecting"])),
                 *(self.garbage(random.Random(rng.random())) for _ in range(c["garbage"]))]
        await asyncio.gather(*tasks)

    def result(self) -> dict[str, Any]:
        return {"read": self.read, "reader_errors": self.reader_errors,
                "cpu_s": time.process_time(),
                "stalled_dropped": self.stalled_dropped, "reconnects": self.reconnects,
                "garbage_sent": self.garbage_sent, "garbage_closed": self.garbage_closed}


def run_clients(port: int, seconds: float, counts: dict[str, int], seed: int) -> None:
    """Child: run ``counts`` clients for ``seconds``; prints the results as one JSON line."""
    load = Load(port, seconds, counts, seed)
    asyncio.run(load.run())
    print(json.dumps(load.result()), flush=True)


def _clients(port: int, seconds: float) -> list[subprocess.Popen[bytes]]:
    """The 100 clients in three processes: two of readers, one of all the others."""
    half = N_READERS // 2
    groups = [{"readers": half, "stalled": 0, "reconnecting": 0, "garbage": 0},
              {"readers": N_READERS - half, "stalled": 0, "reconnecting": 0, "garbage": 0},
              {"readers": 0, "stalled": N_STALLED, "reconnecting": N_RECONNECT,
               "garbage": N_GARBAGE}]
    return [_spawn(f"from bench.bench_ws import run_clients; "
                   f"run_clients({port}, {seconds}, {g!r}, {i})", stdout=subprocess.PIPE)
            for i, g in enumerate(groups)]


def _merge(procs: list[subprocess.Popen[bytes]]) -> dict[str, Any]:
    total: dict[str, Any] = {"read": [], "reader_errors": 0, "stalled_dropped": 0, "cpu_s": 0.0,
                             "reconnects": 0, "garbage_sent": 0, "garbage_closed": {}}
    for proc in procs:
        out, _ = proc.communicate(timeout=120)
        r = json.loads(out.decode().strip().splitlines()[-1])
        total["read"] += r["read"]
        for k in ("reader_errors", "stalled_dropped", "reconnects", "garbage_sent", "cpu_s"):
            total[k] += r[k]
        for code, n in r["garbage_closed"].items():
            total["garbage_closed"][code] = total["garbage_closed"].get(code, 0) + n
    return total


def measure(root: Path = ROOT) -> dict[str, Any]:
    """One run: the console of the code in ``root`` (this tree, or ``--before TREE``) under
    the 100 clients, and the 0-client baseline before and after, on the same server."""
    with tempfile.TemporaryDirectory() as rec_dir:
        port = _free_port()
        # The server's log goes to a file: a pipe nobody reads would block it once full.
        log = Path(rec_dir) / "server.log"
        with log.open("wb") as log_file:
            proc = _spawn(f"from bench.bench_ws import serve_console; "
                          f"serve_console({port}, {rec_dir!r})", stderr=log_file, root=root)
        try:
            _wait_port(port, proc, log)
            time.sleep(2.0)  # first frames, pipeline warm-up
            _health(port)  # the first request imports what health needs: not measured
            load_avg = os.getloadavg()[0]
            cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
            base = _probe_result(_probe(port, BASE_S))
            cpu1, t1 = _cpu_s(proc.pid), time.monotonic()
            before = _health(port)
            probe = _probe(port, LOAD_S)
            load = _merge(_clients(port, LOAD_S))
            loaded = _probe_result(probe)
            cpu2, t2 = _cpu_s(proc.pid), time.monotonic()
            health = _health(port)
            # The baseline again after the load: the machine's load moves (other work), so
            # the baseline brackets the loaded run.
            base += _probe_result(_probe(port, BASE_S))
            load_avg = max(load_avg, os.getloadavg()[0])
        finally:
            _stop(proc)
        lines = log.read_text(errors="replace").splitlines()
    return {"health": health, "before": before, "base": base, "loaded": loaded, "load": load,
            "lines": lines, "load_avg": load_avg, "cpu": (cpu0, t0, cpu1, t1, cpu2, t2)}


def report(r: dict[str, Any], label: str = "ours") -> None:
    health, before, base, loaded, load, lines = (r[k] for k in (
        "health", "before", "base", "loaded", "load", "lines"))
    load_avg = r["load_avg"]
    cpu0, t0, cpu1, t1, cpu2, t2 = r["cpu"]
    ws = health["ws"]
    pipeline = "pipeline on" if health.get("pipeline") else "pipeline OFF (no model)"
    print(f"console: {health['source']} ({pipeline}); {N_READERS} readers (types=all), "
          f"{N_STALLED} stalled, {N_RECONNECT} reconnecting, {N_GARBAGE} garbage; {LOAD_S:.0f} s"
          f" under load, baseline 2 x {BASE_S:.0f} s with 0 clients (before and after); "
          f"machine load average "
          f"{load_avg:.1f} on {os.cpu_count()} cores")
    print(f"{'measure':44s} {label:>10s} {'baseline':>10s} {'ratio':>7s} {'target':>10s}")
    for name, q, target in (("health p50 (ms)", 0.5, ""), ("health p99 (ms)", 0.99, "<= 100"),
                            ("health max (ms)", 1.0, "")):
        ours, b = _p(loaded, q), _p(base, q)
        print(f"{name:44s} {ours:10.1f} {b:10.1f} {ours / b:7.1f} {target:>10s}")
    cpu_base, cpu_load = (cpu1 - cpu0) / (t1 - t0), (cpu2 - cpu1) / (t2 - t1)
    print(f"{'server CPU (cores busy)':44s} {cpu_load:10.2f} {cpu_base:10.2f} "
          f"{cpu_load / cpu_base:7.1f}")
    print(f"{'client processes CPU (cores busy)':44s} {load['cpu_s'] / LOAD_S:10.2f}")
    full = ws.get("full_to_drop_ms") or {}
    print(f"{'stalled: queue full -> dropped p50/max (ms)':44s} "
          f"{full.get('p50', float('nan')):10.0f} {full.get('max', float('nan')):10.0f} "
          f"{'':>7s} {'<= 1000':>10s}")
    print(f"{'stalled clients dropped (server / seen)':44s} {ws.get('slow_dropped', 0):10d} "
          f"{load['stalled_dropped']:10d}")
    rates = sorted(n / LOAD_S / 1e3 for n in load['read'])
    print(f"{'reader kB/s (min / median)':44s} {rates[0]:10.1f} {_p(rates, 0.5):10.1f}")
    published = (ws["published"] - before["ws"]["published"]) / LOAD_S
    print(f"{'messages published / s (all types)':44s} {published:10.1f}")
    if "flushes" in ws:  # not counted before the lazy flush
        flushes = (ws["flushes"] - before["ws"]["flushes"]) / LOAD_S
        print(f"{'flushes / s (one write per client each)':44s} {flushes:10.1f}")
    if "raw_delay_ms" in ws:  # the flush policy at the end of the load (not before c-ws)
        print(f"{'raw-stream readers / their max wait (ms)':44s} {ws['raw_clients']:10d} "
              f"{ws['raw_delay_ms']:10.1f}")
    print(f"{'messages dropped from client queues':44s} "
          f"{ws['dropped'] - before['ws']['dropped']:10d}")
    print(f"{'reader connection errors':44s} {load['reader_errors']:10d}")
    print(f"{'reconnect cycles / garbage frames sent':44s} {load['reconnects']:10d} "
          f"{load['garbage_sent']:10d}")
    print(f"{'garbage clients closed, by close code':44s} {json.dumps(load['garbage_closed'])}")
    print(f"{'bad client frames counted / log lines':44s} {ws.get('bad_frames', 0):10d} "
          f"{len(lines):10d}")
    print(f"{'tracebacks in the server log':44s} "
          f"{sum('Traceback' in line for line in lines):10d}")
    print(f"{'missed packet deadlines / frames':44s} {health['loop']['deadline_misses']:10d} "
          f"{health['loop']['frames']:10d}")
    common: dict[str, int] = {}
    for line in lines:
        key = line[:70]
        common[key] = common.get(key, 0) + 1
    for key, n in sorted(common.items(), key=lambda kv: -kv[1])[:4]:
        print(f"  server log x{n}: {key}")
    print("baseline: the same health probe on the same server with 0 /ws clients, before and"
          " after the load")


def capability_checks() -> None:
    """``isinstance(source, Linked)``-style checks the runtime makes several times a frame,
    holding the GIL the event loop waits for: cached per class (``sources/base.py``) against
    typing's own check (baseline) on the same objects, in this process."""
    import timeit

    from backend.sources import base
    from backend.sources.sim import SimSource

    src = SimSource("thesis-trials", "speed_0.4", seed=1, duration_s=2.0)
    caps = (base.Haltable, base.Pausable, base.Seekable, base.Linked)
    plain = type(base.Pausable).__mro__[1].__instancecheck__  # typing's, uncached
    n = 2000
    ours = timeit.timeit(lambda: [isinstance(src, c) for c in caps], number=n) / n / 4 * 1e6
    theirs = timeit.timeit(lambda: [plain(c, src) for c in caps], number=n) / n / 4 * 1e6
    print(f"{'capability isinstance per check (us)':44s} {ours:10.2f} {theirs:10.2f} "
          f"{ours / theirs:7.3f}   (baseline: typing's check)")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench ws")
    p.add_argument("--before", type=Path, default=None, metavar="TREE",
                   help="also run the same load on the console of the code in TREE (e.g. "
                   "`git archive COMMIT | tar -x -C TREE`), in this run: a baseline row set")
    p.add_argument("--runs", type=int, default=1, help="runs of each (alternating)")
    a = p.parse_args(argv or [])
    for i in range(a.runs):
        if a.before is not None:
            print(f"-- run {i + 1}: baseline code {a.before}")
            report(measure(a.before), label="before")
        print(f"-- run {i + 1}: this tree")
        report(measure())
    capability_checks()


if __name__ == "__main__":
    main()
