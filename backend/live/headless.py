"""A headless run: source -> (pipeline) -> recorder, one thread, deterministic.

``gaitwise simulate`` uses this instead of the threaded console runtime: with no operator
there is nothing to wait for, and one thread makes a seeded run byte-for-byte repeatable.
Every channel the console records is written the same way (sensors, truth, power with the
runtime's energy and distance bookkeeping, pipeline events). In adaptive mode a gait decision
that picks another gait is applied to the source from the next frame, as the runtime's auto
control does; with a fixed gait the pipeline still runs and explains, but ``auto`` is off.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from backend.core.schemas import from_event
from backend.live.ledger import RunLedger
from backend.recording.writer import Recorder
from pipeline.events import GaitDecision, PacketClassified, PipelineWarning
from pipeline.gaits import CATALOGUE, get_gait


@dataclass
class RunSummary:
    """What a headless run did."""

    frames: int = 0
    duration_s: float = 0.0
    distance_m: float = 0.0
    energy_j: float = 0.0
    gait_switches: int = 0
    gaits: list[str] = field(default_factory=list)
    terrains: list[str] = field(default_factory=list)
    error: str | None = None
    packets_seen: int = 0  # packets the pipeline was given (classified or dropped)
    leg_turned: bool = False  # the reference leg's angle changed at least once
    warnings: dict[str, int] = field(default_factory=dict)  # pipeline warnings by code

    @property
    def energy_per_metre_j(self) -> float | None:
        return self.energy_j / self.distance_m if self.distance_m > 0.1 else None


def record_run(source: Any, recorder: Recorder, *, engine: Any = None, adaptive: bool = False,
               distance_m: float | None = None,
               progress: Callable[[RunSummary], None] | None = None) -> RunSummary:
    """Run ``source`` to its end (or ``distance_m``) and record everything.

    Parameters
    ----------
    source : SensorSource
        Entered and iterated here (e.g. ``SimSource``).
    recorder : Recorder
        Open recorder; not closed here.
    engine : GaitAdaptation, optional
        Steps every frame; its events are recorded.
    adaptive : bool
        Apply the engine's gait decisions to the source.
    distance_m : float, optional
        Stop once the distance travelled (from ground truth speed) reaches this (m).
    progress : callable(RunSummary), optional
        Called every 50 frames.
    """
    if adaptive and engine is None:
        raise ValueError("adaptive runs need a trained pipeline (engine)")
    summary = RunSummary()
    if engine is not None and hasattr(engine, "auto"):
        engine.auto = adaptive
    ledger = RunLedger()
    first_t: int | None = None
    first_angle: float | None = None
    with source:
        for sample in source:
            frame, truth = sample.frame, sample.truth
            t = int(frame.t_ns)
            walked = sample.gait if isinstance(sample.gait, str) else sample.gait.name
            first_t = t if first_t is None else first_t
            angle = float(frame.leg_angle_rad[0])
            # (a NaN, a sensor dropout, says nothing of the leg turning)
            if not summary.leg_turned and math.isfinite(angle):
                if first_angle is None:
                    first_angle = angle
                summary.leg_turned = abs(angle - first_angle) > 1e-9
            for topic, msg in ledger.messages(frame, truth, walked):
                recorder.write(topic, msg, t)
            summary.energy_j, summary.distance_m = ledger.energy_j, ledger.distance_m
            if truth is not None and truth.terrain not in summary.terrains:
                summary.terrains.append(truth.terrain)
            if walked not in summary.gaits:
                summary.gaits.append(walked)
            if engine is not None:
                for event in engine.step(frame, walked):
                    topic, msg = from_event(event)
                    recorder.write(topic, msg, int(event.t_ns))
                    if isinstance(event, PacketClassified):
                        summary.packets_seen += 1
                    elif isinstance(event, PipelineWarning):
                        summary.warnings[event.code] = summary.warnings.get(event.code, 0) + 1
                    if (adaptive and isinstance(event, GaitDecision)
                            and event.chosen_gait != walked and event.chosen_gait in CATALOGUE):
                        source.command_gait(get_gait(event.chosen_gait))
                        if hasattr(engine, "set_gait"):
                            engine.set_gait(event.chosen_gait, source="command")
                        summary.gait_switches += 1
            summary.frames += 1
            summary.duration_s = (t - first_t) / 1e9
            if progress is not None and summary.frames % 50 == 0:
                progress(summary)
            if distance_m is not None and summary.distance_m >= distance_m:
                break
    summary.error = recorder.error
    return summary
