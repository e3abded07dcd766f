"""The runtime's sink side: every message to every sink, a failing sink dropped, loop timing.

``SinkFanout`` serialises sink calls with one lock (so a sink needs no locking of its own),
times each sink, keeps the recent operator commands and events for a reconnecting console,
and drops a sink that raises (telling its owner through ``on_drop``). ``LoopStats`` records
how late frames are handled. Both are used by ``backend/live/runtime.py``; see
``backend/live/sinks.py`` for the sink contract.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel

from backend.live.sinks import Sink
from pipeline.frames import FRAME_PERIOD_NS

log = logging.getLogger(__name__)

# What the console's event log shows when it (re)connects: GET /api/v1/log.
_LOGGED = {"/operator/command": "command", "/operator/event": "event"}


class LoopStats:
    """How late frames are handled: from the reader handing a frame over to all its sinks
    and the pipeline being done with it. Later than one frame period is a missed deadline."""

    def __init__(self, *, keep: int = 3000) -> None:
        self.latencies_ns: deque[int] = deque(maxlen=keep)
        self.frames = 0
        self.deadline_misses = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        self.frames += 1
        self.latencies_ns.append(latency_ns)
        self.max_ns = max(self.max_ns, latency_ns)
        if latency_ns > FRAME_PERIOD_NS:
            self.deadline_misses += 1

    def summary(self) -> dict[str, Any]:
        lat = sorted(self.latencies_ns)
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] / 1e6 if lat else None
        return {"frames": self.frames, "deadline_misses": self.deadline_misses,
                "frame_period_ms": FRAME_PERIOD_NS / 1e6, "p99_frame_latency_ms": p99,
                "max_frame_latency_ms": self.max_ns / 1e6}


class SinkFanout:
    """Hands each message to every sink, one call at a time.

    Parameters
    ----------
    sinks : tuple of Sink
        The first sinks; more with ``add``.
    on_drop : callable (sink, exception) -> None
        Called (under the fan-out lock, which is re-entrant: it may ``emit``) after a sink
        that raised was removed and closed.

    Attributes
    ----------
    lock : threading.RLock
        Serialises sink calls; the last lock in the runtime's lock order.
    stats : dict of str to [calls, total ns, max ns]
        Time spent in each sink (by name): which renderer or writer costs the loop time.
    recent : deque of (kind, message)
        The latest operator commands (``"command"``) and events (``"event"``).
    """

    def __init__(self, sinks: tuple[Sink, ...] = (), *,
                 on_drop: Callable[[Sink, Exception], None]) -> None:
        self._sinks: list[Sink] = list(sinks)
        self._on_drop = on_drop
        self.lock = threading.RLock()
        self.stats: dict[str, list[int]] = {}
        self.recent: deque[tuple[str, BaseModel]] = deque(maxlen=500)

    @property
    def sinks(self) -> list[Sink]:
        return list(self._sinks)

    def add(self, sink: Sink) -> None:
        with self.lock:
            self._sinks.append(sink)

    def remove(self, sink: Sink) -> None:
        """Stop sending to ``sink`` and close it."""
        with self.lock:
            if sink in self._sinks:
                self._sinks.remove(sink)
        sink.close()

    def close_all(self) -> None:
        """Close every sink (a failure is logged) and send to none from now on."""
        with self.lock:
            sinks, self._sinks = self._sinks, []
        for sink in sinks:
            try:
                sink.close()
            except Exception:
                log.exception("sink %s failed to close", getattr(sink, "name", sink))

    def emit(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        """Hand one message to every sink; a sink that raises is dropped and reported."""
        failed: list[tuple[Sink, Exception]] = []
        with self.lock:
            if topic in _LOGGED:
                self.recent.append((_LOGGED[topic], msg))
            for sink in tuple(self._sinks):
                t0 = time.perf_counter_ns()
                try:
                    sink.handle(topic, msg, t_ns)
                    self._time(sink, time.perf_counter_ns() - t0)
                except Exception as exc:
                    log.exception("sink %s failed; dropping it", getattr(sink, "name", sink))
                    self._sinks.remove(sink)
                    failed.append((sink, exc))
            for sink, error in failed:
                with contextlib.suppress(Exception):
                    sink.close()
                self._on_drop(sink, error)

    def _time(self, sink: Sink, dt_ns: int) -> None:
        st = self.stats.setdefault(getattr(sink, "name", "?"), [0, 0, 0])
        st[0] += 1
        st[1] += dt_ns
        if dt_ns > st[2]:
            st[2] = dt_ns
