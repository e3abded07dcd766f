"""Frames of a recording the pipeline cannot use: how many, and why, so a replay says so.

A replay of a run with NaN or Inf sensor values, unknown gait names or timestamps going
backwards used to end in "0 terrain estimates" and no word why. The reader now counts:

- ``time_backwards``: frames whose ``t_ns`` is not after every earlier frame's (file order).
  They are *dropped* when the sensor track is read: a replay plays, seeks and paces in time
  order, and re-sorting would interleave the two sides of a clock reset into nonsense.
- ``non_finite``: frames with a NaN or Inf leg angle, current, acceleration or rotation rate.
  Kept (the recording is what it is); the pipeline skips them, so they yield no packets.
- ``unknown_gait``: frames whose gait is neither a catalogue gait nor ``"halt"``. Kept; no
  classifier exists for them, so their packets are dropped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from pipeline.gaits import CATALOGUE

HALT = "halt"  # the gait name a source reports while the legs are stopped on purpose
WHY: dict[str, str] = {
    "time_backwards": "dropped: timestamp not after an earlier frame's",
    "non_finite": "skipped by the pipeline: a NaN or Inf sensor value",
    "unknown_gait": "unusable: gait not in the catalogue",
}


def forward_in_time(t_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Mask (n,) of frames whose time is after every earlier frame's (the first is kept)."""
    keep = np.ones(len(t_ns), dtype=bool)
    if len(t_ns) > 1:
        keep[1:] = t_ns[1:] > np.maximum.accumulate(t_ns)[:-1]
    return keep


def frame_problems(values: NDArray[np.float64], gaits: Sequence[str], *, backwards: int
                   ) -> tuple[dict[str, int], int]:
    """Counts by reason (only reasons that occur) and the frames with any problem.

    ``values`` (n, k) are the sensor columns the pipeline reads (angles, currents, IMU) of
    the kept frames; ``backwards`` frames were dropped before (they count as unusable).
    """
    out: dict[str, int] = {}
    if backwards:
        out["time_backwards"] = backwards
    bad = ~np.isfinite(values).all(axis=1) if len(values) else np.zeros(0, dtype=bool)
    unknown = np.array([g not in CATALOGUE and g != HALT for g in gaits], dtype=bool)
    if bad.any():
        out["non_finite"] = int(np.count_nonzero(bad))
    if unknown.any():
        out["unknown_gait"] = int(np.count_nonzero(unknown))
    return out, backwards + int(np.count_nonzero(bad | unknown))


def problems_note(problems: Mapping[str, int], unusable: int, frames: int, *,
                  gaits: Sequence[str] = ()) -> str | None:
    """One line for the operator: ``N of M frames ...: count reason; ...`` (None if none)."""
    if not problems:
        return None
    parts = []
    for reason, n in problems.items():
        text = WHY.get(reason, reason)
        if reason == "unknown_gait":
            names = sorted({g for g in gaits if g not in CATALOGUE and g != HALT})[:5]
            text += f" ({', '.join(map(repr, names))}; known: {', '.join(sorted(CATALOGUE))})"
        parts.append(f"{n} {text}")
    return (f"{unusable} of {frames} recorded frames cannot be used: "
            + "; ".join(parts))
