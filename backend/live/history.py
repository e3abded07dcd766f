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

The memory is taken once, up front, and touched (so it is resident from the start): one
``max_bytes`` byte ring for the UTF-8 texts and three ``max_messages`` arrays for where each
text lies and when it came. Messages then only overwrite the oldest ones, so a console's
memory does not climb for the first ``keep_s`` while the history fills (issue 9's soak: a
deque of strings grew ~2 MB over its first 10 minutes), and varying message sizes cannot
fragment the heap. ``max_bytes`` (6 MiB) holds ~2.7 times the 600 s of a beach run
(``python -m bench history``); past it, age no longer decides and the oldest go first.
"""

from __future__ import annotations

import threading
import time
from array import array
from collections.abc import Callable

from pydantic import BaseModel

from backend.core.schemas import TOPIC_TO_WS, OperatorEventMsg
from backend.live.sinks import STATE_TOPIC

HISTORY_MAX_S = 600.0
HISTORY_MAX_BYTES = 6 * 1024 * 1024
HISTORY_MAX_MESSAGES = 20_000
HISTORY_TYPES: frozenset[str] = frozenset({"state", "terrain", "gait", "packet", "command",
                                           "event"})
_WS_TYPE = {**TOPIC_TO_WS, STATE_TOPIC: "state"}


def ws_text(ws_type: str, msg: BaseModel) -> str:
    """The /ws text of one message (as ``backend.api.hub.encode`` writes it)."""
    return '{"type":"' + ws_type + '","data":' + msg.model_dump_json() + "}"


class HistoryRing:
    """A sink keeping the recent /ws messages as their encoded text, in preallocated memory.

    Parameters
    ----------
    keep_s : float
        Wall seconds of messages kept (the longest history a page can ask for).
    state_every_s : float
        Wall seconds between the states kept (the state comes at 10..50 Hz).
    max_messages, max_bytes : int
        Hard bounds on what is kept (oldest dropped first), both allocated up front. A
        single message longer than ``max_bytes`` is not kept (``too_long`` counts them).
    clock : callable () -> int
        Monotonic ns (tests drive it).
    """

    name = "history"

    def __init__(self, *, keep_s: float = HISTORY_MAX_S, state_every_s: float = 0.5,
                 max_messages: int = HISTORY_MAX_MESSAGES, max_bytes: int = HISTORY_MAX_BYTES,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        if max_messages < 1 or max_bytes < 1:
            raise ValueError(f"max_messages and max_bytes must be >= 1, got {max_messages}, "
                             f"{max_bytes}")
        self.keep_ns = int(keep_s * 1e9)
        self.state_every_ns = int(state_every_s * 1e9)
        self.max_messages, self.max_bytes = int(max_messages), int(max_bytes)
        self._clock = clock
        self._lock = threading.Lock()
        # bytearray(b"\0") * n writes every byte (bytearray(n) would be calloc'ed pages that
        # become resident only as the ring first passes over them).
        self._buf = bytearray(b"\0") * self.max_bytes
        self._t = array("q", [0]) * self.max_messages      # monotonic ns of each message
        self._off = array("q", [0]) * self.max_messages    # where its text starts in _buf
        self._len = array("q", [0]) * self.max_messages    # its length in bytes
        self._first = 0   # slot of the oldest message
        self._count = 0   # messages kept
        self._head = 0    # where the next text goes in _buf
        self._bytes = 0
        self._last_state_ns: int | None = None
        self.too_long = 0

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
        data = ws_text(ws_type, msg).encode()
        with self._lock:
            if isinstance(msg, OperatorEventMsg) and msg.kind == "source_changed":
                self._clear()
            self._append(now, data)
            self._trim(now)

    def close(self) -> None:
        with self._lock:
            self._clear()

    # -- reading --------------------------------------------------------------------------
    def since(self, seconds: float) -> list[str]:
        """The /ws texts of the last ``seconds`` (wall time), oldest first."""
        now = self._clock()
        floor = now - int(seconds * 1e9)
        with self._lock:
            self._trim(now)
            out = []
            buf, n = self._buf, self.max_messages
            for i in range(self._count):
                slot = (self._first + i) % n
                if self._t[slot] >= floor:
                    off = self._off[slot]
                    out.append(buf[off:off + self._len[slot]].decode())
            return out

    @property
    def bytes_kept(self) -> int:
        return self._bytes

    @property
    def bytes_allocated(self) -> int:
        """What the ring holds in memory whatever it keeps (its text ring and arrays)."""
        return len(self._buf) + 3 * self.max_messages * self._t.itemsize

    def __len__(self) -> int:
        return self._count

    # -- internals ------------------------------------------------------------------------
    def _clear(self) -> None:
        self._first = self._count = self._head = self._bytes = 0

    def _drop_oldest(self) -> None:
        self._bytes -= self._len[self._first]
        self._first = (self._first + 1) % self.max_messages
        self._count -= 1
        if self._count == 0:
            self._first = self._head = 0

    def _append(self, now: int, data: bytes) -> None:
        size = len(data)
        if size > self.max_bytes:
            self.too_long += 1
            return
        if self._count == self.max_messages:
            self._drop_oldest()
        start = self._head
        if start + size > self.max_bytes:
            # No room before the end: the text goes at 0, and whatever lies after the head
            # (the oldest messages, in ring order) goes first.
            while self._count and self._off[self._first] >= start:
                self._drop_oldest()
            start = 0
        end = start + size
        # Then the oldest messages that [start, end) would overwrite. In ring order from the
        # head they come first, so the loop stops at the first one clear of it.
        while self._count and self._overlaps(self._first, start, end):
            self._drop_oldest()
        slot = (self._first + self._count) % self.max_messages
        self._buf[start:end] = data
        self._t[slot], self._off[slot], self._len[slot] = now, start, size
        self._count += 1
        self._bytes += size
        self._head = end

    def _overlaps(self, slot: int, start: int, end: int) -> bool:
        off = self._off[slot]
        return off < end and start < off + self._len[slot]

    def _trim(self, now: int) -> None:
        while self._count and now - self._t[self._first] > self.keep_ns:
            self._drop_oldest()
