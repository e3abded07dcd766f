"""The capability protocols answer ``isinstance`` once per class (``base._Capability``): the
same answers as typing's own check, for sources that have a capability and ones that lack it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runtime_doubles

from runtime_doubles import SAMPLE_RUN, FakeSource  # noqa: E402

from backend.sources.base import (  # noqa: E402
    Describable,
    Haltable,
    Linked,
    Pausable,
    Seekable,
    SensorSource,
)
from backend.sources.replay import ReplaySource  # noqa: E402
from backend.sources.sim import SimSource  # noqa: E402

CAPABILITIES = (SensorSource, Haltable, Pausable, Seekable, Describable, Linked)


class Nothing:
    pass


def _sources() -> list[Any]:
    out: list[Any] = [FakeSource(), Nothing(),
                      SimSource("thesis-trials", "speed_0.4", seed=1, duration_s=2.0)]
    if SAMPLE_RUN.is_file():
        out.append(ReplaySource(SAMPLE_RUN))
    return out


@pytest.mark.parametrize("cap", CAPABILITIES, ids=lambda c: c.__name__)
def test_cached_isinstance_is_typings_answer(cap: type) -> None:
    plain = type(Pausable).__mro__[1].__instancecheck__  # typing's _ProtocolMeta, uncached
    for source in _sources():
        for _ in range(2):  # the first call fills the cache, the second reads it
            assert isinstance(source, cap) == plain(cap, source), (cap, source)


def test_the_fake_source_is_haltable_and_nothing_else_it_lacks() -> None:
    src = FakeSource()
    assert isinstance(src, SensorSource) and isinstance(src, Haltable)
    assert not any(isinstance(src, c) for c in (Pausable, Seekable, Linked))
