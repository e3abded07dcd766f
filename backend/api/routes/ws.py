"""/ws: state at settings.state_rate_hz and every event, as ``{"type", "data"}`` JSON."""

from __future__ import annotations

import logging

from fastapi import APIRouter, WebSocket
from fastapi.responses import JSONResponse

from backend.api.guards import origin_refusal
from backend.api.hub import ALL_TYPES

log = logging.getLogger(__name__)
_refused = [0]  # /ws connections refused for their Origin, for the log

router = APIRouter(tags=["ws"])


@router.websocket("/ws")
async def ws(websocket: WebSocket) -> None:
    """Watch the robot: ``{"type", "data"}`` JSON messages (``schemas.WsMessage``).

    ``?types=`` picks what is sent, comma-separated from state, packet, terrain, gait,
    command, event, sensors, truth, power, or ``all``. Default: the state and every event
    (state, packet, terrain, gait, command, event); the raw 50 Hz sensors, truth and power
    streams only when asked for. No token is needed to watch; commands go through REST.

    A browser page that is not the console's (its ``Origin``) is refused with 403 before the
    handshake completes (``backend/api/guards.py``): WebSockets are not covered by CORS, so
    without this any web page could watch the robot through the operator's browser."""
    why = origin_refusal(websocket, websocket.app.state.allowed)
    if why is not None:
        _refused[0] += 1
        if _refused[0] & (_refused[0] - 1) == 0:  # 1st, 2nd, 4th...: a page retrying in a
            log.warning("refused /ws client %d: %s", _refused[0], why)  # loop floods no log
        body = {"detail": why, "code": "cross_origin"}
        if "websocket.http.response" in websocket.scope.get("extensions", {}):
            await websocket.send_denial_response(JSONResponse(body, status_code=403))
        else:  # a server without the denial extension: closing before accept is a 403 too
            await websocket.close(code=1008, reason="cross-origin")
        return
    ctx = getattr(websocket.app.state, "ctx", None)
    await websocket.accept()
    if ctx is None:
        await websocket.close(code=1013)
        return
    raw = websocket.query_params.get("types")
    types = frozenset(t.strip() for t in raw.split(",") if t.strip()) if raw else None
    if types is not None and "all" in types:
        types = ALL_TYPES
    await ctx.hub.serve(websocket, types=types)
