"""The fan-out to sinks: a message a sink cannot take is skipped and counted, only a sink that
keeps failing (every message for BROKEN_AFTER_S and at least BROKEN_AFTER_FAILURES in a row)
is dropped. The clock is injected: no test waits for the drop in wall time."""

from __future__ import annotations

from typing import Any

from runtime_doubles import ListSink

from backend.core.schemas import OperatorEventMsg
from backend.live.fanout import BROKEN_AFTER_FAILURES, BROKEN_AFTER_S, SinkFailures, SinkFanout


class FakeClock:
    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns

    def advance(self, s: float) -> None:
        self.now_ns += int(s * 1e9)


class FailingSink(ListSink):
    """Raises on the messages whose (1-based) number ``fails(n)`` says."""

    def __init__(self, name: str, fails: Any) -> None:
        super().__init__(name)
        self.fails = fails
        self.calls = 0

    def handle(self, topic: str, msg: Any, t_ns: int) -> None:
        self.calls += 1
        if self.fails(self.calls):
            raise ValueError(f"cannot write message {self.calls}")
        super().handle(topic, msg, t_ns)


class Utf8JsonSink(ListSink):
    """Writes like the recorder and the hub do: the message as UTF-8 JSON."""

    def handle(self, topic: str, msg: Any, t_ns: int) -> None:
        msg.model_dump_json().encode("utf-8")
        super().handle(topic, msg, t_ns)


def event(i: int, message: str = "ok") -> OperatorEventMsg:
    return OperatorEventMsg(t_ns=i, kind="test", severity="info", message=message, details={})


def fanout(*sinks: Any, clock: FakeClock | None = None) -> tuple[SinkFanout, list[Any],
                                                                   list[Any]]:
    dropped: list[tuple[Any, SinkFailures]] = []
    skipped: list[tuple[Any, SinkFailures]] = []
    f = SinkFanout(tuple(sinks), on_drop=lambda s, fl: dropped.append((s, fl)),
                   on_skip=lambda s, fl: skipped.append((s, fl)), clock=clock or FakeClock())
    return f, dropped, skipped


def test_a_sink_that_cannot_take_one_message_skips_it_and_stays() -> None:
    flaky = FailingSink("flaky", lambda n: n == 3)
    good = ListSink("good")
    f, dropped, skipped = fanout(flaky, good)
    for i in range(50):
        f.emit("/operator/event", event(i), i)
    assert flaky in f.sinks and dropped == [] and not flaky.closed
    assert [m.t_ns for m in flaky.of("/operator/event")] == [i for i in range(50) if i != 2]
    assert len(good.of("/operator/event")) == 50
    failures = f.failures["flaky"]
    assert (failures.failed, failures.consecutive) == (1, 0)
    assert failures.last_error == "ValueError: cannot write message 3"
    assert [(s.name, fl.last_topic) for s, fl in skipped] == [("flaky", "/operator/event")]
    assert f.stats["flaky"][0] == 49  # messages taken


def test_an_unencodable_message_is_skipped_by_a_json_sink_and_the_next_one_written() -> None:
    sink = Utf8JsonSink("json")
    f, dropped, skipped = fanout(sink)
    f.emit("/operator/event", event(1), 1)
    f.emit("/operator/event", event(2, "lone \ud800 surrogate"), 2)
    f.emit("/operator/event", event(3), 3)
    assert [m.t_ns for m in sink.of("/operator/event")] == [1, 3] and dropped == []
    assert f.failures["json"].failed == 1
    f.failures["json"].last_error.encode("utf-8")  # the error is itself safe to show


def test_a_sink_that_always_fails_is_dropped_once_broken_and_reported_once() -> None:
    clock = FakeClock()
    dead = FailingSink("dead", lambda n: True)
    good = ListSink("good")
    f, dropped, skipped = fanout(dead, good, clock=clock)
    # Many failures in less than BROKEN_AFTER_S: a burst of bad messages, not a broken sink.
    for i in range(3 * BROKEN_AFTER_FAILURES):
        f.emit("/robot/sensors", event(i), i)
    assert dead in f.sinks and dropped == []
    clock.advance(BROKEN_AFTER_S)
    f.emit("/robot/sensors", event(99), 99)
    assert dead not in f.sinks and dead.closed
    assert [(s.name, fl.failed) for s, fl in dropped] == [("dead", 3 * BROKEN_AFTER_FAILURES + 1)]
    assert f.dropped == [{"name": "dead", "failed": 3 * BROKEN_AFTER_FAILURES + 1,
                          "error": "ValueError: cannot write message 61"}]
    assert len(skipped) == 1  # only the first skip is reported
    f.emit("/robot/sensors", event(100), 100)
    assert dead.calls == 3 * BROKEN_AFTER_FAILURES + 1 and len(dropped) == 1
    assert len(good.of("/robot/sensors")) == 3 * BROKEN_AFTER_FAILURES + 2


def test_a_slow_trickle_of_failures_needs_enough_of_them_in_a_row() -> None:
    clock = FakeClock()
    dead = FailingSink("dead", lambda n: True)
    f, dropped, _ = fanout(dead, clock=clock)
    for i in range(BROKEN_AFTER_FAILURES - 1):  # one message a second (a stalled source)
        f.emit("state", event(i), i)
        clock.advance(1.0)
    assert dead in f.sinks
    f.emit("state", event(99), 99)
    assert dead not in f.sinks and len(dropped) == 1


def test_one_message_taken_ends_a_failing_streak() -> None:
    clock = FakeClock()
    # Fails on all but every 10th message: a sink that fails on one topic, not a dead one.
    picky = FailingSink("picky", lambda n: n % 10 != 0)
    f, dropped, _ = fanout(picky, clock=clock)
    for i in range(200):
        f.emit("/robot/sensors", event(i), i)
        clock.advance(0.1)
    assert picky in f.sinks and dropped == []
    assert f.failures["picky"].failed == 180 and len(picky.messages) == 20
