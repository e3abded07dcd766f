"""GaitAdaptation speed (issue 3 §6), against a plain scikit-learn pipeline in the same run.

1. On-line step latency, live path (``step(frame)``): frames that complete no packet
   (per-frame cost) and frames that complete one (packetizing, classification, the Bayes
   filter and the gait decision), median and p99. Targets: per frame <= 20 µs median;
   per packet <= 200 µs median, p99 <= 1 ms.
   Baseline per packet: ``StandardScaler -> PCA(2) -> KNeighborsClassifier(3)`` fitted on
   the same training packets, ``predict`` on one flattened packet at a time.
2. Batch pipeline over an hour of simulated frames (``step_block``), target <= 5 s.
   Baseline: the same packetizer, then the scikit-learn pipeline's ``predict`` per packet.
3. Training the default bank (the simulated training set, linear), for reference.

Run with ``python -m bench engine``. ``--variants``: only the live per-packet median of the
default config beside ``decision="map"`` (the default before 8803987), ``unknown_test=False``
and both, stepped in turn packet by packet on the same frames (each engine steps the frames up
to and including the one that completes a packet, the order rotating, so each one's packet
step follows its own frames, not another engine's packet), with the sklearn baseline of the
same run.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

HOUR_S = 3600.0
LIVE_S = 120.0


def _pct(values: list[int] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) / 1e3  # ns -> µs


def _row(name: str, ours: float, base: float | None, unit: str, target: str) -> str:
    ratio = f"{base / ours:8.1f}x" if base is not None and ours > 0 else "        -"
    b = f"{base:12.1f}" if base is not None else "           -"
    return f"{name:<34} {ours:12.1f} {b} {ratio}  {unit:<3} {target}"


def _baseline(packets: list[Any], labels: list[str]) -> Any:
    from sklearn.decomposition import PCA
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    X = np.stack([p.data.reshape(-1) for p in packets])
    return make_pipeline(
        StandardScaler(), PCA(n_components=2), KNeighborsClassifier(n_neighbors=3)
    ).fit(X, labels)


VARIANTS: dict[str, dict[str, Any]] = {
    "default (expected, test)": {},
    'decision="map"': {"decision": "map"},
    "unknown_test=False": {"unknown_test": False},
    'map, no test': {"decision": "map", "unknown_test": False},
}


def variants(rounds: int = 3) -> None:
    """Per-packet step median of each config in VARIANTS beside the sklearn baseline."""
    from backend.models.training import train_bank
    from backend.models.training_sets import simulated_training_runs
    from backend.sim.courses import get_course
    from backend.sim.simulate import simulate
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation
    from pipeline.events import PacketClassified
    from pipeline.learning import packetize_runs
    from pipeline.packets import Packetizer

    runs = simulated_training_runs(seed=0)
    bank = train_bank(runs, seed=0)
    train_packets, train_labels = packetize_runs(runs)
    base = _baseline(
        [p for p in train_packets if p.gait == "B"],
        [lab for p, lab in zip(train_packets, train_labels, strict=True) if p.gait == "B"],
    )
    course = get_course("patchwork", seed=42, transition_cycles=20, n_patches=40)
    live = simulate(course, "B", seed=42, duration_s=LIVE_S)
    frames = [live.frames.frame(i) for i in range(len(live.frames))]
    gaits = live.truth.gait.tolist()
    scout = GaitAdaptation(bank, PipelineConfig(), initial_gait="B")
    ends = [i for i, (f, g) in enumerate(zip(frames, gaits, strict=True))
            if any(isinstance(e, PacketClassified) for e in scout.step(f, g))]
    flat = [p.data.reshape(1, -1) for p in Packetizer().push_block(live.frames, gaits)
            if p.usable]
    names = list(VARIANTS)
    times: dict[str, list[int]] = {n: [] for n in names}
    base_packet: list[int] = []
    clock = time.perf_counter_ns
    for _ in range(rounds):
        engines = {n: GaitAdaptation(bank, PipelineConfig(**VARIANTS[n]), initial_gait="B")
                   for n in names}
        start = 0
        for j, end in enumerate(ends):
            order = names[j % len(names):] + names[:j % len(names)]
            for n in order:
                eng = engines[n]
                for i in range(start, end):
                    eng.step(frames[i], gaits[i])
                s = clock()
                eng.step(frames[end], gaits[end])
                times[n].append(clock() - s)
            start = end + 1
        for x in flat:
            s = clock()
            base.predict(x)
            base_packet.append(clock() - s)
    b50 = _pct(base_packet, 50)
    print(f"live per packet, {len(ends)} packets x {rounds} rounds; sklearn predict median "
          f"{b50:.1f} µs (the baseline, same run)")
    print(f"{'config':<34} {'median µs':>12} {'p99 µs':>12} {'ratio':>9}")
    for n in names:
        print(f"{n:<34} {_pct(times[n], 50):12.1f} {_pct(times[n], 99):12.1f} "
              f"{b50 / _pct(times[n], 50):8.1f}x")


def main(argv: list[str] | None = None) -> None:
    if argv and "--variants" in argv:
        variants()
        return
    if argv:
        raise SystemExit(f"bench engine: unknown options {argv} (only --variants)")
    from backend.models.training import train_bank
    from backend.models.training_sets import simulated_training_runs
    from backend.sim.courses import get_course
    from backend.sim.simulate import simulate
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation
    from pipeline.learning import packetize_runs
    from pipeline.packets import Packetizer

    t0 = time.perf_counter()
    runs = simulated_training_runs(seed=0)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    bank = train_bank(runs, seed=0)
    t_train = time.perf_counter() - t0
    train_packets, train_labels = packetize_runs(runs)
    n_train = len(train_packets)
    base = _baseline(
        [p for p in train_packets if p.gait == "B"],
        [lab for p, lab in zip(train_packets, train_labels, strict=True) if p.gait == "B"],
    )

    # 1. live path: one frame at a time, gait B on a patchwork course.
    course = get_course("patchwork", seed=42, transition_cycles=20, n_patches=40)
    live = simulate(course, "B", seed=42, duration_s=LIVE_S)
    engine = GaitAdaptation(bank, PipelineConfig(), initial_gait="B")
    frames = [live.frames.frame(i) for i in range(len(live.frames))]
    gaits = live.truth.gait.tolist()
    per_frame: list[int] = []
    per_packet: list[int] = []
    clock = time.perf_counter_ns
    for frame, gait in zip(frames, gaits, strict=True):
        s = clock()
        out = engine.step(frame, gait)
        dt = clock() - s
        (per_packet if out else per_frame).append(dt)
    packets = Packetizer().push_block(live.frames, gaits)
    flat = [p.data.reshape(1, -1) for p in packets if p.usable]
    base_packet: list[int] = []
    for x in flat:
        s = clock()
        base.predict(x)
        base_packet.append(clock() - s)

    # 2. batch: an hour of frames.
    hour_course = get_course("patchwork", seed=43, transition_cycles=20, n_patches=400)
    hour = simulate(hour_course, "B", seed=43, duration_s=HOUR_S)
    hour_gaits = hour.truth.gait.tolist()
    engine = GaitAdaptation(bank, PipelineConfig(), initial_gait="B")
    t0 = time.perf_counter()
    events = engine.step_block(hour.frames, hour_gaits)
    t_batch = time.perf_counter() - t0
    t0 = time.perf_counter()
    hour_packets = Packetizer().push_block(hour.frames, hour_gaits)
    for p in hour_packets:
        if p.usable:
            base.predict(p.data.reshape(1, -1))
    t_base_batch = time.perf_counter() - t0

    print(
        f"training set: {len(runs)} simulated walks in {t_sim:.1f} s; {n_train} labelled packets; "
        f"bank {sorted(bank.gaits)} trained in {t_train:.1f} s (linear)"
    )
    print(
        f"live: {len(frames)} frames, {len(per_packet)} with a packet; "
        f"batch: {len(hour.frames)} frames ({HOUR_S / 3600:.0f} h), {len(events)} events"
    )
    print(f"{'measure':<34} {'gaitwise':>12} {'sklearn':>12} {'ratio':>9}  unit target")
    print(_row("per frame, median", _pct(per_frame, 50), None, "µs", "<= 20 µs"))
    print(_row("per frame, p99", _pct(per_frame, 99), None, "µs", ""))
    print(
        _row("per packet, median", _pct(per_packet, 50), _pct(base_packet, 50), "µs", "<= 200 µs")
    )
    print(_row("per packet, p99", _pct(per_packet, 99), _pct(base_packet, 99), "µs", "<= 1000 µs"))
    print(_row("batch, one hour of frames", t_batch, t_base_batch, "s", "<= 5 s"))


if __name__ == "__main__":
    main(sys.argv[1:])
