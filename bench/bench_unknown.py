"""Cost of the unknown-terrain test on the on-line step (issue 10 §5: <= 50 µs per packet).

Two engines on the same bank and the same frames, one frame at a time (the live path),
stepped alternately so machine load hits both alike: the baseline with
``PipelineConfig(unknown_test=False)`` (the on-line step without the test), ours with it.
Per packet (the frames that complete a leg cycle): median and p99 of each, and the median of
the per-packet difference. Also the test's own call inside the live step (the engine's novelty
hook timed as it runs: matrices cold in the cache between packets) and the bare
``UnknownTest.score`` call repeated on one packet (hot). And what the default stretch rule
("shift": the last 5 packets' mean and spread, ``ShiftStretch``) adds over the per-packet
count rule (``PipelineConfig(unknown_rule="count")``, a third engine stepped in turn).

Run with ``python -m bench unknown``.
"""

from __future__ import annotations

import time

import numpy as np

LIVE_S = 240.0


def _us(values: list[int] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) / 1e3  # ns -> µs


def main() -> None:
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
    count = GaitAdaptation(bank, PipelineConfig(unknown_rule="count"), initial_gait="B")
    by_count: list[int] = []
    over_count: list[int] = []
    clock = time.perf_counter_ns
    in_step: list[int] = []
    hook = with_test._novelty  # the bank's novelty(packet), timed where the engine calls it
    if hook is not None:
        def timed(packet: object) -> object:
            t0 = clock()
            out = hook(packet)
            in_step.append(clock() - t0)
            return out
        with_test._novelty = timed
    base: list[int] = []
    ours: list[int] = []
    diff: list[int] = []
    for i, f in enumerate(frames):
        first, second = (without, with_test) if i % 2 else (with_test, without)
        t0 = clock()
        out_a = first.step(f, "B")
        t1 = clock()
        second.step(f, "B")
        t2 = clock()
        count.step(f, "B")
        t3 = clock()
        if any(isinstance(e, PacketClassified) for e in out_a):
            a, b = t1 - t0, t2 - t1
            t_with, t_without = (a, b) if first is with_test else (b, a)
            ours.append(t_with)
            base.append(t_without)
            diff.append(t_with - t_without)
            by_count.append(t3 - t2)
            over_count.append(t_with - (t3 - t2))
    packet = np.zeros(test.matrix.shape[0]) + test.mean
    calls = []
    for _ in range(2000):
        t0 = clock()
        test.score(packet)
        calls.append(clock() - t0)
    print(f"unknown-terrain test, {len(ours)} packets (gait B, {LIVE_S:.0f} s patchwork walk)")
    print(f"{'per packet':40s} {'median us':>10s} {'p99 us':>8s}")
    print(f"{'baseline: step without the test':40s} {_us(base, 50):10.1f} {_us(base, 99):8.1f}")
    print(f"{'ours: step with the test':40s} {_us(ours, 50):10.1f} {_us(ours, 99):8.1f}")
    print(f"{'added (median of per-packet diffs)':40s} {_us(diff, 50):10.1f}"
          f" {'':8s}  target <= 50 us")
    print(f"{'count rule: step with the test':40s} {_us(by_count, 50):10.1f}"
          f" {_us(by_count, 99):8.1f}")
    print(f"{'shift over count (median of diffs)':40s} {_us(over_count, 50):10.1f}")
    print(f"{'the test inside the step (cold)':40s} {_us(in_step, 50):10.1f}"
          f" {_us(in_step, 99):8.1f}")
    print(f"{'UnknownTest.score alone (hot)':40s} {_us(calls, 50):10.1f} {_us(calls, 99):8.1f}")


if __name__ == "__main__":
    main()
