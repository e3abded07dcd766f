"""``gaitwise replay``: a recording through the pipeline, headless; what-if with --config."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "replay",
        help="run a recording through the pipeline; --config/--compare for what-if",
        description="Run the recorded /robot/sensors (with the gait each frame was walked "
        "with) through the pipeline as fast as possible. With --config ALT.toml the pipeline "
        "uses that configuration (PipelineConfig fields, top level or in a [pipeline] table; "
        "fields not given keep the recorded values). With --compare it reports every stretch "
        "where the terrain estimates and gait decisions differ from the recorded ones, with "
        "times, and the resulting time and energy difference, estimated from the utility "
        "tables (speed and J/m per terrain x fc) on the true terrain when the recording has "
        "ground truth, else on the recorded estimates.",
    )
    p.add_argument("recording", metavar="RUN.mcap", help="a finished gaitwise recording")
    p.add_argument("--config", metavar="ALT.toml", default=None,
                   help="alternative pipeline configuration (TOML)")
    p.add_argument("--compare", action="store_true",
                   help="report differences from the recorded run (what-if)")
    p.add_argument("--models-dir", default=None, metavar="DIR",
                   help="trained models (default GAITWISE_MODELS_DIR, else the per-user "
                   "cache folder)")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="model file to replay with (GAITWISE_MODEL; default: the models "
                   "folder's default.json, else the simulated training set's model); one "
                   "trained on another robot profile than the recording's is refused")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def _progress(enabled: bool) -> Any:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("replaying {task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total} frames"), TimeRemainingColumn(),
                    disable=not enabled, transient=True)


def _truth_timeline(rec: Any) -> Any:
    from backend.replay.whatif import Timeline

    rows = rec.messages("/robot/truth")
    t: list[int] = []
    v: list[str] = []
    for r in rows:
        if not v or r["terrain"] != v[-1]:
            t.append(r["t_ns"])
            v.append(r["terrain"])
    return Timeline(t, v) if t else None


def _load_model(args: argparse.Namespace, metadata: dict[str, Any],
                frames: tuple[float, str]) -> Any:
    """The model to replay with (``--model`` or the default), checked against the robot
    profile, the packet kind the recording was made with and (a window model) its frames'
    rate (``ModelFileError``: exit 2, one line)."""
    from backend.core.settings import load_settings
    from backend.models.store import check_recording, console_model
    from backend.models.training_sets import robot_profile

    settings = load_settings(models_dir=args.models_dir, model=args.model)
    # Progress (if the default model must be trained first) goes to stderr: a bar on a
    # terminal, else a line every ~10 %.
    bank, path = console_model(settings, profile=robot_profile(metadata), progress=True,
                               frames=frames)
    check_recording(bank, metadata, where=f"file {path}" if path.exists()
                    else "(the simulated training set's)")
    return bank


def _trained_classifier(model: Any) -> str | None:
    """The classifier the model was trained with, as its training notes say (or None)."""
    trained = (getattr(model, "training", None) or {}).get("classifier")
    return None if trained is None else str(trained)


def _model_for_classifier(model: Any, classifier: str, args: argparse.Namespace,
                          show: bool, notes: list[str]) -> Any:
    """A bank trained with ``classifier``: the classifier is part of the trained model, so a
    what-if on it needs a bank trained that way (trained once on the simulated set, cached
    beside the default model)."""
    trained = _trained_classifier(model)
    if trained is None or trained == classifier:
        return model

    from backend.core.settings import load_settings
    from backend.models.store import load_bank, models_dir, save_bank
    from backend.models.training import train_simulated

    settings = load_settings(models_dir=args.models_dir)
    path = models_dir(settings) / f"default-{classifier}.json"
    try:
        bank = load_bank(path)
    except Exception:
        bank = train_simulated(classifier=classifier, seed=settings.seed, progress=show)
        save_bank(bank, path)
    notes.append(f"classifier {classifier!r}: used a bank trained with it ({path}); the "
                 f"model loaded was trained with {trained!r}")
    return bank


def run(args: argparse.Namespace) -> int:
    from backend.live.run_notes import run_notes
    from backend.models.engines import engine_factory
    from backend.models.engines import model_hash_of as model_hash
    from backend.models.training_sets import profiles_agree, robot_profile
    from backend.recording.reader import Recording, frames_rate_hz
    from backend.replay.whatif import (
        PipelineRun,
        compare,
        config_changes,
        load_config_file,
        recorded_config,
        replay_pipeline,
        with_overrides,
    )
    from pipeline.config import CLASSIFIERS
    from pipeline.events import PacketClassified
    from pipeline.learning import bank_gaits
    from pipeline.packets import SENSOR_NAMES

    rec = Recording.open(args.recording)
    track = rec.sensors()
    notes = list(rec.notes)
    frames_note = track.problems_note()
    if frames_note:
        notes.append(frames_note)
    model = _load_model(args, rec.metadata,
                        (frames_rate_hz(track.block.t_ns), f"the recording {rec.path.name}"))
    base, note = recorded_config(rec.metadata)
    if note:
        notes.append(note)
        # A recording that does not state its pipeline is cut the way the model was trained,
        # and classified with the classifier it was trained with (else the default config's
        # "linear" swapped a kNN model for the simulated default-linear bank).
        from backend.models.store import model_packets, model_window_rate

        kind, window_s = model_packets(model)
        trained = _trained_classifier(model)
        base = with_overrides(base, {"packets": kind, "window_s": window_s,
                                     "window_rate_hz": model_window_rate(model),
                                     **({"classifier": trained} if trained in CLASSIFIERS
                                        else {})})
    alt = with_overrides(base, load_config_file(args.config)) if args.config else base
    show = not args.json and sys.stderr.isatty()
    h = model_hash(model)
    if h and rec.metadata.get("model_hash") and h != rec.metadata["model_hash"]:
        notes.append(f"recorded with model {rec.metadata['model_hash']}, replayed with {h}")
    banks = {cfg.classifier: _model_for_classifier(model, cfg.classifier, args, show, notes)
             for cfg in (base, alt)}
    makers = {c: engine_factory(bank) for c, bank in banks.items()}

    def run_with(cfg: Any, label: str) -> tuple[list[Any], float]:
        engine = makers[cfg.classifier](cfg, track.gaits[0])
        with _progress(show) as prog:
            task = prog.add_task(label, total=len(track))
            t0 = time.perf_counter()
            events = replay_pipeline(track, engine,
                                     progress=lambda done, _n: prog.update(task, completed=done))
            return events, time.perf_counter() - t0

    events, wall_s = run_with(alt, "alternative")
    duration_s = (int(track.block.t_ns[-1]) - int(track.block.t_ns[0])) / 1e9 + 0.02
    alt_run = PipelineRun.from_events(events)
    out: dict[str, Any] = {
        "recording": str(rec.path), "frames": len(track), "duration_s": duration_s,
        "replay_wall_s": wall_s, "speed_x_realtime": duration_s / wall_s if wall_s else None,
        "config": alt.to_dict(),
        "config_changes": {k: {"recorded": a, "alternative": b}
                           for k, (a, b) in config_changes(base, alt).items()},
        "terrain_estimates": len(alt_run.terrain.t_ns), "gait_decisions": len(alt_run.gait.t_ns),
        "gait_switches": alt_run.switches,
        **_what_it_found(alt_run, int(track.block.t_ns[0]), int(track.block.t_ns[-1])),
        "recorded_frames": track.file_frames or len(track), "unusable_frames": track.unusable,
        "frame_problems": dict(track.problems), "pipeline_warnings": _warnings(events),
        "notes": notes,
    }
    import numpy as np

    angle = track.block.leg_angle_rad[:, 0]
    angle = angle[np.isfinite(angle)]  # (a NaN is a dropout, not a leg that never turned)
    notes.extend(run_notes(out["pipeline_warnings"],
                           packets_seen=sum(isinstance(e, PacketClassified) for e in events),
                           packets=alt.packets, walked=track.gaits,
                           trained=bank_gaits(banks[alt.classifier]),
                           leg_turned=bool(angle.size and np.ptp(angle) > 1e-9)))
    if args.compare:
        if rec.topics.get("/pipeline/gait") or rec.topics.get("/pipeline/terrain"):
            recorded = PipelineRun.from_recording(rec)
        else:
            notes.append("the recording has no pipeline events: compared with a replay under "
                         "the recorded configuration")
            recorded = PipelineRun.from_events(run_with(base, "recorded config")[0])
        report = compare(track, recorded, alt_run, truth_terrain=_truth_timeline(rec))
        out["compare"] = report.to_dict()
        theirs = robot_profile(rec.metadata)
        if "sensors" not in theirs or profiles_agree(theirs, robot_profile()) is not None:
            what = ("its sensors are not recorded" if "sensors" not in theirs
                    else f"it has {len(theirs['sensors'])} of the hexapod's "
                    f"{len(SENSOR_NAMES)} sensors" if theirs["sensors"] != list(SENSOR_NAMES)
                    else "its joints are not the hexapod's")
            notes.append("time and energy are priced with the hexapod simulator's calibration "
                         f"(Table 5-1), and this recording's robot may be another ({what}): "
                         "read them as the hexapod's what-if, not this robot's")
    if args.json:
        print(json.dumps(out, indent=2, default=str))
        return 0
    _print(out)
    return 0


def _what_it_found(run: Any, t0: int, t1: int) -> dict[str, Any]:
    """Which terrains the replay named and which gaits it chose, for how long (share of the
    time from the first estimate on), and the terrain timeline as stretches."""
    from backend.recording.index import stretches_of

    out: dict[str, Any] = {}
    for key, tl in (("terrain", run.terrain), ("gait", run.gait)):
        parts = stretches_of(tl.t_ns, tl.values, t0, (t1 - t0) / 1e9)
        total = sum(p.end_s - p.start_s for p in parts)
        share: dict[str, float] = {}
        if total > 0:
            for p in parts:
                share[p.terrain] = share.get(p.terrain, 0.0) + (p.end_s - p.start_s) / total
        else:  # it all fell on the last frame: by count
            for v in tl.values:
                share[v] = share.get(v, 0.0) + 1.0 / len(tl.values)
        out[f"{key}_share"] = dict(sorted(share.items(), key=lambda kv: -kv[1]))
        if key == "terrain":
            out["terrain_stretches"] = [{"start_s": p.start_s, "end_s": p.end_s,
                                         "terrain": p.terrain} for p in parts]
    return out


def _warnings(events: list[Any]) -> dict[str, int]:
    """Pipeline warnings by code (each is one dropped packet or a stall)."""
    from pipeline.events import PipelineWarning

    counts: dict[str, int] = {}
    for e in events:
        if isinstance(e, PipelineWarning):
            counts[e.code] = counts.get(e.code, 0) + 1
    return counts


def _print(out: dict[str, Any]) -> None:
    print(f"{out['recording']}: {out['frames']} frames, {out['duration_s']:.1f} s replayed in "
          f"{out['replay_wall_s']:.2f} s ({out['speed_x_realtime']:.0f}x real time)")
    for k, v in out["config_changes"].items():
        print(f"  config {k}: {v['recorded']!r} -> {v['alternative']!r}")
    print(f"  {out['terrain_estimates']} terrain estimates, {out['gait_decisions']} gait "
          f"decisions, {out['gait_switches']} switches")
    for key in ("terrain", "gait"):
        if out[f"{key}_share"]:
            print(f"  {key}: " + ", ".join(f"{k} {100 * v:.0f} %"
                                            for k, v in out[f"{key}_share"].items()))
    parts = out["terrain_stretches"]
    if 1 < len(parts):
        shown = parts if len(parts) <= 12 else parts[:6] + parts[-6:]
        print(f"  terrain timeline ({len(parts)} stretches" +
              (", the first and last 6" if len(parts) > 12 else "") + "):")
        for p in shown:
            print(f"    {p['start_s']:8.1f} .. {p['end_s']:8.1f} s  {p['terrain']}")
    c = out.get("compare")
    if c:
        print(f"\nterrain estimates differ on {len(c['terrain_differences'])} stretches:")
        for d in c["terrain_differences"]:
            print(f"  {d['start_s']:8.2f} .. {d['end_s']:8.2f} s  recorded {d['recorded']:<10}"
                  f" alternative {d['alternative']}")
        print(f"gait decisions differ on {len(c['gait_differences'])} stretches "
              f"(switches: recorded {c['recorded_switches']}, alternative "
              f"{c['alternative_switches']}):")
        for d in c["gait_differences"]:
            print(f"  {d['start_s']:8.2f} .. {d['end_s']:8.2f} s  recorded {d['recorded']:<10}"
                  f" alternative {d['alternative']}")
        print(f"estimated on {c['terrain_basis']} terrain: time {c['recorded_time_s']:.1f} s -> "
              f"{c['alternative_time_s']:.1f} s ({c['time_difference_s']:+.1f} s), energy "
              f"{c['recorded_energy_j']:.0f} J -> {c['alternative_energy_j']:.0f} J "
              f"({c['energy_difference_j']:+.0f} J)")
        if c["not_estimated_s"]:
            print(f"  not estimated (no table for swim/surf/water): {c['not_estimated_s']:.1f} s")
        if c["unpriced_s"]:
            print(f"  energies cover {c['duration_s'] - c['unpriced_s'] - c['not_estimated_s']:.1f}"
                  f" of {c['duration_s']:.1f} s: for {c['unpriced_s']:.1f} s both sides ran "
                  "the same gait where the table has no price (swim gaits, surf, water, "
                  "unnamed clusters)")
    for n in out["notes"]:
        print(f"note: {n}")
