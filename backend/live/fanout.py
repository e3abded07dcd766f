"""The runtime's sink side: every message to every sink, a broken sink dropped, loop timing.

``SinkFanout`` serialises sink calls with one lock (so a sink needs no locking of its own),
times each sink and keeps the recent operator commands and events for a reconnecting console.
A sink that raises on a message has that one message skipped and counted (``failures``); only
a sink that keeps failing is dropped (``SinkFailures.broken``), telling its owner through
``on_drop``. ``LoopStats`` records how late frames are handled. Both are used by
``backend/live/runtime.py``; see ``backend/live/sinks.py`` for the sink contract.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from backend.core.text import safe
from backend.live.sinks import Sink
from pipeline.frames import FRAME_PERIOD_NS

log = logging.getLogger(__name__)

# What the console's event log shows when it (re)connects: GET /api/v1/log.
_LOGGED = {"/operator/command": "command", "/operator/event": "event"}

# When a failing sink counts as broken: it failed on every message for at least this long AND
# on at least this many in a row. One message a sink cannot write (an unencodable field, a
# value out of range) is a fault of that message, not of the sink, and one bad frame is up to
# ~8 messages in a row (sensors, truth, power, packet, terrain, gait, events, state), so
# a count alone would drop a good recorder on one bad frame; a duration alone would drop a
# sink after two failures when messages are rare (a stalled source sends only the state).
# A closed socket or a full disk fails every message: at 50 Hz that is ~100 frames (~400
# messages) skipped before the drop, each costing the loop microseconds.
BROKEN_AFTER_FAILURES = 20
BROKEN_AFTER_S = 2.0


@dataclass
class SinkFailures:
    """What one sink could not take: ``failed`` messages in all, the current run of
    ``consecutive`` failures (since ``failing_since_ns``, monotonic), the last error (and
    the topic it was on); ``dropped`` once it was found broken."""

    name: str
    failed: int = 0
    consecutive: int = 0
    failing_since_ns: int = 0
    last_error: str | None = None
    last_topic: str | None = None
    dropped: bool = False

    def failure(self, topic: str, exc: Exception, now_ns: int) -> None:
        if self.consecutive == 0:
            self.failing_since_ns = now_ns
        self.failed += 1
        self.consecutive += 1
        # Made safe: the error may quote the very text that could not be encoded, and it is
        # shown in the health answer and in the operator event.
        self.last_error = safe(f"{type(exc).__name__}: {exc}", 300)
        self.last_topic = topic

    def success(self) -> None:
        self.consecutive = 0

    def broken(self, now_ns: int) -> bool:
        """Failing on every message for long enough to be taken for a broken sink."""
        return (self.consecutive >= BROKEN_AFTER_FAILURES
                and now_ns - self.failing_since_ns >= BROKEN_AFTER_S * 1e9)


class LoopStats:
    """How late frames are handled: from the reader handing a frame over to all its sinks
    and the pipeline being done with it. Later than one frame period is a missed deadline;
    ``period_ns``: the source's (the live link's grid can be faster than 50 Hz)."""

    def __init__(self, *, keep: int = 3000, period_ns: int = FRAME_PERIOD_NS) -> None:
        self.period_ns = int(period_ns)
        self.latencies_ns: deque[int] = deque(maxlen=keep)
        self.frames = 0
        self.deadline_misses = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        self.frames += 1
        self.latencies_ns.append(latency_ns)
        self.max_ns = max(self.max_ns, latency_ns)
        if latency_ns > self.period_ns:
            self.deadline_misses += 1

    def summary(self) -> dict[str, Any]:
        lat = sorted(self.latencies_ns)
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] / 1e6 if lat else None
        return {"frames": self.frames, "deadline_misses": self.deadline_misses,
                "frame_period_ms": self.period_ns / 1e6, "p99_frame_latency_ms": p99,
                "max_frame_latency_ms": self.max_ns / 1e6}


class SinkFanout:
    """Hands each message to every sink, one call at a time.

    Parameters
    ----------
    sinks : tuple of Sink
        The first sinks; more with ``add``.
    on_drop : callable (sink, SinkFailures) -> None
        Called (under the fan-out lock, which is re-entrant: it may ``emit``) after a broken
        sink (``SinkFailures.broken``) was removed and closed.
    on_skip : callable (sink, SinkFailures) -> None, optional
        Called the same way for the first message each sink could not take (later ones are
        only counted), so the operator learns that, e.g., the recording lacks a message.
    clock : callable () -> int
        Monotonic ns: how long a sink has been failing.

    Attributes
    ----------
    lock : threading.RLock
        Serialises sink calls; the last lock in the runtime's lock order.
    stats : dict of str to [calls, total ns, max ns]
        Time spent in each sink (by name): which renderer or writer costs the loop time.
    recent : deque of (kind, message)
        The latest operator commands (``"command"``) and events (``"event"``).
    failures : dict of str to SinkFailures
        Messages each sink (by name) could not take; kept after a sink is dropped.
    dropped : list of dict
        The sinks dropped as broken: name, messages failed, last error.
    """

    def __init__(self, sinks: tuple[Sink, ...] = (), *,
                 on_drop: Callable[[Sink, SinkFailures], None],
                 on_skip: Callable[[Sink, SinkFailures], None] | None = None,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self._sinks: list[Sink] = list(sinks)
        self._on_drop = on_drop
        self._on_skip = on_skip
        self._clock = clock
        self.lock = threading.RLock()
        self.stats: dict[str, list[int]] = {}
        self.recent: deque[tuple[str, BaseModel]] = deque(maxlen=500)
        self.failures: dict[str, SinkFailures] = {}
        self.dropped: list[dict[str, Any]] = []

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
        """Hand one message to every sink.

        A sink that raises misses this message (counted in ``failures``, the first one
        reported through ``on_skip``); a sink that is broken by now is dropped and reported
        through ``on_drop``.
        """
        skipped: list[tuple[Sink, SinkFailures]] = []
        broken: list[tuple[Sink, SinkFailures]] = []
        with self.lock:
            if topic in _LOGGED:
                self.recent.append((_LOGGED[topic], msg))
            for sink in tuple(self._sinks):
                name = _name(sink)
                t0 = time.perf_counter_ns()
                try:
                    sink.handle(topic, msg, t_ns)
                except Exception as exc:
                    failures = self._failed(name, topic, exc)
                    if failures.dropped:
                        self._sinks.remove(sink)
                        broken.append((sink, failures))
                    elif failures.failed == 1:
                        skipped.append((sink, failures))
                    continue
                self._time(name, time.perf_counter_ns() - t0)
                streak = self.failures.get(name)
                if streak is not None:
                    streak.success()
            # Reported after the loop: a report is itself a message to every sink.
            if self._on_skip is not None:
                for sink, failures in skipped:
                    self._on_skip(sink, failures)
            for sink, failures in broken:
                with contextlib.suppress(Exception):
                    sink.close()
                self._on_drop(sink, failures)

    def _failed(self, name: str, topic: str, exc: Exception) -> SinkFailures:
        """Count one failure; ``dropped`` is set if the sink is broken by now."""
        now = self._clock()
        failures = self.failures.setdefault(name, SinkFailures(name))
        failures.failure(topic, exc, now)
        if failures.broken(now):
            failures.dropped = True
            log.error("sink %s failed on %d messages in a row over %.1f s; dropping it: %s",
                      name, failures.consecutive, (now - failures.failing_since_ns) / 1e9,
                      failures.last_error)
            self.dropped.append({"name": name, "failed": failures.failed,
                                 "error": failures.last_error})
            return failures
        # Logged on the 1st, 2nd, 4th, 8th... failure: a sink failing on every message must
        # not write a traceback per message.
        if failures.failed & (failures.failed - 1) == 0:
            log.warning("sink %s could not take a %s message; skipped (%d so far)", name, topic,
                        failures.failed, exc_info=exc)
        return failures

    def _time(self, name: str, dt_ns: int) -> None:
        st = self.stats.setdefault(name, [0, 0, 0])
        st[0] += 1
        st[1] += dt_ns
        if dt_ns > st[2]:
            st[2] = dt_ns


def _name(sink: Sink) -> str:
    return safe(getattr(sink, "name", "?"), 64)
