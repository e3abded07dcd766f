"""The WebSocket hub: fans the runtime's messages out to every /ws client.

::

    runtime thread ──handle()──▶ pending batch ──call_soon_threadsafe──▶ event loop
                                                                          │ _flush
                                   ┌──────────────┬───────────────────────┤
                                   ▼              ▼                       ▼
                             client queue    client queue   ...     client queue
                             (deque, maxlen: a full queue drops its OLDEST message)
                                   │              │
                              sender task    sender task  ──send_text──▶ browser

The runtime thread never waits on a client: ``handle`` encodes the message once (JSON text
``{"type": ..., "data": ...}``, a ``schemas.WsMessage``), appends it to a batch and wakes the
event loop at most once per batch. On the loop, each client has its own bounded queue and its
own sender task, so a slow or stuck client only loses its own oldest messages (counted in
``dropped``) and never slows the loop or the other clients.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel
from starlette.websockets import WebSocket, WebSocketDisconnect

from backend.core.schemas import TOPIC_TO_WS
from backend.live.sinks import STATE_TOPIC

log = logging.getLogger(__name__)

WS_TYPES: dict[str, str] = {**TOPIC_TO_WS, STATE_TOPIC: "state"}
# What a client gets unless it asks (``/ws?types=...``): the state and every event. The raw
# 50 Hz streams (sensors, truth, power) are opt-in: they are 3 of every 4 messages, and the
# state already carries their latest values.
DEFAULT_TYPES: frozenset[str] = frozenset({"state", "packet", "terrain", "gait", "command",
                                           "event"})
ALL_TYPES: frozenset[str] = frozenset(WS_TYPES.values())


def encode(ws_type: str, msg: BaseModel) -> str:
    """The WebSocket text of one message: ``{"type": ws_type, "data": <msg as JSON>}``."""
    return '{"type":"' + ws_type + '","data":' + msg.model_dump_json() + "}"


@dataclass(eq=False)
class Client:
    """One connected WebSocket and its bounded queue of encoded messages."""

    websocket: WebSocket
    queue_size: int
    types: frozenset[str] | None = None
    queue: deque[str] = field(init=False)
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    sent: int = 0
    dropped: int = 0

    def __post_init__(self) -> None:
        self.queue = deque(maxlen=self.queue_size)

    def push(self, ws_type: str, text: str) -> None:
        """Queue one message (event loop only); a full queue drops its oldest message."""
        if self.types is not None and ws_type not in self.types:
            return
        if len(self.queue) == self.queue_size:
            self.dropped += 1  # deque(maxlen) drops the oldest on append
        self.queue.append(text)
        self.ready.set()


class Hub:
    """The /ws fan-out; a ``Sink`` (``handle``/``close``) for the runtime.

    Parameters
    ----------
    queue_size : int
        Messages buffered per client before its oldest are dropped (settings.ws_queue_size).
    """

    def __init__(self, *, queue_size: int = 256, name: str = "hub") -> None:
        self.name = name
        self.queue_size = queue_size
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: set[Client] = set()
        self._lock = threading.Lock()
        self._pending: list[tuple[str, str]] = []
        self._scheduled = False
        self._closed = False
        self.last_state: str | None = None
        self.published = 0
        self._wanted: frozenset[str] = frozenset()  # types some client asked for
        self._gone_sent = 0  # counters of clients that have disconnected
        self._gone_dropped = 0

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
        with self._lock:
            self._pending.append((ws_type, text))
            self.published += 1
            if self._scheduled:
                return
            self._scheduled = True
        try:
            loop.call_soon_threadsafe(self._flush)
        except RuntimeError:  # the loop is closed: the server is going down
            with self._lock:
                self._pending.clear()
                self._scheduled = False

    def close(self) -> None:
        self._closed = True
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._wake_all)

    # -- event-loop side --------------------------------------------------------------------

    def _flush(self) -> None:
        with self._lock:
            batch, self._pending = self._pending, []
            self._scheduled = False
        clients = tuple(self._clients)
        for ws_type, text in batch:
            # The state a new client is greeted with is the newest one already handed to
            # the clients, set here on the event loop: set on publish, a client connecting
            # between publish and flush got the newer state first and the older after it.
            if ws_type == "state":
                self.last_state = text
            for client in clients:
                client.push(ws_type, text)

    def _update_wanted(self) -> None:
        wanted: set[str] = set()
        for c in self._clients:
            wanted |= c.types if c.types is not None else ALL_TYPES
        self._wanted = frozenset(wanted)

    def _wake_all(self) -> None:
        for client in self._clients:
            client.ready.set()

    async def serve(self, websocket: WebSocket, *, types: frozenset[str] | None = None) -> None:
        """Run one accepted WebSocket until it disconnects (or the hub closes).

        The latest state is sent first so a new console draws at once. Anything the client
        sends is read and ignored (it keeps the connection's receive side drained and tells us
        when it closes).
        """
        client = Client(websocket, self.queue_size, DEFAULT_TYPES if types is None else types)
        if self.last_state is not None and "state" in client.types:  # type: ignore[operator]
            client.push("state", self.last_state)
        self._clients.add(client)
        self._update_wanted()
        sender = asyncio.create_task(self._send_loop(client))
        receiver = asyncio.create_task(self._receive_loop(client))
        try:
            await asyncio.wait({sender, receiver}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            self._clients.discard(client)
            self._update_wanted()
            self._gone_sent += client.sent
            self._gone_dropped += client.dropped
            for task in (sender, receiver):
                task.cancel()
            for task in (sender, receiver):
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task

    async def _send_loop(self, client: Client) -> None:
        while not self._closed:
            await client.ready.wait()
            client.ready.clear()
            while client.queue and not self._closed:
                text = client.queue.popleft()
                await client.websocket.send_text(text)
                client.sent += 1
        with contextlib.suppress(Exception):
            await client.websocket.close(code=1001)

    async def _receive_loop(self, client: Client) -> None:
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                message = await client.websocket.receive()
                if message.get("type") == "websocket.disconnect":
                    return

    # -- introspection -----------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        """Clients connected, messages published, and per-client sent / dropped counts."""
        clients = list(self._clients)
        return {
            "clients": len(clients),
            "published": self.published,
            "sent": self._gone_sent + sum(c.sent for c in clients),
            "dropped": self._gone_dropped + sum(c.dropped for c in clients),
            "queue_size": self.queue_size,
        }
