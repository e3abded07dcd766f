"""Streams at their own rates onto the 50 Hz frame grid: one implementation for import and link.

``GridAligner`` takes the messages of named streams (IMU, joint states, battery...) one at a
time, each with its own time stamp, and hands out grid points ``t0 + k * period`` once every
stream that the grid waits for has a message at or after that point:

- a ``linear`` stream is interpolated linearly between the messages either side;
- an ``angle`` stream (leg angles) is unwrapped as it arrives (each step taken the short way
  round, as ``np.unwrap``), interpolated and wrapped again, so a leg passing +-pi does not
  swing through zero;
- a stream with ``wait=False`` (a 1 Hz battery on a live link) never holds the grid back:
  when no message after the grid point has arrived yet, its latest value is held; one that
  arrives after its grid point was handed out is held from the next grid point on.

``import-ros2`` (``backend.sources.ros2``) feeds whole bags, every stream waited for, so its
frames are the linear interpolation over the span all streams cover; the live link
(``backend.sources.robot``) feeds messages as they arrive. Both therefore follow the same
rules. Messages are never reordered; what cannot be used is dropped and counted by reason in
``dropped``:

- ``out_of_order``: stamped before the stream's previous message;
- ``duplicate``: the same stamp as the stream's previous message;
- ``late``: the live link's rule (``backend.sources.robot``): older than the clock
  estimate allows.

With ``max_gap_ns`` a grid point between two messages further apart than that is skipped
(counted in ``gap_frames``) instead of interpolated across a link cut.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from pipeline.frames import FRAME_PERIOD_NS

DROP_REASONS = ("out_of_order", "duplicate", "late")


@dataclass(frozen=True)
class StreamSpec:
    """One stream: its name, values per message, how it is interpolated, whether the grid
    waits for it."""

    name: str
    width: int
    kind: Literal["linear", "angle"] = "linear"
    wait: bool = True


class _Stream:
    # Values are tuples of Python floats, not numpy arrays: for six numbers the arithmetic of
    # the unwrap and the interpolation is a few times cheaper per message than numpy's
    # per-call overhead, and IEEE double + - * / and fmod-based % give the very same bits
    # (Python's float % and numpy's mod both take fmod and add the divisor when the signs
    # differ). tests/backend/sources/test_align.py holds it bit-identical to the numpy maths.
    __slots__ = ("spec", "width", "wait", "angle", "msgs", "last_t", "last_raw",
                 "last_unwrapped")

    def __init__(self, spec: StreamSpec) -> None:
        self.spec = spec
        # the spec's fields as slots: read for every message (no attribute chain)
        self.width, self.wait, self.angle = spec.width, spec.wait, spec.kind == "angle"
        self.msgs: deque[tuple[int, tuple[float, ...]]] = deque()
        self.last_t: int | None = None
        self.last_raw: tuple[float, ...] | None = None
        self.last_unwrapped: tuple[float, ...] | None = None


class GridAligner:
    """Aligns named streams onto one grid of period ``period_ns``.

    Parameters
    ----------
    specs : sequence of StreamSpec
    period_ns : int
        Grid period (default the 50 Hz frame period).
    anchor : {"first", "period"}
        Where the grid starts: at the latest first message of all streams (``first``, as
        ``import-ros2`` always did), or at the next multiple of ``period_ns`` from there
        (``period``: a live link whose first messages were lost still lands on the grid
        the robot's own frames are on).
    max_gap_ns : int, optional
        Skip grid points between messages further apart than this (a link cut).
    """

    def __init__(self, specs: Sequence[StreamSpec], *, period_ns: int = FRAME_PERIOD_NS,
                 anchor: Literal["first", "period"] = "first",
                 max_gap_ns: int | None = None) -> None:
        names = [s.name for s in specs]
        if not specs or len(set(names)) != len(names):
            raise ValueError(f"streams need distinct names, got {names}")
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.period_ns = int(period_ns)
        self.anchor = anchor
        self.max_gap_ns = max_gap_ns
        self.specs = list(specs)
        self._streams = {s.name: _Stream(s) for s in specs}
        self._waited = [st for st in self._streams.values() if st.spec.wait]
        self._next: int | None = None  # the next grid time to hand out
        self.last_grid_ns: int | None = None
        self.dropped: dict[str, dict[str, int]] = {n: dict.fromkeys(DROP_REASONS, 0)
                                                   for n in names}
        self.gap_frames = 0
        self.frames = 0

    @property
    def names(self) -> list[str]:
        return list(self._streams)

    def dropped_total(self) -> dict[str, int]:
        """Dropped messages per reason over all streams."""
        out = dict.fromkeys(DROP_REASONS, 0)
        for per in self.dropped.values():
            for reason, n in per.items():
                out[reason] += n
        return out

    def push(self, name: str, t_ns: int, values: Iterable[float] | NDArray[np.float64]
             ) -> str | None:
        """Add one message; returns the reason it was dropped, or None if it was taken.

        Raises KeyError for an unknown stream and ValueError for values of the wrong width.
        """
        if type(values) is np.ndarray and values.dtype == np.float64 and values.ndim == 1:
            v = tuple(values.tolist())  # what asarray + reshape would give, as floats
        else:
            v = tuple(np.asarray(values, dtype=np.float64).reshape(-1).tolist())
        return self.push_floats(name, t_ns, v)

    def push_floats(self, name: str, t_ns: int, v: tuple[float, ...]) -> str | None:
        """``push`` of values already a tuple of Python floats (the live link's hot path)."""
        st = self._streams[name]
        if len(v) != st.width:
            raise ValueError(f"stream {name} takes {st.width} values, got {len(v)}")
        t = t_ns if type(t_ns) is int else int(t_ns)
        last_t = st.last_t
        if last_t is not None and t <= last_t:
            reason = "out_of_order" if t < last_t else "duplicate"
            self.dropped[name][reason] += 1
            return reason
        last_grid = self.last_grid_ns
        if st.wait and last_grid is not None and t <= last_grid:
            # cannot happen while the grid waits for the stream; kept as a guard
            self.dropped[name]["late"] += 1
            return "late"
        if st.angle:
            raw, prev = st.last_raw, st.last_unwrapped
            if raw is None or prev is None:
                unwrapped = v
            else:
                # last_unwrapped + wrap_angle(v - last_raw), element by element
                unwrapped = tuple([u + ((x - r + _PI) % _TWO_PI - _PI)
                                   for x, r, u in zip(v, raw, prev, strict=True)])
            st.last_raw, st.last_unwrapped = v, unwrapped
            st.msgs.append((t, unwrapped))
        else:
            st.msgs.append((t, v))
        st.last_t = t
        return None

    def _start(self) -> int | None:
        if any(st.last_t is None for st in self._streams.values()):
            return None
        t0 = max(st.msgs[0][0] for st in self._streams.values())
        if self.anchor == "period":
            t0 = -(-t0 // self.period_ns) * self.period_ns
        return t0

    def _covered(self, g: int) -> bool:
        for st in self._waited:  # a loop, not all(genexpr): this runs once per message
            t = st.last_t
            if t is None or t < g:
                return False
        return True

    def _value(self, st: _Stream, g: int) -> Sequence[float] | None:
        """The stream's value at ``g`` as Python floats (None inside a gap); drops messages
        no longer needed."""
        msgs = st.msgs
        while len(msgs) > 1 and msgs[1][0] <= g:
            msgs.popleft()
        t_a, v_a = msgs[0]
        if t_a == g or len(msgs) == 1:
            # exact, or held (only a stream the grid does not wait for); v_a stays stored
            return [(a + _PI) % _TWO_PI - _PI for a in v_a] if st.angle else v_a
        t_b, v_b = msgs[1]
        if self.max_gap_ns is not None and t_b - t_a > self.max_gap_ns:
            return None
        frac = (g - t_a) / (t_b - t_a)
        # v_a + (v_b - v_a) * frac, the operations in numpy's order (same bits)
        if st.angle:
            return [((b - a) * frac + a + _PI) % _TWO_PI - _PI
                    for a, b in zip(v_a, v_b, strict=True)]
        return [(b - a) * frac + a for a, b in zip(v_a, v_b, strict=True)]

    def ready(self) -> list[tuple[int, dict[str, NDArray[np.float64]]]]:
        """Grid points every waited-for stream now covers, in time order, with each stream's
        value there: ``[(t_ns, {name: values (width,)})]``."""
        return [(g, {name: np.array(v, dtype=np.float64) for name, v in values.items()})
                for g, values in self.ready_floats()]

    def ready_floats(self) -> list[tuple[int, dict[str, Sequence[float]]]]:
        """``ready`` with each value a sequence of Python floats, not an array (the live
        link builds one array per frame from them)."""
        nxt = self._next
        if nxt is None:
            nxt = self._next = self._start()
            if nxt is None:
                return []
        else:
            # ``_covered``, inlined: the common case on a live link, called for every message
            for st in self._waited:
                t = st.last_t
                if t is None or t < nxt:
                    return []
        out: list[tuple[int, dict[str, Sequence[float]]]] = []
        g = nxt
        while self._covered(g):
            values: dict[str, Sequence[float]] = {}
            gap = False
            for name, st in self._streams.items():
                val = self._value(st, g)
                if val is None:
                    gap = True
                    break
                values[name] = val
            self._next = g + self.period_ns
            self.last_grid_ns = g
            if gap:
                self.gap_frames += 1
            else:
                self.frames += 1
                out.append((g, values))
            g = self._next
        return out


_PI = float(np.pi)
_TWO_PI = 2 * _PI


# The streams of a ROS 2 robot (import and live link): IMU accel + gyro, JointState position
# (leg angles) and effort, BatteryState voltage and current. ``live_streams`` lets the 1 Hz
# battery not hold the grid back.
ROS_STREAMS: tuple[StreamSpec, ...] = (
    StreamSpec("imu", 6), StreamSpec("leg_angle", 6, "angle"), StreamSpec("effort", 6),
    StreamSpec("battery", 2),
)


def live_streams(*, battery: bool = True) -> list[StreamSpec]:
    """``ROS_STREAMS`` for a live link: the battery is held, not waited for."""
    out = [s for s in ROS_STREAMS if s.name != "battery"]
    if battery:
        out.append(StreamSpec("battery", 2, wait=False))
    return out


def align_arrays(series: Mapping[str, tuple[NDArray[np.int64], NDArray[np.float64]]],
                 specs: Sequence[StreamSpec], *, period_ns: int = FRAME_PERIOD_NS
                 ) -> tuple[NDArray[np.int64], dict[str, NDArray[np.float64]], GridAligner]:
    """Whole recorded streams onto the grid (``import-ros2``): each stream is put in time
    order first (stable), so only true duplicates are dropped.

    Parameters
    ----------
    series : {name: (t_ns (n,), values (n, width))}
    specs : the streams, each waited for

    Returns
    -------
    grid (m,), {name: values (m, width)}, and the aligner (its ``dropped`` counts).
    """
    aligner = GridAligner(specs, period_ns=period_ns)
    for spec in specs:
        t, v = series[spec.name]
        order = np.argsort(t, kind="stable")
        vals = np.asarray(v, dtype=np.float64).reshape(len(t), -1)
        for i in order:
            aligner.push(spec.name, int(t[i]), vals[i])
    rows = aligner.ready()
    grid = np.array([g for g, _ in rows], dtype=np.int64)
    out = {s.name: (np.stack([r[s.name] for _, r in rows]) if rows
                    else np.empty((0, s.width))) for s in specs}
    return grid, out, aligner
