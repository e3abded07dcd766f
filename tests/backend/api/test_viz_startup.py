"""viser and rerun start alongside the running loop (issue 9 §5): the console answers and
frames flow while a renderer is still starting; it joins the sinks when up; one that fails
is one operator event, and one that comes up after shutdown began is closed."""

from __future__ import annotations

import sys
import threading
import time
import types
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from backend.api import app as app_module

WAIT_S = 20.0


class SlowSink:
    name = "slowviz"

    def __init__(self) -> None:
        self.messages = 0
        self.closed = False

    def handle(self, topic: str, msg: Any, t_ns: int) -> None:
        self.messages += 1

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def slow_viz(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[threading.Event, list[SlowSink]]]:
    """viser's factory replaced by one that waits for ``release``; rerun's by one that fails."""
    release = threading.Event()
    made: list[SlowSink] = []

    def slow_make_sink(settings: Any, *, runtime_info: Any) -> SlowSink:
        assert release.wait(WAIT_S)
        made.append(SlowSink())
        return made[-1]

    def failing_make_sink(settings: Any, *, runtime_info: Any) -> None:
        raise RuntimeError("rerun gRPC port 9876 is in use; choose a free one with --rerun-port")

    for name, fn in (("slow", slow_make_sink), ("failing", failing_make_sink)):
        module = types.ModuleType(f"_test_viz_{name}")
        module.make_sink = fn  # type: ignore[attr-defined]
        monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setattr(app_module, "VIZ_SINKS", {"viser": "_test_viz_slow",
                                                  "rerun": "_test_viz_failing"})
    yield release, made
    release.set()


def _until(cond: Callable[[], bool]) -> bool:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_the_loop_runs_while_a_renderer_starts_and_it_joins_when_up(
        harness_factory: Any, slow_viz: tuple[threading.Event, list[SlowSink]]) -> None:
    release, made = slow_viz
    h = harness_factory(viser=True, rerun=True)
    # Frames flow and the console answers before viser is up.
    assert _until(lambda: h.state()["frames"] > 5)
    health = h.client.get("/api/v1/health").json()
    assert health["starting"] == ["viser"] and made == []
    # The failing one is one operator event naming the problem, and left out.
    events = [e for e in h.client.get("/api/v1/log").json() if e["type"] == "event"]
    assert [e["data"]["message"] for e in events if e["data"]["kind"] == "sink_failed"] == [
        "rerun could not start: rerun gRPC port 9876 is in use; choose a free one with "
        "--rerun-port"]
    release.set()
    assert _until(lambda: h.client.get("/api/v1/health").json()["starting"] == [])
    assert _until(lambda: bool(made) and made[0].messages > 0)
    assert "slowviz" in [s["name"] for s in h.client.get("/api/v1/health").json()["sinks"]]


def test_a_renderer_that_comes_up_after_shutdown_began_is_closed(
        harness_factory: Any, slow_viz: tuple[threading.Event, list[SlowSink]]) -> None:
    release, made = slow_viz
    h = harness_factory(viser=True, rerun=False)
    assert _until(lambda: h.state()["frames"] > 0)
    viz = h.client.app.state.ctx.services["viz"]
    stopper = threading.Thread(target=h.client.__exit__, args=(None, None, None))
    stopper.start()
    assert _until(lambda: viz._closed)  # shutdown is waiting for the starter
    release.set()
    stopper.join(WAIT_S)
    assert not stopper.is_alive()
    assert len(made) == 1 and made[0].closed
