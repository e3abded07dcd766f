"""When the hub flushes the raw 50 Hz streams (sensors, truth, power): at once while few
clients read them (issue 11 §6: publish -> /ws p99 <= 25 ms), batched with the next flush
under many (issue 9 §2: the loop's writes with 100 hostile clients), never later than the
cap. No wall-clock assertion: flushes are counted per loop turn, deferrals read off the
hub's timer."""

from __future__ import annotations

import asyncio
import time
from typing import Any

from backend.api.hub import ALL_TYPES, LAZY_FLUSH_S, LAZY_TYPES, RAW_WRITES_PER_S, Hub, raw_delay_s


class FakeWebSocket:
    """Records sent texts; no fast path (the hub uses send_text)."""

    def __init__(self) -> None:
        self.sent: list[str] = []
        self.closed = asyncio.Event()
        self.scope: dict[str, Any] = {}

    async def send_text(self, text: str) -> None:
        self.sent.append(text)

    async def receive(self) -> dict[str, Any]:
        await self.closed.wait()
        return {"type": "websocket.disconnect"}

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.closed.set()


async def _until(pred: Any, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        await asyncio.sleep(0.005)


async def _turns_until(pred: Any, max_turns: int = 20) -> int:
    """Loop turns (``sleep(0)``) until ``pred()``; ``max_turns + 1`` if it never held."""
    for turn in range(max_turns + 1):
        if pred():
            return turn
        await asyncio.sleep(0)
    return max_turns + 1


async def _connect(hub: Hub, n: int, types: frozenset[str] = ALL_TYPES
                   ) -> list[tuple[FakeWebSocket, asyncio.Task[None]]]:
    before = hub.client_count()
    out = []
    for _ in range(n):
        ws = FakeWebSocket()
        out.append((ws, asyncio.create_task(hub.serve(ws, types=types))))  # type: ignore[arg-type]
    await _until(lambda: hub.client_count() == before + n)
    return out


async def _hang_up(clients: list[tuple[FakeWebSocket, asyncio.Task[None]]]) -> None:
    for ws, _ in clients:
        await ws.close()
    for _, task in clients:
        await task


def test_raw_delay_is_zero_while_a_flush_per_frame_is_in_budget_else_the_cap() -> None:
    assert RAW_WRITES_PER_S == 1500.0 and LAZY_FLUSH_S == 0.1
    assert [raw_delay_s(n) for n in (0, 1, 25, 30)] == [0.0] * 4  # 30 x 50 Hz = 1500
    assert [raw_delay_s(n) for n in (31, 40, 70, 10_000)] == [0.1] * 4
    assert raw_delay_s(1, writes_per_s=50.0) == 0.0
    assert raw_delay_s(2, writes_per_s=50.0, cap_s=0.2) == 0.2


def test_a_few_raw_readers_get_each_raw_message_within_loop_turns_of_its_publish() -> None:
    # main's policy (every raw message waits for the state or the 0.1 s timer) fails this:
    # the timer is an hour here, so only an immediate flush can deliver.
    async def go() -> tuple[list[int], int, list[list[str]]]:
        hub = Hub(lazy_flush_s=3600.0)
        hub.attach(asyncio.get_running_loop())
        clients = await _connect(hub, 25, frozenset({"state", "sensors"}))
        turns = []
        for i in range(5):
            hub.publish("sensors", f'"s{i}"')
            turns.append(await _turns_until(
                lambda i=i: all(len(ws.sent) == i + 1 for ws, _ in clients)))
        flushes = hub.flushes
        await _hang_up(clients)
        return turns, flushes, [ws.sent for ws, _ in clients]

    turns, flushes, sent = asyncio.run(go())
    assert max(turns) <= 5, turns  # a flush, then each sender task's turn
    assert flushes == 5
    assert all(s == [f'"s{i}"' for i in range(5)] for s in sent)


def test_one_frame_burst_of_raw_messages_is_one_flush_in_order() -> None:
    async def go() -> tuple[int, list[str]]:
        hub = Hub(lazy_flush_s=3600.0)
        hub.attach(asyncio.get_running_loop())
        clients = await _connect(hub, 1)
        for t in sorted(LAZY_TYPES):  # what the runtime emits for one frame, no yield
            hub.publish(t, f'"{t}"')
        hub.publish("event", '"e"')
        await _turns_until(lambda: len(clients[0][0].sent) == 4)
        flushes = hub.flushes
        await _hang_up(clients)
        return flushes, clients[0][0].sent

    flushes, sent = asyncio.run(go())
    assert flushes == 1
    assert sent == [f'"{t}"' for t in sorted(LAZY_TYPES)] + ['"e"']


def test_many_raw_readers_wait_at_most_their_delay_and_a_few_again_go_at_once() -> None:
    async def go() -> tuple[float, float, int, int, int]:
        loop = asyncio.get_running_loop()
        hub = Hub()
        hub.attach(loop)
        few = await _connect(hub, 25)
        others = await _connect(hub, 20, frozenset({"state", "event"}))  # no raw: not counted
        many = await _connect(hub, 15)  # 40 raw readers
        t0 = loop.time()
        hub.publish("sensors", '"s"')
        await _turns_until(lambda: hub._timer is not None)
        timer = hub._timer
        assert timer is not None
        stats = hub.stats()
        assert (stats["raw_clients"], stats["raw_delay_ms"]) == (40, 100.0)
        armed_for, left = timer.when() - t0, timer.when() - loop.time()
        not_yet = hub.flushes  # the timer has not fired in a few loop turns...
        await _until(lambda: hub.flushes == 1)  # ...and does
        await _hang_up(many)  # 25 raw readers again: at once
        hub.publish("sensors", '"t"')
        turns = await _turns_until(lambda: hub.flushes == 2)
        await _hang_up(few + others)
        return armed_for, left, not_yet, turns, len(few[0][0].sent)

    armed_for, left, not_yet, turns, got = asyncio.run(go())
    assert armed_for >= LAZY_FLUSH_S and left <= LAZY_FLUSH_S
    assert not_yet == 0 and turns <= 3 and got == 2


def test_raw_streams_wait_for_the_next_flush_and_an_event_takes_them_at_once_in_order(
) -> None:
    # Lazy for one reader (a budget of 1 write a second) with a timed flush this test never
    # reaches: the raw streams go out only with the event. Each ``sleep(0)`` lets the loop
    # run what was scheduled.
    async def go() -> tuple[list[str], FakeWebSocket, int]:
        hub = Hub(lazy_flush_s=3600.0, raw_writes_per_s=1.0)
        hub.attach(asyncio.get_running_loop())
        [(ws, task)] = await _connect(hub, 1)
        for i in range(20):
            hub.publish(sorted(LAZY_TYPES)[i % len(LAZY_TYPES)], f'"raw{i}"')
            await asyncio.sleep(0)
        before = list(ws.sent)
        hub.publish("event", '"e"')
        await _until(lambda: len(ws.sent) >= 21)
        await ws.close()
        await task
        return before, ws, hub.flushes

    before, ws, flushes = asyncio.run(go())
    assert before == [] and flushes == 1
    assert ws.sent == [f'"raw{i}"' for i in range(20)] + ['"e"']


def test_raw_streams_alone_are_flushed_after_the_cap() -> None:
    async def go() -> FakeWebSocket:
        hub = Hub(lazy_flush_s=0.01, raw_writes_per_s=1.0)
        hub.attach(asyncio.get_running_loop())
        [(ws, task)] = await _connect(hub, 1)
        for i in range(3):
            hub.publish("sensors", f'"s{i}"')
        await _until(lambda: len(ws.sent) >= 3)
        await ws.close()
        await task
        return ws

    assert asyncio.run(go()).sent == ['"s0"', '"s1"', '"s2"']
