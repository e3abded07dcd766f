"""Sinks: where the runtime sends everything it sees (recorder, WebSocket hub, viser, rerun).

The runtime (``backend/live/runtime.py``) owns the one loop. For every step it calls each sink's
``handle(topic, msg, t_ns)`` once per message, always from one thread at a time (the runtime
serialises sink calls with a lock, so a sink needs no locking of its own), in this order per
frame::

    /robot/sensors    SensorsMsg        every frame (50 Hz), the gait walked
    /robot/truth      TruthMsg          every frame when the source knows ground truth (sim)
    /power            PowerMsg          every frame
    /pipeline/packet  PacketMsg         one per leg cycle
    /pipeline/terrain TerrainMsg        after each terrain estimate
    /pipeline/gait    GaitDecisionMsg   after each gait decision (with its explanation)
    /operator/command OperatorCommandMsg  every operator command, accepted or refused (audit)
    /operator/event   OperatorEventMsg  warnings, stalls, lease and sink changes
    state             StateMsg          the console state, ``settings.state_rate_hz`` (>= 10 Hz)
                                        and right after every command

``STATE_TOPIC`` ("state") is not an MCAP channel: a recorder ignores it (``RecorderSink`` does),
renderers (viser, rerun) may use it for labels. ``t_ns`` is the runtime's time base: the
source's time of the latest frame (integer ns), so recordings and replays line up.

A sink must be quick (it runs inside the loop: keep ``handle`` well under a millisecond, hand
slow work to your own thread) and must not call back into the runtime. A sink that raises on
a message misses that one message: it is counted (``GET /api/v1/health``), the first one is
reported as an ``/operator/event`` (kind ``sink_skipped``), and the sink stays. Only a sink
that keeps failing (every message for a few seconds, ``backend/live/fanout.py``) is reported
(kind ``sink_failed``) and dropped; the loop goes on either way. ``close()`` is called once
when the runtime stops or drops the sink; it must not raise for a sink that never received a
message.

Building the sinks: ``backend/api/app.py`` builds them in its lifespan. The viz sinks are found by
convention, each module exposing a factory ``make_sink(settings, *, runtime_info) -> Sink``
where ``runtime_info`` is a ``RuntimeInfo`` (course, seed, leg type, recording path); a
factory may return None when it is disabled. A sink may have an optional ``url`` attribute
(str) that the console links to or embeds (``GET /api/v1/health`` lists it).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from pydantic import BaseModel

from backend.core.schemas import CHANNELS

log = logging.getLogger(__name__)

STATE_TOPIC = "state"


@runtime_checkable
class Sink(Protocol):
    """Receives every message of the runtime; see the module docstring for the contract."""

    name: str

    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class RuntimeInfo:
    """What a sink factory may want to know about the run it is attached to."""

    source: str
    course: str | None
    seed: int
    leg_type: str
    recording_path: Path | None = None


class RecorderSink:
    """Adapts a recorder (``write(topic, model, log_time_ns)``, ``close()``) to ``Sink``.

    Only MCAP channels (``schemas.CHANNELS``) are written; the console ``state`` is derived
    data and is not recorded.
    """

    def __init__(self, recorder: Any, *, path: Path | None = None, name: str = "recorder"):
        self.name = name
        self.path = path
        self._recorder = recorder

    @property
    def recorder(self) -> Any:
        """The recorder written to (``backend.recording.writer.Recorder``: ``status()``)."""
        return self._recorder

    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        if topic in CHANNELS:
            self._recorder.write(topic, msg, t_ns)

    def close(self) -> None:
        close = getattr(self._recorder, "close", None) or getattr(self._recorder, "finish", None)
        if close is not None:
            close()
