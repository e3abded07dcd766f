"""Recording benchmarks: recorder CPU at 50 Hz, read throughput, replay through the pipeline.

1. Recording cost: the runtime's per-frame message traffic (sensors, truth, power at 50 Hz;
   packet, terrain and gait decision once per leg cycle, ~1.7 Hz) for 10 min of data, with
   the recorder and without it (baseline: the same loop building the same messages). The cost
   is the extra process CPU time per second of recorded data, as % of one core (target <= 5).
2. Reading: every message of a 10 min all-channel recording decoded to dicts by
   ``Recording`` (target >= 100 k msgs/s), baseline mcap's own reader with a JSON decoder.
3. Replay through the whole pipeline as fast as possible (read the file, sensors to columns,
   ``replay_pipeline``) on a simulated beach run, in x real time (target >= 300) of process
   CPU time (stable on a shared machine; wall clock shown too); baseline the same read with
   the frame-by-frame ``step`` path. Needs ``backend.models.store.default_model``.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

from backend.core.schemas import PacketMsg, PowerMsg, TerrainMsg, sensors_msg, truth_msg
from backend.recording.reader import Recording
from backend.recording.synthetic import decision, synthetic_samples
from backend.recording.writer import Recorder

SECONDS = 600
CYCLE_FRAMES = 29  # ~1.7 Hz leg cycles at 50 Hz


def _traffic(samples: list[Any], write: Any) -> None:
    """The runtime's messages for ``samples``; ``write(topic, model, t_ns)``."""
    energy = 0.0
    for i, s in enumerate(samples):
        t = s.frame.t_ns
        write("/robot/sensors", sensors_msg(s.frame, s.gait), t)
        write("/robot/truth", truth_msg(s.truth), t)
        energy += 24.0 * 0.02
        write("/power", PowerMsg(t_ns=t, battery_v=s.frame.battery_v, battery_a=s.frame.battery_a,
                                 power_w=24.0, energy_j=energy, distance_m=0.01 * i,
                                 energy_per_metre_j=None), t)
        if i % CYCLE_FRAMES == CYCLE_FRAMES - 1:
            write("/pipeline/packet", PacketMsg(
                t_ns=t, t_start_ns=t - 580_000_000, cycle_index=i // CYCLE_FRAMES, gait=s.gait,
                features=[0.1 * k for k in range(8)],
                posteriors={"concrete": 0.7, "grass": 0.1, "dry_sand": 0.1, "wet_sand": 0.1},
                label="concrete", usable=True), t)
            write("/pipeline/terrain", TerrainMsg(t_ns=t, terrain="concrete", confidence=0.9,
                                                  strategy="bayes", packets_used=3), t)
            write("/pipeline/gait", decision(t, s.gait, s.gait), t)


def bench_recording_cpu(tmp: Path) -> list[tuple[str, float, str, float | None]]:
    samples = synthetic_samples(SECONDS * 50)
    t0 = time.process_time()
    _traffic(samples, lambda topic, model, t: model.model_dump_json())
    baseline = time.process_time() - t0
    t0 = time.process_time()
    _traffic(samples, lambda topic, model, t: None)
    build_only = time.process_time() - t0
    t0 = time.process_time()
    with Recorder(tmp / "cpu.mcap", metadata={"bench": True}) as rec:
        _traffic(samples, rec.write)
    recorded = time.process_time() - t0
    n = rec.message_count
    cost = (recorded - build_only) / SECONDS * 100
    return [
        ("messages per second of data", n / SECONDS, "msgs/s", None),
        ("loop without recorder (build messages)", build_only / SECONDS * 100, "% core", None),
        ("loop with recorder", recorded / SECONDS * 100, "% core", recorded / build_only),
        ("recording cost (target <= 5)", cost, "% core", None),
        ("  of which JSON serialisation", (baseline - build_only) / SECONDS * 100, "% core",
         None),
    ]


def _timed(fn: Any) -> tuple[Any, float, float]:
    """(result, wall s, process CPU s) of ``fn()``."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def bench_reading(tmp: Path) -> list[tuple[str, float, str, float | None]]:
    from mcap.decoder import DecoderFactory
    from mcap.reader import make_reader

    path = tmp / "cpu.mcap"

    class Json(DecoderFactory):
        def decoder_for(self, message_encoding: str, schema: Any) -> Any:
            return json.loads if message_encoding == "json" else None

    def baseline() -> int:
        with open(path, "rb") as f:
            return sum(1 for _ in make_reader(f, decoder_factories=[Json()])
                       .iter_decoded_messages(log_time_order=False))

    def ours() -> int:
        rec = Recording.open(path)
        return sum(len(rec.messages(topic)) for topic in rec.topics)

    n_base, w_base, c_base = _timed(baseline)
    n, w, c = _timed(ours)
    frames, wf, cf = _timed(lambda: len(Recording.open(path, topics=("/robot/sensors",))
                                        .sensors()))
    return [
        ("mcap reader + json decoder, CPU (baseline)", n_base / c_base, "msgs/s", None),
        ("read all channels, CPU (target >= 100k)", n / c, "msgs/s", c_base / c * n / n_base),
        ("read all channels, wall clock", n / w, "msgs/s", w_base / w * n / n_base),
        ("read sensors to FrameBlock (Recording), CPU", frames / cf, "frames/s", None),
    ]


def bench_replay(tmp: Path) -> list[tuple[str, float, str, float | None]]:
    try:
        from backend.core.settings import load_settings
        from backend.models.store import default_model
    except ImportError as exc:
        return [(f"replay through pipeline: skipped ({exc})", float("nan"), "", None)]
    from backend.live.headless import record_run
    from backend.models.engines import engine_factory
    from backend.replay.whatif import replay_pipeline
    from backend.sources.sim import SimSource
    from pipeline.config import PipelineConfig

    make = engine_factory(default_model(load_settings()))
    path = tmp / "beach.mcap"
    with Recorder(path, metadata={"bench": True}) as rec:
        record_run(SimSource("beach", "A", seed=0, duration_s=300.0), rec)
    track, w_read, c_read = _timed(
        lambda: Recording.open(path, topics=("/robot/sensors",)).sensors())
    data_s = len(track) / 50.0
    _, w_batch, c_batch = _timed(
        lambda: replay_pipeline(track, make(PipelineConfig(), track.gaits[0])))
    engine = make(PipelineConfig(), track.gaits[0])

    def frame_by_frame() -> None:
        for i in range(len(track)):
            engine.step(track.block.frame(i), track.gaits[i])

    _, w_step, c_step = _timed(frame_by_frame)
    c_all, w_all = c_read + c_batch, w_read + w_batch
    return [
        ("read sensors to FrameBlock, CPU", data_s / c_read, "x real time", None),
        ("pipeline frame by frame (step), CPU (baseline)", data_s / c_step, "x real time", None),
        ("pipeline batch (replay_pipeline), CPU", data_s / c_batch, "x real time",
         c_step / c_batch),
        ("read + pipeline, CPU (target >= 300)", data_s / c_all, "x real time",
         (c_read + c_step) / c_all),
        ("read + pipeline, wall clock", data_s / w_all, "x real time",
         (w_read + w_step) / w_all),
    ]


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = bench_recording_cpu(tmp) + bench_reading(tmp) + bench_replay(tmp)
    print(f"{'measure':<46} {'value':>12}  {'unit':<12} {'vs baseline':>11}")
    for name, value, unit, ratio in rows:
        r = f"{ratio:.2f}x" if ratio is not None else ""
        print(f"{name:<46} {value:>12.2f}  {unit:<12} {r:>11}")


if __name__ == "__main__":
    main()
