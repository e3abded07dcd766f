"""Rewind a pipeline to any frame of a recording: replay seek, and what-if runs.

``PipelineRewinder`` re-runs the engine over the recorded frames (with their recorded gaits)
from the start or from the nearest earlier snapshot, so after a seek the engine's state is
the one it had live at that point, never a silently wrong one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backend.models.engines import Engine, Rewindable
from backend.recording.reader import SensorTrack
from pipeline.events import GaitDecision, TerrainEstimate
from pipeline.frames import FRAME_PERIOD_NS


def step_frames(engine: Any, track: SensorTrack, start: int, stop: int) -> list[Any]:
    """The events of ``engine`` on frames ``start..stop-1`` of ``track`` (recorded gaits).

    One ``step_block`` call when the engine has it (same events as frame-by-frame ``step``,
    many times faster), else ``step(frame, gait_name)`` per frame.
    """
    if isinstance(engine, Rewindable):
        return list(engine.step_block(track.block.slice(start, stop), track.gaits[start:stop]))
    events: list[Any] = []
    for k in range(start, stop):
        events.extend(engine.step(track.block.frame(k), track.gaits[k]))
    return events


class PipelineRewinder:
    """Rebuilds a pipeline's state at any frame of a recording, never a silently wrong one.

    The engine is stepped through the recorded frames (with their recorded gaits) from the
    start, or from the nearest earlier snapshot when the engine supports
    ``snapshot()``/``restore(snap)``. Snapshots are taken every ``snapshot_every_s`` of
    recording time while stepping, so seeking back and forth gets cheap after the first pass.

    Parameters
    ----------
    track : SensorTrack
        The recording's sensors.
    engine : Engine
        ``step(frame, gait_name) -> events`` and ``reset()``; a ``Rewindable`` one
        (``pipeline.engine.GaitAdaptation``) is stepped in blocks and snapshotted.
    snapshot_every_s : float
        Recording time between snapshots.
    """

    def __init__(self, track: SensorTrack, engine: Any, *,
                 snapshot_every_s: float = 30.0) -> None:
        self.track = track
        self.engine = engine
        self.every = max(1, int(round(snapshot_every_s * 1e9 / FRAME_PERIOD_NS)))
        self.can_snapshot = isinstance(engine, Rewindable)
        self._snapshots: dict[int, Any] = {}  # frame index -> state before that frame

    def run(self, start: int, stop: int) -> list[Any]:
        """Step frames ``start..stop-1`` (engine already in the state before ``start``).

        Uses the engine's batch ``step_block`` between snapshot points when it has one (same
        events as frame-by-frame ``step``, many times faster); gaits are passed by name.
        """
        events: list[Any] = []
        i = start
        while i < stop:
            if self.can_snapshot and i % self.every == 0 and i not in self._snapshots:
                self._snapshots[i] = self.engine.snapshot()
            j = min(stop, (i // self.every + 1) * self.every)
            events.extend(step_frames(self.engine, self.track, i, j))
            i = j
        return events

    def state_at(self, index: int) -> list[Any]:
        """Put the engine in the state it had just before frame ``index``.

        Returns the events emitted while catching up from the restored point (from the
        start when no snapshot applies), so a console can show the latest estimate.
        """
        index = int(np.clip(index, 0, len(self.track)))
        start = 0
        if self.can_snapshot:
            before = [k for k in self._snapshots if k <= index]
            if before:
                start = max(before)
                self.engine.restore(self._snapshots[start])
        if start == 0:
            if isinstance(self.engine, Engine):
                self.engine.reset()
            elif index > 0:
                raise TypeError("PipelineRewinder needs an engine with reset() or snapshots")
        return self.run(start, index)

    def latest_at(self, index: int) -> tuple[TerrainEstimate | None, GaitDecision | None]:
        """``state_at(index)``, then the engine's latest terrain estimate and gait decision.

        An engine that keeps them (``last_estimate``, ``last_decision``) is asked: they
        survive a snapshot restore, while the catch-up events only cover the frames after
        that snapshot. For any other engine they are the latest of the catch-up events.
        """
        events = self.state_at(index)
        engine = self.engine
        if isinstance(engine, Rewindable):
            return engine.last_estimate, engine.last_decision
        estimate = next((e for e in reversed(events) if isinstance(e, TerrainEstimate)), None)
        decision = next((e for e in reversed(events) if isinstance(e, GaitDecision)), None)
        return estimate, decision
