"""Start-up (issue 9 §5): ``gaitwise serve`` to its first state, on a warm model cache.

Each run starts the real command (``python -m backend.cli serve``: simulator, pipeline from
the per-user model cache, recorder, viser and rerun on free ports of 127.0.0.1) and polls
``GET /api/v1/state`` every 20 ms until a state with frames in it answers: that is *first
state*. *Banner* is when the console printed its URL block with the viser and rerun links
(both renderers up). Median (and range) of 5 runs, interleaved with the baselines so the
machine's load hits all rows alike:

- baseline ``import backend.cli``: a bare interpreter loading the entry point (the floor any
  command pays);
- baseline ``eager imports``: the heavy libraries serve used to load one after the other
  before its first state (scikit-learn, scipy.spatial, scipy.optimize, FastAPI, uvicorn,
  viser, rerun) — what the start-up cost before the lazy imports and the concurrent start.

Target: first state <= 3 s on this machine. The model must be trained once first (``gaitwise
serve`` does it on first start; this benchmark says so instead of timing a training run).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = 5
POLL_S = 0.02
TIMEOUT_S = 120.0
EAGER = ("import sklearn.base, sklearn.cluster, scipy.spatial, scipy.optimize, fastapi, "
         "uvicorn, viser, rerun")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env(root: Path = ROOT) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(root)}


def time_command(code: str) -> float:
    """Wall seconds of ``python -c code`` from spawn to exit."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(), check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def time_serve(recordings: str, root: Path = ROOT) -> tuple[float, float]:
    """(first state, banner) seconds from spawning ``serve`` of the tree at ``root``; stops
    it with Ctrl-C."""
    port = _free_port()
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "serve", "--host", "127.0.0.1", "--port",
         str(port), "--viser-port", "0", "--rerun-port", "0", "--rerun-web-port", "0",
         "--token", "bench", "--recordings-dir", recordings], cwd=root, env=_env(root),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    first = banner = None
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)  # type: ignore[arg-type]
    reader.start()
    try:
        while (first is None or banner is None) and time.perf_counter() - t0 < TIMEOUT_S:
            if proc.poll() is not None:
                raise RuntimeError(f"serve exited with {proc.returncode}")
            if first is None:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/state",
                                                timeout=2) as r:
                        if json.load(r).get("frames", 0) > 0:
                            first = time.perf_counter() - t0
                except OSError:
                    pass
            if banner is None:
                out = "".join(lines)
                if re.search(r"rerun: http", out) and "Ctrl-C" in out:
                    banner = time.perf_counter() - t0
            time.sleep(POLL_S)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if first is None or banner is None:
        raise RuntimeError(f"serve did not start within {TIMEOUT_S} s")
    return first, banner


def _row(name: str, values: list[float], base: float | None) -> str:
    med = statistics.median(values)
    ratio = f"{med / base:5.2f}x" if base else "     "
    return (f"{name:42s} {med:6.2f} s  ({min(values):.2f}-{max(values):.2f})  {ratio}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench startup")
    p.add_argument("--runs", type=int, default=RUNS)
    p.add_argument("--before", type=Path, default=None, metavar="TREE",
                   help="also time serve of another checkout (e.g. `git archive` of the "
                   "commit before a change, extracted) as a baseline row")
    a = p.parse_args(argv or [])
    recordings = tempfile.mkdtemp(prefix="gaitwise-startup-")
    # One run first, not timed: trains the model if the cache is cold and warms the disk cache
    # for every row alike.
    t0 = time.perf_counter()
    time_serve(recordings)
    if a.before is not None:
        time_serve(recordings, a.before)
    warm_s = time.perf_counter() - t0
    if warm_s > 30:
        print(f"(the first, untimed run took {warm_s:.0f} s: the model was trained into the "
              "cache)")
    firsts, banners, bare, eager = [], [], [], []
    before_first, before_banner = [], []
    for _ in range(a.runs):
        bare.append(time_command("import backend.cli"))
        eager.append(time_command(EAGER))
        f, b = time_serve(recordings)
        firsts.append(f)
        banners.append(b)
        if a.before is not None:
            f, b = time_serve(recordings, a.before)
            before_first.append(f)
            before_banner.append(b)
    base = statistics.median(bare)
    print(f"median of {a.runs} runs (range), ratio to `import backend.cli`:")
    print(_row("baseline: python -c 'import backend.cli'", bare, base))
    print(_row("baseline: eager imports (pre-change set)", eager, base))
    print(_row("serve -> first state (target <= 3 s)", firsts, base))
    print(_row("serve -> banner (viser and rerun up)", banners, base))
    if a.before is not None:
        print(_row(f"baseline: {a.before.name} serve -> first state", before_first, base))
        print(_row(f"baseline: {a.before.name} serve -> banner", before_banner, base))


if __name__ == "__main__":
    main(sys.argv[1:])
