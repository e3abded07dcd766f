"""/ws: state at settings.state_rate_hz and every event, as ``{"type", "data"}`` JSON."""

from __future__ import annotations

from fastapi import APIRouter, WebSocket

from backend.api.hub import ALL_TYPES

router = APIRouter(tags=["ws"])


@router.websocket("/ws")
async def ws(websocket: WebSocket) -> None:
    """Watch the robot: ``{"type", "data"}`` JSON messages (``schemas.WsMessage``).

    ``?types=`` picks what is sent, comma-separated from state, packet, terrain, gait,
    command, event, sensors, truth, power, or ``all``. Default: the state and every event
    (state, packet, terrain, gait, command, event); the raw 50 Hz sensors, truth and power
    streams only when asked for. No token is needed to watch; commands go through REST."""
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
