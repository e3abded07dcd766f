"""Time-window packets, for robots without a leg phase (wheeled, tracked, IMU-only logs).

A leg-cycle packet (``pipeline.packets``) needs the reference leg's encoder to find where a
cycle starts. A robot that has none is cut into fixed windows of ``window_s`` seconds instead:
window k holds every frame with ``origin + k*W <= t < origin + (k+1)*W``, where ``origin`` is
the time of the first frame. Each frame is in exactly one window; a window is emitted when
the first frame past its end arrives (the last, still open window is not emitted).

What changes against a leg cycle, and why (the features that need leg phase degrade):

- **Samples over cycle phase -> statistics over the window.** A cycle packet's 30 columns
  are the same points of the step in every packet, so its 390 values can be compared one by
  one. A window starts at an arbitrary point of whatever periodic motion the robot has, so
  sample i of one window is not sample i of the next. The window's rows are therefore
  resampled onto ``round(window_s * rate_hz)`` points evenly spaced in time and reduced to
  three phase-free statistics per sensor, ``WINDOW_STATS``: the mean, the standard
  deviation, and the mean absolute rate of change (mean ``|dx/dt|`` on the grid, unit per
  second). ``Packet.data`` has shape (13, 3): rows ``SENSOR_NAMES``, columns
  ``WINDOW_STATS``.
- **The resampling is a low-pass the same in seconds for every log at least as fast as the
  grid,** so that a 100 Hz and a 50 Hz log of the same motion give the same numbers: each
  grid point is a local linear fit to the frames around it, Gaussian-weighted with sigma =
  ``SMOOTH_STEPS`` grid steps (12 ms on the 50 Hz grid). Its response exp(-2 pi^2 sigma^2
  f^2) passes 0.75 at 10 Hz and 0.17 at the 50 Hz grid's Nyquist 25 Hz, so content the grid
  cannot hold does not alias into it; a linear stretch is reproduced exactly. A log slower
  than the grid (or a short hole in one) has nothing to resolve on the grid's scale: there
  sigma grows to ``SMOOTH_STEPS`` times the step between its frames, and its statistics
  read smoother (a 1.3 Hz sine's std ~10 % lower at 10 Hz, ~35 % at 5 Hz). Point
  samples of the linear interpolant, as before, were rate-dependent: on a 50 Hz log the grid
  points (between frames) averaged two frames, on a 100 Hz log they were single frames, so
  DogSurf's concrete, logged at 100 Hz and every other surface at 50 Hz, stood apart by
  processing alone (its 25-50 Hz vibration folded into the grid's band).
- **The grid's rate** is 50 Hz unless said (``rate_hz``, ``PipelineConfig.window_rate_hz``).
  A model trained from logs picks it from them (``grid_rate_for``: the slowest log's rate,
  at least 50 Hz, at most 500 Hz) and stores it, so a fast IMU's vibration above 20 Hz,
  which a 50 Hz grid smooths away, is kept, and logs at least as fast as the grid still read
  alike (a slower log read on it reads smoother, as above).
- **The reference leg's angle** keeps only its mean absolute rate (how fast the leg turns,
  rad/s, from the angle unwrapped in the window); its mean and spread depend on where in the
  cycle the window happened to open, so they are set to 0.
- **Single-angle features** (the thesis's I0 and Az at one leg angle,
  ``pipeline.features.single_angle_features``) do not exist for windows and refuse them.

Downstream nothing changes: ``GaitFeatures`` standardises the 39 values and projects them on
their principal axes, and the same clustering and identification follow. A sensor the robot
does not have should read 0 (constant rows stay exactly 0 in the features) or be left out
with ``sensors=``; its values are then ignored, NaN included.

Bad input never raises, as in ``Packetizer``: a window with non-finite samples, a step
between frames over ``max_gap_ns`` (the windows on both sides of the gap), a stray sample
out of order, a gait change or fewer than ``min_samples`` frames is emitted with
``usable=False`` and its ``reason`` (``pipeline.packets.REASONS``). Windows lying wholly in a
gap are not emitted; their indices are skipped, so ``run_groups`` starts a new run there. A
jump back in time by more than ``max_gap_ns`` drops the open window and starts a new window
grid at that frame (indices jump by one more, again a new run).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from pipeline.frames import FrameBlock, SensorFrame
from pipeline.packets import ANGLE_ROW, N_SENSORS, SENSOR_NAMES, Packet, Packetizer

WINDOW_STATS: tuple[str, ...] = ("mean", "std", "mean_abs_rate")
PACKET_KINDS: tuple[str, ...] = ("cycle", "window")
# The resampling's Gaussian sigma, in grid steps (see the module docstring).
SMOOTH_STEPS = 0.6
# The window grid's rate by default, and the fastest a model picks from its logs
# (``grid_rate_for``): a 1 s window on a 500 Hz grid is a (500, m) smoother per window.
GRID_RATE_HZ = 50.0
MAX_GRID_RATE_HZ = 500.0
# What packets of each kind are called in messages (a window is no leg cycle).
PACKET_WORDS: dict[str, str] = {"cycle": "cycles", "window": "windows"}


class WindowPacketizer:
    """Cut a stream of frames into packets of ``window_s`` seconds each.

    Parameters
    ----------
    window_s : float
        Window length in seconds (> 0).
    rate_hz : float
        Rate of the time grid the window is resampled on before its statistics (> 0;
        default 50 Hz, the frame rate of ``pipeline.frames``).
    sensors : sequence of str, optional
        Rows of ``SENSOR_NAMES`` the robot has; the others are 0 in every packet and their
        values are never read. Default: all 13.
    max_gap_ns : int
        A step between frames longer than this is a data gap (default 0.2 s).
    min_samples : int
        Fewest frames in a window for it to be usable (default 3).

    ``push``, ``push_block``, ``reset``, ``dropped`` and ``n_emitted`` behave as those of
    ``pipeline.packets.Packetizer``, so the engine and training take either.
    """

    def __init__(
        self,
        *,
        window_s: float = 1.0,
        rate_hz: float = GRID_RATE_HZ,
        sensors: Sequence[str] | None = None,
        max_gap_ns: int = 200_000_000,
        min_samples: int = 3,
    ) -> None:
        if isinstance(window_s, bool) or not isinstance(window_s, (int, float)) \
                or not math.isfinite(window_s) or window_s <= 0:
            raise ValueError(f"window_s must be a number of seconds > 0, got {window_s!r}")
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) \
                or not math.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate_hz must be a number > 0, got {rate_hz!r}")
        if max_gap_ns <= 0:
            raise ValueError(f"max_gap_ns must be > 0, got {max_gap_ns!r}")
        if not isinstance(min_samples, int) or min_samples < 2:
            raise ValueError(f"min_samples must be an int >= 2, got {min_samples!r}")
        names = list(SENSOR_NAMES) if sensors is None else [str(s) for s in sensors]
        unknown = [s for s in names if s not in SENSOR_NAMES]
        if unknown or not names:
            raise ValueError(f"sensors must be names from {list(SENSOR_NAMES)}, got {unknown}")
        self.window_s = float(window_s)
        self.window_ns = max(1, int(round(self.window_s * 1e9)))
        self.rate_hz = float(rate_hz)
        self.n_grid = max(2, int(round(self.window_s * self.rate_hz)))
        self.sensors = tuple(s for s in SENSOR_NAMES if s in names)
        self._used = np.array([s in self.sensors for s in SENSOR_NAMES])
        self._used_idx = [i for i, u in enumerate(self._used) if u]
        # the reference leg's angle among the used columns (unwrapped, its mean and spread 0)
        self._angle_col = (self._used_idx.index(ANGLE_ROW) if ANGLE_ROW in self._used_idx
                           else None)
        self.max_gap_ns = int(max_gap_ns)
        self.min_samples = min_samples
        # Grid points at the middle of n_grid equal slices of [0, 1) of the window.
        self._grid = (np.arange(self.n_grid) + 0.5) / self.n_grid
        self.reset()

    def reset(self) -> None:
        """Forget all state (as after construction); ``dropped`` counts restart at zero."""
        self.dropped: dict[str, int] = {}
        self.n_emitted = 0
        self._origin: int | None = None
        self._base = 0               # index of window 0 of the current grid
        self._k = 0                  # the open window, on the current grid
        self._times: list[int] = []
        self._rows: list[list[float]] = []
        self._gait = ""
        self._reason: str | None = None
        self._prev_t: int | None = None
        self._prev_row: list[float] | None = None  # the last good frame, for interpolation
        self._before: tuple[int, list[float]] | None = None  # last frame before the window

    # -- public -----------------------------------------------------------------------------

    def push(self, frame: SensorFrame, gait: str) -> list[Packet]:
        """Feed one frame walked with ``gait``; return the windows it completed (0 or 1)."""
        try:
            acc, gyr = frame.accel_mps2, frame.gyro_radps
            cur, ang = frame.motor_current_a, frame.leg_angle_rad
            if len(acc) != 3 or len(gyr) != 3 or len(cur) != 6 or len(ang) != 6:
                raise ValueError
            row = [float(acc[0]), float(acc[1]), float(acc[2]),
                   float(gyr[0]), float(gyr[1]), float(gyr[2]), float(ang[0]),
                   *(float(c) for c in cur)]
            t = int(frame.t_ns)
        except (TypeError, ValueError, IndexError, AttributeError):
            if self._origin is not None and self._reason is None:
                self._reason = "missing_sensor"
            return []
        return self._step(t, row, gait)

    def push_block(self, block: FrameBlock, gaits: Sequence[str] | str) -> list[Packet]:
        """Feed ``len(block)`` frames; ``gaits`` is one name for all or one per frame."""
        n = len(block)
        gait_list = [gaits] * n if isinstance(gaits, str) else list(gaits)
        if len(gait_list) != n:
            raise ValueError(f"gaits has {len(gait_list)} entries for {n} frames")
        shapes_ok = (
            block.accel_mps2.shape == (n, 3) and block.gyro_radps.shape == (n, 3)
            and block.motor_current_a.shape == (n, 6) and block.leg_angle_rad.shape == (n, 6)
        )
        out: list[Packet] = []
        if not shapes_ok:
            for i in range(n):
                out.extend(self.push(block.frame(i), gait_list[i]))
            return out
        # The same float values push() builds, so streaming and batch agree exactly.
        table = np.concatenate([block.accel_mps2, block.gyro_radps, block.leg_angle_rad[:, :1],
                                block.motor_current_a], axis=1).tolist()
        times = block.t_ns.tolist()
        for i in range(n):
            out.extend(self._step(int(times[i]), table[i], gait_list[i]))
        return out

    # -- state machine ---------------------------------------------------------------------

    def _mark(self, reason: str) -> None:
        if self._reason is None:
            self._reason = reason

    def _step(self, t: int, row: list[float], gait: str) -> list[Packet]:
        if self._origin is None:
            if not self._finite(row):
                return []
            self._start_grid(t)
            self._open(0, gait)
            self._add(t, row)
            return []
        if not self._finite(row):
            self._mark("non_finite")
            return []
        assert self._prev_t is not None
        dt = t - self._prev_t
        if dt <= 0:
            if -dt <= self.max_gap_ns:
                self._mark("time_backwards")  # a stray sample: skip it
                return []
            # A clock reset or the next recording: drop the open window, start a new grid.
            self.dropped["time_backwards"] = self.dropped.get("time_backwards", 0) + 1
            next_index = self._base + self._k + 2
            self._start_grid(t)
            self._base = next_index
            self._open(0, gait)
            self._add(t, row)
            return []
        out: list[Packet] = []
        gap = dt > self.max_gap_ns
        if gap:
            self._mark("gap")
        k = (t - self._origin) // self.window_ns
        if k != self._k:
            out.append(self._close(t, row, gap=gap))
            self._open(k, gait)
            if gap:
                self._mark("gap")
        elif gait != self._gait:
            self._mark("gait_change")
        self._add(t, row)
        return out

    def _finite(self, row: list[float]) -> bool:
        return all(math.isfinite(row[i]) for i in self._used_idx)

    def _start_grid(self, t: int) -> None:
        self._origin = t
        self._base = 0
        self._times, self._rows = [], []
        self._prev_t, self._prev_row, self._before = None, None, None

    def _open(self, k: int, gait: str) -> None:
        """Window k of the grid opens; the frame before it (if any) is kept for interpolation."""
        self._k = k
        self._gait = gait
        self._reason = None
        self._times, self._rows = [], []

    def _add(self, t: int, row: list[float]) -> None:
        self._times.append(t)
        self._rows.append(row)
        self._prev_t, self._prev_row = t, row

    def _close(self, t_next: int, row_next: list[float], *, gap: bool) -> Packet:
        """Emit the open window; ``t_next``/``row_next`` is the frame just past its end."""
        assert self._origin is not None
        start = self._origin + self._k * self.window_ns
        end = start + self.window_ns
        reason = self._reason
        n = len(self._times)
        if reason is None and n < self.min_samples:
            reason = "too_few_samples"
        times, rows = list(self._times), list(self._rows)
        # Neighbours just outside the window, when contiguous, so the grid's first and last
        # points interpolate instead of repeating the edge frame.
        if self._before is not None and times and times[0] - self._before[0] <= self.max_gap_ns:
            times.insert(0, self._before[0])
            rows.insert(0, self._before[1])
        if not gap:
            times.append(t_next)
            rows.append(row_next)
        data = self._statistics(np.asarray(times, dtype=np.int64), np.asarray(rows), start)
        if reason is None and not np.all(np.isfinite(data)):
            reason = "non_finite"
        if reason is not None:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1
        packet = Packet(t_start_ns=start, t_end_ns=end, cycle_index=self._base + self._k,
                        gait=str(self._gait), data=data, usable=reason is None, reason=reason,
                        n_frames=n, kind="window")
        self.n_emitted += 1
        self._before = (self._times[-1], self._rows[-1]) if self._times else None
        return packet

    def _statistics(self, t_ns: NDArray[np.int64], rows: NDArray[np.float64],
                    start_ns: int) -> NDArray[np.float64]:
        """Rows (m, 13) at times t_ns -> statistics (13, 3) on the window's time grid."""
        out = np.zeros((N_SENSORS, len(WINDOW_STATS)))
        if rows.shape[0] < 2:
            out[self._used] = np.nan
            return out
        x = (t_ns - start_ns) / float(self.window_ns)
        dt_s = self.window_s / self.n_grid
        cols = rows[:, self._used_idx]                         # (m, used), a copy
        angle = self._angle_col
        if angle is not None:
            cols[:, angle] = np.unwrap(cols[:, angle])
        g = self._smoother(x) @ cols                           # (n_grid, used)
        stats = np.column_stack([g.mean(axis=0), g.std(axis=0),
                                 np.abs(np.diff(g, axis=0)).mean(axis=0) / dt_s])
        if angle is not None:
            stats[angle, :2] = 0.0  # where in the cycle the window opened: no meaning
        out[self._used_idx] = stats
        return out

    def _smoother(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The (n_grid, m) matrix that maps the m frames at window fractions ``x`` (sorted,
        m >= 2) to the grid: per grid point, the weights of a Gaussian-weighted local linear
        fit evaluated at the point. Sigma is ``SMOOTH_STEPS`` grid steps, or as many times
        the step between the two frames around the point where that is longer (a log slower
        than the grid, or a short hole in it): with a fixed sigma the fit in a hole would
        extrapolate the slope of the two frames on one side (weights of +-9 seen)."""
        step = 1.0 / self.n_grid
        grid = self._grid
        j = np.clip(np.searchsorted(x, grid), 1, x.size - 1)
        sigma = SMOOTH_STEPS * np.maximum(step, x[j] - x[j - 1])[:, None]    # (n_grid, 1)
        d = x[None, :] - grid[:, None]                                       # (n_grid, m)
        q = (d / sigma) ** 2
        # each row's weights over its largest (1 at the nearest frame: they must not
        # underflow to 0 / 0; the fit's weights are ratios, so the scale changes nothing)
        w = np.exp(-0.5 * (q - q.min(axis=1, keepdims=True)))
        w /= w.sum(axis=1, keepdims=True)
        # centred, so nothing cancels: mu the weighted mean offset of the frames from the
        # point, v their weighted variance; the fit's weights are w (1 - mu (d - mu) / v)
        mu = (w * d).sum(axis=1, keepdims=True)
        dc = d - mu
        v = (w * dc * dc).sum(axis=1, keepdims=True)
        # where the frames hardly spread around the point (one carries the weight), the fit
        # has no slope to speak of: the weighted mean
        ok = v > 1e-8 * sigma * sigma
        out: NDArray[np.float64] = np.where(ok, w * (1.0 - mu * dc / np.where(ok, v, 1.0)), w)
        return out


def make_packetizer(packets: str = "cycle", window_s: float = 1.0,
                    rate_hz: float = GRID_RATE_HZ) -> Packetizer | WindowPacketizer:
    """The packetizer ``PipelineConfig(packets=..., window_s=..., window_rate_hz=...)`` asks
    for (defaults each)."""
    if packets == "cycle":
        return Packetizer()
    if packets == "window":
        return WindowPacketizer(window_s=window_s, rate_hz=rate_hz)
    raise ValueError(f"packets must be one of {list(PACKET_KINDS)}, got {packets!r}")


def grid_rate_for(log_rates_hz: Sequence[float]) -> float:
    """The window grid's rate for logs at these frame rates (Hz): the slowest log's, to the
    nearest whole Hz (a 200 Hz clock's jitter reads 199.99 Hz: two models of one robot must
    not land on grids 1 Hz apart), but never under ``GRID_RATE_HZ`` nor over
    ``MAX_GRID_RATE_HZ``.

    Why: the statistics should hold only what every log can hold (the common band), so the
    slowest log sets the grid; but a grid of at least 50 Hz keeps what a 50 Hz log shows
    (slower logs read smoother on it, as before), and a fast IMU (200 Hz, 1 kHz) keeps the
    vibration above 20 Hz that a 50 Hz grid low-passes away: on such a log terrains that
    differ only there were one cluster at 50 Hz."""
    rates = [float(r) for r in log_rates_hz if math.isfinite(r) and r > 0]
    if not rates:
        return GRID_RATE_HZ
    return float(min(MAX_GRID_RATE_HZ, max(GRID_RATE_HZ, round(min(rates)))))


def log_rate_hz(t_ns: NDArray[np.int64], max_gap_ns: int = 200_000_000) -> float:
    """A log's frame rate (Hz) from its time stamps (ns): one over the mean step forward,
    data gaps (steps over ``max_gap_ns``, as ``WindowPacketizer``'s) left out, so a 120 Hz
    log stamped in whole ms (steps of 8, 8 and 9 ms) reads 120 Hz, not the 125 of its median
    step. NaN when no step is left."""
    t = np.asarray(t_ns, dtype=np.int64)
    steps = np.diff(t)
    steps = steps[(steps > 0) & (steps <= max_gap_ns)]
    return 1e9 / float(steps.mean()) if steps.size else math.nan


__all__ = ["WindowPacketizer", "WINDOW_STATS", "PACKET_KINDS", "PACKET_WORDS",
           "GRID_RATE_HZ", "MAX_GRID_RATE_HZ", "make_packetizer", "grid_rate_for",
           "log_rate_hz"]
