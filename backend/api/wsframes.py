"""WebSocket frames of /ws, both ways: the one frame a server sends for a text message, and
what to say about a frame a client sent (/ws takes none; ``backend/api/hub.py`` logs it)."""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from typing import Any

from backend.core.text import safe

CLOSE_UNSUPPORTED = 1003  # RFC 6455: a data type the endpoint does not accept (binary)
CLOSE_POLICY = 1008  # RFC 6455: policy violation (too slow; too many bad frames)
CLOSE_TOO_BIG = 1009  # RFC 6455: message too big (sent by the server's protocol)


def text_frame(payload: bytes) -> bytes:
    """One unmasked, unfragmented, uncompressed WebSocket text frame (RFC 6455 §5.2), as a
    server sends it; the same bytes for every client."""
    n = len(payload)
    if n < 126:
        head = struct.pack("!BB", 0x81, n)
    elif n < 1 << 16:
        head = struct.pack("!BBH", 0x81, 126, n)
    else:
        head = struct.pack("!BBQ", 0x81, 127, n)
    return head + payload


def describe_client_frame(message: Mapping[str, Any]) -> tuple[str, int | None]:
    """What an ASGI ``websocket.receive`` message from a /ws client is, for one log line
    (its size and kind, never its content but a short type name), and the close code it
    calls for at once (binary: 1003), or None."""
    data = message.get("bytes")
    if data is not None:
        return f"a binary frame ({len(data)} bytes); /ws is text only", CLOSE_UNSUPPORTED
    text = message.get("text") or ""
    try:
        value = json.loads(text)
    except ValueError:
        return f"a text frame that is not JSON ({len(text)} chars)", None
    kind = value.get("type") if isinstance(value, dict) else None
    if isinstance(kind, str):
        return f"a message of unknown type {safe(kind, 40)!r}", None
    return 'JSON that is not a {"type": ...} message', None
