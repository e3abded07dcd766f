"""What the per-frame sensor health check (issue 9 sec. 2b) costs the runtime loop.

``SensorHealth.update`` runs on every frame (50 Hz) in ``backend/live/runtime.py``. Baseline,
measured in the same run on the same frames: ``Packetizer.push``, the pipeline's own per-frame
work (the first stage of every frame). Frames are a synthetic walk, all finite (the usual
case), and then with one current stuck at NaN (a failed sensor: the slow path on every frame).
Wall-clock medians over many frames (``perf_counter_ns``); p99 beside them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from backend.live.sensor_health import SensorHealth, cycle_ns
from pipeline.frames import FRAME_PERIOD_NS, SensorFrame
from pipeline.gaits import angle_at_phase, get_gait
from pipeline.packets import Packetizer

N = 20_000
GAIT = "A"


def _frames(n: int, *, nan: bool = False) -> list[SensorFrame]:
    gait = get_gait(GAIT)
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        t = i * FRAME_PERIOD_NS
        angles = np.array([float(angle_at_phase(t / 1e9 * gait.fc_hz, gait, leg))
                           for leg in range(6)])
        currents = rng.normal(1.0, 0.2, 6)
        if nan:
            currents[0] = math.nan
        out.append(SensorFrame(t, angles, currents, rng.normal(0, 1, 3) + [0, 0, 9.81],
                               rng.normal(0, 0.1, 3), 24.0, 2.0))
    return out


def _per_call_ns(fn: Callable[[SensorFrame], object], frames: list[SensorFrame]
                 ) -> tuple[float, float]:
    times = np.empty(len(frames), dtype=np.int64)
    for i, f in enumerate(frames):
        t0 = time.perf_counter_ns()
        fn(f)
        times[i] = time.perf_counter_ns() - t0
    return float(np.median(times)), float(np.percentile(times, 99))


def main() -> None:
    frames, bad = _frames(N), _frames(N, nan=True)
    cycle = cycle_ns(GAIT)
    packetizer = Packetizer()
    base_med, base_p99 = _per_call_ns(lambda f: packetizer.push(f, GAIT), frames)
    health = SensorHealth()
    ok_med, ok_p99 = _per_call_ns(lambda f: health.update(f, cycle), frames)
    failed = SensorHealth()
    bad_med, bad_p99 = _per_call_ns(lambda f: failed.update(f, cycle), bad)
    print(f"{'per frame':44s} {'median us':>10s} {'p99 us':>8s} {'x baseline':>11s}")
    for name, med, p99 in (("baseline: Packetizer.push", base_med, base_p99),
                           ("SensorHealth.update, all finite", ok_med, ok_p99),
                           ("SensorHealth.update, one sensor NaN", bad_med, bad_p99)):
        print(f"{name:44s} {med / 1e3:10.2f} {p99 / 1e3:8.2f} {med / base_med:11.2f}")
    print(f"frame period {FRAME_PERIOD_NS / 1e3:.0f} us; {N} frames each")


if __name__ == "__main__":
    main()
