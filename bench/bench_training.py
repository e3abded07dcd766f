"""Training from 1 h of unlabelled logs per gait (issue 10 sec. 5), against the supervised path.

The logs are made once here: per gait (B and D) one hour of the simulator walking a patchwork
of the four thesis terrains, written as recordings. They carry /robot/truth, which the
unlabelled path never trains on (``score_against_truth`` only scores with it, which adds its
cost to the measured number: a pessimistic figure) and the baseline needs.

- measured: ``train_from_recordings`` on the two files, no labels, K chosen per gait from the
  data (``gaitwise train --recordings B.mcap D.mcap``): reading, cutting cycles, the K scan,
  cross-gait matching, trust, measured properties, scoring. Target <= 60 s on one core.
- baseline ("the current number", the supervised path): the same hours read from the files
  with their truth and trained by ``pipeline.learning.fit_bank`` (K = the 4 known terrains,
  names from the labels), as ``gaitwise train --simulated`` trains.

Both run single-threaded (``threadpoolctl.threadpool_limits(1)``). "CPU s" is this process's
CPU time (``time.process_time``): the one-core cost, robust to the other processes sharing the
machine; "wall s" is printed beside it and includes waiting for a core.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from backend.core.samples import Sample
from backend.models.training import train_from_recordings
from backend.models.training_sets import logged_runs
from backend.recording.writer import Recorder
from backend.sim.courses import get_course
from backend.sim.simulate import simulate
from pipeline.gaits import get_gait
from pipeline.learning import fit_bank

HOURS_S = 3600.0
GAITS = (("B", 1), ("D", 2))
TARGET_S = 60.0


def _make_logs(folder: Path) -> list[Path]:
    """One hour per gait, recorded (sensors and truth)."""
    paths = []
    for gait, seed in GAITS:
        fc = get_gait(gait).fc_hz
        course = get_course("patchwork", seed=seed, n_patches=int(HOURS_S * fc / 20) + 1,
                            fc_hz=fc)
        run = simulate(course, gait, seed=seed, duration_s=HOURS_S)
        path = folder / f"{gait}.mcap"
        with Recorder(path, metadata={"course": "patchwork", "seed": seed}) as rec:
            for i in range(len(run.frames)):
                rec.record_sample(Sample(run.frames.frame(i), run.truth.truth(i), gait))
        paths.append(path)
    return paths


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    with threadpool_limits(1):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        return out, time.process_time() - c0, time.perf_counter() - t0


def _supervised(paths: list[Path]) -> Any:
    runs = logged_runs(paths)
    return fit_bank([(r.block, r.gaits, r.terrain) for r in runs])[0]


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="gaitwise-bench-") as tmp:
        t0 = time.perf_counter()
        paths = _make_logs(Path(tmp))
        print(f"logs: {len(GAITS)} gaits x {HOURS_S / 3600:g} h simulated (patchwork of the "
              f"four thesis terrains), written in {time.perf_counter() - t0:.0f} s")
        bank, cpu, wall = _timed(lambda: train_from_recordings(paths, progress=False))
        _, cpu_b, wall_b = _timed(lambda: _supervised(paths))
    ks = ", ".join(f"{g} K={len(bank.model(g).class_names)}" for g in bank.gaits)
    cycles = sum(int(bank.model(g).info["n_train"]) for g in bank.gaits)
    acc = (bank.training.get("score") or {}).get("accuracy")
    rows = [
        ("unlabelled, K chosen (train --recordings)", cpu, wall, cpu_b / cpu, f"<= {TARGET_S:g}"),
        ("baseline: supervised fit_bank (4 terrains)", cpu_b, wall_b, 1.0, ""),
    ]
    print(f"{'training from 1 h per gait':<46}{'CPU s':>8}{'wall s':>9}{'vs base':>9}"
          f"{'target':>9}")
    for name, c, w, ratio, target in rows:
        print(f"{name:<46}{c:>8.1f}{w:>9.1f}{ratio:>8.2f}x{target:>9}")
    print(f"unlabelled: {cycles} cycles, {ks}; its clusters vs the truth it did not train on: "
          f"{'-' if acc is None else f'{100 * acc:.1f} %'} (Hungarian)")
    verdict = "meets" if cpu <= TARGET_S else "MISSES"
    print(f"{verdict} the target: {cpu:.1f} s CPU on one core (<= {TARGET_S:g} s)")


if __name__ == "__main__":
    main()
