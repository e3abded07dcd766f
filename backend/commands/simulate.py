"""``gaitwise simulate``: a headless simulated run recorded to MCAP (fixed gait or adaptive)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="a headless simulated run to an MCAP file (fixed gait or adaptive)",
        description="Simulate the robot on a course and record every channel (sensors, "
        "ground truth, power, pipeline packets, terrain estimates and gait decisions) to an "
        "MCAP file, as fast as possible or paced in real time. With --adaptive the pipeline's "
        "decisions switch the gait; with --gait the gait stays fixed while the pipeline still "
        "runs and explains (if a trained model is available). Without -o the run goes to the "
        "recordings folder under a sortable unique name.",
    )
    p.add_argument("--course", default=None, help="course name: beach, patchwork, "
                   "thesis-trials, surf-drill (default GAITWISE_COURSE or beach)")
    p.add_argument("--seed", type=int, default=None, help="seed of the run (default 0)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--gait", default=None, help="fixed gait, a catalogue name (default A)")
    mode.add_argument("--adaptive", action="store_true",
                      help="let the pipeline switch gaits (needs a trained model)")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--duration", type=float, default=None, metavar="S",
                      help="simulated seconds to run")
    stop.add_argument("--distance", type=float, default=None, metavar="M",
                      help="metres to travel (default: the whole course)")
    p.add_argument("--realtime", action="store_true", help="pace frames at 50 Hz wall time")
    p.add_argument("-o", "--output", default=None, metavar="RUN.mcap", help="output file")
    p.add_argument("--recordings-dir", default=None, metavar="DIR",
                   help="folder for the run when -o is not given")
    p.add_argument("--leg-type", choices=("rhex", "ninja"), default=None,
                   help="leg type (default rhex)")
    p.add_argument("--no-pipeline", action="store_true",
                   help="fixed gait only: record sensors, truth and power without the pipeline")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="model file the pipeline runs (default GAITWISE_MODEL, else the "
                   "models folder's default.json, else the simulated training set's)")
    p.add_argument("--models-dir", default=None, metavar="DIR",
                   help="models folder (default GAITWISE_MODELS_DIR, else the per-user cache "
                   "folder)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def _engine(settings: Any, adaptive: bool, no_pipeline: bool, gait: str,
            notes: list[str]) -> tuple[Any, Any, str | None]:
    """(engine or None, pipeline config or None, model hash)."""
    if no_pipeline:
        if adaptive:
            raise ValueError("--adaptive needs the pipeline; drop --no-pipeline")
        if settings.model is not None:
            raise ValueError("a model (--model or GAITWISE_MODEL) needs the pipeline; drop "
                             "--no-pipeline")
        return None, None, None
    from backend.core.errors import ModelFileError
    from backend.models.engines import engine_factory
    from backend.models.engines import model_hash_of as model_hash
    from backend.models.store import SIMULATOR_FRAMES, TRAIN_FOR_THE_SIMULATOR, console_model
    from backend.models.training_sets import robot_profile
    from pipeline.config import PipelineConfig

    try:  # the simulator logs all 13 sensors, with gaitwise's joint names
        model, _ = console_model(settings, profile=robot_profile(),
                                 advice=TRAIN_FOR_THE_SIMULATOR,
                                 frames=SIMULATOR_FRAMES)
    except ModelFileError as exc:
        if adaptive or settings.model is not None:  # asked for: refused, not a note
            raise ValueError(f"{'--adaptive needs a' if adaptive else 'the'} model for the "
                             f"simulator: {exc}") from None
        notes.append(f"no pipeline events recorded: {exc}")
        return None, None, None
    config = getattr(model, "config", None) or PipelineConfig()
    return engine_factory(model)(config, gait), config, model_hash(model)


def run(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from backend.core.settings import load_settings
    from backend.live.headless import record_run
    from backend.recording.writer import Recorder, recording_path
    from backend.sim.courses import get_course
    from backend.sources.sim import SimSource
    from pipeline.gaits import get_gait

    settings = load_settings(course=args.course, seed=args.seed, leg_type=args.leg_type,
                             recordings_dir=args.recordings_dir, model=args.model,
                             models_dir=args.models_dir)
    for name, value in (("--duration", args.duration), ("--distance", args.distance)):
        if value is not None and not value > 0:
            raise ValueError(f"{name} must be > 0, got {value}")
    course = get_course(settings.course, seed=settings.seed)
    gait = get_gait(args.gait or "A")
    distance = args.distance if args.duration is None else None
    if args.duration is None and distance is None:
        distance = course.length_m
    notes: list[str] = []
    engine, config, mhash = _engine(settings, args.adaptive, args.no_pipeline, gait.name, notes)
    out = Path(args.output) if args.output else recording_path(
        settings.recordings_dir, course=course.name, seed=settings.seed)
    metadata = {
        "course": course.name, "seed": settings.seed, "leg_type": settings.leg_type,
        "source": "sim", "mode": "adaptive" if args.adaptive else "fixed",
        "initial_gait": gait.name, "model_hash": mhash or "",
        "config": {"pipeline": config.to_dict() if config is not None else None,
                   "course": course.name, "seed": settings.seed,
                   "leg_type": settings.leg_type, "duration_s": args.duration,
                   "distance_m": distance, "realtime": args.realtime},
    }
    source = SimSource(course, gait, seed=settings.seed, leg_type=settings.leg_type,
                       realtime=args.realtime, duration_s=args.duration)
    total = args.duration if args.duration is not None else distance
    unit = "s" if args.duration is not None else "m"
    show = not args.json and sys.stderr.isatty()
    with Progress(TextColumn(f"simulating {course.name}"), BarColumn(),
                  TextColumn("{task.completed:.1f}/{task.total:.1f} " + unit),
                  TimeElapsedColumn(), disable=not show, transient=True) as prog:
        task = prog.add_task("run", total=total)

        def tick(s: Any) -> None:
            prog.update(task, completed=min(total, s.duration_s if unit == "s" else s.distance_m))

        with Recorder(out, metadata=metadata) as rec:
            summary = record_run(source, rec, engine=engine, adaptive=args.adaptive,
                                 distance_m=distance, progress=tick)
    if rec.error:
        raise ValueError(rec.error)
    if engine is not None:
        from backend.live.run_notes import run_notes
        from pipeline.learning import bank_gaits

        notes.extend(run_notes(summary.warnings, packets_seen=summary.packets_seen,
                               packets=config.packets, walked=summary.gaits,
                               trained=bank_gaits(getattr(engine, "bank", None)),
                               leg_turned=summary.leg_turned))
    result = {"output": str(out), "frames": summary.frames, "duration_s": summary.duration_s,
              "distance_m": summary.distance_m, "energy_j": summary.energy_j,
              "energy_per_metre_j": summary.energy_per_metre_j,
              "gait_switches": summary.gait_switches, "gaits": summary.gaits,
              "terrains": summary.terrains, "messages": rec.message_count,
              "size_bytes": out.stat().st_size, "notes": notes}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"recorded {summary.frames} frames ({summary.duration_s:.1f} s, "
          f"{summary.distance_m:.1f} m, {summary.energy_j:.0f} J) to {out}")
    print(f"  gaits: {', '.join(summary.gaits)}; switches: {summary.gait_switches}; "
          f"terrains: {', '.join(summary.terrains)}")
    print(f"  {rec.message_count} messages, {out.stat().st_size / 1e6:.2f} MB")
    for n in notes:
        print(f"  note: {n}")
    return 0
