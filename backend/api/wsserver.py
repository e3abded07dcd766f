"""The uvicorn server of the console, with a WebSocket protocol that knows back-pressure.

``server_config(app, host=..., port=...)`` is how ``gaitwise serve`` (and the tests and
benchmarks that want the real thing) build the uvicorn config:

- ``ws=HubWebSocketProtocol``: uvicorn's websockets-sansio protocol plus the ``gaitwise.ws``
  ASGI extension the hub uses (``backend/api/hub.py``): ``send_frames`` writes many ready-made
  frames in one ``transport.write`` (one system call, one GIL release, per client and
  wake-up, instead of one per message), and ``abort`` drops a client that stopped reading.
  Without it a stalled client is only noticed by the keep-alive ping after ~40 s: ASGI has no
  way to abort, and a close frame waits behind the full socket buffer.
- ``ws_per_message_deflate=False``: compressing every message once per client cost two
  zlib calls per message and client on the event loop; without it every client gets the same
  bytes. The console's stream is ~20-50 kB/s uncompressed.
- a send buffer of ``WS_SNDBUF`` on each /ws socket, so that a client that stops reading
  fills it in seconds, not minutes.
- ``ws_max_size``: /ws takes no client messages, so a frame over ``WS_MAX_SIZE`` closes the
  connection (1009) before it is buffered.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import struct
from typing import Any

import uvicorn
from uvicorn.protocols.utils import ClientDisconnected
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.http11 import Request

from backend.api.hub import FAST_PATH

WS_MAX_SIZE = 64 * 1024
# The kernel's send buffer of a /ws socket (Linux doubles it). Left to autotuning it grows to
# megabytes, which at the console's ~20-100 kB/s is tens of seconds of messages buffered for
# a client that stopped reading before the hub even sees its queue fill; this is a few
# seconds' worth, and still more than a LAN's bandwidth-delay product.
WS_SNDBUF = 64 * 1024


class HubWebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's websockets-sansio protocol with the hub's ``gaitwise.ws`` extension."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        sock = transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, WS_SNDBUF)

    def handle_connect(self, event: Request) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)  # set only when the handshake goes on
        if scope is not None:
            scope["extensions"][FAST_PATH] = {"send_frames": self.send_frames,
                                              "try_write": self.try_write,
                                              "abort": self.abort}

    async def send_frames(self, frames: list[bytes]) -> None:
        """Write whole data frames (``hub.text_frame``) in one write, once the transport is
        below its high-water mark; ClientDisconnected (an OSError) once it is gone.

        Frames bypass the websockets state machine, which only frames and checks the
        state: they are complete unfragmented frames with RSV1 clear (not compressed,
        legal with or without permessage-deflate) and only written while open.
        """
        await self.writable.wait()
        if self.disconnected or self.close_sent or self.transport.is_closing():
            raise ClientDisconnected()
        self.transport.write(b"".join(frames))

    def try_write(self, frames: list[bytes]) -> bool:
        """``send_frames`` without waiting: False (nothing written) if the transport is
        above its high-water mark or the connection is closing."""
        if (not self.writable.is_set() or self.disconnected or self.close_sent
                or self.transport.is_closing()):
            return False
        self.transport.write(b"".join(frames))
        return True

    def abort(self) -> None:
        """Drop the connection now, buffered data and all (the peer is not reading).

        With a zero linger time the close resets the connection: a plain close would leave
        the kernel sending the buffered data (and the FIN after it) to a peer that takes
        none, for minutes, and the peer would never learn it was dropped.
        """
        if self.disconnected:
            return
        sock = self.transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.transport.abort()


def server_config(app: Any, *, host: str, port: int, **kwargs: Any) -> uvicorn.Config:
    """The console's uvicorn config (``kwargs`` go to ``uvicorn.Config``)."""
    options: dict[str, Any] = {"ws": HubWebSocketProtocol, "ws_per_message_deflate": False,
                               "ws_max_size": WS_MAX_SIZE, "log_level": "warning",
                               "lifespan": "on"}
    return uvicorn.Config(app, host=host, port=port, **{**options, **kwargs})
