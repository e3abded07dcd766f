"""Packets: sensor frames cut into leg cycles of the reference leg, 13 sensors x 30 samples.

A cycle is found from the reference leg's *wrapped encoder angle only* (thesis sec. 5.1.2), so
the packetizer works on logged data whose gait clock is unknown:

- walking gaits: the leg turns forwards and the encoder wraps; a cycle starts each time the
  leg passes ``boundary_rad`` (default pi, the middle of the fast swing of the Buehler clock,
  far from the stance where the terrain is felt). A crossing only counts after a full net
  turn since the previous one, so encoder jitter around the boundary cannot split a cycle.
- the swim gait (``amplitude * cos(...) + offset``): a cycle is one oscillation, from one
  upward crossing of the oscillation centre (``Gait.swim_offset_rad``) to the next, with a
  small hysteresis for the same reason.

The crossing instant is interpolated between the two frames around it, and every one of the
13 signals is linearly interpolated there, so a packet starts and ends exactly on the
boundary. The samples are then resampled to ``n_samples`` points evenly spaced in *cycle
phase*: the fraction of the cycle (start crossing to end crossing, both found from the angle)
elapsed. Phase is measured in time between the angle-defined boundaries rather than in angle,
because the Buehler clock spends 62 % of the cycle in a 0.7 rad stance: angle-even samples
would throw away most of the stance (where the terrain is felt) and upsample the swing, and
they are undefined for the oscillating swim gait. With a constant duty factor the same phase
is the same point of the step at every fc, so packets at different fc line up.
``phase="angle"`` samples evenly in unwrapped angle instead (walking gaits only).

Rows of ``Packet.data`` (see ``SENSOR_NAMES``): accel x, y, z (m/s^2); gyro x, y, z (rad/s);
the reference leg's angle (rad, unwrapped over the cycle: for walking it rises from
``boundary_rad`` to ``boundary_rad + 2*pi``); motor currents of legs 0..5 (A).

Bad input never raises: a cycle with non-finite samples, missing sensors, timestamps going
backwards, a gap over ``max_gap_ns``, a gait change, or fewer than ``min_samples`` frames is
emitted with ``usable=False`` and a ``reason`` (one of ``REASONS``), and counted in
``Packetizer.dropped``. A single sample out of order is skipped; a jump back by more than
``max_gap_ns`` (a clock reset, the next recording) drops the open cycle (counted as
``"time_backwards"``) and starts over from there. A leg that stops turning for
``max_cycle_ns`` ends the cycle silently (counted as ``"stalled"``). ``push`` (one frame) and
``push_block`` (many) run the same state machine, so streaming and batch give identical
packets.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.frames import FrameBlock, SensorFrame
from pipeline.gaits import CATALOGUE

SENSOR_NAMES: tuple[str, ...] = (
    "accel_x", "accel_y", "accel_z",
    "gyro_x", "gyro_y", "gyro_z",
    "leg_angle",
    "current_0", "current_1", "current_2", "current_3", "current_4", "current_5",
)
N_SENSORS = len(SENSOR_NAMES)
ANGLE_ROW = 6
AZ_ROW = 2
CURRENT_ROW0 = 7
REASONS: tuple[str, ...] = (
    "non_finite", "missing_sensor", "time_backwards", "gap", "gait_change",
    "too_few_samples", "stalled",
)
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True, eq=False)
class Packet:
    """One complete cycle of the reference leg.

    Attributes
    ----------
    t_start_ns, t_end_ns : int
        Interpolated boundary crossings that open and close the cycle (ns).
    cycle_index : int
        0, 1, 2, ... for the packets one packetizer emits (unusable ones included).
    gait : str
        Gait the cycle was walked with (the gait at its start).
    data : ndarray, shape (13, n_samples)
        Rows as ``SENSOR_NAMES``; columns evenly spaced in cycle phase ``i / n_samples``.
        For an unusable packet it is a best effort and may contain NaN.
    usable : bool
        False if the cycle must not be used for decisions; then ``reason`` says why.
    reason : str or None
        One of ``REASONS``, or None for a usable packet.
    n_frames : int
        Frames that fell inside the packet (a cycle: between its two crossings).
    kind : {"cycle", "window"}
        A leg cycle (this module: ``data`` columns over cycle phase) or a time window
        (``pipeline.windows``: ``data`` columns are ``WINDOW_STATS``).
    """

    t_start_ns: int
    t_end_ns: int
    cycle_index: int
    gait: str
    data: NDArray[np.float64]
    usable: bool = True
    reason: str | None = None
    n_frames: int = 0
    kind: str = "cycle"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Packet):
            return NotImplemented
        return (
            (self.t_start_ns, self.t_end_ns, self.cycle_index, self.gait, self.usable,
             self.reason, self.n_frames, self.kind)
            == (other.t_start_ns, other.t_end_ns, other.cycle_index, other.gait, other.usable,
                other.reason, other.n_frames, other.kind)
            and np.array_equal(self.data, other.data, equal_nan=True)
        )

    __hash__ = None  # type: ignore[assignment]


def _swim_centres() -> dict[str, float]:
    return {name: g.swim_offset_rad for name, g in CATALOGUE.items() if g.mode == "swim"}


class Packetizer:
    """Cut a stream of frames into packets, one per cycle of the reference leg.

    Parameters
    ----------
    reference_leg : int
        Leg 0..5 whose encoder defines the cycle (thesis: leg 0).
    n_samples : int
        Samples per sensor in a packet (thesis: 30).
    max_gap_ns : int
        A step between frames longer than this is a data gap (default 0.2 s).
    min_samples : int
        Fewest frames inside a cycle for it to be usable (default 8; at 50 Hz a cycle at the
        catalogue's fastest 3 Hz has about 16).
    boundary_rad : float
        Walking gaits: encoder angle at which a cycle starts (default pi, mid swing).
    swim_gaits : mapping of str to float, optional
        Gait names that oscillate (swim), with their oscillation centre in rad. Default: the
        swim gaits of ``pipeline.gaits.CATALOGUE``. Every other gait name is walking.
    swim_hysteresis_rad : float
        The swim angle must dip this far below the centre before an upward crossing counts.
    max_cycle_ns : int
        A cycle still open after this long is abandoned (the leg stalled; default 5 s).
    phase : {"time", "angle"}
        What "evenly spaced in cycle phase" means (module docstring); "angle" only for walking.
    """

    def __init__(
        self,
        *,
        reference_leg: int = 0,
        n_samples: int = 30,
        max_gap_ns: int = 200_000_000,
        min_samples: int = 8,
        boundary_rad: float = math.pi,
        swim_gaits: dict[str, float] | None = None,
        swim_hysteresis_rad: float = 0.02,
        max_cycle_ns: int = 5_000_000_000,
        phase: str = "time",
    ) -> None:
        if not isinstance(reference_leg, int) or not 0 <= reference_leg < 6:
            raise ValueError(f"reference_leg must be an int 0..5, got {reference_leg!r}")
        if not isinstance(n_samples, int) or n_samples < 2:
            raise ValueError(f"n_samples must be an int >= 2, got {n_samples!r}")
        if max_gap_ns <= 0 or max_cycle_ns <= 0:
            raise ValueError("max_gap_ns and max_cycle_ns must be > 0")
        if not isinstance(min_samples, int) or min_samples < 1:
            raise ValueError(f"min_samples must be an int >= 1, got {min_samples!r}")
        if phase not in ("time", "angle"):
            raise ValueError(f"phase must be 'time' or 'angle', got {phase!r}")
        self.reference_leg = reference_leg
        self.n_samples = n_samples
        self.max_gap_ns = int(max_gap_ns)
        self.min_samples = min_samples
        self.boundary_rad = float(boundary_rad)
        self.swim_gaits = dict(_swim_centres() if swim_gaits is None else swim_gaits)
        self.swim_hysteresis_rad = float(swim_hysteresis_rad)
        self.max_cycle_ns = int(max_cycle_ns)
        self.phase = phase
        self._grid = np.arange(n_samples, dtype=np.float64) / n_samples
        self._rows_idx = np.arange(n_samples)
        self.reset()

    def reset(self) -> None:
        """Forget all state (as after construction); ``dropped`` counts restart at zero."""
        self.dropped: dict[str, int] = {}
        self.n_emitted = 0
        self._origin = 0            # ns; rows store t - origin as float (exact to ~2^53 ns)
        self._prev_t = 0
        self._prev_row: list[float] | None = None  # last good frame, raw wrapped angle
        self._prev_gait = ""
        self._progress = 0.0        # walking: angle travelled since the last boundary (rad)
        self._armed = False         # swim: dipped below the centre since the last crossing
        self._open = False          # a cycle start has been seen
        # The open cycle, row-major floats [t - origin, 13 values (angle unwrapped)] per
        # sample: array('d') appends as cheaply as a list and becomes numpy without a copy
        # loop when the cycle closes.
        self._buf = array("d")
        self._rows = 0
        self._t_open = 0.0       # t - origin of the cycle start
        self._angle_open = 0.0   # row-6 value at the cycle start
        self._angle_last = 0.0   # row-6 value of the last stored sample
        self._cycle_gait = ""
        self._reason: str | None = None

    # -- public -----------------------------------------------------------------------------

    def push(self, frame: SensorFrame, gait: str) -> list[Packet]:
        """Feed one frame walked with ``gait``; return the packets it completed (0 or 1)."""
        leg = self.reference_leg
        try:
            acc = frame.accel_mps2
            gyr = frame.gyro_radps
            cur = frame.motor_current_a
            ang = frame.leg_angle_rad
            if len(acc) != 3 or len(gyr) != 3 or len(cur) != 6 or len(ang) != 6:
                raise ValueError
            row = [float(acc[0]), float(acc[1]), float(acc[2]),
                   float(gyr[0]), float(gyr[1]), float(gyr[2]), float(ang[leg]),
                   float(cur[0]), float(cur[1]), float(cur[2]),
                   float(cur[3]), float(cur[4]), float(cur[5])]
            t = int(frame.t_ns)
        except (TypeError, ValueError, IndexError, AttributeError):
            return self._bad("missing_sensor")
        return self._step(t, row, gait)

    def push_block(self, block: FrameBlock, gaits: Sequence[str] | str) -> list[Packet]:
        """Feed ``len(block)`` frames; ``gaits`` is one name for all or one per frame."""
        n = len(block)
        if isinstance(gaits, str):
            gait_list: Sequence[str] = [gaits] * n
        else:
            gait_list = gaits
            if len(gait_list) != n:
                raise ValueError(f"gaits has {len(gait_list)} entries for {n} frames")
        leg = self.reference_leg
        shapes_ok = (
            block.accel_mps2.shape == (n, 3) and block.gyro_radps.shape == (n, 3)
            and block.motor_current_a.shape == (n, 6) and block.leg_angle_rad.shape == (n, 6)
        )
        if not shapes_ok:
            out: list[Packet] = []
            for i in range(n):
                out.extend(self.push(block.frame(i), gait_list[i]))
            return out
        # Same float values as push() builds row by row, so the two paths agree exactly.
        table = np.concatenate(
            [block.accel_mps2, block.gyro_radps, block.leg_angle_rad[:, leg:leg + 1],
             block.motor_current_a], axis=1).tolist()
        times = block.t_ns.tolist()
        packets: list[Packet] = []
        step = self._step
        for i in range(n):
            packets.extend(step(int(times[i]), table[i], gait_list[i]))
        return packets

    # -- state machine ---------------------------------------------------------------------

    def _bad(self, reason: str) -> list[Packet]:
        """Mark the open cycle (first reason wins); the frame itself is skipped."""
        if self._open and self._reason is None:
            self._reason = reason
        return []

    def _step(self, t: int, row: list[float], gait: str) -> list[Packet]:
        for v in row:
            if not math.isfinite(v):
                return self._bad("non_finite")
        prev = self._prev_row
        if prev is None:
            self._origin = t
            self._resync(row[ANGLE_ROW], gait)
            self._remember(t, row, gait)
            return []
        dt = t - self._prev_t
        if dt <= 0:
            if -dt <= self.max_gap_ns:
                return self._bad("time_backwards")  # a stray sample: skip it
            # A jump back (a clock reset, the next recording): drop the open cycle and start
            # over from this frame, or every later frame would look "backwards".
            if self._open:
                self.dropped["time_backwards"] = self.dropped.get("time_backwards", 0) + 1
            self._open = False
            self._buf = array("d")
            self._rows = 0
            self._resync(row[ANGLE_ROW], gait)
            self._remember(t, row, gait)
            return []
        out: list[Packet] = []
        centre = self.swim_gaits.get(gait)
        swim_before = self._prev_gait in self.swim_gaits
        if dt > self.max_gap_ns or (centre is not None) != swim_before:
            # Crossings cannot be traced across a gap or a walk <-> swim change: mark the open
            # cycle and re-synchronise the detector; the cycle ends at the next crossing.
            self._bad("gap" if dt > self.max_gap_ns else "gait_change")
            self._resync(row[ANGLE_ROW], gait)
            self._append(t, row, gait)
            self._remember(t, row, gait)
            return out
        if self._open and (t - self._origin) - self._t_open > self.max_cycle_ns:
            self.dropped["stalled"] = self.dropped.get("stalled", 0) + 1
            self._open = False
            self._buf = array("d")
            self._rows = 0
        a = row[ANGLE_ROW]
        frac = -1.0
        if centre is None:
            d = _wrap(a - prev[ANGLE_ROW])
            before = self._progress
            self._progress = before + d
            # A crossing needs a full net turn since the last one, so jitter cannot count.
            if d > 0.0 and self._progress >= TWO_PI:
                frac = (TWO_PI - before) / d
                self._progress -= TWO_PI
        else:
            rel0 = _wrap(prev[ANGLE_ROW] - centre)
            rel1 = _wrap(a - centre)
            if rel1 < -self.swim_hysteresis_rad:
                self._armed = True
            elif self._armed and rel0 < 0.0 <= rel1:
                frac = -rel0 / (rel1 - rel0)
                self._armed = False
        if frac >= 0.0:
            frac = min(max(frac, 0.0), 1.0)
            t0 = float(self._prev_t - self._origin)
            edge = [t0 + (float(t - self._origin) - t0) * frac]
            edge.extend(p + (c - p) * frac for p, c in zip(prev, row, strict=True))
            edge[1 + ANGLE_ROW] = self.boundary_rad if centre is None else centre
            if self._open:
                out.append(self._close(edge))
            self._open = True
            self._cycle_gait = gait
            self._reason = None
            self._buf = array("d", edge)
            self._rows = 1
            self._t_open = edge[0]
            self._angle_open = self._angle_last = edge[1 + ANGLE_ROW]
        self._append(t, row, gait)
        self._remember(t, row, gait)
        return out

    def _resync(self, a: float, gait: str) -> None:
        centre = self.swim_gaits.get(gait)
        if centre is None:
            self._progress = (a - self.boundary_rad) % TWO_PI
            if self._open:
                self._progress -= TWO_PI  # the open cycle ends at the next boundary
        else:
            self._armed = _wrap(a - centre) < -self.swim_hysteresis_rad

    def _remember(self, t: int, row: list[float], gait: str) -> None:
        self._prev_t = t
        self._prev_row = row
        self._prev_gait = gait

    def _append(self, t: int, row: list[float], gait: str) -> None:
        """Add a good frame to the open cycle, with the angle unwrapped along the cycle."""
        if not self._open:
            return
        if gait != self._cycle_gait and self._reason is None:
            self._reason = "gait_change"
        last = self._angle_last
        self._angle_last = last + _wrap(row[ANGLE_ROW] - last)
        buf = self._buf
        buf.append(float(t - self._origin))
        buf.extend(row)
        buf[-N_SENSORS + ANGLE_ROW] = self._angle_last
        self._rows += 1

    def _close(self, edge: list[float]) -> Packet:
        """Turn the open cycle plus its closing boundary sample into a packet."""
        end = list(edge)
        if self._cycle_gait not in self.swim_gaits:
            end[1 + ANGLE_ROW] = self._angle_open + TWO_PI
        self._buf.extend(end)
        rows = np.frombuffer(self._buf, dtype=np.float64).reshape(self._rows + 1, 1 + N_SENSORS)
        reason = self._reason
        if reason is None and self._rows - 1 < self.min_samples:
            reason = "too_few_samples"
        data = self._resample(rows, gait=self._cycle_gait)
        if reason is None and not np.all(np.isfinite(data)):
            reason = "non_finite"
        if reason is not None:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1
        packet = Packet(
            t_start_ns=self._origin + int(round(rows[0, 0])),
            t_end_ns=self._origin + int(round(rows[-1, 0])),
            cycle_index=self.n_emitted, gait=str(self._cycle_gait), data=data,
            usable=reason is None, reason=reason, n_frames=self._rows - 1,
        )
        self.n_emitted += 1
        return packet

    def _resample(self, rows: NDArray[np.float64], *, gait: str) -> NDArray[np.float64]:
        """Linear interpolation of rows[:, 1:] (m, 13) at the phase grid -> (13, n_samples)."""
        span = rows[-1, 0] - rows[0, 0]
        if rows.shape[0] < 2 or span <= 0:
            return np.full((N_SENSORS, self.n_samples), np.nan)
        if self.phase == "angle" and gait not in self.swim_gaits:
            ang = rows[:, 1 + ANGLE_ROW]
            x = np.maximum.accumulate(ang - ang[0]) / TWO_PI
        else:
            x = (rows[:, 0] - rows[0, 0]) / span
        m = x.shape[0]
        # idx = last sample at or before each grid phase; then x[idx] <= g < x[idx + 1]
        # strictly (x ends at 1 > every grid point), so no division by zero.
        idx = np.searchsorted(x, self._grid, side="right") - 1
        np.minimum(idx, m - 2, out=idx)
        np.maximum(idx, 0, out=idx)
        x0 = x[idx]
        w = (self._grid - x0) / (x[idx + 1] - x0)
        # Interpolation as one (n_samples, m) weight matrix: a single small matmul is far
        # cheaper than fancy-indexing the (m, 13) block twice.
        M = np.zeros((self.n_samples, m))
        M[self._rows_idx, idx] = 1.0 - w
        M[self._rows_idx, idx + 1] = w
        out: NDArray[np.float64] = rows[:, 1:].T @ M.T
        return out


def _wrap(x: float) -> float:
    """Wrap an angle difference to [-pi, pi)."""
    return (x + math.pi) % TWO_PI - math.pi


def packets_to_array(packets: Sequence[Packet], *, usable_only: bool = True) -> NDArray[np.float64]:
    """Stack packet data into shape (n, 13, n_samples) (only usable ones by default)."""
    chosen = [p.data for p in packets if p.usable or not usable_only]
    if not chosen:
        return np.empty((0, N_SENSORS, 0))
    return np.stack(chosen)


def run_groups(packets: Sequence[Packet], *, max_gap_ns: int = 200_000_000) -> NDArray[np.int64]:
    """Run id per packet: a new run starts where cycles are not back to back.

    Consecutive packets stay in one run when ``cycle_index`` advances by one, the gait is the
    same and the next cycle starts within ``max_gap_ns`` of the previous one's end (so an
    unusable cycle removed in between, a gait change or a new recording splits the run).

    Returns
    -------
    ndarray of int64, shape (n,)
    """
    out = np.zeros(len(packets), dtype=np.int64)
    run = 0
    for i in range(1, len(packets)):
        a, b = packets[i - 1], packets[i]
        if (b.cycle_index != a.cycle_index + 1 or b.gait != a.gait
                or not 0 <= b.t_start_ns - a.t_end_ns <= max_gap_ns):
            run += 1
        out[i] = run
    return out


__all__ = [
    "Packet", "Packetizer", "SENSOR_NAMES", "REASONS", "packets_to_array", "run_groups",
    "ANGLE_ROW", "AZ_ROW", "CURRENT_ROW0",
]
