"""Fixtures for the API tests: the real app on a fast fake source and a scripted engine.

viser, rerun and recording are off unless a test turns them on; the token is fixed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from api_harness import Clock, Harness, make_settings  # noqa: E402
from runtime_doubles import FakeEngine, FakeSource  # noqa: E402

from backend.api.app import create_app  # noqa: E402


@pytest.fixture
def harness_factory(tmp_path: Path) -> Iterator[Callable[..., Harness]]:
    stack: list[TestClient] = []

    def make(*, source: FakeSource | None = None, engine: FakeEngine | None = None,
             **kw: Any) -> Harness:
        src = source or FakeSource()
        eng = engine or FakeEngine()
        clock = Clock()
        settings = make_settings(tmp_path, **kw)
        app = create_app(settings, source_factory=lambda s: (src, "fake"),
                         engine_factory=lambda s: eng, clock=clock)
        client = TestClient(app)
        client.__enter__()
        stack.append(client)
        return Harness(client, src, eng, clock, settings)

    yield make
    for client in reversed(stack):
        client.__exit__(None, None, None)


@pytest.fixture
def h(harness_factory: Callable[..., Harness]) -> Harness:
    return harness_factory()
