"""The WebSocket hub: typed JSON, a bounded queue per client that drops the oldest, no client
(slow or stuck) holding up the publisher or the other clients, and a client whose queue stays
full (it is not reading) dropped."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from backend.api.hub import FAST_PATH, Client, Hub, Out, encode
from backend.api.wsframes import CLOSE_POLICY, describe_client_frame, text_frame
from backend.core.schemas import OperatorEventMsg, WsMessage
from backend.core.text import is_clean
from backend.live.sinks import STATE_TOPIC


class FakeWebSocket:
    """Records sent texts; ``gate`` (an asyncio.Event) blocks sends while cleared."""

    def __init__(self, gate: asyncio.Event | None = None) -> None:
        self.sent: list[str] = []
        self.gate = gate
        self.closed = asyncio.Event()
        self.close_code: int | None = None
        self.scope: dict[str, Any] = {}  # no fast path: the hub uses send_text

    async def send_text(self, text: str) -> None:
        if self.gate is not None:
            await self.gate.wait()
        self.sent.append(text)

    async def receive(self) -> dict[str, Any]:
        await self.closed.wait()
        return {"type": "websocket.disconnect"}

    async def close(self, code: int = 1000, reason: str = "") -> None:
        if self.close_code is None:
            self.close_code = code
        self.closed.set()


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def event(i: int) -> OperatorEventMsg:
    return OperatorEventMsg(t_ns=i, kind="test", message=f"m{i}")


def test_encode_is_a_valid_ws_message() -> None:
    text = encode("event", event(3))
    msg = WsMessage.model_validate_json(text)
    assert msg.type == "event" and msg.data["message"] == "m3"


def test_text_frame_is_what_a_websocket_client_parses() -> None:
    from websockets.frames import Frame, Opcode
    from websockets.streams import StreamReader

    for n in (0, 125, 126, 65535, 65536):
        reader = StreamReader()
        reader.feed_data(text_frame(b"x" * n))
        gen = Frame.parse(reader.read_exact, mask=False)
        try:
            next(gen)
        except StopIteration as done:
            frame = done.value
        assert frame.opcode is Opcode.TEXT and frame.fin and len(frame.data) == n


def test_client_queue_drops_the_oldest_when_full_and_taking_empties_it() -> None:
    async def go() -> Client:
        client = Client(FakeWebSocket(), queue_size=3)  # type: ignore[arg-type]
        for i in range(5):
            client.push(Out("event", str(i)), now=float(i))
        return client

    client = asyncio.run(go())
    assert [o.text for o in client.queue] == ["2", "3", "4"] and client.dropped == 2
    assert client.full_since == 3.0  # the first push that found it full
    assert [o.text for o in client.take()] == ["2", "3", "4"]
    assert not client.queue and client.full_since is None


def test_push_many_is_push_of_each() -> None:
    async def go() -> tuple[Client, Client]:
        one = Client(FakeWebSocket(), 4, frozenset({"event"}))  # type: ignore[arg-type]
        many = Client(FakeWebSocket(), 4, frozenset({"event"}))  # type: ignore[arg-type]
        batches = [[Out("event", "a"), Out("state", "s")],
                   [Out("event", str(i)) for i in range(5)], [Out("state", "t")]]
        for now, batch in enumerate(batches):
            for out in batch:
                one.push(out, float(now))
            many.push_many(batch, float(now))
        return one, many

    one, many = asyncio.run(go())
    assert [o.text for o in many.queue] == [o.text for o in one.queue] == ["1", "2", "3", "4"]
    assert (many.dropped, many.full_since) == (one.dropped, one.full_since) == (2, 1.0)


def test_type_filter_only_queues_wanted_types() -> None:
    async def go() -> Client:
        client = Client(FakeWebSocket(), 8, frozenset({"state"}))  # type: ignore[arg-type]
        client.push(Out("event", "e"), 0.0)
        client.push(Out("state", "s"), 0.0)
        return client

    assert [o.text for o in asyncio.run(go()).queue] == ["s"]


async def _two_clients(hub: Hub, gate: asyncio.Event) -> tuple[FakeWebSocket, FakeWebSocket,
                                                                list[asyncio.Task[None]]]:
    stuck, fast = FakeWebSocket(gate), FakeWebSocket()
    tasks = [asyncio.create_task(hub.serve(stuck)), asyncio.create_task(hub.serve(fast))]
    while hub.stats()["clients"] < 2:
        await asyncio.sleep(0.001)
    return stuck, fast, tasks


def _publish_paced(hub: Hub, fast: FakeWebSocket, first: int, n: int, size: int) -> None:
    """Publish events first..n-1 from another thread (like the runtime's frames), paced by the
    fast client's progress, not by wall time: it is never more than half a queue behind,
    however slowly a loaded machine runs its loop."""
    for i in range(first, n):
        hub.handle("/operator/event", event(i), i)
        deadline = time.monotonic() + 30.0
        while len(fast.sent) < i + 1 - size // 2 and time.monotonic() < deadline:
            time.sleep(0.001)


async def _until(pred: Any, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        await asyncio.sleep(0.005)


def test_slow_client_loses_only_its_own_oldest_and_others_get_everything() -> None:
    # The hub's clock stands still: the queue is full but never for stall_s, so the slow
    # client is downsampled (oldest dropped), not disconnected.
    n, size = 400, 100

    async def go() -> tuple[FakeWebSocket, FakeWebSocket, Hub]:
        hub = Hub(queue_size=size, clock=FakeClock())
        hub.attach(asyncio.get_running_loop())
        gate = asyncio.Event()  # closed until every message is published: a stuck socket
        stuck, fast, tasks = await _two_clients(hub, gate)
        await asyncio.to_thread(_publish_paced, hub, fast, 0, n, size)
        await _until(lambda: len(fast.sent) >= n)
        gate.set()  # the slow client reads again: it gets the newest `size` and what it held
        await _until(lambda: bool(stuck.sent)
                     and json.loads(stuck.sent[-1])["data"]["t_ns"] == n - 1)
        for ws in (stuck, fast):
            await ws.close()
        await asyncio.gather(*tasks)
        return stuck, fast, hub

    stuck, fast, hub = asyncio.run(go())
    got = [json.loads(t)["data"]["t_ns"] for t in fast.sent]
    assert got == list(range(n))  # in order, none lost
    late = [json.loads(t)["data"]["t_ns"] for t in stuck.sent]
    assert late == sorted(late) and late[-size:] == list(range(n - size, n))
    stats = hub.stats()
    assert stats["dropped"] == n - len(late)  # every message sent or counted as dropped
    assert stats["slow_dropped"] == 0 and stats["clients"] == 0


def test_client_whose_queue_stays_full_for_stall_s_is_dropped_and_others_go_on() -> None:
    size, clock = 20, FakeClock()

    async def go() -> tuple[FakeWebSocket, FakeWebSocket, Hub, dict[str, Any]]:
        hub = Hub(queue_size=size, stall_s=0.5, clock=clock)
        hub.attach(asyncio.get_running_loop())
        stuck, fast, tasks = await _two_clients(hub, asyncio.Event())  # never reads
        await asyncio.to_thread(_publish_paced, hub, fast, 0, 3 * size, size)
        await _until(lambda: len(fast.sent) >= 3 * size)
        full = hub.stats()
        clock.t += 0.5  # the stuck client's queue has been full for stall_s
        await asyncio.to_thread(_publish_paced, hub, fast, 3 * size, 3 * size + 1, size)
        await _until(lambda: hub.stats()["clients"] == 1 and stuck.closed.is_set())
        await asyncio.to_thread(_publish_paced, hub, fast, 3 * size + 1, 4 * size, size)
        await _until(lambda: len(fast.sent) >= 4 * size)
        await fast.close()
        await asyncio.gather(*tasks)
        return stuck, fast, hub, full

    stuck, fast, hub, full = asyncio.run(go())
    assert full["slow_dropped"] == 0 and full["clients"] == 2  # full, but not for stall_s
    stats = hub.stats()
    assert stats["slow_dropped"] == 1 and stuck.close_code == CLOSE_POLICY
    assert stats["full_to_drop_ms"] == {"p50": 500.0, "max": 500.0}
    assert [json.loads(t)["data"]["t_ns"] for t in fast.sent] == list(range(4 * size))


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


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.one_of(st.builds(lambda t: {"type": "websocket.receive", "text": t}, st.text()),
                 st.builds(lambda b: {"type": "websocket.receive", "bytes": b}, st.binary()),
                 st.builds(lambda t: {"type": "websocket.receive",
                                      "text": json.dumps({"type": t})}, st.text()),
                 st.builds(lambda v: {"type": "websocket.receive", "text": json.dumps(v)},
                           st.recursive(st.none() | st.text() | st.integers(),
                                        lambda c: st.lists(c) | st.dictionaries(st.text(), c),
                                        max_leaves=10))))
def test_any_client_frame_is_described_in_one_clean_line(message: dict[str, Any]) -> None:
    what, close = describe_client_frame(message)
    assert what and "\n" not in what and is_clean(what) and len(what) < 120
    assert close == (1003 if "bytes" in message else None)


def test_only_types_a_connected_client_wants_are_encoded() -> None:
    async def go() -> list[frozenset[str]]:
        hub = Hub()
        hub.attach(asyncio.get_running_loop())
        seen = [hub._wanted]
        a, b = FakeWebSocket(), FakeWebSocket()
        ta = asyncio.create_task(hub.serve(a, types=frozenset({"state", "sensors"})))
        tb = asyncio.create_task(hub.serve(b, types=frozenset({"state", "event"})))
        await _until(lambda: hub.stats()["clients"] == 2)
        seen.append(hub._wanted)
        await a.close()
        await ta
        seen.append(hub._wanted)
        await b.close()
        await tb
        seen.append(hub._wanted)
        return seen

    assert asyncio.run(go()) == [frozenset(), frozenset({"state", "sensors", "event"}),
                                 frozenset({"state", "event"}), frozenset()]


class FastWebSocket(FakeWebSocket):
    """A socket with the fast path (``wsserver.HubWebSocketProtocol``'s extension): records
    the bytes of each write; ``writable`` cleared: the socket takes nothing now."""

    def __init__(self) -> None:
        super().__init__()
        self.writes: list[bytes] = []
        self.writable = True
        self.scope = {"extensions": {FAST_PATH: {
            "try_write": self._try_write, "send_frames": self._send_frames,
            "abort": lambda: None}}}

    def _try_write(self, frames: list[bytes]) -> bool:
        if self.writable:
            self.writes.append(b"".join(frames))
        return self.writable

    async def _send_frames(self, frames: list[bytes]) -> None:
        self.writes.append(b"".join(frames))


def test_clients_of_the_same_types_get_the_same_bytes_and_a_late_one_its_backlog() -> None:
    async def go() -> tuple[FastWebSocket, FastWebSocket, FastWebSocket]:
        hub = Hub()
        hub.attach(asyncio.get_running_loop())
        a, b, late = FastWebSocket(), FastWebSocket(), FastWebSocket()
        late.writable = False
        tasks = [asyncio.create_task(hub.serve(ws, types=frozenset({"event"})))
                 for ws in (a, b, late)]
        await _until(lambda: hub.stats()["clients"] == 3)
        hub.publish("event", '"e1"')
        await _until(lambda: len(a.writes) == 1 and len(b.writes) == 1)
        late.writable = True  # it takes writes again: its backlog comes with the next one
        hub.publish("state", '"s"')  # a type none of them takes
        hub.publish("event", '"e2"')
        await _until(lambda: len(a.writes) == 2 and bool(late.writes))
        for ws in (a, b, late):
            await ws.close()
        await asyncio.gather(*tasks)
        return a, b, late

    a, b, late = asyncio.run(go())
    frames = {t: text_frame(t.encode()) for t in ('"e1"', '"e2"')}
    assert a.writes == b.writes == [frames['"e1"'], frames['"e2"']]
    assert b"".join(late.writes) == frames['"e1"'] + frames['"e2"']
