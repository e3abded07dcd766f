"""GET /api/v1/state: the console state snapshot (the same model /ws sends as ``state``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

from backend.api.deps import RuntimeDep
from backend.core.schemas import StateMsg

router = APIRouter(tags=["state"])


@router.get("/state", response_model=StateMsg, summary="The console state now")
def get_state(runtime: RuntimeDep) -> StateMsg:
    """Gait, mode, control (auto / override with countdown / halted), terrain estimate and
    truth, power, heave, lease, recording and replay. Anyone may read it; no token needed."""
    return runtime.state()


@router.get("/log", summary="Recent operator commands and events")
def get_log(runtime: RuntimeDep,
            limit: int = Query(200, ge=1, le=500)) -> list[dict[str, Any]]:
    """The last ``limit`` audit records (``command``) and operator events (``event``), oldest
    first, as /ws messages ``{"type", "data"}``: what a console shows in its event log when it
    connects. The recording holds all of them."""
    items = list(runtime.recent)[-limit:]
    return [{"type": kind, "data": msg.model_dump(mode="json")} for kind, msg in items]
