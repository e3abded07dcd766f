"""The viser sink's cost per frame: what the loop pays (``handle``) and what the view's own
thread pays per tick (``render_once``), on the simulator's surf-drill run (wet sand, surf,
water, the turn and back: 110 s of frames at 50 Hz, with a gait switch in the surf).

Each tree runs in a child process (its own imports, no browser connected): this one and the
baseline, by default ``main`` as ``git archive`` extracts it (``--before TREE`` for another).
``handle`` is called for /robot/sensors and /robot/truth each frame (and /pipeline/terrain
every 25 frames), ``render_once`` once per frame (the scene thread's 50 Hz for a few
browsers). Numbers: median and p99 of per-frame times, and the scene's node count.

    python -m bench viser [--before TREE] [--seconds S]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
import numpy as np
from backend.core.schemas import SensorsMsg, TerrainMsg, TruthMsg
from backend.core.settings import Settings
from backend.sim.courses import get_course
from backend.sim.simulate import simulate
from backend.viz.viser_scene import ViserScene

seconds = float(sys.argv[1])
run = simulate("surf-drill", [(0.0, "D"), (6.0, "swim"), (46.0, "D")], seed=0,
               duration_s=seconds)
fb, tb = run.frames, run.truth
terr = tb.terrain
msgs = []
for i in range(len(tb)):
    t = int(tb.t_ns[i])
    m = [("/robot/sensors", SensorsMsg(
            t_ns=t, leg_angle_rad=fb.leg_angle_rad[i].tolist(),
            motor_current_a=fb.motor_current_a[i].tolist(), accel_mps2=fb.accel_mps2[i].tolist(),
            gyro_radps=fb.gyro_radps[i].tolist(), battery_v=float(fb.battery_v[i]),
            battery_a=float(fb.battery_a[i]), gait=str(tb.gait[i]))),
         ("/robot/truth", TruthMsg(
            t_ns=t, terrain=str(terr[i]), x_m=float(tb.x_m[i]), y_m=float(tb.y_m[i]),
            yaw_rad=float(tb.yaw_rad[i]), speed_mps=float(tb.speed_mps[i]),
            depth_m=float(tb.depth_m[i]), heave_m=float(tb.heave_m[i])))]
    if i % 25 == 0:
        m.append(("/pipeline/terrain", TerrainMsg(t_ns=t, terrain=str(terr[max(0, i - 75)]),
                                                  confidence=0.9, strategy="bayes",
                                                  packets_used=3)))
    msgs.append((t, m))
scene = ViserScene(Settings(host="127.0.0.1", viser_port=0), course=get_course("surf-drill"))
scene.start(run_thread=False)
handle, render = [], []
for t, m in msgs:
    t0 = time.perf_counter()
    for topic, msg in m:
        scene.handle(topic, msg, t)
    t1 = time.perf_counter()
    scene.render_once()
    t2 = time.perf_counter()
    handle.append(t1 - t0)
    render.append(t2 - t1)
nodes = len(scene.server.scene._handle_from_node_name)
buffered = len(scene.server._websock_server._broadcast_buffer.message_from_id)
scene.close()
print("RESULT " + json.dumps({"handle": handle, "render": render, "nodes": nodes,
                              "buffered": buffered}))
"""


def _run(tree: Path, seconds: float) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", CHILD, str(seconds)], cwd=tree,
                         capture_output=True, text=True, timeout=900)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if line is None:
        raise RuntimeError(f"bench child in {tree} failed: {out.stderr[-2000:]}")
    return json.loads(line[len("RESULT "):])  # type: ignore[no-any-return]


def _main_tree(tmp: Path) -> Path:
    """``main`` as ``git archive`` extracts it (the baseline: the view before issue 12)."""
    tar = tmp / "main.tar"
    with tar.open("wb") as f:
        subprocess.run(["git", "archive", "main"], cwd=ROOT, stdout=f, check=True)
    dest = tmp / "main"
    with tarfile.open(tar) as t:
        t.extractall(dest, filter="data")
    return dest


def main(argv: list[str] | None = None) -> None:
    import numpy as np

    p = argparse.ArgumentParser(prog="python -m bench viser", description=__doc__)
    p.add_argument("--before", type=Path, default=None, metavar="TREE",
                   help="baseline checkout (default: `git archive main`, extracted)")
    p.add_argument("--seconds", type=float, default=110.0, help="simulated run length")
    a = p.parse_args(argv or [])
    with tempfile.TemporaryDirectory() as tmp:
        before = a.before or _main_tree(Path(tmp))
        name = "main" if a.before is None else a.before.name
        rows = {f"baseline ({name})": _run(before, a.seconds), "this tree": _run(ROOT, a.seconds)}
    base = rows[f"baseline ({name})"]
    print(f"viser sink per 50 Hz frame, surf-drill {a.seconds:.0f} s, no browser connected")
    print(f"{'':22} {'handle p50':>11} {'handle p99':>11} {'render p50':>11} "
          f"{'render p99':>11} {'nodes':>6} {'buffered':>9}  render p50 vs baseline")
    for label, r in rows.items():
        h = np.asarray(r["handle"]) * 1e6
        g = np.asarray(r["render"]) * 1e3
        ratio = np.median(g) / np.median(np.asarray(base["render"]) * 1e3)
        print(f"{label:22} {np.median(h):9.1f}us {np.percentile(h, 99):9.1f}us "
              f"{np.median(g):9.2f}ms {np.percentile(g, 99):9.2f}ms {r['nodes']:>6} "
              f"{r['buffered']:>9}  x{ratio:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
