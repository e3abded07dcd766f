"""The WebSocket hub: typed JSON, a bounded queue per client that drops the oldest, and no
client (slow or stuck) holding up the publisher or the other clients."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from typing import Any

from backend.api.hub import Client, Hub, encode
from backend.core.schemas import OperatorEventMsg, WsMessage
from backend.live.sinks import STATE_TOPIC


class FakeWebSocket:
    """Records sent texts; ``gate`` (an asyncio.Event) blocks sends while cleared."""

    def __init__(self, gate: asyncio.Event | None = None) -> None:
        self.sent: list[str] = []
        self.gate = gate
        self.closed = asyncio.Event()

    async def send_text(self, text: str) -> None:
        if self.gate is not None:
            await self.gate.wait()
        self.sent.append(text)

    async def receive(self) -> dict[str, Any]:
        await self.closed.wait()
        return {"type": "websocket.disconnect"}

    async def close(self, code: int = 1000) -> None:
        self.closed.set()


def event(i: int) -> OperatorEventMsg:
    return OperatorEventMsg(t_ns=i, kind="test", message=f"m{i}")


def test_encode_is_a_valid_ws_message() -> None:
    text = encode("event", event(3))
    msg = WsMessage.model_validate_json(text)
    assert msg.type == "event" and msg.data["message"] == "m3"


def test_client_queue_drops_the_oldest_when_full() -> None:
    async def go() -> Client:
        client = Client(FakeWebSocket(), queue_size=3)  # type: ignore[arg-type]
        for i in range(5):
            client.push("event", str(i))
        return client

    client = asyncio.run(go())
    assert list(client.queue) == ["2", "3", "4"] and client.dropped == 2


def test_type_filter_only_queues_wanted_types() -> None:
    async def go() -> Client:
        client = Client(FakeWebSocket(), 8, frozenset({"state"}))  # type: ignore[arg-type]
        client.push("event", "e")
        client.push("state", "s")
        return client

    assert list(asyncio.run(go()).queue) == ["s"]


def test_stuck_client_loses_only_its_own_oldest_and_others_get_everything() -> None:
    n, size = 400, 100

    async def go() -> tuple[FakeWebSocket, FakeWebSocket, Hub, int]:
        loop = asyncio.get_running_loop()
        hub = Hub(queue_size=size)
        hub.attach(loop)
        gate = asyncio.Event()  # never opened: this client's socket is stuck
        stuck, fast = FakeWebSocket(gate), FakeWebSocket()
        tasks = [asyncio.create_task(hub.serve(stuck)), asyncio.create_task(hub.serve(fast))]
        while hub.stats()["clients"] < 2:
            await asyncio.sleep(0.001)

        def publish() -> None:  # from another thread, like the runtime's frames
            for i in range(n):
                hub.handle("/operator/event", event(i), i)
                # Paced by the fast client's progress, not by wall time: it is never more
                # than half a queue behind, however slowly a loaded machine runs its loop.
                deadline = time.monotonic() + 30.0
                while len(fast.sent) < i + 1 - size // 2 and time.monotonic() < deadline:
                    time.sleep(0.001)

        t = threading.Thread(target=publish)
        t.start()
        await asyncio.to_thread(t.join)
        for _ in range(400):
            if len(fast.sent) >= n:
                break
            await asyncio.sleep(0.005)
        dropped = hub.stats()["dropped"]
        gate.set()  # the stuck client recovers: it gets the newest `size` (+1 in flight)
        for _ in range(2000):
            if stuck.sent and json.loads(stuck.sent[-1])["data"]["t_ns"] == n - 1:
                break
            await asyncio.sleep(0.005)
        for ws in (stuck, fast):
            await ws.close()
        await asyncio.gather(*tasks)
        return stuck, fast, hub, dropped

    stuck, fast, hub, dropped = asyncio.run(go())
    got = [json.loads(t)["data"]["t_ns"] for t in fast.sent]
    assert got == list(range(n))  # in order, none lost
    late = [json.loads(t)["data"]["t_ns"] for t in stuck.sent]
    assert len(late) <= size + 1 and late[-1] == n - 1 and late == sorted(late)
    assert dropped >= n - size - 1
    assert hub.stats()["clients"] == 0


def test_new_client_gets_the_latest_state_first_and_unknown_topics_are_ignored() -> None:
    async def go() -> FakeWebSocket:
        hub = Hub()
        hub.attach(asyncio.get_running_loop())
        hub.handle(STATE_TOPIC, event(7), 7)  # any model works for the hub
        hub.handle("/not/a/topic", event(8), 8)
        ws = FakeWebSocket()
        task = asyncio.create_task(hub.serve(ws))
        await asyncio.sleep(0.02)
        await ws.close()
        await task
        return ws

    ws = asyncio.run(go())
    assert len(ws.sent) == 1 and json.loads(ws.sent[0])["type"] == "state"


def test_a_client_connecting_between_publish_and_flush_gets_states_in_order() -> None:
    # The runtime publishes from its own thread; the flush runs later on the event loop. A
    # client that connects in between must not be greeted with a state newer than the ones
    # still queued for everybody (it once got 4, 3, 4).
    async def go() -> FakeWebSocket:
        hub = Hub()
        hub.attach(asyncio.get_running_loop())
        hub.handle(STATE_TOPIC, event(2), 2)
        await asyncio.sleep(0.01)  # 2 is flushed: the greeting of the next client
        ws = FakeWebSocket()
        task = asyncio.create_task(hub.serve(ws))  # runs before the flush scheduled below
        hub.handle(STATE_TOPIC, event(3), 3)
        hub.handle(STATE_TOPIC, event(4), 4)
        await asyncio.sleep(0.02)
        await ws.close()
        await task
        return ws

    ws = asyncio.run(go())
    assert [json.loads(t)["data"]["t_ns"] for t in ws.sent] == [2, 3, 4]


def test_publish_before_attach_or_after_close_is_harmless() -> None:
    hub = Hub()
    hub.handle("/operator/event", event(1), 1)
    loop = asyncio.new_event_loop()
    hub.attach(loop)
    loop.close()
    hub.handle("/operator/event", event(2), 2)  # closed loop: dropped, no exception
    hub.close()
    assert hub.stats()["clients"] == 0
