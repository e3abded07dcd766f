"""Console backend under load (issue 5 §7), each against a bare baseline measured in this run.

1. 50 Hz state to 25 WebSocket clients (the default /ws stream a console gets: state and
   every event):
   p99 latency from the state being built (``StateMsg.wall_ns``) to the client's receive,
   and the runtime's missed packet deadlines (frames handled more than one frame period after
   they arrived: ``/api/v1/health`` ``loop``). Baseline: a bare ``websockets`` server
   broadcasting a timestamped message at 50 Hz to 25 clients.
2. Command round trip: REST ``POST /control/override`` until the new gait is seen in a /ws
   state, p99. Baseline: a bare ``websockets`` echo round trip.

The servers (ours: the real app on the paced simulator with the pipeline if a model is
available; viser and rerun off) run in child processes so the clients here do not share their
interpreter. Targets: state p99 <= 50 ms with 0 missed deadlines; command p99 <= 20 ms.

3. The browser console in headless Chromium (1024x768, the tablet layout) on the real app at
   the default 20 Hz state (issue 12), with the plots on, against the same page with the
   plots off (``?plots=0``) in the same run:
   - state message -> DOM updated: from the /ws ``onmessage`` of a state (an init script wraps
     the handler ws.js sets) to the end of its handling (every view's DOM writes are
     synchronous; the plots only mark themselves dirty); p99 target <= 16 ms. Beside it:
     onmessage -> the next frame's rAF callbacks done (the plots redraw there) and -> after
     that frame (a MessageChannel task queued in rAF: the frame painted, approximately), and
     the server's ``wall_ns`` -> DOM updated (includes waiting behind a plot redraw).
   - first usable state: navigation start (``performance.timeOrigin``) -> the header shows
     the first state's gait, on a warm server (one page opened and closed first); target
     <= 3 s. Beside it: -> /ws live.

``python -m bench console --browser-only`` runs part 3 alone; ``--no-browser`` skips it.
"""

from __future__ import annotations

import asyncio
import http.client
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

N_CLIENTS = 25
STATE_HZ = 50.0
MEASURE_S = 10.0
N_COMMANDS = 150
ROOT = Path(__file__).resolve().parents[1]
TOKEN = "bench-token"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _p(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


# -- child processes ------------------------------------------------------------------------

def serve_console(port: int, recordings: str, state_hz: float = STATE_HZ) -> None:
    """Child: the real console on the paced simulator (pipeline if a model is available),
    started the way ``gaitwise serve`` starts it."""
    from backend.commands.serve import serve
    from backend.core.settings import Settings

    settings = Settings(host="127.0.0.1", port=port, token=TOKEN, viser=False, rerun=False,
                        record=True, recordings_dir=Path(recordings), state_rate_hz=state_hz)
    serve(settings, announce=False)


def serve_baseline(port: int) -> None:
    """Child: a bare websockets server; broadcasts at 50 Hz to /bcast, echoes on /echo."""
    from websockets.asyncio.server import broadcast, serve

    clients: set[Any] = set()

    async def handler(ws: Any) -> None:
        if ws.request.path == "/echo":
            async for msg in ws:
                await ws.send(msg)
            return
        clients.add(ws)
        try:
            await ws.wait_closed()
        finally:
            clients.discard(ws)

    async def main() -> None:
        async with serve(handler, "127.0.0.1", port):
            period = 1.0 / STATE_HZ
            nxt = time.monotonic()
            while True:
                nxt += period
                await asyncio.sleep(max(0.0, nxt - time.monotonic()))
                # A payload about the size of a StateMsg.
                broadcast(clients, json.dumps({"type": "state", "data": {
                    "wall_ns": time.time_ns(), "pad": "x" * 700}}))

    asyncio.run(main())


def _spawn(code: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_port(port: int, proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {proc.stderr.read().decode()[-2000:]}")  # type: ignore[union-attr]
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"server on port {port} did not start within {timeout_s} s")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()  # SIGTERM: uvicorn shuts down, the lifespan finishes the recording
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


# -- clients ----------------------------------------------------------------------------------

async def _state_latencies(url: str, seconds: float, n: int = N_CLIENTS) -> dict[str, Any]:
    from websockets.asyncio.client import connect

    lat_ms: list[float] = []
    counts = [0] * n
    gaps: list[int] = []

    async def client(i: int) -> None:
        async with connect(url, max_size=None) as ws:
            end = time.monotonic() + seconds
            last_seq = None
            while time.monotonic() < end:
                try:
                    text = await asyncio.wait_for(ws.recv(), timeout=1.0)
                except TimeoutError:
                    continue
                now = time.time_ns()
                if '"type":"state"' not in text[:20] and '"type": "state"' not in text[:20]:
                    continue
                data = json.loads(text)["data"]
                lat_ms.append((now - data["wall_ns"]) / 1e6)
                counts[i] += 1
                seq = data.get("seq")
                if seq is not None and last_seq is not None and seq > last_seq + 1:
                    gaps.append(seq - last_seq - 1)  # states this client never got
                last_seq = seq

    await asyncio.gather(*(client(i) for i in range(n)))
    return {"lat_ms": lat_ms, "per_client_hz": [c / seconds for c in counts],
            "missed_states": sum(gaps)}


def _post(conn: http.client.HTTPConnection, path: str, body: dict[str, Any],
          headers: dict[str, str]) -> dict[str, Any]:
    conn.request("POST", path, body=json.dumps(body),
                 headers={**headers, "Content-Type": "application/json"})
    resp = conn.getresponse()
    data = json.loads(resp.read())
    if resp.status != 200:
        raise RuntimeError(f"{path}: {resp.status} {data}")
    return data


async def _command_round_trips(port: int, n: int) -> list[float]:
    from websockets.asyncio.client import connect

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    lease = _post(conn, "/api/v1/control/lease", {"operator": "bench"}, auth)
    headers = {**auth, "X-Lease-Id": lease["result"]["lease_id"]}
    loop = asyncio.get_running_loop()
    out: list[float] = []
    async with connect(f"ws://127.0.0.1:{port}/ws?types=state") as ws:
        for i in range(n):
            gait = "B" if i % 2 == 0 else "C"
            t0 = time.perf_counter()
            post = loop.run_in_executor(None, _post, conn, "/api/v1/control/override",
                                        {"gait": gait, "reason": "bench"}, headers)
            while True:
                data = json.loads(await ws.recv())["data"]
                if data["gait"] == gait and data["control"] == "override":
                    out.append((time.perf_counter() - t0) * 1e3)
                    break
            await post
            await asyncio.sleep(0.03)
    conn.close()
    return out


async def _echo_round_trips(port: int, n: int) -> list[float]:
    from websockets.asyncio.client import connect

    out: list[float] = []
    async with connect(f"ws://127.0.0.1:{port}/echo") as ws:
        for i in range(n):
            t0 = time.perf_counter()
            await ws.send(json.dumps({"gait": "B", "i": i}))
            await ws.recv()
            out.append((time.perf_counter() - t0) * 1e3)
            await asyncio.sleep(0.03)
    return out


def _health(port: int) -> dict[str, Any]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", "/api/v1/health")
    data = json.loads(conn.getresponse().read())
    conn.close()
    return data


def main(argv: list[str] | None = None) -> None:
    args = set(argv or [])
    if "--browser-only" not in args:
        backend_main()
    if "--no-browser" not in args:
        browser_main()


def backend_main() -> None:
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as rec_dir:
        port = _free_port()
        proc = _spawn(f"from bench.bench_console import serve_console; "
                      f"serve_console({port}, {rec_dir!r})")
        try:
            _wait_port(port, proc)
            time.sleep(2.0)  # let the loop settle (first frames, pipeline warm-up)
            before = _health(port)["loop"]
            ours = asyncio.run(_state_latencies(f"ws://127.0.0.1:{port}/ws", MEASURE_S))
            health = _health(port)
            cmd = asyncio.run(_command_round_trips(port, N_COMMANDS))
            after = _health(port)
        finally:
            _stop(proc)
    bport = _free_port()
    bproc = _spawn(f"from bench.bench_console import serve_baseline; serve_baseline({bport})")
    try:
        _wait_port(bport, bproc)
        base = asyncio.run(_state_latencies(f"ws://127.0.0.1:{bport}/bcast", MEASURE_S))
        echo = asyncio.run(_echo_round_trips(bport, N_COMMANDS))
    finally:
        _stop(bproc)

    loop = health["loop"]
    misses = after["loop"]["deadline_misses"] - before["deadline_misses"]
    results = {
        "state_p50_ms": _p(ours["lat_ms"], 0.5), "state_p99_ms": _p(ours["lat_ms"], 0.99),
        "base_p50_ms": _p(base["lat_ms"], 0.5), "base_p99_ms": _p(base["lat_ms"], 0.99),
        "cmd_p50_ms": _p(cmd, 0.5), "cmd_p99_ms": _p(cmd, 0.99),
        "echo_p50_ms": _p(echo, 0.5), "echo_p99_ms": _p(echo, 0.99),
    }
    pipeline = "pipeline on" if health.get("pipeline") else "pipeline OFF (no model)"
    print(f"console: {health['source']} ({pipeline}), {N_CLIENTS} clients x (state + events), "
          f"state {STATE_HZ:.0f} Hz, {MEASURE_S:.0f} s; frames handled {after['loop']['frames']}")
    print(f"{'measure':44s} {'ours':>10s} {'baseline':>10s} {'ratio':>7s} {'target':>10s}")
    rows = [
        ("state -> client p50 (ms)", results["state_p50_ms"], results["base_p50_ms"], ""),
        ("state -> client p99 (ms)", results["state_p99_ms"], results["base_p99_ms"], "<= 50"),
        ("REST command -> state on /ws p50 (ms)", results["cmd_p50_ms"],
         results["echo_p50_ms"], ""),
        ("REST command -> state on /ws p99 (ms)", results["cmd_p99_ms"],
         results["echo_p99_ms"], "<= 20"),
    ]
    for name, ours_v, base_v, target in rows:
        print(f"{name:44s} {ours_v:10.2f} {base_v:10.2f} {ours_v / base_v:7.1f} {target:>10s}")
    hz = ours["per_client_hz"]
    print(f"{'state rate per client (Hz, min..max)':44s} {min(hz):5.1f}..{max(hz):4.1f}"
          f" {min(base['per_client_hz']):5.1f}..{max(base['per_client_hz']):4.1f}")
    print(f"{'states a client missed (seq gaps)':44s} {ours['missed_states']:10d}")
    print(f"{'missed packet deadlines (frames > 20 ms)':44s} {misses:10d} {'':>10s} "
          f"{'':>7s} {'0':>10s}")
    print(f"{'frame handling p99 / max (ms)':44s} {loop['p99_frame_latency_ms'] or 0:10.2f} "
          f"{loop['max_frame_latency_ms']:10.2f}")
    print(f"{'ws messages dropped (slow clients)':44s} {after['ws']['dropped']:10d}")
    print("baselines: bare websockets broadcast (state) and bare websockets echo (command)")


# -- 3. the browser console --------------------------------------------------------------------

BROWSER_STATE_HZ = 20.0  # the default (Settings.state_rate_hz): what a console gets
BROWSER_MEASURE_S = 10.0  # per round and variant
BROWSER_ROUNDS = 3  # variants interleaved round by round: machine load hits both alike
BROWSER_SETTLE_S = 3.0
N_OPENS = 8
CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run"]

# Runs before the console's modules: times each state's handling and the first state shown.
_PAGE_HOOKS = r"""
(() => {
  const B = window.__bench = { dom: [], raf: [], paint: [], server: [], first: null, live: null };
  const STATE = /^\{"type": ?"state"/, WALL = /"wall_ns": ?(\d+)/;
  const desc = Object.getOwnPropertyDescriptor(WebSocket.prototype, "onmessage");
  Object.defineProperty(WebSocket.prototype, "onmessage", {
    configurable: true,
    get() { return desc.get.call(this); },
    set(fn) {
      desc.set.call(this, fn && function (ev) {
        const t0 = performance.now();
        const out = fn.call(this, ev);
        if (typeof ev.data === "string" && STATE.test(ev.data)) {
          const t1 = performance.now();
          B.dom.push(t1 - t0);
          const w = WALL.exec(ev.data);
          if (w) B.server.push(performance.timeOrigin + t1 - Number(w[1]) / 1e6);
          requestAnimationFrame(() => {
            // Registered after the handler: runs after the plots' rAF redraw of this frame.
            B.raf.push(performance.now() - t0);
            const ch = new MessageChannel();
            ch.port1.onmessage = () => B.paint.push(performance.now() - t0);
            ch.port2.postMessage(0);
          });
        }
        return out;
      });
    },
  });
  const mo = new MutationObserver(() => {
    const gait = document.getElementById("strip-gait"), conn = document.getElementById("conn");
    const shown = gait && gait.textContent && gait.textContent !== "?";
    if (B.first === null && shown) B.first = performance.now();
    if (B.live === null && conn && /^live/.test(conn.textContent || "")) B.live = performance.now();
    if (B.first !== null && B.live !== null) mo.disconnect();
  });
  mo.observe(document, { subtree: true, childList: true, characterData: true });
})();
"""


def _page_latencies(context: Any, url: str) -> dict[str, list[float]]:
    page = context.new_page()
    try:
        page.goto(url, wait_until="domcontentloaded")
        page.wait_for_function("() => window.__bench.live !== null", timeout=30_000)
        time.sleep(BROWSER_SETTLE_S)  # not a check: let history and the first plots settle
        page.evaluate("() => { const B = window.__bench; B.dom.length = B.raf.length = "
                      "B.paint.length = B.server.length = 0; "
                      "if (window.__plotsBench) window.__plotsBench.length = 0; }")
        time.sleep(BROWSER_MEASURE_S)
        out: dict[str, list[float]] = page.evaluate(
            "() => ({...window.__bench, plots: window.__plotsBench || []})")
        return out
    finally:
        page.close()


def _first_state(context: Any, url: str) -> tuple[float, float]:
    page = context.new_page()
    try:
        page.goto(url, wait_until="domcontentloaded")
        page.wait_for_function(
            "() => window.__bench.first !== null && window.__bench.live !== null",
            timeout=30_000)
        first, live = page.evaluate("() => [window.__bench.first, window.__bench.live]")
        return float(first), float(live)
    finally:
        page.close()


def browser_main() -> None:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as rec_dir, tempfile.TemporaryDirectory() as profile:
        port = _free_port()
        proc = _spawn(f"from bench.bench_console import serve_console; "
                      f"serve_console({port}, {rec_dir!r}, {BROWSER_STATE_HZ})")
        try:
            _wait_port(port, proc)
            base = f"http://127.0.0.1:{port}/?bench=1"
            variants = {"plots on": base, "plots off (baseline)": base + "&plots=0"}
            with sync_playwright() as p:
                context = p.chromium.launch_persistent_context(
                    profile, executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS,
                    viewport={"width": 1024, "height": 768})
                context.add_init_script(_PAGE_HOOKS)
                try:
                    _first_state(context, base)  # warm: server caches, the browser's cache
                    firsts: dict[str, list[tuple[float, float]]] = {k: [] for k in variants}
                    for _ in range(N_OPENS):  # interleaved: drift hits both alike
                        for name, url in variants.items():
                            firsts[name].append(_first_state(context, url))
                    lat: dict[str, dict[str, list[float]]] = {
                        k: {"dom": [], "raf": [], "paint": [], "server": [], "plots": []}
                        for k in variants}
                    for _ in range(BROWSER_ROUNDS):
                        for name, url in variants.items():
                            got = _page_latencies(context, url)
                            for key, values in lat[name].items():
                                values.extend(got[key])
                finally:
                    context.close()
        finally:
            _stop(proc)

    on, off = "plots on", "plots off (baseline)"
    print(f"\nbrowser console: headless chromium 1024x768, state {BROWSER_STATE_HZ:.0f} Hz, "
          f"{BROWSER_ROUNDS} x {BROWSER_MEASURE_S:.0f} s per variant, "
          f"{N_OPENS} page opens per variant; "
          f"states timed: {len(lat[on]['dom'])} / {len(lat[off]['dom'])}")
    print(f"{'measure':44s} {'plots on':>10s} {'baseline':>10s} {'ratio':>7s} {'target':>10s}")

    def row(label: str, a: float, b: float, target: str = "") -> None:
        ratio = a / b if b else float("nan")
        print(f"{label:44s} {a:10.2f} {b:10.2f} {ratio:7.1f} {target:>10s}")

    for key, label, target in (("dom", "state onmessage -> DOM updated", "<= 16"),
                               ("raf", "state onmessage -> next frame's rAF done", ""),
                               ("paint", "state onmessage -> after that frame", ""),
                               ("server", "server wall_ns -> DOM updated", "")):
        row(f"{label} p50 (ms)", _p(lat[on][key], 0.5), _p(lat[off][key], 0.5))
        row(f"{label} p99 (ms)", _p(lat[on][key], 0.99), _p(lat[off][key], 0.99), target)
    first_on = [f for f, _ in firsts[on]]
    first_off = [f for f, _ in firsts[off]]
    row("first state shown p50 (ms from navigation)", _p(first_on, 0.5), _p(first_off, 0.5))
    row("first state shown max (ms from navigation)", max(first_on), max(first_off), "<= 3000")
    row("/ws live max (ms from navigation)", max(v for _, v in firsts[on]),
        max(v for _, v in firsts[off]))
    redraws = lat[on]["plots"]
    if redraws:
        print(f"{'plots redraw (4 charts) p50 / p99 / max (ms)':44s} {_p(redraws, 0.5):10.2f} "
              f"{_p(redraws, 0.99):10.2f} {max(redraws):7.2f}   ({len(redraws)} redraws, "
              f"{len(redraws) / (BROWSER_ROUNDS * BROWSER_MEASURE_S):.1f} Hz)")
    print("baseline: the same page with the plots off (?plots=0), same server, same run")
