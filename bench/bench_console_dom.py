"""Console page: time from a /ws state message to the DOM updated, in headless Chromium.

The console's static files from a local HTTP server; /ws is Playwright's WebSocket route
sending ``N_STATES`` states (a beach run's fields, changing every message) at 20 Hz. An
init script wraps the page's WebSocket message handler: the time from the message event to
the handler's return plus a forced layout (``document.body.offsetHeight``), i.e. the DOM
written and laid out. Baseline: the previous console (console/console.js, one global object)
from git commit ``BASELINE_COMMIT``, measured in the same run the same way.

    python -m bench console_dom
"""

from __future__ import annotations

import functools
import json
import statistics
import subprocess
import tempfile
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BASELINE_COMMIT = "6960f91"
N_STATES = 400
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

TIMING = """
(() => {
  const times = [];
  self.__gwTimes = times;
  const Native = self.WebSocket;
  self.WebSocket = class extends Native {
    set onmessage(fn) {
      super.onmessage = (ev) => {
        const t0 = performance.now();
        fn.call(this, ev);
        void document.body.offsetHeight;  // the DOM written and laid out
        times.push(performance.now() - t0);
      };
    }
    get onmessage() { return super.onmessage; }
  };
})();
"""


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args: Any) -> None:
        pass


def _state(i: int) -> dict[str, Any]:
    terrains = ["concrete", "grass", "dry_sand", "wet_sand", "surf"]
    return {"type": "state", "data": {
        "t_ns": int(i * 5e7), "source": "sim:beach", "running": True, "stalled": False,
        "gait": "BCDA"[i // 50 % 4], "mode": "walk", "fc_hz": 1.7 + i * 1e-3,
        "control": "auto", "terrain": terrains[i // 80 % 5],
        "terrain_confidence": 0.5 + (i % 50) / 100, "truth_terrain": terrains[i // 80 % 5],
        "speed_mps": 0.3 + (i % 7) / 100, "distance_m": i * 0.015, "power_w": 40 + i % 9,
        "energy_j": i * 2.0, "energy_per_metre_j": 120.0 + i % 5, "battery_v": 24.0,
        "battery_a": 1.6, "heave_m": None, "lease": None, "auto_gait": "B",
        "seq": i, "frames": i * 2}}


def _measure(folder: Path) -> list[float]:
    from playwright.sync_api import sync_playwright

    handler = functools.partial(_Quiet, directory=str(folder))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                              daemon=True)
    thread.start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1024, "height": 768})
            page.route("**/api/v1/**", lambda route: route.fulfill(status=404, body="{}"))
            sockets: list[Any] = []
            page.route_web_socket("**/ws**", sockets.append)
            page.add_init_script(TIMING)
            page.goto(f"http://127.0.0.1:{server.server_address[1]}/index.html")
            page.wait_for_function("() => self.__gwTimes !== undefined")
            for _ in range(200):
                if sockets:
                    break
                page.wait_for_timeout(50)
            for i in range(N_STATES):
                sockets[-1].send(json.dumps(_state(i)))
                page.wait_for_timeout(50)  # 20 Hz, as the backend sends states
            page.wait_for_function(f"() => self.__gwTimes.length >= {N_STATES}", timeout=60_000)
            times = [float(t) for t in page.evaluate("() => self.__gwTimes")]
            browser.close()
            return times
    finally:
        server.shutdown()
        server.server_close()


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def main(argv: list[str] | None = None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "console"
        old.mkdir()
        for name in ("index.html", "console.css", "console.js"):
            (old / name).write_bytes(subprocess.run(
                ["git", "show", f"{BASELINE_COMMIT}:console/{name}"], cwd=ROOT, check=True,
                capture_output=True).stdout)
        base = _measure(old)
        ours = _measure(ROOT / "console")
    print(f"{N_STATES} states at 20 Hz, 1024x768, message -> DOM written and laid out (ms)")
    print(f"{'console':<34}{'p50':>8}{'p99':>8}{'max':>8}{'vs baseline p99':>18}")
    for label, xs in ((f"baseline: console.js @ {BASELINE_COMMIT}", base),
                      ("ES modules (this tree)", ours)):
        p99 = _pct(xs, 0.99)
        print(f"{label:<34}{statistics.median(xs):8.2f}{p99:8.2f}{max(xs):8.2f}"
              f"{p99 / _pct(base, 0.99):17.2f}x")


if __name__ == "__main__":
    main()
