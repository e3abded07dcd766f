"""Packetizer, classifier bank and training speed (issue 3 sec. 6), against a named baseline.

Baseline (measured in the same run): a plain per-packet scikit-learn pipeline
``StandardScaler -> PCA(2) -> KNeighborsClassifier(3)``, fitted on the same packets with
their true labels and asked ``predict`` one packet at a time.

1. Per frame: ``Packetizer.push`` (median, p99; target median <= 20 us).
2. Per packet, on line: ``ClassifierBank.classify`` (linear and kNN), and the frame push that
   completes a packet plus its classification (target median <= 200 us, p99 <= 1 ms).
3. Training on 2,000 packets (4 terrains): linear (target <= 10 s) and kNN (<= 30 s), CPU
   time of this process (one core; fits run single-threaded).
4. Batch: an hour of frames through ``push_block`` and ``classify_batch`` (target <= 5 s).

Frames come from the simulator (``backend.sim``: a patchwork of the four thesis terrains at
1.332 Hz); without it, from a synthetic walk. Latencies are wall clock (``perf_counter_ns``)
and on a shared machine the p99 includes preemption; medians are robust to it, and the p99 of
the calling thread's CPU time (``thread_time_ns``) is printed beside it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from pipeline.bank import ClassifierBank
from pipeline.frames import FRAME_PERIOD_NS, FrameBlock
from pipeline.gaits import angle_at_phase, get_gait, wrap_angle
from pipeline.packets import Packet, Packetizer

GAIT = "speed_0.4"  # 1.332 Hz, the thesis's four-terrain setting
N_TRAIN = 2000


def _sim_frames(duration_s: float, seed: int) -> tuple[FrameBlock, list[str], str]:
    """Frames and the true terrain per frame; simulator if present, else synthetic."""
    try:
        from backend.sim.courses import get_course
        from backend.sim.simulate import simulate
        from backend.sim.terrains import TERRAINS

        fc = get_gait(GAIT).fc_hz
        course = get_course("patchwork", seed=seed, n_patches=int(duration_s * fc / 20) + 1,
                            fc_hz=fc)
        run = simulate(course, GAIT, seed=seed, duration_s=duration_s)
        names = [t.name if hasattr(t, "name") else str(t) for t in TERRAINS]
        return run.frames, [names[c] for c in run.truth.terrain_code], "simulator"
    except Exception:  # the simulator is another package; fall back to a synthetic walk
        return (*_synthetic_frames(duration_s, seed), "synthetic")


def _synthetic_frames(duration_s: float, seed: int) -> tuple[FrameBlock, list[str]]:
    gait = get_gait(GAIT)
    rng = np.random.default_rng(seed)
    n = int(duration_s * 50)
    t_ns = np.arange(n, dtype=np.int64) * FRAME_PERIOD_NS
    phase = t_ns / 1e9 * gait.fc_hz
    ang = np.stack([angle_at_phase(phase, gait, leg) for leg in range(6)], axis=1)
    terrain = (np.floor(phase / 20) % 4).astype(int)
    level = terrain[:, None] - 1.5
    p = 2 * np.pi * phase[:, None]
    cur = (1 + 0.3 * level) * np.sin(p + np.arange(6)) + 0.3 * rng.normal(size=(n, 6))
    acc = np.column_stack([0.3 * np.cos(p[:, 0]), 0.1 * np.sin(2 * p[:, 0]),
                           9.81 + (1 + 0.2 * level[:, 0]) * np.sin(p[:, 0])])
    acc += 0.3 * rng.normal(size=acc.shape)
    gyr = 0.05 * rng.normal(size=(n, 3))
    names = ("concrete", "grass", "dry_sand", "wet_sand")
    block = FrameBlock(t_ns=t_ns, leg_angle_rad=wrap_angle(ang), motor_current_a=cur,
                       accel_mps2=acc, gyro_radps=gyr, battery_v=np.full(n, 16.0),
                       battery_a=np.ones(n))
    return block, [names[i] for i in terrain]


def _label_packets(packets: list[Packet], block: FrameBlock, terrain: list[str]) -> list[str]:
    mid = np.array([(p.t_start_ns + p.t_end_ns) // 2 for p in packets], dtype=np.int64)
    idx = np.clip(np.searchsorted(block.t_ns, mid), 0, len(block) - 1)
    return [terrain[i] for i in idx]


def _lat(fn: Callable[[], object], n: int, cpu: list[float] | None = None) -> np.ndarray:
    """Wall-clock latency of n calls (us); the thread CPU time of each goes into ``cpu``."""
    out = np.empty(n)
    for i in range(n):
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        fn()
        out[i] = time.perf_counter_ns() - t0
        if cpu is not None:
            cpu.append((time.thread_time_ns() - c0) / 1e3)
    return out / 1e3  # us


def _cycle(fn: Callable[[int], object]) -> Callable[[], object]:
    """A no-argument call that passes 0, 1, 2, ... to ``fn`` (a new packet each call)."""
    counter = iter(range(10**12))
    return lambda: fn(next(counter))


def _row(rows: list[tuple[str, float, str, str, str]], name: str, value: float, unit: str,
         baseline: float | None = None, target: str = "") -> None:
    ratio = f"{baseline / value:.1f}x" if baseline is not None and value > 0 else ""
    rows.append((name, value, unit, ratio, target))


def main() -> None:
    rows: list[tuple[str, float, str, str, str]] = []
    cycles_s = N_TRAIN / get_gait(GAIT).fc_hz + 60.0
    block, terrain, source = _sim_frames(cycles_s, seed=1)
    print(f"frames: {source}, {len(block)} frames ({len(block) / 50 / 60:.1f} min)")

    # 1. per frame
    pk = Packetizer()
    frames = list(block)
    lat = np.empty(len(frames))
    packets: list[Packet] = []
    closing: list[float] = []
    for i, fr in enumerate(frames):
        t0 = time.perf_counter_ns()
        got = pk.push(fr, GAIT)
        lat[i] = time.perf_counter_ns() - t0
        if got:
            packets.extend(got)
            closing.append(lat[i] / 1e3)
    lat /= 1e3
    _row(rows, "packetizer push per frame, median", float(np.median(lat)), "us",
         target="<= 20")
    _row(rows, "packetizer push per frame, p99", float(np.percentile(lat, 99)), "us")
    usable = [p for p in packets if p.usable][:N_TRAIN]
    labels = _label_packets(usable, block, terrain)
    data = np.stack([p.data for p in usable])
    print(f"packets: {len(packets)} ({len(usable)} usable used), terrains "
          f"{sorted(set(labels))}")

    # 3. training (CPU time, before the latency loops so caches are comparable)
    banks: dict[str, ClassifierBank] = {}
    fit_s: dict[str, float] = {}
    for kind in ("linear", "knn"):
        c0 = time.process_time()
        banks[kind] = ClassifierBank().fit(usable, terrain_labels=labels, classifier=kind,
                                           random_state=0)
        fit_s[kind] = time.process_time() - c0
    from sklearn.decomposition import PCA
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    flat = data.reshape(len(data), -1)
    c0 = time.process_time()
    base = make_pipeline(StandardScaler(), PCA(2), KNeighborsClassifier(3)).fit(flat, labels)
    base_fit = time.process_time() - c0
    _row(rows, f"train linear, {len(usable)} packets", fit_s["linear"], "s CPU", base_fit,
         "<= 10")
    _row(rows, f"train kNN, {len(usable)} packets", fit_s["knn"], "s CPU", base_fit, "<= 30")
    _row(rows, "baseline: sklearn pipeline fit (supervised)", base_fit, "s CPU")
    for kind, bank in banks.items():
        _row(rows, f"train accuracy {kind} (unsupervised, named)",
             100 * bank.model(GAIT).info["train_accuracy"], "%")

    # 2. per packet
    sample = usable[:500]
    flats = [p.data.reshape(1, -1) for p in sample]
    base_lat = _lat(_cycle(lambda i: base.predict(flats[i % 500])), 500)
    bmed = float(np.median(base_lat))
    for kind, bank in banks.items():
        def one(i: int, b: ClassifierBank = bank) -> object:
            return b.classify(sample[i % 500])

        cpu: list[float] = []
        c = _lat(_cycle(one), 2000, cpu)
        _row(rows, f"classify per packet ({kind}), median", float(np.median(c)), "us", bmed,
             "<= 200")
        _row(rows, f"classify per packet ({kind}), p99 wall", float(np.percentile(c, 99)),
             "us", float(np.percentile(base_lat, 99)), "<= 1000")
        _row(rows, f"classify per packet ({kind}), p99 thread CPU",
             float(np.percentile(cpu, 99)), "us", target="<= 1000")
    _row(rows, "baseline: sklearn pipeline predict per packet, median", bmed, "us")
    close = np.asarray(closing) + np.median(_lat(lambda: banks["knn"].classify(sample[0]),
                                                  500))
    _row(rows, "push that closes a packet + kNN classify, median", float(np.median(close)),
         "us", bmed, "<= 200")

    # 4. batch: an hour of frames
    hour = FrameBlock.concat([block] * int(np.ceil(180_000 / len(block)))).slice(0, 180_000)
    hour = FrameBlock(t_ns=np.arange(180_000, dtype=np.int64) * FRAME_PERIOD_NS,
                      leg_angle_rad=hour.leg_angle_rad, motor_current_a=hour.motor_current_a,
                      accel_mps2=hour.accel_mps2, gyro_radps=hour.gyro_radps,
                      battery_v=hour.battery_v, battery_a=hour.battery_a)
    c0 = time.process_time()
    hp = Packetizer().push_block(hour, GAIT)
    ok = [p for p in hp if p.usable]
    banks["linear"].classify_batch(GAIT, np.stack([p.data for p in ok]))
    batch_s = time.process_time() - c0
    _row(rows, f"batch: 1 h of frames -> {len(ok)} packets classified", batch_s, "s CPU",
         target="<= 5")

    print(f"{'measure':<58} {'value':>10}  {'unit':<6} {'vs baseline':>11}  {'target':>8}")
    for name, value, unit, ratio, target in rows:
        print(f"{name:<58} {value:>10.2f}  {unit:<6} {ratio:>11}  {target:>8}")


if __name__ == "__main__":
    main()
