"""The live link's hot path: the clock estimate's sliding minimum and the frame builders."""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.core.samples import Sample
from backend.sources.robot import ClockEstimate, _new_frame, _new_sample
from pipeline.frames import SensorFrame


def test_clock_offset_is_the_window_minimum_by_hand() -> None:
    est = ClockEstimate(window=3)
    offsets = []
    for d in (5, 3, 4, 6, 7, 8, 2):
        est.add(d)
        offsets.append(est.offset_ns)
    # windows: [5] [5 3] [5 3 4] [3 4 6] [4 6 7] [6 7 8] [7 8 2]
    assert offsets == [5, 3, 3, 3, 4, 6, 2]


@settings(max_examples=80, derandomize=True, deadline=None)
@given(window=st.integers(1, 12), deltas=st.lists(st.integers(-50, 50), min_size=1,
                                                  max_size=120))
def test_clock_offset_follows_the_sliding_minimum(window: int, deltas: list[int]) -> None:
    """Ties and minima leaving the window included (the position is tracked, not scanned)."""
    est = ClockEstimate(window=window)
    seen: deque[int] = deque(maxlen=window)
    for d in deltas:
        before = est.offset_ns
        late = est.late_then_add(d, 10)
        seen.append(d)
        assert late == (before is not None and d > before and d - before > 10)
        assert est.offset_ns == min(seen)


def test_the_frame_builders_give_the_dataclasses_own_objects() -> None:
    a = np.arange(18.0)
    args = (7, a[6:12], a[12:18], a[0:3], a[3:6], 24.5, -1.5)
    fast, slow = _new_frame(*args), SensorFrame(*args)
    assert type(fast) is SensorFrame
    for name in SensorFrame.__slots__:
        assert getattr(fast, name) is getattr(slow, name)
    s_fast, s_slow = _new_sample(fast, None, "B"), Sample(fast, None, "B")
    assert s_fast == s_slow and type(s_fast) is Sample
