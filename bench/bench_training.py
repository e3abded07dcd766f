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

Memory of reading the logs (the part that grows with the hours and the rate): the peak
resident size of a fresh process that reads both files as training does
(``logged_runs``: the sensor channel decoded ``SENSOR_CHUNK`` messages at a time), against
the same files decoded whole (``sensors_from_dicts(messages(...))``, how it read before
b1ad54f), each in its own process so neither inherits the other's heap.
"""

from __future__ import annotations

import subprocess
import sys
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


_READ = {
    "bare": "import backend.models.training_sets\nn = 0",
    "chunked": ("from backend.models.training_sets import logged_runs\n"
                "n = sum(len(r.block) for r in logged_runs(paths))"),
    "whole": ("from backend.recording import Recording\n"
              "from backend.recording.reader import sensors_from_dicts\n"
              "n = 0\n"
              "for p in paths:\n"
              "    r = Recording.open(p, topics={'/robot/sensors', '/robot/truth'})\n"
              "    n += len(sensors_from_dicts(r.messages('/robot/sensors')))\n"
              "    r.messages('/robot/truth')"),
}


def _peak_mb(how: str, paths: list[Path]) -> tuple[float, int]:
    """(peak resident MB, frames read) of a fresh process that reads ``paths`` the ``how``
    way ("bare": only the imports)."""
    # VmHWM, not ru_maxrss: Linux keeps a process's ru_maxrss across exec, so a child of
    # this (large) process would report at least this one's size; VmHWM is its own memory's
    code = (f"paths = {[str(p) for p in paths]!r}\n{_READ[how]}\n"
            "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')]\n"
            "print(hwm[0].split()[1], n)")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=Path(__file__).resolve().parents[1]).stdout
    kib, n = out.split()[-2:]
    return int(kib) / 1024.0, int(n)  # VmHWM is in kB


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="gaitwise-bench-") as tmp:
        t0 = time.perf_counter()
        paths = _make_logs(Path(tmp))
        print(f"logs: {len(GAITS)} gaits x {HOURS_S / 3600:g} h simulated (patchwork of the "
              f"four thesis terrains), written in {time.perf_counter() - t0:.0f} s")
        bank, cpu, wall = _timed(lambda: train_from_recordings(paths, progress=False))
        _, cpu_b, wall_b = _timed(lambda: _supervised(paths))
        (bare, _), (chunked, n), (whole, _) = (_peak_mb(h, paths) for h in _READ)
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
    print(f"\n{f'reading the {n} frames (peak resident)':<46}{'MB':>8}{'KB/frame':>10}"
          f"{'vs base':>9}")
    for name, mb in (("ours: a chunk of messages at a time", chunked),
                     ("baseline: every message decoded at once", whole)):
        print(f"{name:<46}{mb:>8.0f}{1024 * (mb - bare) / n:>10.2f}{mb / whole:>8.2f}x")
    print(f"{'(the imports alone, not counted per frame)':<46}{bare:>8.0f}")


if __name__ == "__main__":
    main()
