"""Streams at their own rates onto the 50 Hz frame grid: one implementation for import and link.

``GridAligner`` takes the messages of named streams (IMU, joint states, battery...) one at a
time, each with its own time stamp, and hands out grid points ``t0 + k * period`` once every
stream that the grid waits for has a message at or after that point:

- a ``linear`` stream is interpolated linearly between the messages either side;
- an ``angle`` stream (leg angles) is interpolated along the step between the two messages
  either side taken the short way round (as ``np.unwrap`` takes each step), and wrapped
  again, so a leg passing +-pi does not swing through zero (``angle_values``: only the
  first so many of its values are angles, the rest linear);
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
from collections.abc import Callable, Iterable, Mapping, Sequence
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
    # An ``angle`` stream whose first ``angle_values`` values are angles and the rest linear
    # (None: all angles): the live link's JointState, six leg angles then six efforts with
    # one stamp, is one stream, so one message is one push and one interpolation.
    angle_values: int | None = None

    def __post_init__(self) -> None:
        if self.width < 1:
            raise ValueError(f"stream {self.name}: width must be >= 1, got {self.width}")
        n = self.angle_values
        if n is not None and (self.kind != "angle" or not 0 <= n <= self.width):
            raise ValueError(f"stream {self.name}: angle_values {n} needs kind 'angle' and "
                             f"0 <= angle_values <= width {self.width}")

    @property
    def angles(self) -> int:
        """How many of the values (the first ones) are angles."""
        if self.kind != "angle":
            return 0
        return self.width if self.angle_values is None else self.angle_values


class _Stream:
    # Values are tuples of Python floats, not numpy arrays: for a dozen numbers or fewer the
    # arithmetic of the interpolation is a few times cheaper per message than numpy's
    # per-call overhead. tests/backend/sources/test_align.py holds it to the numpy maths of
    # np.unwrap + interpolation + wrap within rounding (linear values to the bit).
    __slots__ = ("spec", "width", "wait", "msgs", "last_t", "lerp", "at")

    def __init__(self, spec: StreamSpec) -> None:
        self.spec = spec
        # the spec's fields as slots: read for every message (no attribute chain)
        self.width, self.wait = spec.width, spec.wait
        self.msgs: deque[tuple[int, tuple[float, ...]]] = deque()
        self.last_t: int | None = None
        # the value between two messages, and at one (None: the message's values as sent)
        self.lerp, self.at = _kernels(spec.angles, spec.width)


_PI = float(np.pi)
_TWO_PI = 2 * _PI
_Values = Sequence[float]
_NO_GAP = 2**63  # max_gap_ns None: no two int64 stamps are further apart
_Lerp = Callable[[_Values, _Values, float], _Values]
_At = Callable[[_Values], _Values]

# One value of a stream between messages a and b at ``f`` = (g - t_a) / (t_b - t_a): linear
# a + (b - a) * f; an angle takes the step b - a wrapped to [-pi, pi) first (the short way
# round), and the result is wrapped. At a message (or held) an angle is wrapped.
_LERP = {False: "(b{i} - a{i}) * f + a{i}",
         True: "(((b{i} - a{i} + P) % T - P) * f + a{i} + P) % T - P"}
_AT = {False: "a{i}", True: "(a{i} + P) % T - P"}
_UNROLL_MAX = 64  # wider streams (none of the robot's) take the loops of _loop_kernels


def _kernels(angles: int, width: int) -> tuple[_Lerp, _At | None]:
    """The functions computing a stream's values between two messages and at one, for
    ``width`` values of which the first ``angles`` are angles.

    Generated as straight-line code (``a0, a1, ... = v_a`` and one expression a value,
    _LERP's text): for the link's streams (6 and 12 values) that is a third of the cost of the same
    arithmetic in a comprehension (its loop, zip and the comprehension's own function call),
    and the arithmetic is the very same, operation by operation, so the results are
    bit-identical (tests/backend/sources/test_align.py compares them with _loop_kernels).
    Only ints go into the text, never a client's input.
    """
    if width > _UNROLL_MAX:
        return _loop_kernels(angles, width)
    idx = range(width)
    a = ", ".join(f"a{i}" for i in idx) + ","
    b = ", ".join(f"b{i}" for i in idx) + ","
    lerp = ", ".join(_LERP[i < angles].format(i=i) for i in idx)
    at = ", ".join(_AT[i < angles].format(i=i) for i in idx)
    src = (f"def lerp(v_a, v_b, f):\n    {a} = v_a\n    {b} = v_b\n    return ({lerp},)\n"
           f"def at(v_a):\n    {a} = v_a\n    return ({at},)\n")
    space: dict[str, object] = {"P": _PI, "T": _TWO_PI}
    exec(compile(src, f"<align kernels {angles}/{width}>", "exec"), space)
    return space["lerp"], space["at"] if angles else None  # type: ignore[return-value]


def _loop_kernels(angles: int, width: int) -> tuple[_Lerp, _At | None]:
    """``_kernels`` as loops (any width; the reference the generated code is tested
    against)."""
    n = angles
    pi, two_pi = _PI, _TWO_PI

    def lerp(v_a: _Values, v_b: _Values, f: float) -> _Values:
        return ([(((b - a + pi) % two_pi - pi) * f + a + pi) % two_pi - pi
                 for a, b in zip(v_a[:n], v_b[:n], strict=True)]
                + [(b - a) * f + a for a, b in zip(v_a[n:], v_b[n:], strict=True)])

    def at(v_a: _Values) -> _Values:
        return [(a + pi) % two_pi - pi for a in v_a[:n]] + list(v_a[n:])

    return lerp, at if angles else None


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
        self._waited = [st for st in self._streams.values() if st.wait]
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
        # An angle stream keeps its values as sent: ``ready_flat`` takes the step between the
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
        streams, period = self._stream_list, self.period_ns
        gap_ns = self.max_gap_ns if self.max_gap_ns is not None else _NO_GAP
        g = nxt
        while True:  # g is covered
            row: list[float] = []
            for st in streams:
                # The stream's value at g (messages no longer needed dropped), added to row;
                # inline (a call per stream and frame cost more than the rest of it).
                msgs = st.msgs
                while len(msgs) > 1 and msgs[1][0] <= g:
                    msgs.popleft()
                t_a, v_a = msgs[0]
                if t_a == g or len(msgs) == 1:
                    # exact, or held (only a stream the grid does not wait for)
                    at = st.at
                    row += v_a if at is None else at(v_a)
                    continue
                t_b, v_b = msgs[1]
                if t_b - t_a > gap_ns:
                    self.gap_frames += 1  # a link cut: no frame at g
                    break
                row += st.lerp(v_a, v_b, (g - t_a) / (t_b - t_a))  # push checked the widths
            else:
                self.frames += 1
                out.append((g, row))
            self.last_grid_ns = g
            g = self.next_grid_ns = g + period
            for st in self._waited:  # and the next one?
                t = st.last_t
                if t is None or t < g:
                    return out


# The streams of a ROS 2 robot as import-ros2 aligns them: IMU accel + gyro, JointState
# position (leg angles) and effort, BatteryState voltage and current. The live link's are
# ``live_streams``.
ROS_STREAMS: tuple[StreamSpec, ...] = (
    StreamSpec("imu", 6), StreamSpec("leg_angle", 6, "angle"), StreamSpec("effort", 6),
    StreamSpec("battery", 2),
)


def live_streams(*, battery: bool = True) -> list[StreamSpec]:
    """The streams of a live link: ``ROS_STREAMS`` with the leg angles and efforts of a
    JointState, one stamp, as one stream ``joint_state`` (angles, then efforts: the same
    ``ready_flat`` row, one push and one interpolation a message); the 1 Hz battery is held,
    not waited for (it would hold the grid back)."""
    out = [ROS_STREAMS[0], StreamSpec("joint_state", 12, "angle", angle_values=6)]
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
