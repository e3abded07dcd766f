"""Cost of the unknown-terrain test on the on-line step (issue 10 §5: <= 50 µs per packet).

Two engines on the same bank and the same frames, one frame at a time (the live path): the
baseline with ``PipelineConfig(unknown_test=False)`` (the on-line step without the test), ours
with it. They take turns packet by packet: each steps the frames up to and including the one
that completes the next packet (the order swapping every packet), so each engine's packet step
follows its own ~30 frames without a packet, as in the live loop, and never the other
engine's packet step (whose numpy and BLAS code it would find warm). Per packet: median and p99
of each, and the median of the per-packet difference, over PASSES passes of the walk.

The row "added, frame-alternated" is the measure this bench printed before: the engines took
turns frame by frame, so on a packet's frame one of them stepped it right after the other had
(warm): the second is ~100-200 µs faster, and the median of the differences depended on how
many packets each engine happened to get first (it moved 3 -> 47 µs between runs of one tree).

Also the test's own calls inside the live step (the stretch's ``project``, which also gives
the classifier's features, and ``judge``, timed as they run in a pass of their own: cold
between packets) and the bare ``UnknownTest.score`` call repeated on one packet (hot).

Run with ``python -m bench unknown``. ``--before TREE`` measures the code in TREE too (``git
archive <commit> | tar -x -C TREE``; the same measurement, this file, run with TREE's pipeline
and backend), ``--rounds N`` times each in turn (before, this tree, before, ...: one process
per measurement, so machine load is shared alike), and prints every round's numbers and
their median beside each other, with the load average (1 min) at each start.

``--ab TREE`` (one process, the closest comparison on a noisy machine): TREE's
``pipeline/engine.py`` and ``pipeline/identify/unknown.py`` loaded beside this tree's (every
other module this tree's; the bank's tests rebuilt as TREE's ``UnknownTest`` from their
``to_dict``), four engines (before / this tree, each without and with the test) taking turns
packet by packet in rotating order on the same frames, ``--rounds`` passes; per packet the
added cost of each tree is its with-test step minus its own without-test step.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

LIVE_S = 240.0
PASSES = 2
ROOT = Path(__file__).resolve().parents[1]
ROWS = [  # key, label, with a p99
    ("base", "baseline: step without the test", True),
    ("ours", "ours: step with the test", True),
    ("added", "added (median of per-packet diffs)", False),
    ("added_frames", "added, frame-alternated (old measure)", False),
    ("in_step", "the test's calls in the step (cold)", True),
    ("hot", "UnknownTest.score alone (hot)", True),
]


def _us(values: list[int] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) / 1e3  # ns -> µs


def measure() -> dict[str, Any]:
    """The numbers of one run (µs), of the code this process imports."""
    from backend.models.training import train_bank
    from backend.models.training_sets import simulated_training_runs
    from backend.sim.courses import get_course
    from backend.sim.simulate import simulate
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation
    from pipeline.events import PacketClassified

    runs = simulated_training_runs(seed=0, gaits=("B",), swim=False, wade=False)
    bank = train_bank(runs, seed=0)
    test = bank.model("B").unknown
    assert test is not None, "the bank has no unknown-terrain test"
    course = get_course("patchwork", seed=42, transition_cycles=20, n_patches=40)
    live = simulate(course, "B", seed=42, duration_s=LIVE_S)
    frames = [live.frames.frame(i) for i in range(len(live.frames))]
    without = GaitAdaptation(bank, PipelineConfig(unknown_test=False), initial_gait="B")
    with_test = GaitAdaptation(bank, PipelineConfig(), initial_gait="B")
    scout = GaitAdaptation(bank, PipelineConfig(unknown_test=False), initial_gait="B")
    clock = time.perf_counter_ns
    in_step: list[int] = []
    # the test's own calls, timed where the engine makes them: the stretch's project and
    # judge (one packet's two halves), or in a tree before them (--before) the engine's
    # novelty hook
    shift = with_test._shift
    timed_at: list[tuple[str, Any]] = []
    if hasattr(shift, "project"):
        project, judge = shift.project, shift.judge
        t_project = [0]

        def timed_project(*args: Any) -> Any:
            t0 = clock()
            out = project(*args)
            t_project[0] = clock() - t0
            return out

        def timed_judge(*args: Any) -> Any:
            t0 = clock()
            out = judge(*args)
            in_step.append(t_project[0] + clock() - t0)
            return out
        timed_at = [("project", timed_project), ("judge", timed_judge)]
    else:
        hook = with_test._check_unknown

        def timed(*args: Any) -> Any:
            t0 = clock()
            out = hook(*args)
            in_step.append(clock() - t0)
            return out
        timed_at = [("_check_unknown", timed)]
    old_diff: list[int] = []
    for i, f in enumerate(frames):
        first, second = (without, with_test) if i % 2 else (with_test, without)
        t0 = clock()
        out_a = first.step(f, "B")
        t1 = clock()
        second.step(f, "B")
        t2 = clock()
        if any(isinstance(e, PacketClassified) for e in out_a):
            a, b = t1 - t0, t2 - t1
            old_diff.append(a - b if first is with_test else b - a)
    ends = [i for i, f in enumerate(frames)
            if any(isinstance(e, PacketClassified) for e in scout.step(f, "B"))]
    base: list[int] = []
    ours: list[int] = []
    diff: list[int] = []
    # PASSES passes for the step's cost, then one with the hook timed (its timer, two clock
    # reads and an append, is not the engine's cost, so it is out of the passes before)
    for p in range(PASSES + 1):
        if p == PASSES:
            for name, fn in timed_at:
                setattr(shift if name != "_check_unknown" else with_test, name, fn)
        without.reset()
        with_test.reset()
        start = 0
        for j, end in enumerate(ends):
            pair = (without, with_test) if j % 2 else (with_test, without)
            took = {}
            for eng in pair:
                for f in frames[start:end]:
                    eng.step(f, "B")
                t0 = clock()
                eng.step(frames[end], "B")
                took[id(eng)] = clock() - t0
            start = end + 1
            if p == PASSES:
                continue
            ours.append(took[id(with_test)])
            base.append(took[id(without)])
            diff.append(took[id(with_test)] - took[id(without)])
    packet = np.zeros(test.matrix.shape[0]) + test.mean
    calls = []
    for _ in range(2000):
        t0 = clock()
        test.score(packet)
        calls.append(clock() - t0)
    out: dict[str, Any] = {"packets": len(ours), "load": os.getloadavg()[0]}
    for key, values in (("base", base), ("ours", ours), ("added", diff),
                        ("added_frames", old_diff), ("in_step", in_step), ("hot", calls)):
        out[key] = (_us(values, 50), _us(values, 99))
    return out


def _table(header: str, columns: list[tuple[str, dict[str, Any]]]) -> None:
    print(header)
    print(f"{'per packet, median (p99) us':40s} " + " ".join(f"{n:>16s}" for n, _ in columns))
    for key, label, p99 in ROWS:
        cells = []
        for _, r in columns:
            med, q99 = r[key]
            cells.append(f"{med:8.1f} ({q99:5.0f})" if p99 else f"{med:16.1f}")
        target = "  target <= 50 us" if key == "added" else ""
        print(f"{label:40s} " + " ".join(f"{c:>16s}" for c in cells) + target)


def _run_tree(root: Path) -> dict[str, Any]:
    """measure() in a child process that imports the pipeline and backend of ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    done = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker"],
                          cwd=root, env=env, capture_output=True, text=True, timeout=600,
                          check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the measurement in {root} failed: {done.stderr.strip()[-500:]}")
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    if not str(result.get("pipeline", "")).startswith(str(root.resolve())):
        raise RuntimeError(f"the child imported {result.get('pipeline')}, not {root}'s code")
    return result


def _median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    return {key: (float(np.median([r[key][0] for r in runs])),
                  float(np.median([r[key][1] for r in runs]))) for key, _, _ in ROWS}


def _load(root: Path, rel: str, name: str) -> Any:
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, root / rel)
    if spec is None or spec.loader is None:
        raise RuntimeError(f"cannot load {root / rel}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def ab(root: Path, passes: int) -> None:
    """Before (TREE's engine and unknown test) and this tree in one process; see --ab."""
    import copy

    from backend.models.training import train_bank
    from backend.models.training_sets import simulated_training_runs
    from backend.sim.courses import get_course
    from backend.sim.simulate import simulate
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation
    from pipeline.events import PacketClassified

    old_unknown = _load(root, "pipeline/identify/unknown.py", "_before_unknown")
    # TREE's engine imports TREE's stretch classes (ShiftStretch), not this tree's.
    ours = sys.modules["pipeline.identify.unknown"]
    sys.modules["pipeline.identify.unknown"] = old_unknown
    try:
        old_engine = _load(root, "pipeline/engine.py", "_before_engine")
    finally:
        sys.modules["pipeline.identify.unknown"] = ours
    runs = simulated_training_runs(seed=0, gaits=("B",), swim=False, wade=False)
    bank = train_bank(runs, seed=0)
    old_bank = copy.deepcopy(bank)
    for m in old_bank.models.values():
        if m.unknown is not None:
            m.unknown = old_unknown.UnknownTest.from_dict(m.unknown.to_dict())
    course = get_course("patchwork", seed=42, transition_cycles=20, n_patches=40)
    live = simulate(course, "B", seed=42, duration_s=LIVE_S)
    frames = [live.frames.frame(i) for i in range(len(live.frames))]
    scout = GaitAdaptation(bank, PipelineConfig(unknown_test=False), initial_gait="B")
    ends = [i for i, f in enumerate(frames)
            if any(isinstance(e, PacketClassified) for e in scout.step(f, "B"))]
    engines = {
        ("before", False): old_engine.GaitAdaptation(old_bank, PipelineConfig(unknown_test=False),
                                                     initial_gait="B"),
        ("before", True): old_engine.GaitAdaptation(old_bank, PipelineConfig(),
                                                    initial_gait="B"),
        ("this tree", False): GaitAdaptation(bank, PipelineConfig(unknown_test=False),
                                             initial_gait="B"),
        ("this tree", True): GaitAdaptation(bank, PipelineConfig(), initial_gait="B"),
    }
    keys = list(engines)
    took: dict[tuple[str, bool], list[int]] = {key: [] for key in keys}
    clock = time.perf_counter_ns
    load0 = os.getloadavg()[0]
    for _ in range(max(1, passes)):
        for eng in engines.values():
            eng.reset()
        start = 0
        for j, end in enumerate(ends):
            for key in keys[j % 4:] + keys[:j % 4]:
                eng = engines[key]
                for f in frames[start:end]:
                    eng.step(f, "B")
                t0 = clock()
                eng.step(frames[end], "B")
                took[key].append(clock() - t0)
            start = end + 1
    load1 = os.getloadavg()[0]
    print(f"unknown-terrain test, in one process: {len(ends)} packets x {passes} passes (gait B, "
          f"{LIVE_S:.0f} s patchwork walk); before = {root}'s engine.py and unknown.py; load "
          f"{load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores")
    print(f"{'per packet':34s} {'before':>16s} {'this tree':>16s}")
    rows = {}
    for tree in ("before", "this tree"):
        w = np.asarray(took[(tree, True)], dtype=np.float64)
        wo = np.asarray(took[(tree, False)], dtype=np.float64)
        rows[tree] = (np.median(wo) / 1e3, np.median(w) / 1e3, np.median(w - wo) / 1e3)
    for i, label in enumerate(("step without the test, median", "step with the test, median",
                               "added (median of per-packet diffs)")):
        print(f"{label:34s} {rows['before'][i]:13.1f} us {rows['this tree'][i]:13.1f} us"
              + ("  target <= 50 us" if i == 2 else ""))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench unknown")
    ap.add_argument("--before", type=Path, default=None, metavar="TREE",
                    help="also measure the code in TREE (`git archive <commit> | tar -x -C "
                    "TREE`), in turn with this tree's")
    ap.add_argument("--ab", type=Path, default=None, metavar="TREE",
                    help="TREE's engine and unknown test beside this tree's, in one process")
    ap.add_argument("--rounds", type=int, default=1, help="measurements of each tree")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv or [])
    if args.worker:
        import pipeline
        print(json.dumps({**measure(), "pipeline": str(Path(pipeline.__file__).resolve())}))
        return
    if args.ab is not None:
        ab(args.ab, max(args.rounds, 1))
        return
    desc = f"unknown-terrain test (gait B, {LIVE_S:.0f} s patchwork walk x {PASSES})"
    if args.before is None and args.rounds == 1:
        r = measure()
        _table(f"{desc}, {r['packets']} packets; load {r['load']:.1f} on {os.cpu_count()} "
               "cores", [("this tree", r)])
        return
    trees = [("before", args.before)] if args.before is not None else []
    trees.append(("this tree", ROOT))
    runs: dict[str, list[dict[str, Any]]] = {label: [] for label, _ in trees}
    for _ in range(max(1, args.rounds)):
        for label, root in trees:
            runs[label].append(_run_tree(root))
    columns = []
    for label, _ in trees:
        for i, r in enumerate(runs[label]):
            columns.append((f"{label} {i + 1}", r))
    loads = ", ".join(f"{label} {i + 1}: {r['load']:.1f}" for label, _ in trees
                      for i, r in enumerate(runs[label]))
    _table(f"{desc}, {runs['this tree'][0]['packets']} packets; load at each start "
           f"({os.cpu_count()} cores): {loads}", columns)
    _table("medians of the rounds", [(f"{label} (median)", _median_of(runs[label]))
                                     for label, _ in trees])


if __name__ == "__main__":
    main(sys.argv[1:])
