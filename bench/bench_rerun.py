"""The rerun web viewer keeps up with the live stream (issue 12): its lag after minutes.

A recorded run (``recordings/sample/beach-seed0-adaptive.mcap``, 90 s, looped with its times
shifted) is fed to a ``RerunStream`` at real time, the way the runtime feeds it (sensors,
truth and power at 50 Hz, state at 20 Hz, packets, terrain and gait decisions per leg cycle),
and the web viewer the console links to is open in headless Chromium (``/usr/bin/chromium``,
software rendering: SwiftShader) at 1280x800.

*Lag* = the run's time now (wall seconds since the feed started, the feed is paced to it)
minus the newest ``time`` the viewer holds. The newest time is read from the viewer itself:
the page's ``window._handle.viewer_state()`` (rerun's Viewer Control ``GetStateResponse``,
protobuf) lists each open recording's timelines with their first and last time; this file
decodes the few fields it needs (see ``_timeline_end_ns``). Sampled every second; the table
prints the lag at 1, 2 and 5 minutes and its maximum over the last minute.

Rows, bytes and chunks per entity are what ``RerunStream`` handed to each sink
(``RerunStream.stats()``: Arrow bytes of the columns, before rerun's own framing), per second
of run time; the child's received and sent bytes are from ``/proc/PID/io`` (its gRPC input
from the SDK, its output to the browser). *frames/s* counts the page's animation frames (an
init script wraps ``requestAnimationFrame``; eframe paints in its callbacks), over the last
minute; *browser CPU* is CPU seconds per second of the browser's processes by kind (the
page's ``renderer``: wasm and JavaScript; ``gpu-process``: SwiftShader's drawing).

Modes, each with a fresh viewer child and a fresh browser: ``full``, the baseline, is the old
behaviour whole (the full-rate stream and layout, the page at full resolution:
``render_scale=1``); ``live`` is the default (one live entity, 0.5 s batches, half resolution
on a software rasterizer); ``live-1s`` and ``live-fullres`` take one lever back each.
``python -m bench rerun [--minutes 5] [--modes full,live] [--viewport 1280x800] [--query
render_scale=1] [--screenshot DIR]``; about 13 minutes for the two default modes.

One run (2026-12-17 14:23-14:40, ``--modes full,live,live-fullres``, load average 15-8 from
other work on the 2 cores; lag at 1 / 2 / 5 min, then over the last minute):

======================================  =============================  ==============  =====
mode                                    lag 1 / 2 / 5 min (s)          last min: mean  frm/s
                                                                       / max (s)
======================================  =============================  ==============  =====
full (old stream, full resolution)      59.6 / 117.6 / 263.9           243.9 / 263.9   0.4
live (one entity, 0.5 s, half res)      1.88 / 0.97 / 0.53             0.85 / 1.58     1.0
live-fullres (one entity, full res)     19.9 / 35.5 / 21.6             34.2 / 46.0     0.3
======================================  =============================  ==============  =====

The old stream sent 383 rows/s in 17.4 chunks/s (6.6 kB/s; the child wrote 30 kB/s to the
browser); the live lane 10.1 rows/s in 2.2 chunks/s (1.5 kB/s; 4.5 kB/s). Fewer chunks alone
(``live-fullres``) kept the lag from growing with the run but not under a frame's time: at
full resolution the viewer drew 0.3 frames/s, its gpu-process (SwiftShader) using 0.55 CPU
s/s against the page's 0.05, so frames cost in proportion to pixels; at half resolution it
drew 1.0 frames/s. The lag at 5 minutes, 0.53 s, meets <= 1 s; its maximum over the last
minute (1.58 s, about a frame plus a batch) does not, on this loaded machine.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from backend.core.settings import Settings
from backend.recording.reader import Recording
from backend.viz.rerun_stream import RerunStream

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "recordings" / "sample" / "beach-seed0-adaptive.mcap"
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run"]
STATE_HZ = 20.0
TOPICS = ("/robot/sensors", "/robot/truth", "/power", "/pipeline/packet", "/pipeline/terrain",
          "/pipeline/gait")
# key: (label, RerunStream options, viewer URL query). The baseline is the old behaviour
# whole: full-rate stream and layout, drawn at the page's full resolution.
MODES: dict[str, tuple[str, dict[str, Any], str]] = {
    "full": ("old: full rate, full resolution", {"live_rate_hz": None}, "render_scale=1"),
    "live": ("live entity, 0.5 s batches, half res", {}, ""),
    "live-1s": ("live entity, 1 s batches, half res", {"live_flush_s": 1.0}, ""),
    "live-fullres": ("live entity, 0.5 s batches, full res", {}, "render_scale=1"),
}


# -- the feed ----------------------------------------------------------------------------

def load_run(path: Path = SAMPLE) -> tuple[list[tuple[int, str, Any]], int]:
    """Every message of the recording in time order, with state messages at 20 Hz added;
    and the run's length in ns."""
    rec = Recording.open(path)
    items: list[tuple[int, str, Any]] = []
    for topic in TOPICS:
        items += [(m.t_ns, topic, m) for m in rec.models(topic)]
    end = int(rec.end_ns or 0)
    step = int(1e9 / STATE_HZ)
    items += [(t, "state", SimpleNamespace(t_ns=t, fc_hz=1.332, recording=None))
              for t in range(0, end, step)]
    items.sort(key=lambda x: x[0])
    return items, end + step


def _shifted(msg: Any, dt: int, dcycle: int) -> Any:
    if isinstance(msg, SimpleNamespace):
        return SimpleNamespace(**{**vars(msg), "t_ns": msg.t_ns + dt})
    update: dict[str, Any] = {"t_ns": msg.t_ns + dt}
    if hasattr(msg, "cycle_index"):
        update["cycle_index"] = msg.cycle_index + dcycle
    return msg.model_copy(update=update)


def feed(stream: RerunStream, items: list[tuple[int, str, Any]], length_ns: int,
         stop: threading.Event, t0: float) -> None:
    """Hand the messages to ``stream`` at real time (run time = wall time since ``t0``)."""
    loop = 0
    while not stop.is_set():
        dt, dcycle = loop * length_ns, loop * 10_000
        for t, topic, msg in items:
            due = t0 + (t + dt) / 1e9
            wait = due - time.perf_counter()
            if wait > 0 and stop.wait(wait):
                return
            stream.handle(topic, _shifted(msg, dt, dcycle), t + dt)
        loop += 1


# -- reading the viewer --------------------------------------------------------------------

def _varint(b: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        byte = b[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _fields(b: bytes) -> list[tuple[int, int | bytes]]:
    """One protobuf message's (field number, varint or bytes); ValueError if not one."""
    out: list[tuple[int, int | bytes]] = []
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        number, wire = key >> 3, key & 7
        if number == 0:
            raise ValueError("field 0")
        if wire == 0:
            v, i = _varint(b, i)
            out.append((number, v))
        elif wire == 2:
            n, i = _varint(b, i)
            if i + n > len(b):
                raise ValueError("truncated")
            out.append((number, b[i:i + n]))
            i += n
        elif wire in (1, 5):
            i += 8 if wire == 1 else 4
        else:
            raise ValueError(f"wire type {wire}")
    return out


def _timeline_end_ns(state: bytes, name: bytes = b"time") -> int | None:
    """The last time on timeline ``name`` in a ``GetStateResponse`` (largest over recordings).

    As this viewer (0.41) encodes it: ``Recording.timelines`` holds messages whose field 1 is
    ``{1: name}``, field 2 the time type and field 3 the range ``{1: start, 2: end}`` (a
    zero start is left out, as protobuf does). Rather than hard-code the nesting, every
    message of that shape is a candidate.
    """
    best: int | None = None
    stack = [state]
    while stack:
        b = stack.pop()
        try:
            fields = _fields(b)
        except (ValueError, IndexError):
            continue
        if fields and fields[0] == (1, _encode_field1(name)):
            for number, value in fields[1:]:
                if number == 3 and isinstance(value, bytes):
                    with contextlib.suppress(ValueError, IndexError):
                        ends = [v for n, v in _fields(value) if n == 2 and isinstance(v, int)]
                        if ends:
                            best = max(best or 0, ends[0])
        stack += [v for _, v in fields if isinstance(v, bytes) and v]
    return best


def _encode_field1(name: bytes) -> bytes:
    """``{1: name}`` as protobuf bytes (field 1, length-delimited)."""
    return bytes([0x0A, len(name)]) + name


_COUNT_FRAMES = """
(() => {
  const raf = window.requestAnimationFrame.bind(window);
  window.__gwFrames = 0;
  window.requestAnimationFrame = (cb) => raf((t) => { window.__gwFrames++; cb(t); });
})();
"""


class Viewer:
    """The web viewer in headless Chromium, polled for the newest time it holds."""

    def __init__(self, url: str, viewport: tuple[int, int] = (1280, 800)) -> None:
        from playwright.sync_api import sync_playwright  # heavy; only the bench needs it

        self._profile = tempfile.mkdtemp(prefix="gw-bench-rerun-")
        self._pw = sync_playwright().start()
        self._ctx = self._pw.chromium.launch_persistent_context(
            self._profile, executable_path=CHROMIUM, headless=True, args=ARGS,
            viewport={"width": viewport[0], "height": viewport[1]})
        self.page = self._ctx.new_page()
        # Count the page's animation frames: eframe paints in requestAnimationFrame
        # callbacks, so the calls it makes are its frames (an init script: the page's
        # Content-Security-Policy does not apply to it).
        self.page.add_init_script(_COUNT_FRAMES)
        self.page.goto(url)
        # Polled by hand: wait_for_function evaluates a string, which the viewer page's
        # Content-Security-Policy refuses (no 'unsafe-eval').
        deadline = time.monotonic() + 180
        while not self.page.evaluate("() => window._handle !== undefined"):
            if time.monotonic() > deadline:
                raise RuntimeError("the rerun web viewer did not start within 180 s")
            time.sleep(0.5)

    def frames(self) -> int:
        """Animation frames the page asked for so far."""
        return int(self.page.evaluate("() => window.__gwFrames || 0"))

    def newest_ns(self) -> int | None:
        raw = self.page.evaluate("() => Array.from(window._handle.viewer_state())")
        return _timeline_end_ns(bytes(raw))

    def cpu_s(self) -> dict[str, float]:
        """CPU seconds used so far by this browser's processes, by kind (``renderer``: the
        page, its wasm and JavaScript; ``gpu-process``: SwiftShader drawing; ``browser``;
        ``other``): the processes whose command line names our profile, and their children."""
        procs: dict[int, tuple[int, list[bytes], float]] = {}
        tick = os.sysconf("SC_CLK_TCK")
        for proc in Path("/proc").iterdir():
            if not proc.name.isdigit():
                continue
            try:
                # Chromium rewrites its children's command lines as one space-separated string.
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").split()
                fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            procs[int(proc.name)] = (int(fields[1]), cmd,
                                     (int(fields[11]) + int(fields[12])) / tick)
        ours = {pid for pid, (_, cmd, _) in procs.items()
                if any(self._profile.encode() in part for part in cmd)}
        grew = True
        while grew:
            more = {pid for pid, (ppid, _, _) in procs.items() if ppid in ours} - ours
            ours |= more
            grew = bool(more)
        out: dict[str, float] = defaultdict(float)
        for pid in ours:
            _, cmd, cpu = procs[pid]
            kind = next((part.decode()[7:] for part in cmd if part.startswith(b"--type=")),
                        "browser")
            out[kind if kind in ("renderer", "gpu-process", "browser") else "other"] += cpu
        return dict(out)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._ctx.close()
        with contextlib.suppress(Exception):
            self._pw.stop()
        shutil.rmtree(self._profile, ignore_errors=True)


def _io(pid: int | None) -> tuple[int, int]:
    try:
        text = Path(f"/proc/{pid}/io").read_text()
    except OSError:
        return 0, 0
    kv = dict(line.split(": ") for line in text.splitlines())
    return int(kv["rchar"]), int(kv["wchar"])


def run_mode(key: str, minutes: float, items: list[tuple[int, str, Any]],
             length_ns: int, query: str = "", screenshot: str = "",
             viewport: tuple[int, int] = (1280, 800)) -> dict[str, Any]:
    label, options, mode_query = MODES[key]
    query = "&".join(q for q in (mode_query, query) if q)
    tmp = Path(tempfile.mkdtemp(prefix="gw-bench-rerun-rec-"))
    settings = Settings(host="127.0.0.1", rerun_port=0, rerun_web_port=0, recordings_dir=tmp)
    stream = RerunStream(settings, rrd_path=tmp / "bench.rrd", serve=True,
                         follow_recordings=False, **options)
    assert stream.url is not None and stream.server is not None
    viewer = Viewer(stream.url + (f"&{query}" if query else ""), viewport)
    cpu0 = viewer.cpu_s()
    stop = threading.Event()
    t0 = time.perf_counter()
    io0 = _io(stream.server.pid)
    feeder = threading.Thread(target=feed, args=(stream, items, length_ns, stop, t0),
                              daemon=True)
    feeder.start()
    samples: list[tuple[float, float | None, int]] = []
    load0 = os.getloadavg()[0]
    try:
        while (now := time.perf_counter() - t0) < minutes * 60:
            newest = viewer.newest_ns()
            frames = viewer.frames()
            run_s = time.perf_counter() - t0
            samples.append((run_s, None if newest is None else run_s - newest / 1e9, frames))
            if len(samples) % 30 == 0:
                lag = samples[-1][1]
                print(f"  [{key}] {now:5.0f} s  lag {'-' if lag is None else f'{lag:.2f}'} s"
                      f"  {_fps(samples, now - 30, now):.1f} frames/s"
                      f"  load {os.getloadavg()[0]:.1f}", flush=True)
            time.sleep(max(0.0, 1.0 - (time.perf_counter() - t0 - now)))
        io1 = _io(stream.server.pid)
        elapsed = time.perf_counter() - t0
        cpu1 = viewer.cpu_s()
        stats = stream.stats()  # now: the rates below are per second of this elapsed time
        if screenshot:
            Path(screenshot).mkdir(parents=True, exist_ok=True)
            viewer.page.screenshot(path=str(Path(screenshot) / f"rerun-{key}.png"),
                                   timeout=120_000)
    finally:
        stop.set()
        feeder.join(timeout=5)
        viewer.close()
        stream.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return {"label": label, "samples": samples, "stats": stats, "elapsed": elapsed,
            "io": (io1[0] - io0[0], io1[1] - io0[1]), "load": (load0, os.getloadavg()[0]),
            "cpu": {k: (cpu1.get(k, 0.0) - cpu0.get(k, 0.0)) / elapsed for k in cpu1}}


def _fps(samples: list[tuple[float, float | None, int]], start: float, end: float) -> float:
    """The page's animation frames per second between run times ``start`` and ``end``."""
    inside = [(s, f) for s, _, f in samples if start <= s <= end]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return 0.0
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def _lag_at(samples: list[tuple[float, float | None, int]], t: float) -> str:
    near = [lag for s, lag, _ in samples if abs(s - t) <= 1.5 and lag is not None]
    return f"{near[-1]:.2f} s" if near else "-"


def _print(results: dict[str, dict[str, Any]], minutes: float) -> None:
    print(f"\n{'mode':44} {'lag 1 min':>10} {'2 min':>8} {f'{minutes:g} min':>8} "
          f"{'max last min':>13} {'mean last min':>14} {'frames/s':>9} {'load':>10}")
    for r in results.values():
        end = r["samples"][-1][0]
        last = [lag for s, lag, _ in r["samples"] if s >= end - 60 and lag is not None]
        worst = f"{max(last):.2f} s" if last else "no data"
        mean = f"{sum(last) / len(last):.2f} s" if last else "no data"
        load = "{:.1f}-{:.1f}".format(*r["load"])
        print(f"{r['label']:44} {_lag_at(r['samples'], 60):>10} {_lag_at(r['samples'], 120):>8}"
              f" {_lag_at(r['samples'], end):>8} {worst:>13} {mean:>14}"
              f" {_fps(r['samples'], end - 60, end):9.1f} {load:>10}")
    for key, r in results.items():
        secs = r["elapsed"]
        rx, tx = r["io"]
        print(f"\n[{key}] {r['label']}: rerun child read {rx / secs / 1e3:.1f} kB/s "
              f"(from the SDK), wrote {tx / secs / 1e3:.1f} kB/s (to the viewer); browser "
              "CPU s/s: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["cpu"].items())))
        print(f"  {'sink / entity':42} {'rows/s':>8} {'kB/s':>8} {'chunks/s':>9}")
        for sink, entities in r["stats"].items():
            total = [0.0, 0.0, 0.0]
            for entity, (rows, nbytes, chunks) in sorted(entities.items()):
                print(f"  {sink + ' ' + entity:42} {rows / secs:8.1f} "
                      f"{nbytes / secs / 1e3:8.2f} {chunks / secs:9.2f}")
                total = [total[0] + rows, total[1] + nbytes, total[2] + chunks]
            print(f"  {sink + ' total':42} {total[0] / secs:8.1f} "
                  f"{total[1] / secs / 1e3:8.2f} {total[2] / secs:9.2f}")
    if len(results) >= 2:
        lags = [r["samples"][-1][1] for r in results.values()]
        if all(lags):
            print("\nlag at the end, baseline / each: " + ", ".join(
                f"{key} {lags[0] / lag:.0f}x" for key, lag in zip(results, lags, strict=True)))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench rerun")
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--query", default="",
                        help="added to the viewer's URL, e.g. renderer=webgl")
    parser.add_argument("--viewport", default="1280x800", help="the page's size, WxH")
    parser.add_argument("--screenshot", default="",
                        help="a folder: save the viewer at the end of each mode there")
    parser.add_argument("--modes", default="full,live",
                        help=f"comma-separated, of {', '.join(MODES)} (baseline first)")
    args = parser.parse_args(argv or [])
    items, length_ns = load_run()
    results = {}
    for key in args.modes.split(","):
        print(f"{key}: {MODES[key][0]}, {args.minutes:g} min ...", flush=True)
        width, height = (int(v) for v in args.viewport.split("x"))
        results[key] = run_mode(key, args.minutes, items, length_ns, args.query,
                                args.screenshot, (width, height))
    _print(results, args.minutes)


if __name__ == "__main__":
    main()
