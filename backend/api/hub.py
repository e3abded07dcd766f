"""The WebSocket hub: fans the runtime's messages out to every /ws client.

::

    runtime thread ──handle()──▶ pending batch ──call_soon_threadsafe──▶ event loop
                                                                          │ _flush
                                   ┌──────────────┬───────────────────────┤
                                   ▼              ▼                       ▼
                             client queue    client queue   ...     client queue
                             (deque, maxlen: a full queue drops its OLDEST message)
                                   │              │
                              sender task    sender task  ──one write per wake-up──▶ browser

The runtime thread never waits on a client: ``handle`` encodes the message once (JSON text
``{"type": ..., "data": ...}``, a ``schemas.WsMessage``, and the WebSocket frame of that text,
shared by every client), appends it to a batch and wakes the event loop at most once per
batch. On the loop, each client has its own bounded queue; what is queued is written at once
in one write when the socket takes it (the fast path), else by the client's own sender task,
which takes everything queued at once. A slow client only loses its own oldest messages
(counted in ``dropped``) and never slows the loop or the other clients.

Back-pressure: a client that stops reading fills the server's socket buffer, its send blocks
and its queue fills. A client whose queue stayed full for ``stall_s`` (or whose one write
has waited ``SEND_TIMEOUT_S``) is dropped: its connection is aborted (``slow_dropped``). A
client that reads, only slower than messages come, is downsampled by its queue instead.

Server side (``backend/api/wsserver.py``): under uvicorn with ``HubWebSocketProtocol`` the
hub writes ready-made frames in one ``transport.write`` per client and flush, and can abort
a stalled connection (the ``gaitwise.ws`` ASGI extension); elsewhere (TestClient, another
server) it falls back to one ASGI ``send_text`` per message and a close with code 1008.

Clients send nothing on /ws. Any frame they do send is logged in one line (no traceback):
binary closes the connection (1003), text that is not a message we take is ignored until
``MAX_BAD_FRAMES`` (then 1008); the server closes an oversized frame itself (1009).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel
from starlette.websockets import WebSocket, WebSocketDisconnect

from backend.api.wsframes import (
    CLOSE_POLICY,
    CLOSE_TOO_BIG,
    CLOSE_UNSUPPORTED,
    describe_client_frame,
    text_frame,
)
from backend.core.schemas import TOPIC_TO_WS
from backend.live.sinks import STATE_TOPIC
from pipeline.frames import FRAME_PERIOD_NS

log = logging.getLogger(__name__)

WS_TYPES: dict[str, str] = {**TOPIC_TO_WS, STATE_TOPIC: "state"}
# What a client gets unless it asks (``/ws?types=...``): the state and every event. The raw
# 50 Hz streams (sensors, truth, power) are opt-in: they are 3 of every 4 messages, and the
# state already carries their latest values.
DEFAULT_TYPES: frozenset[str] = frozenset({"state", "packet", "terrain", "gait", "command",
                                           "event"})
ALL_TYPES: frozenset[str] = frozenset(WS_TYPES.values())

# The ASGI extension of backend/api/wsserver.py: {"send_frames": async (list of bytes) ->
# None, raising OSError once the connection is gone; "try_write": (list of bytes) -> bool,
# False if the socket cannot take them now; "abort": () -> None}.
FAST_PATH = "gaitwise.ws"
STALL_S = 0.5  # a queue full this long: the client is not reading; drop it
SEND_TIMEOUT_S = 5.0  # one write waiting this long (socket buffer full): drop the client
MAX_BAD_FRAMES = 8  # text frames /ws does not take, per connection, before closing
KEEP_DROP_TIMES = 200  # queue-full -> drop times kept for stats()
# The raw 50 Hz streams (sensors, truth, power) cost the loop one write per reader and flush.
# While a flush per frame costs at most RAW_WRITES_PER_S writes a second (up to 30 readers:
# a console's plots, a logger, the link bench's 25), they go out at once, so a frame is on
# /ws within a loop turn of its publish (issue 11 §6: publish -> /ws p99 <= 25 ms). Beyond
# that (issue 9 §2: 40 readers of ``types=all`` and 30 stalled ones at ~60 flushes a second
# were the loop's largest cost, beside /api/v1/health) they wait for the next flush, which
# the state (>= 10 Hz) or any event triggers at once, at most ``lazy_flush_s``: no wake-up
# of their own (a delay growing with the readers instead made 70 of them cost the loop twice
# the flushes of issue 9's measured fix). The state and the events, what a console shows,
# are never delayed.
LAZY_TYPES: frozenset[str] = frozenset({"sensors", "truth", "power"})
LAZY_FLUSH_S = 0.1
RAW_WRITES_PER_S = 1500.0  # 30 readers at 50 Hz; issue 9's overload was ~2400 (40 x 60)
RAW_HZ = 1e9 / FRAME_PERIOD_NS


def raw_delay_s(raw_clients: int, *, writes_per_s: float = RAW_WRITES_PER_S,
                cap_s: float = LAZY_FLUSH_S) -> float:
    """How long (s) a raw-stream message may wait for a flush with ``raw_clients`` readers
    of the raw streams: 0 (at once) while a flush per frame costs at most ``writes_per_s``
    writes a second, else ``cap_s`` (the next state or event flush takes it sooner)."""
    return 0.0 if raw_clients * RAW_HZ <= writes_per_s else cap_s


_IDLE, _LATER, _NOW = 0, 1, 2  # Hub._scheduled: no flush due, a timed one, one at once


def encode(ws_type: str, msg: BaseModel) -> str:
    """The WebSocket text of one message: ``{"type": ws_type, "data": <msg as JSON>}``."""
    return '{"type":"' + ws_type + '","data":' + msg.model_dump_json() + "}"


class Out:
    """One encoded message: its text (the ASGI path) and its frame (the fast path)."""

    __slots__ = ("ws_type", "text", "_frame")

    def __init__(self, ws_type: str, text: str) -> None:
        self.ws_type, self.text = ws_type, text
        self._frame: bytes | None = None

    @property
    def frame(self) -> bytes:
        if self._frame is None:  # built by the first client that needs it, shared after
            self._frame = text_frame(self.text.encode())
        return self._frame


class Shared:
    """Part of one flush for the clients of one set of types: the messages, and the bytes of
    their frames joined once (on first use) for all of those clients."""

    __slots__ = ("outs", "_data")

    def __init__(self, outs: list[Out]) -> None:
        self.outs = outs
        self._data: bytes | None = None

    @property
    def data(self) -> bytes:
        if self._data is None:
            self._data = b"".join(o.frame for o in self.outs)
        return self._data


@dataclass(eq=False)
class Client:
    """One connected WebSocket and its bounded queue of encoded messages.

    ``full_since`` (hub clock, s) is when the queue last overflowed with nothing taken since;
    ``sending_since`` when the write in progress began (None: not writing).
    """

    websocket: WebSocket
    queue_size: int
    types: frozenset[str] | None = None
    queue: deque[Out] = field(init=False)
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    gone: asyncio.Event = field(default_factory=asyncio.Event)
    sent: int = 0
    dropped: int = 0
    bad_frames: int = 0
    full_since: float | None = None
    sending_since: float | None = None
    drop_reason: str | None = None
    try_write: Callable[[list[bytes]], bool] | None = None  # the fast path's, if any

    def __post_init__(self) -> None:
        self.queue = deque(maxlen=self.queue_size)

    @property
    def peer(self) -> str:
        c = getattr(self.websocket, "client", None)
        return f"{c[0]}:{c[1]}" if c else "?"

    def push(self, out: Out, now: float) -> None:
        """Queue one message (event loop only); a full queue drops its oldest message."""
        if self.types is not None and out.ws_type not in self.types:
            return
        if len(self.queue) == self.queue_size:
            self.dropped += 1  # deque(maxlen) drops the oldest on append
            if self.full_since is None:
                self.full_since = now
        self.queue.append(out)
        self.ready.set()

    def push_many(self, batch: list[Out], now: float, shared: Shared | None = None) -> None:
        """``push`` for each of ``batch``, in one pass, then ``kick``. ``shared``: the part
        of ``batch`` this client's types take, already filtered and framed (``Shared``)."""
        if shared is None:
            types = self.types
            shared = Shared(batch if types is None else [o for o in batch if o.ws_type in types])
        wanted = shared.outs
        if not wanted:
            return
        was_empty = not self.queue
        overflow = len(self.queue) + len(wanted) - self.queue_size
        if overflow > 0:
            self.dropped += overflow
            if self.full_since is None:
                self.full_since = now
        self.queue.extend(wanted)
        # The usual case, nothing left over from before: the bytes to write are the same
        # for every client of these types, joined once per flush.
        self.kick(shared if was_empty and overflow <= 0 else None)

    def kick(self, shared: Shared | None = None) -> None:
        """Send what is queued: written at once when the socket takes it and no write is in
        progress (no task switch: the loop's cost per client and flush is one write), else
        by the sender task once the socket drains. ``shared``: what is queued, framed."""
        if self.try_write is not None and self.sending_since is None and self.queue:
            n = len(self.queue)
            data = shared.data if shared is not None else b"".join(o.frame for o in self.queue)
            if self.try_write([data]):
                self.take()
                self.sent += n
                return
        self.ready.set()

    def take(self) -> list[Out]:
        """Everything queued, oldest first; the queue is empty (so not full) after."""
        batch = list(self.queue)
        self.queue.clear()
        self.full_since = None
        return batch


class Hub:
    """The /ws fan-out; a ``Sink`` (``handle``/``close``) for the runtime.

    Parameters
    ----------
    queue_size : int
        Messages buffered per client before its oldest are dropped (settings.ws_queue_size).
    stall_s : float
        A client whose queue stayed full this long is dropped (settings.ws_stall_s).
    clock : callable () -> float
        Monotonic seconds (tests drive stalls with it).
    lazy_flush_s : float
        The longest a message of the raw streams (``LAZY_TYPES``) may wait for a flush.
    raw_writes_per_s : float
        The writes a second the raw streams may cost the loop before they wait
        (``raw_delay_s``).
    """

    def __init__(self, *, queue_size: int = 256, stall_s: float = STALL_S, name: str = "hub",
                 clock: Callable[[], float] = time.monotonic,
                 lazy_flush_s: float = LAZY_FLUSH_S,
                 raw_writes_per_s: float = RAW_WRITES_PER_S) -> None:
        self.name = name
        self.lazy_flush_s = lazy_flush_s
        self.raw_writes_per_s = raw_writes_per_s
        self._raw_clients = 0  # clients taking any of LAZY_TYPES (event loop only)
        # raw_delay_s of them: written on the loop, read by publish (a float: no lock).
        self._raw_delay = 0.0
        self.queue_size = queue_size
        self.stall_s = stall_s
        self._clock = clock
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: set[Client] = set()
        self._lock = threading.Lock()
        self._pending: list[Out] = []
        self._scheduled = _IDLE  # under _lock
        self._timer: asyncio.TimerHandle | None = None  # event loop only
        self._closed = False
        self.last_state: str | None = None
        self._greeting: Out | None = None  # last_state as sent: its frame built once
        self.published = 0
        self.flushes = 0  # batches handed to the clients (each one write per client)
        self._wanted: frozenset[str] = frozenset()  # types some client asked for
        self._type_count: dict[str, int] = {}  # clients asking for each type
        self._gone_sent = 0  # counters of clients that have disconnected
        self._gone_dropped = 0
        self.slow_dropped = 0  # clients dropped for not reading
        self.bad_frames = 0  # client frames /ws does not take
        self.full_to_drop_s: deque[float] = deque(maxlen=KEEP_DROP_TIMES)

    # -- runtime side (any thread) ---------------------------------------------------------

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """Deliver on ``loop`` (the server's event loop); until then messages are discarded."""
        self._loop = loop

    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        ws_type = WS_TYPES.get(topic)
        # Encoding is most of the cost: skip types no client wants (the state is always kept
        # for the next client to connect).
        if ws_type is None or (ws_type != "state" and ws_type not in self._wanted):
            return
        self.publish(ws_type, encode(ws_type, msg))

    def publish(self, ws_type: str, text: str) -> None:
        """Queue an encoded message for every client; thread-safe, never blocks on clients."""
        loop = self._loop
        if loop is None or self._closed:
            if ws_type == "state":
                self.last_state = text  # no client can be connected yet: nothing to order
            return
        due = _LATER if ws_type in LAZY_TYPES and self._raw_delay > 0.0 else _NOW
        with self._lock:
            self._pending.append(Out(ws_type, text))
            self.published += 1
            if self._scheduled >= due:  # a flush soon enough is already on its way
                return
            self._scheduled = due
        try:
            loop.call_soon_threadsafe(self._flush if due == _NOW else self._flush_later)
        except RuntimeError:  # the loop is closed: the server is going down
            with self._lock:
                self._pending.clear()
                self._scheduled = _IDLE

    def close(self) -> None:
        self._closed = True
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._wake_all)

    # -- event-loop side --------------------------------------------------------------------

    def _flush_later(self) -> None:
        """Arm the timed flush of lazy messages (unless a flush already took them)."""
        with self._lock:
            due = self._scheduled == _LATER and self._timer is None
        if due and self._loop is not None:
            self._timer = self._loop.call_later(self._raw_delay, self._flush)

    def _flush(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        with self._lock:
            batch, self._pending = self._pending, []
            self._scheduled = _IDLE
        if not batch:
            return
        self.flushes += 1
        clients = tuple(self._clients)
        now = self._clock()
        # The state a new client is greeted with is the newest one already handed to the
        # clients, set here on the event loop: set on publish, a client connecting between
        # publish and flush got the newer state first and the older after it.
        for out in reversed(batch):
            if out.ws_type == "state":
                self.last_state, self._greeting = out.text, out
                break
        shared: dict[frozenset[str] | None, Shared] = {}
        for client in clients:
            part = shared.get(client.types)
            if part is None:
                types = client.types
                part = shared[types] = Shared(
                    batch if types is None else [o for o in batch if o.ws_type in types])
            client.push_many(batch, now, part)
        self._drop_stalled(clients, now)

    def _drop_stalled(self, clients: tuple[Client, ...], now: float) -> None:
        """Drop every client that is not reading: its queue stayed full for ``stall_s``, or
        one write has waited ``SEND_TIMEOUT_S`` for the socket to take it."""
        for c in clients:
            if c.gone.is_set():
                continue
            if c.full_since is not None and now - c.full_since >= self.stall_s:
                why = f"its queue of {self.queue_size} stayed full for {now - c.full_since:.1f} s"
                self.full_to_drop_s.append(now - c.full_since)
            elif c.sending_since is not None and now - c.sending_since >= SEND_TIMEOUT_S:
                why = f"one write waited {now - c.sending_since:.1f} s"
            else:
                continue
            self.slow_dropped += 1
            c.drop_reason = why
            self._remove(c)
            c.gone.set()
            log.warning("/ws client %s dropped: not reading (%s; %d messages dropped)",
                        c.peer, why, c.dropped)

    def _add(self, client: Client) -> None:
        self._clients.add(client)
        for t in client.types if client.types is not None else ALL_TYPES:
            self._type_count[t] = self._type_count.get(t, 0) + 1
        self._wanted = frozenset(t for t, n in self._type_count.items() if n > 0)
        self._count_raw(client, 1)

    def _remove(self, client: Client) -> None:
        """Forget ``client`` (once; a dropped client is removed again when it ends)."""
        if client not in self._clients:
            return
        self._clients.discard(client)
        for t in client.types if client.types is not None else ALL_TYPES:
            self._type_count[t] -= 1
        # Counted per type, not recomputed over every client: clients that reconnect in a
        # loop made that a cost per connection growing with the number connected.
        self._wanted = frozenset(t for t, n in self._type_count.items() if n > 0)
        self._count_raw(client, -1)

    def _count_raw(self, client: Client, step: int) -> None:
        if client.types is None or not client.types.isdisjoint(LAZY_TYPES):
            self._raw_clients += step
            self._raw_delay = raw_delay_s(self._raw_clients, writes_per_s=self.raw_writes_per_s,
                                          cap_s=self.lazy_flush_s)

    def _wake_all(self) -> None:
        for client in self._clients:
            client.ready.set()

    async def serve(self, websocket: WebSocket, *, types: frozenset[str] | None = None) -> None:
        """Run one accepted WebSocket until it disconnects, is dropped or the hub closes.

        The latest state is sent first so a new console draws at once. What the client
        sends is read (it keeps the connection's receive side drained and tells us when it
        closes); /ws takes no client messages, so each frame is logged as a bad one.
        """
        client = Client(websocket, self.queue_size, DEFAULT_TYPES if types is None else types)
        if self.last_state is not None and "state" in client.types:  # type: ignore[operator]
            greeting = self._greeting
            if greeting is None or greeting.text is not self.last_state:
                greeting = self._greeting = Out("state", self.last_state)
            client.push(greeting, self._clock())
        self._add(client)
        fast = websocket.scope.get("extensions", {}).get(FAST_PATH)
        if fast is not None:
            client.try_write = fast["try_write"]
        send = self._send_loop(client, fast["send_frames"] if fast else None)
        sender = asyncio.create_task(send)
        receiver = asyncio.create_task(self._receive_loop(client))
        gone = asyncio.create_task(client.gone.wait())
        try:
            await asyncio.wait({sender, receiver, gone}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            self._remove(client)
            self._gone_sent += client.sent
            self._gone_dropped += client.dropped
            for task in (sender, receiver, gone):
                task.cancel()
            for task in (sender, receiver, gone):
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
            if client.drop_reason is not None:
                await self._hang_up(client, fast)

    async def _hang_up(self, client: Client, fast: dict[str, Any] | None) -> None:
        """Close a dropped client: abort the connection (it is not reading, a close frame
        would wait behind a full buffer), or without the fast path a bounded close."""
        if fast is not None:
            fast["abort"]()
            return
        with contextlib.suppress(Exception):
            await asyncio.wait_for(client.websocket.close(code=CLOSE_POLICY,
                                                          reason="too slow"), 1.0)

    async def _send_loop(self, client: Client,
                         send_frames: Callable[[list[bytes]], Awaitable[None]] | None) -> None:
        while not self._closed:
            await client.ready.wait()
            client.ready.clear()
            while client.queue and not self._closed:
                batch = client.take()
                client.sending_since = self._clock()
                if send_frames is not None:
                    await send_frames([o.frame for o in batch])
                else:
                    for out in batch:
                        await client.websocket.send_text(out.text)
                client.sending_since = None
                client.sent += len(batch)
        with contextlib.suppress(Exception):  # bounded: a stalled socket never takes it
            await asyncio.wait_for(client.websocket.close(code=1001), 1.0)

    async def _receive_loop(self, client: Client) -> None:
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                message = await client.websocket.receive()
                if message.get("type") == "websocket.disconnect":
                    if message.get("code") == CLOSE_TOO_BIG:
                        self._bad(client, "sent a frame over the size limit; closed (1009)")
                    return
                close = self._client_frame(client, message)
                if close is not None:
                    code, reason = close
                    with contextlib.suppress(Exception):
                        await asyncio.wait_for(
                            client.websocket.close(code=code, reason=reason), 1.0)
                    return

    def _client_frame(self, client: Client,
                      message: MutableMapping[str, Any]) -> tuple[int, str] | None:
        """Log one frame the client sent (/ws takes none); (close code, reason) to close."""
        what, close = describe_client_frame(message)
        if close == CLOSE_UNSUPPORTED:
            self._bad(client, f"sent {what}; closing ({close})")
            return close, "binary frames are not accepted"
        if client.bad_frames + 1 >= MAX_BAD_FRAMES:
            self._bad(client, f"sent {what}; /ws takes no client messages; "
                      f"{MAX_BAD_FRAMES} bad frames: closing ({CLOSE_POLICY})")
            return CLOSE_POLICY, "too many bad frames"
        self._bad(client, f"sent {what}; /ws takes no client messages; ignored")
        return None

    def _bad(self, client: Client, what: str) -> None:
        """One log line per bad client frame: no traceback, no frame content but a type."""
        self.bad_frames += 1
        client.bad_frames += 1
        log.warning("/ws client %s %s", client.peer, what)

    # -- introspection -----------------------------------------------------------------------

    def client_count(self) -> int:
        """/ws connections now (any thread: the state's ``presence``)."""
        return len(self._clients)

    def stats(self) -> dict[str, Any]:
        """Clients connected, messages published, flushes, the raw streams' readers and
        delay, sent / dropped counts, clients dropped for not reading (and how long their
        queue was full), bad client frames."""
        clients = list(self._clients)
        waits = sorted(self.full_to_drop_s)
        return {
            "clients": len(clients),
            "published": self.published,
            "flushes": self.flushes,
            # The flush policy now: readers of the raw streams, how long those may wait.
            "raw_clients": self._raw_clients,
            "raw_delay_ms": round(self._raw_delay * 1e3, 1),
            "sent": self._gone_sent + sum(c.sent for c in clients),
            "dropped": self._gone_dropped + sum(c.dropped for c in clients),
            "queue_size": self.queue_size,
            "slow_dropped": self.slow_dropped,
            "full_to_drop_ms": {"p50": round(waits[len(waits) // 2] * 1e3, 1),
                                "max": round(waits[-1] * 1e3, 1)} if waits else None,
            "bad_frames": self.bad_frames,
        }
