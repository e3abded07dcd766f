"""/ws takes a short lane past the middleware stack and the router (``app.WsLane``): it must
reach the endpoint the router would pick, behind the same Host and Origin checks."""

from __future__ import annotations

import json

import pytest
from api_harness import Harness
from starlette.testclient import WebSocketDenialResponse

from backend.api.app import WS_PATH
from backend.api.routes import ws


def test_the_lane_goes_where_the_router_would() -> None:
    routes = [(r.path, getattr(r, "endpoint", None)) for r in ws.router.routes]
    assert routes == [(WS_PATH, ws.ws)]


def test_ws_through_the_lane_streams_and_keeps_the_host_and_origin_checks(h: Harness) -> None:
    with h.client.websocket_connect("/ws?types=state") as conn:
        assert json.loads(conn.receive_text())["type"] == "state"
    for headers in ({"Host": "evil.example"}, {"Origin": "http://evil.example"}):
        with pytest.raises(WebSocketDenialResponse) as denied:
            with h.client.websocket_connect("/ws", headers=headers):
                pass
        assert denied.value.status_code in (400, 403), headers
