"""HistoryRing's memory: taken once up front, flat however many messages pass, and the ring
(a byte ring of texts that wraps) still returns exactly the newest messages, in order."""

from __future__ import annotations

import json
import tracemalloc

from hypothesis import given
from hypothesis import strategies as st

import backend.live.history as history_module
from backend.core.schemas import OperatorEventMsg
from backend.live.history import HistoryRing


class Tick:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def _event(message: str) -> OperatorEventMsg:
    return OperatorEventMsg(t_ns=0, kind="note", severity="info", message=message, details={})


def _history_bytes(snapshot: tracemalloc.Snapshot) -> int:
    """Bytes of live allocations made in backend/live/history.py."""
    only = snapshot.filter_traces([tracemalloc.Filter(True, history_module.__file__)])
    return sum(s.size for s in only.statistics("filename"))


def test_memory_is_taken_up_front_and_stays_flat_once_messages_flow() -> None:
    clock = Tick()
    tracemalloc.start()
    try:
        ring = HistoryRing(max_bytes=200_000, max_messages=2_000, clock=clock)
        empty = _history_bytes(tracemalloc.take_snapshot())
        for i in range(4_000):  # ~1.3 MB of text: the ring wraps six times
            clock.ns += 10_000_000
            ring.handle("/operator/event", _event(f"m{i} " + "x" * (i % 400)), 0)
            if i == 1_500:
                filling = _history_bytes(tracemalloc.take_snapshot())
        full = _history_bytes(tracemalloc.take_snapshot())
    finally:
        tracemalloc.stop()
    assert empty >= ring.bytes_allocated  # the ring and its arrays exist before any message
    # A deque of strings grew by every text kept (~200 kB here); the ring by nothing.
    assert filling - empty < 4_000 and full - empty < 4_000, (empty, filling, full)
    assert 150_000 < ring.bytes_kept <= 200_000
    assert json.loads(ring.since(600)[-1])["data"]["message"].startswith("m3999 ")


@given(sizes=st.lists(st.integers(0, 600), min_size=1, max_size=300),
       max_bytes=st.integers(800, 5_000), max_messages=st.integers(1, 40))
def test_the_ring_keeps_the_newest_messages_in_order(sizes: list[int], max_bytes: int,
                                                     max_messages: int) -> None:
    clock = Tick()
    ring = HistoryRing(max_bytes=max_bytes, max_messages=max_messages, clock=clock)
    sent: list[str] = []
    for i, size in enumerate(sizes):
        clock.ns += 1_000_000
        msg = _event(f"{i}:" + "y" * size)
        ring.handle("/operator/event", msg, 0)
        sent.append('{"type":"event","data":' + msg.model_dump_json() + "}")
        kept = ring.since(600)
        # Always a suffix of what was sent, the newest included (every one fits here).
        assert kept and kept == sent[len(sent) - len(kept):]
        assert len(kept) == len(ring) <= max_messages
        assert ring.bytes_kept == sum(len(t) for t in kept) <= max_bytes
        # Eviction is not over-eager: short of the count bound, what is lost is at most the
        # space two messages take (the one overwritten, the gap left at the end on a wrap).
        longest = max(len(t) for t in sent)
        if len(kept) < min(max_messages, len(sent)):
            assert ring.bytes_kept + len(sent[len(sent) - len(kept) - 1]) > max_bytes - 2 * longest


def test_age_count_and_source_change_still_bound_it() -> None:
    clock = Tick()
    ring = HistoryRing(keep_s=1.0, max_messages=3, clock=clock)
    for i in range(5):
        ring.handle("/operator/event", _event(f"e{i}"), 0)
    assert [json.loads(t)["data"]["message"] for t in ring.since(600)] == ["e2", "e3", "e4"]
    clock.ns += 2_000_000_000
    assert ring.since(600) == [] and len(ring) == 0 and ring.bytes_kept == 0
    ring.handle("/operator/event", _event("a"), 0)
    ring.handle("/operator/event", OperatorEventMsg(
        t_ns=0, kind="source_changed", severity="info", message="replay", details={}), 0)
    assert [json.loads(t)["data"]["kind"] for t in ring.since(600)] == ["source_changed"]


def test_a_message_longer_than_the_ring_is_not_kept_and_the_rest_stay() -> None:
    ring = HistoryRing(max_bytes=1_000, clock=Tick())
    ring.handle("/operator/event", _event("small"), 0)
    ring.handle("/operator/event", _event("z" * 2_000), 0)
    assert ring.too_long == 1
    assert [json.loads(t)["data"]["message"] for t in ring.since(600)] == ["small"]
