"""The last minutes of /ws messages, for a console page that opens mid-run.

``HistoryRing`` is a sink (``backend/live/sinks.py``): it keeps, for ``keep_s`` of wall time,
the messages a /ws client gets by default (``state`` decimated to ``state_every_s``,
``terrain``, ``gait``, ``packet``, ``command``, ``event``) as the very JSON text /ws sends,
``{"type": ..., "data": ...}`` (``schemas.WsMessage``), encoded once when they pass. A source
change (a ``source_changed`` event: a replay loaded) starts the history over from that event,
so a page never mixes the simulator's timeline into a replay's.

Memory is bounded three ways: by age (``keep_s``), by count (``max_messages``) and by the
bytes of text kept (``max_bytes``); an event flood loses its oldest messages, never the
process. ``bytes_kept`` says what it holds now (``GET /api/v1/health`` may show it).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from pydantic import BaseModel

from backend.core.schemas import TOPIC_TO_WS, OperatorEventMsg
from backend.live.sinks import STATE_TOPIC

HISTORY_MAX_S = 600.0
HISTORY_TYPES: frozenset[str] = frozenset({"state", "terrain", "gait", "packet", "command",
                                           "event"})
_WS_TYPE = {**TOPIC_TO_WS, STATE_TOPIC: "state"}


def ws_text(ws_type: str, msg: BaseModel) -> str:
    """The /ws text of one message (as ``backend.api.hub.encode`` writes it)."""
    return '{"type":"' + ws_type + '","data":' + msg.model_dump_json() + "}"


class HistoryRing:
    """A sink keeping the recent /ws messages as their encoded text.

    Parameters
    ----------
    keep_s : float
        Wall seconds of messages kept (the longest history a page can ask for).
    state_every_s : float
        Wall seconds between the states kept (the state comes at 10..50 Hz).
    max_messages, max_bytes : int
        Hard bounds on what is kept (oldest dropped first).
    clock : callable () -> int
        Monotonic ns (tests drive it).
    """

    name = "history"

    def __init__(self, *, keep_s: float = HISTORY_MAX_S, state_every_s: float = 0.5,
                 max_messages: int = 50_000, max_bytes: int = 32 * 1024 * 1024,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.keep_ns = int(keep_s * 1e9)
        self.state_every_ns = int(state_every_s * 1e9)
        self.max_messages, self.max_bytes = max_messages, max_bytes
        self._clock = clock
        self._lock = threading.Lock()
        self._items: deque[tuple[int, str]] = deque()  # (monotonic ns, /ws text)
        self._bytes = 0
        self._last_state_ns: int | None = None

    # -- Sink -----------------------------------------------------------------------------
    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        ws_type = _WS_TYPE.get(topic)
        if ws_type is None or ws_type not in HISTORY_TYPES:
            return
        now = self._clock()
        if ws_type == "state":
            last = self._last_state_ns
            if last is not None and now - last < self.state_every_ns:
                return
            self._last_state_ns = now
        text = ws_text(ws_type, msg)
        with self._lock:
            if isinstance(msg, OperatorEventMsg) and msg.kind == "source_changed":
                self._items.clear()
                self._bytes = 0
            self._items.append((now, text))
            self._bytes += len(text)
            self._trim(now)

    def close(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0

    # -- reading --------------------------------------------------------------------------
    def since(self, seconds: float) -> list[str]:
        """The /ws texts of the last ``seconds`` (wall time), oldest first."""
        now = self._clock()
        floor = now - int(seconds * 1e9)
        with self._lock:
            self._trim(now)
            return [text for t, text in self._items if t >= floor]

    @property
    def bytes_kept(self) -> int:
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def _trim(self, now: int) -> None:
        items = self._items
        while items and (now - items[0][0] > self.keep_ns or len(items) > self.max_messages
                         or self._bytes > self.max_bytes):
            self._bytes -= len(items.popleft()[1])
