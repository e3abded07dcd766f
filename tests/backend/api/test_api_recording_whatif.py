"""A run recorded by the console records its pipeline config and model, so ``gaitwise
replay`` (the what-if path) re-runs it with that config and reproduces every decision."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from api_harness import make_settings
from fastapi.testclient import TestClient
from runtime_doubles import TruthBank, wait

from backend.api.app import create_app
from backend.core.samples import Sample
from backend.models.engines import engine_factory
from backend.recording.reader import Recording
from backend.replay.whatif import PipelineRun, compare, recorded_config, replay_pipeline
from backend.sources.sim import SimSource
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision


def _decisions(events: list[Any]) -> list[tuple[int, str, str, bool]]:
    return [(e.t_ns, e.current_gait, e.chosen_gait, e.switched) for e in events
            if isinstance(e, GaitDecision)]


def test_a_served_recording_replays_to_its_recorded_decisions(tmp_path: Path) -> None:
    # Not the default config: replaying with defaults would decide differently.
    config = PipelineConfig(strategy="max_appearance", dps=5, min_dwell_cycles=3)
    live_bank = TruthBank()

    class TappedSim(SimSource):
        """The simulator, telling the stand-in bank the terrain of each frame it yields."""

        def __iter__(self) -> Iterator[Sample]:
            for sample in super().__iter__():
                live_bank.observe(sample.truth)
                yield sample

    source = TappedSim("thesis-trials", "A", seed=0, realtime=False, duration_s=60)
    settings = make_settings(tmp_path, record=True)
    app = create_app(settings, source_factory=lambda s: (source, "sim:thesis-trials"),
                     engine_factory=lambda s: GaitAdaptation(live_bank, config, initial_gait="A"))
    with TestClient(app) as client:
        runtime = client.app.state.ctx.runtime  # type: ignore[attr-defined]
        wait(lambda: runtime.ended, 30)
    (path,) = tmp_path.glob("*.mcap")  # the recording started with the console
    rec = Recording.open(path)
    assert rec.metadata["model_hash"] == "truth-bank"
    assert rec.metadata["config"]["course"] == "beach"  # the Settings dump is still there
    recorded_cfg, note = recorded_config(rec.metadata)
    assert note is None and recorded_cfg == config

    track = rec.sensors()
    assert len(track) == 3000 and len(set(track.gaits)) >= 2  # the robot switched gaits
    recorded = [(m["t_ns"], m["current_gait"], m["chosen_gait"], m["switched"])
                for m in rec.messages("/pipeline/gait")]
    assert sum(r[3] for r in recorded) >= 1

    make = engine_factory(TruthBank(rec.truth()))
    events = replay_pipeline(track, make(recorded_cfg, track.gaits[0]))
    assert _decisions(events) == recorded
    report = compare(track, PipelineRun.from_recording(rec), PipelineRun.from_events(events))
    assert report.terrain_differences == [] and report.gait_differences == []
    # What the recorded config is worth: the defaults would not have reproduced the run.
    default = replay_pipeline(track, make(PipelineConfig(), track.gaits[0]))
    assert _decisions(default) != recorded
