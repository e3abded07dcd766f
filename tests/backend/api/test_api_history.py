"""GET /api/v1/history: a page that opens mid-run gets the last seconds of /ws messages."""

from __future__ import annotations

import json

from api_harness import Harness
from runtime_doubles import wait

from backend.api.hub import encode
from backend.core.schemas import OperatorEventMsg, StateMsg
from backend.live.history import HistoryRing


def _history(h: Harness, **params: float) -> dict:
    r = h.client.get("/api/v1/history", params=params)
    assert r.status_code == 200, r.text
    return r.json()


def test_history_holds_the_ws_messages_of_the_run_oldest_first(h: Harness) -> None:
    with h.client.websocket_connect("/ws?types=command") as ws:
        h.lease("ana")
        live = json.loads(ws.receive_text())
    h.runtime.notify("note", "info", "hello", {})
    wait(lambda: h.engine.steps > 40)  # the fake engine: terrain + gait every 10 frames
    body = _history(h)
    assert set(body) == {"now_ns", "server_id", "messages"} and isinstance(body["now_ns"], int)
    assert body["server_id"] == h.runtime.instance_id == _history(h)["server_id"]
    msgs = body["messages"]
    types = {m["type"] for m in msgs}
    assert {"state", "terrain", "gait", "command", "event"} <= types
    assert not types & {"sensors", "truth", "power", "refused"}
    assert live in msgs  # the very object /ws sent
    terrain_t = [m["data"]["t_ns"] for m in msgs if m["type"] == "terrain"]
    assert terrain_t == sorted(terrain_t)
    seqs = [m["data"]["seq"] for m in msgs if m["type"] == "state"]
    assert seqs == sorted(seqs)


def test_history_refuses_seconds_outside_1_to_600(h: Harness) -> None:
    for bad in ("0", "601", "ten", "nan", "-5"):
        r = h.client.get("/api/v1/history", params={"seconds": bad})
        assert r.status_code == 422, bad
        assert "seconds" in r.text
    assert _history(h, seconds=600)["messages"] is not None


class Tick:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def _event(kind: str = "note", message: str = "x") -> OperatorEventMsg:
    return OperatorEventMsg(t_ns=0, kind=kind, severity="info", message=message, details={})


def test_the_ring_decimates_state_ages_out_and_is_the_hub_format(h: Harness) -> None:
    clock = Tick()
    ring = HistoryRing(keep_s=10, state_every_s=0.5, clock=clock)
    state = h.runtime.state()
    for _ in range(50):  # 50 Hz for 1 s: 2 states kept
        ring.handle("state", state, 0)
        clock.ns += 20_000_000
    ring.handle("/robot/sensors", state, 0)  # not a history type
    ring.handle("/operator/event", _event(), 0)
    texts = ring.since(10)
    assert [json.loads(t)["type"] for t in texts] == ["state", "state", "event"]
    assert texts[0] == encode("state", state)  # one format with /ws
    assert StateMsg.model_validate(json.loads(texts[0])["data"]) == state
    clock.ns += 9_700_000_000
    assert len(ring.since(10)) == 1  # the states (t <= 1 s) aged out, the event not yet
    assert ring.since(0.1) == []
    ring.handle("/operator/event", _event("source_changed"), 0)
    assert [json.loads(t)["data"]["kind"] for t in ring.since(600)] == ["source_changed"]


def test_the_ring_is_bounded_in_bytes_under_an_event_flood() -> None:
    ring = HistoryRing(max_bytes=100_000, clock=Tick())
    for i in range(10_000):
        ring.handle("/operator/event", _event(message=f"flood {i} " + "x" * 200), 0)
    assert ring.bytes_kept <= 100_000 and len(ring) > 100
    assert "flood 9999" in ring.since(600)[-1]
