"""Simulator benchmarks: batch speed (x real time) and the paced source's frame jitter.

1. Batch: ``simulate`` of one hour of 50 Hz frames on the beach course (out to the water and
   back, then walking on), process CPU time, as x real time (target >= 5000: an hour in under
   0.72 s). Baselines: real time (1x) and a naive per-frame Python loop (the same simulator
   advanced one frame at a time, ``Simulator.advance(1)``) on a 60 s run.
2. Paced source: ``SimSource(realtime=True)`` for 10 s; the p99 of |frame period - 20 ms|
   (target < 5 ms), baseline the same loop without pacing (period = generation time).
"""

from __future__ import annotations

import time

import numpy as np

from backend.sim.simulate import Simulator, simulate
from backend.sources.sim import SimSource

HOUR_S = 3600.0
NAIVE_S = 60.0
PACED_S = 10.0


def bench_batch() -> list[tuple[str, float, str, float | None]]:
    simulate("beach", "speed_0.4", seed=0, duration_s=10.0)  # warm caches and imports
    t0 = time.process_time()
    run = simulate("beach", [(0.0, "speed_0.4"), (600.0, "B"), (1200.0, "swim"),
                             (1800.0, "D")], seed=0, duration_s=HOUR_S)
    batch_s = time.process_time() - t0
    assert len(run.frames) == int(HOUR_S * 50)
    batch_x = HOUR_S / batch_s
    sim = Simulator("beach", "speed_0.4", seed=0)
    t0 = time.process_time()
    for _ in range(int(NAIVE_S * 50)):
        sim.advance(1)
    naive_s = time.process_time() - t0
    naive_x = NAIVE_S / naive_s
    return [
        ("batch: 1 h of 50 Hz frames, CPU time", batch_s, "s", None),
        ("batch speed vs real time", batch_x, "x real time", batch_x / 1.0),
        ("naive per-frame loop (advance(1)), 60 s run", naive_x, "x real time", None),
        ("batch vs naive per-frame loop", batch_x, "x real time", batch_x / naive_x),
    ]


def _p99_jitter_ms(stamps: list[float]) -> float:
    period = np.diff(np.asarray(stamps)) * 1000.0
    return float(np.percentile(np.abs(period - 20.0), 99))


def bench_paced() -> list[tuple[str, float, str, float | None]]:
    stamps: list[float] = []
    with SimSource("beach", "speed_0.4", seed=0, realtime=True, duration_s=PACED_S) as src:
        for _ in src:
            stamps.append(time.monotonic())
    paced = _p99_jitter_ms(stamps)
    stamps = []
    with SimSource("beach", "speed_0.4", seed=0, realtime=False, duration_s=PACED_S) as src:
        for _ in src:
            stamps.append(time.monotonic())
    unpaced = _p99_jitter_ms(stamps)
    mean_ms = float(np.mean(np.diff(stamps)) * 1000.0)
    return [
        ("paced source: p99 |period - 20 ms| (10 s)", paced, "ms", None),
        ("unpaced loop: p99 |period - 20 ms|", unpaced, "ms", unpaced / max(paced, 1e-9)),
        ("unpaced loop: mean period", mean_ms, "ms", None),
    ]


def main() -> None:
    rows = bench_batch() + bench_paced()
    print(f"{'measure':<46} {'value':>12}  {'unit':<12} {'vs baseline':>11}")
    for name, value, unit, ratio in rows:
        r = f"{ratio:.1f}x" if ratio is not None else ""
        print(f"{name:<46} {value:>12.3f}  {unit:<12} {r:>11}")


if __name__ == "__main__":
    main()
