"""Memory soak (issue 9 §2): RSS of an idle console (no clients at all) over time.

The real ``serve`` (paced simulator, pipeline, recording) runs in child processes, each with
nothing connected; this samples their resident set size (``VmRSS``) every few seconds, drops
a warm-up, and reports the growth over the rest (last sample minus first after warm-up, and
the least-squares slope in MB/min). Rows:

- ``console + viser + rerun``: what ``gaitwise serve`` runs (the rerun binary's own RSS is
  shown apart: its proxy buffers up to ``--server-memory-limit`` for late viewers, by design);
- ``console + viser``, ``console + rerun``, ``console (no viser, no rerun)``: which part grows;
- baseline ``idle interpreter``: a child that imports the same app and sleeps — the growth a
  process that does nothing shows on this machine (allocator, page cache noise).

Each row gives the growth over the whole measured span (last sample minus first) and its
slope, and the same over the last ``--tail`` minutes (20 by default): what a bounded buffer
still filling early on cannot hide, a leak shows there as well. The load average at start and
end is printed with the table (the machine is shared; numbers from a loaded run are noisier).

Warm-up (2 min by default, counted from frames flowing): start-up allocations, the loop's
latency window (3000 frames: 60 s) and the first viser/rerun messages. It need not cover the
``/api/v1/history`` ring's 600 s any more: that ring allocates all its memory up front
(``backend/live/history.py``), and the recorder's chunk index lives in a scratch file
(``backend/recording/writer.py``), the two growers found with ``--trace``.

Target: <= 5 MB over 30 minutes after warm-up (``python -m bench soak --minutes 30``). The
default run is short (3 minutes) so ``make bench`` stays usable; ``--modes neither`` (or
``viser``, ``rerun``, ``both``; comma-separated) runs only those rows, always with the
baseline. ``--trace`` also runs the no-viz console under tracemalloc (started once frames
flow) and prints the source lines whose allocations grew most between the end of warm-up and
the end (how the growers were found).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_S = 5.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- child processes ------------------------------------------------------------------------

def child_console(recordings: str, viser: bool, rerun: bool, port: int, trace_out: str = "",
                  warmup_s: float = 0.0) -> None:
    """Child: ``serve`` as the command runs it, no clients; optional tracemalloc report
    (first snapshot ``warmup_s`` after frames flow, then one compared to it every 30 s)."""
    import threading
    import tracemalloc

    from backend.commands.serve import serve
    from backend.core.settings import Settings

    if trace_out:
        def snapshots() -> None:
            _wait_ready(port, None, 3600.0)
            # Started here, not at import: tracing the start-up (a model trained on first
            # use) would slow it many times over and trace nothing of the soak.
            tracemalloc.start(8)
            time.sleep(warmup_s)
            first = tracemalloc.take_snapshot()
            while True:
                time.sleep(30.0)
                now = tracemalloc.take_snapshot()
                stats = now.compare_to(first, "traceback")[:8]
                lines = []
                for st in stats:
                    lines.append(f"{st.size_diff / 1e6:+.3f} MB {st.count_diff:+d} blocks")
                    lines.extend("    " + str(f) for f in st.traceback.format()[-8:])
                Path(trace_out).write_text("\n".join(lines) + "\n")

        threading.Thread(target=snapshots, daemon=True).start()
    settings = Settings(host="127.0.0.1", port=port, viser_port=0, rerun_port=0,
                        rerun_web_port=0, token="soak", viser=viser, rerun=rerun, record=True,
                        recordings_dir=Path(recordings))
    serve(settings, announce=False)


def child_idle(port: int) -> None:
    """Baseline child: the same imports, no loop; answers ``frames > 0`` once imported."""
    import http.server
    import json

    import backend.api.app  # noqa: F401

    class Ready(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = json.dumps({"frames": 1}).encode()
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    http.server.HTTPServer(("127.0.0.1", port), Ready).serve_forever()


def _wait_ready(port: int, proc: subprocess.Popen[bytes] | None, timeout_s: float) -> None:
    """Until ``/api/v1/health`` on ``port`` says frames flow (bounded)."""
    import json
    import urllib.request

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"child exited with {proc.returncode} before it was ready")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/health",
                                        timeout=2) as r:
                if json.load(r).get("frames", 0) > 0:
                    return
        except OSError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"child on port {port} not ready within {timeout_s} s")


def _spawn(code: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` in MB (``/proc/PID/status`` VmRSS), None if gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def children_of(pid: int) -> list[int]:
    """Children of ``pid``, whichever of its threads forked them."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out += [int(p) for p in task.read_text().split()]
        except OSError:
            continue
    return out


def slope_mb_per_min(ts: list[float], ys: list[float]) -> float:
    n = len(ts)
    if n < 2:
        return float("nan")
    mt, my = sum(ts) / n, sum(ys) / n
    den = sum((t - mt) ** 2 for t in ts)
    num = sum((t - mt) * (y - my) for t, y in zip(ts, ys, strict=True))
    return 60.0 * num / den if den else 0.0


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


MODES = {
    "both": ("console + viser + rerun", "child_console({tmp!r}, True, True, {port})"),
    "viser": ("console + viser", "child_console({tmp!r}, True, False, {port})"),
    "rerun": ("console + rerun", "child_console({tmp!r}, False, True, {port})"),
    "neither": ("console (no viser, no rerun)", "child_console({tmp!r}, False, False, {port})"),
}
BOTH = MODES["both"][0]


def tail_points(pts: list[tuple[float, float]], tail_min: float) -> list[tuple[float, float]]:
    """The samples of the last ``tail_min`` minutes of ``pts`` ((seconds, MB), in order)."""
    if not pts:
        return []
    since = pts[-1][0] - tail_min * 60.0
    return [p for p in pts if p[0] >= since]


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def run(minutes: float, warmup_min: float, trace: bool, *, modes: list[str] | None = None,
        tail_min: float = 20.0) -> None:
    tmp = tempfile.mkdtemp(prefix="gaitwise-soak-")
    trace_out = str(Path(tmp) / "tracemalloc.txt")
    calls = dict(MODES[m] for m in (modes or list(MODES)))
    calls["baseline: idle interpreter"] = "child_idle({port})"
    if trace:
        calls["no-viz console, tracemalloc"] = (
            "child_console({tmp!r}, False, False, {port}, {trace_out!r}, {warm})")
    ports = {name: _free_port() for name in calls}
    procs = {name: _spawn("from bench.bench_soak import child_console, child_idle; " + call.format(
        tmp=tmp, port=ports[name], trace_out=trace_out, warm=warmup_min * 60.0))
        for name, call in calls.items()}
    samples: dict[str, list[tuple[float, float]]] = {n: [] for n in calls}
    rerun_rss: list[float] = []
    try:
        # Warm-up counts from the moment each one is ready (frames flowing), not from spawn:
        # on a loaded machine the imports alone can take most of a minute.
        ready_at = {}
        for name, proc in procs.items():
            _wait_ready(ports[name], proc, 600.0)
            ready_at[name] = time.monotonic()
        t0 = max(ready_at.values()) + warmup_min * 60.0
        load_start = ""
        end = t0 + minutes * 60.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= t0 and not load_start:
                load_start = _load()
            for name, proc in procs.items():
                if proc.poll() is not None:
                    raise RuntimeError(f"{name}: exited with {proc.returncode}")
                rss = rss_mb(proc.pid)
                if rss is not None and now >= t0:
                    samples[name].append((now - t0, rss))
            kids = children_of(procs[BOTH].pid) if BOTH in procs else []
            if kids and now >= t0:
                rerun_rss.append(sum(rss_mb(k) or 0.0 for k in kids))
            time.sleep(SAMPLE_S)
        load_end = _load()
    finally:
        for proc in procs.values():
            _stop(proc)
    tail = min(tail_min, minutes)
    print(f"RSS over {minutes:g} min after {warmup_min:g} min warm-up (from frames flowing), "
          f"no clients, sampled every {SAMPLE_S:g} s; load average (1/5/15 min) "
          f"{load_start} at start, {load_end} at end:")
    print(f"{'process':30s} {'after warm-up':>13s} {'end':>8s} {'growth':>9s} {'slope':>13s} "
          f"{f'last {tail:g} min':>10s} {'its slope':>13s}")
    base = None
    for name, pts in samples.items():
        last = tail_points(pts, tail)
        if len(pts) < 2 or len(last) < 2:
            print(f"{name:30s} (too few samples)")
            continue
        ts, ys = [t for t, _ in pts], [y for _, y in pts]
        growth, slope = ys[-1] - ys[0], slope_mb_per_min(ts, ys)
        t_growth = last[-1][1] - last[0][1]
        t_slope = slope_mb_per_min([t for t, _ in last], [y for _, y in last])
        if name.startswith("baseline"):
            base = slope
        print(f"{name:30s} {ys[0]:10.1f} MB {ys[-1]:5.1f} MB {growth:+6.2f} MB "
              f"{slope:+7.3f} MB/min {t_growth:+7.2f} MB {t_slope:+7.3f} MB/min")
    if base is not None:
        print(f"(baseline slope {base:+.3f} MB/min; target: growth <= 5 MB over 30 min)")
    if rerun_rss:
        print(f"rerun binary (child of the first): {rerun_rss[0]:.1f} -> {rerun_rss[-1]:.1f} MB "
              "(its proxy keeps up to 256 MB for late viewers)")
    if trace and Path(trace_out).is_file():
        print("\ntracemalloc, biggest growth since warm-up (no-viz console):")
        print(Path(trace_out).read_text())


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench soak")
    p.add_argument("--minutes", type=float, default=3.0, help="measured minutes (30: full soak)")
    p.add_argument("--warmup", type=float, default=2.0,
                   help="warm-up minutes, not measured (from frames flowing)")
    p.add_argument("--tail", type=float, default=20.0,
                   help="minutes at the end also reported on their own (default 20)")
    p.add_argument("--modes", default=",".join(MODES),
                   help=f"rows to run, comma-separated, of {', '.join(MODES)} (default all; "
                   "the idle-interpreter baseline always runs)")
    p.add_argument("--trace", action="store_true", help="also run one child under tracemalloc")
    a = p.parse_args(argv or [])
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        p.error(f"--modes: unknown {', '.join(bad) or '(none given)'}; "
                f"choose from {', '.join(MODES)}")
    if not (a.minutes > 0 and a.warmup >= 0 and a.tail > 0):
        p.error("--minutes and --tail must be > 0 and --warmup >= 0")
    run(a.minutes, a.warmup, a.trace, modes=modes, tail_min=a.tail)


if __name__ == "__main__":
    main(sys.argv[1:])
