"""GET /api/v1/history: the last minutes of /ws messages, for a page that opens mid-run."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response

from backend.api.deps import RuntimeDep
from backend.live.history import HISTORY_MAX_S

router = APIRouter(tags=["state"])

_EXAMPLE = {"now_ns": 123_000_000_000, "server_id": "3f9a0c2b7d1e",
            "messages": [{"type": "terrain", "data": {"t_ns": 122_500_000_000}}]}


@router.get("/history", summary="The last seconds of /ws messages",
            responses={200: {"content": {"application/json": {"example": _EXAMPLE}}}})
def get_history(runtime: RuntimeDep,
                seconds: Annotated[float, Query(ge=1, le=HISTORY_MAX_S,
                                                description="how far back, 1..600 s")] = 120,
                ) -> Response:
    """``{"now_ns", "messages"}``: the /ws messages (the very ``{"type", "data"}`` objects
    /ws sent) of the last ``seconds`` of wall time, oldest first: ``state`` at ~2 Hz (it
    carries the heave), ``terrain``, ``gait``, ``packet``, ``command`` and ``event``; from
    the latest source change at most (a replay loaded starts a new history). ``now_ns`` is
    the runtime's time now, on the same base as the messages' ``t_ns``; ``server_id`` names
    this server's runtime (a page that reconnects tells a restarted server, whose run time
    starts again, from the same one). Anyone may read it.
    """
    texts = runtime.history.since(seconds)
    body = ('{"now_ns":' + str(int(runtime.now_ns())) + ',"server_id":"' + runtime.instance_id
            + '","messages":[' + ",".join(texts) + "]}")
    return Response(body, media_type="application/json")
