"""Console in the browser: what the replay timeline, alarms and event log (issue 12 part 2b)
cost per state message, against the console without them (baseline: the same page at
``BASE``, main with c-con and c-plots merged), both measured in this run in headless Chromium.

Each page is the console's static files with /api/v1 and /ws answered by Playwright (no
backend); in the page, ``publish("state", s)`` of store.js is called for N replay states
(position moving on, a terrain change every 40 states, a failed sensor from the middle), and
the time of each call (every view's handler runs inside it) is taken with performance.now().
Then the timeline's redraw (bands + markers, on requestAnimationFrame) is timed alone.
Numbers, not a test: nothing is asserted.
"""

from __future__ import annotations

import functools
import json
import subprocess
import tempfile
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BASE = "dba4ea4"  # main (c-con, c-plots merged): the console before these three views
N_STATES = 2000
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

MEASURE = """async (n) => {
  const { publish } = await import('/js/store.js');
  const times = [];
  const terrains = ['concrete', 'grass', 'dry_sand', 'wet_sand', 'surf', 'water'];
  for (let i = 0; i < n; i++) {
    const s = {t_ns: 100e9 + i * 5e7, source: 'replay:run.mcap', running: true, stalled: false,
      gait: i % 300 < 150 ? 'A' : 'D', mode: 'walk', fc_hz: 1, control: 'auto',
      terrain: terrains[Math.floor(i / 40) % 6], terrain_confidence: 0.9,
      truth_terrain: terrains[Math.floor(i / 40) % 6], battery_v: 24, distance_m: i / 100,
      power_w: 40, energy_j: i, failed_sensors: i > n / 2 ? ['accel_mps2[x]'] : [],
      replay: {name: 'run.mcap', path: '/r/run.mcap', position_ns: i * 5e7, duration_ns: n * 5e7,
               speed: 1, paused: false, loop: false, ended: false, seek_count: 0, loop_index: 0}};
    const t0 = performance.now();
    publish('state', s, {});
    times.push(performance.now() - t0);
    if (i % 50 === 0) await new Promise(requestAnimationFrame);  // let the redraws run
  }
  times.sort((a, b) => a - b);
  const q = (p) => times[Math.min(times.length - 1, Math.floor(p * times.length))];
  let draw = null;
  const tl = await import('/js/views/timeline.js').catch(() => null);
  if (tl && tl.redraw) {  // the timeline's full redraw alone (bands + markers), with layout
    const d = [];
    for (let k = 0; k < 30; k++) {
      const t0 = performance.now();
      tl.redraw();
      document.body.getBoundingClientRect();  // force the layout it causes
      d.push(performance.now() - t0);
    }
    d.sort((a, b) => a - b);
    draw = d[Math.floor(0.5 * d.length)];
  }
  return {p50: q(0.5), p99: q(0.99), max: times[times.length - 1], draw};
}"""


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args: Any) -> None:
        pass


def _static(folder: Path) -> tuple[ThreadingHTTPServer, str]:
    server = ThreadingHTTPServer(("127.0.0.1", 0),
                                 functools.partial(_Quiet, directory=str(folder)))
    threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                     daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}"


def _measure(context: Any, base: str) -> dict[str, Any]:
    page = context.new_page()
    replies = {"/gaits": [], "/terrains": [], "/recordings": [], "/log": [],
               "/history": {"now_ns": 0, "messages": []},
               "/health": {"status": "ok", "starting": []}}

    def api(route: Any) -> None:
        path = route.request.url.split("/api/v1", 1)[1].split("?", 1)[0]
        body = replies.get(path)
        if body is None:
            route.fulfill(status=404, content_type="application/json", body="{}")
        else:
            route.fulfill(status=200, content_type="application/json", body=json.dumps(body))
    page.route("**/api/v1/**", api)
    page.route_web_socket("**/ws**", lambda ws: None)
    page.goto(base + "/index.html", wait_until="load")
    page.wait_for_function("() => document.getElementById('conn').textContent !== 'offline'",
                           timeout=30_000)
    result = dict(page.evaluate(MEASURE, N_STATES))
    page.close()
    return result


def main() -> None:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "base"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", BASE, "console"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        ours_srv, ours = _static(ROOT / "console")
        base_srv, base = _static(old / "console")
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
                context = browser.new_context(viewport={"width": 1280, "height": 800})
                rb = _measure(context, base)
                ro = _measure(context, ours)
                browser.close()
        finally:
            ours_srv.shutdown()
            base_srv.shutdown()
    print(f"{N_STATES} replay states through store.publish('state') in headless Chromium")
    print(f"{'measure':36s} {'ours':>9s} {'baseline':>9s} {'ratio':>7s}")
    for key in ("p50", "p99", "max"):
        ratio = ro[key] / rb[key] if rb[key] else float("nan")
        print(f"{'state handling ' + key + ' (ms)':36s} {ro[key]:9.3f} {rb[key]:9.3f} "
              f"{ratio:7.2f}")
    if ro["draw"] is not None:
        print(f"{'timeline full redraw p50 (ms)':36s} {ro['draw']:9.3f} {'-':>9s} "
              f"{'-':>7s}")
    print(f"baseline: the console at {BASE} (before the timeline, alarms and event log)")


if __name__ == "__main__":
    main()
