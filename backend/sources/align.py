"""Streams at their own rates onto the 50 Hz frame grid: one implementation for import and link.

``GridAligner`` takes the messages of named streams (IMU, joint states, battery...) one at a
time, each with its own time stamp, and hands out grid points ``t0 + k * period`` once every
stream that the grid waits for has a message at or after that point:

- a ``linear`` stream is interpolated linearly between the messages either side;
- an ``angle`` stream (leg angles) is interpolated along the step between the two messages
  either side taken the short way round (as ``np.unwrap`` takes each step), and wrapped
  again, so a leg passing +-pi does not swing through zero;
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
    # the interpolation is a few times cheaper per message than numpy's per-call overhead
    # (Python's float % and numpy's mod both take fmod and add the divisor when the signs
    # differ). tests/backend/sources/test_align.py holds it to the numpy maths of np.unwrap
    # + interpolation + wrap within rounding.
    __slots__ = ("spec", "width", "wait", "angle", "msgs", "last_t")

    def __init__(self, spec: StreamSpec) -> None:
        self.spec = spec
        # the spec's fields as slots: read for every message (no attribute chain)
        self.width, self.wait, self.angle = spec.width, spec.wait, spec.kind == "angle"
        self.msgs: deque[tuple[int, tuple[float, ...]]] = deque()
        self.last_t: int | None = None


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
        self._stream_list = list(self._streams.values())
        # where each stream's values start and end in a ``ready_flat`` row
        self._cuts = [0, *np.cumsum([s.width for s in specs]).tolist()]
        # The next grid time to hand out (None before the grid starts); public so the live
        # link can tell, before asking ``ready_flat``, whether a message may complete a frame.
        self.next_grid_ns: int | None = None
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
        return self.push_floats(name, int(t_ns), v)

    def push_floats(self, name: str, t_ns: int, v: tuple[float, ...]) -> str | None:
        """``push`` of values already a tuple of Python floats and an int time (the live
        link's hot path)."""
        st = self._streams[name]
        if len(v) != st.width:
            raise ValueError(f"stream {name} takes {st.width} values, got {len(v)}")
        last_t = st.last_t
        if last_t is not None and t_ns <= last_t:
            reason = "out_of_order" if t_ns < last_t else "duplicate"
            self.dropped[name][reason] += 1
            return reason
        last_grid = self.last_grid_ns
        if last_grid is not None and t_ns <= last_grid and st.wait:
            # cannot happen while the grid waits for the stream; kept as a guard
            self.dropped[name]["late"] += 1
            return "late"
        # An angle stream keeps its values as sent: ``_value`` takes the step between the
        # two messages either side of a grid point the short way round (what unwrapping
        # every message as it came did, for the one step that is used).
        st.msgs.append((t_ns, v))
        st.last_t = t_ns
        return None

    def _start(self) -> int | None:
        if any(st.last_t is None for st in self._streams.values()):
            return None
        t0 = max(st.msgs[0][0] for st in self._streams.values())
        if self.anchor == "period":
            t0 = -(-t0 // self.period_ns) * self.period_ns
        return t0

    def ready(self) -> list[tuple[int, dict[str, NDArray[np.float64]]]]:
        """Grid points every waited-for stream now covers, in time order, with each stream's
        value there: ``[(t_ns, {name: values (width,)})]``."""
        return [(g, {name: np.array(v, dtype=np.float64) for name, v in values.items()})
                for g, values in self.ready_floats()]

    def ready_floats(self) -> list[tuple[int, dict[str, Sequence[float]]]]:
        """``ready`` with each value a sequence of Python floats, not an array."""
        cuts, names = self._cuts, list(self._streams)
        return [(g, {name: row[a:b] for name, a, b in zip(names, cuts, cuts[1:], strict=False)})
                for g, row in self.ready_flat()]

    def ready_flat(self) -> list[tuple[int, list[float]]]:
        """``ready`` with each grid point's values one list of Python floats, the streams'
        values one after the other in ``specs`` order (the live link's hot path: it builds
        one array per frame from them)."""
        nxt = self.next_grid_ns
        if nxt is None:
            nxt = self.next_grid_ns = self._start()
            if nxt is None:
                return []
        # every stream the grid waits for has reached nxt? (the common case on a live link:
        # not yet)
        for st in self._waited:
            t = st.last_t
            if t is None or t < nxt:
                return []
        out: list[tuple[int, list[float]]] = []
        streams, gap_ns, period = self._stream_list, self.max_gap_ns, self.period_ns
        g = nxt
        while True:  # g is covered
            row: list[float] = []
            for st in streams:
                # The stream's value at g (messages no longer needed dropped), added to row;
                # inline (a call per stream and frame cost more than the arithmetic).
                msgs = st.msgs
                while len(msgs) > 1 and msgs[1][0] <= g:
                    msgs.popleft()
                t_a, v_a = msgs[0]
                if t_a == g or len(msgs) == 1:
                    # exact, or held (only a stream the grid does not wait for)
                    row += [(a + _PI) % _TWO_PI - _PI for a in v_a] if st.angle else v_a
                    continue
                t_b, v_b = msgs[1]
                if gap_ns is not None and t_b - t_a > gap_ns:
                    break  # a link cut: no frame at g
                frac = (g - t_a) / (t_b - t_a)
                # v_a + (v_b - v_a) * frac; for an angle the step v_b - v_a wrapped to
                # [-pi, pi) first (the short way round) and the result wrapped (push checked
                # the widths)
                if st.angle:
                    row += [(((b - a + _PI) % _TWO_PI - _PI) * frac + a + _PI) % _TWO_PI - _PI
                            for a, b in zip(v_a, v_b, strict=False)]
                else:
                    row += [(b - a) * frac + a for a, b in zip(v_a, v_b, strict=False)]
            else:
                self.frames += 1
                out.append((g, row))
            if not out or out[-1][0] != g:
                self.gap_frames += 1
            self.last_grid_ns = g
            g = self.next_grid_ns = g + period
            for st in self._waited:  # and the next one?
                t = st.last_t
                if t is None or t < g:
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
