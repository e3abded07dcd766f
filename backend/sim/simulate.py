"""Run the simulated robot: stepwise (``Simulator``) or as one batch (``simulate``).

Both drive the same vectorised synthesis (``physics.synthesize``); the batch run is the
stepwise simulator advanced from one gait switch to the next, so with the same seed and the
same command frames the two give byte-identical frames. A gait command takes effect at the
next frame boundary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.sim.courses import Course, get_course
from backend.sim.legs import LEG_X_M, get_leg_type
from backend.sim.physics import (
    DT_S,
    Streams,
    mean_swim_speed_mps,
    mean_walk_speed_mps,
    synthesize,
    trial_draw,
)
from backend.sim.runs import SimRun, TruthBlock
from backend.sim.terrains import Terrain, terrain_by_code
from pipeline.frames import FRAME_PERIOD_NS, SENSOR_RATE_HZ, FrameBlock
from pipeline.gaits import Gait, LegClock, get_gait

# A distance-limited run gives up after this many frames (10 h).
_LEG_X = np.asarray(LEG_X_M)
_ROW_X = tuple(sorted(set(LEG_X_M)))
MAX_DISTANCE_RUN_FRAMES = 1_800_000
HALT = "halt"  # gait name reported while the legs are stopped
GaitLike = Gait | str
Schedule = Sequence[tuple[float, "Gait | str | None"]]


def _as_gait(gait: GaitLike, field: str = "gait") -> Gait:
    if isinstance(gait, Gait):
        return gait
    if isinstance(gait, str):
        return get_gait(gait)
    raise ValueError(f"{field} must be a Gait or a catalogue gait name, got {gait!r}")


def _as_course(course: Course | str) -> Course:
    if isinstance(course, Course):
        return course
    if isinstance(course, str):
        return get_course(course)
    raise ValueError(f"course must be a Course or a course name, got {course!r}")


class Simulator:
    """The simulated robot, advanced a block of frames at a time.

    Parameters
    ----------
    course : Course or str
    gait : Gait or str
        Initial gait (a catalogue name is looked up).
    seed : int
        Seeds the trial variation, sensor noise and terrain irregularity (>= 0).
    leg_type : {"rhex", "ninja"}
    t0_ns : int
        Time stamp of frame 0.
    noise_scale, irregularity_scale : float
        Multipliers (>= 0; 1 = nominal) on the white sensor noise and on the ground's
        stance-to-stance irregularity (``params.IRREGULARITY``): the robustness knob of the
        course experiments (e.g. both 1.5 for a rougher, noisier world).
    """

    def __init__(self, course: Course | str, gait: GaitLike, *, seed: int = 0,
                 leg_type: str = "rhex", t0_ns: int = 0, noise_scale: float = 1.0,
                 irregularity_scale: float = 1.0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.noise_scale = _scale("noise_scale", noise_scale)
        self.irregularity_scale = _scale("irregularity_scale", irregularity_scale)
        self.course = _as_course(course)
        self.leg_type = get_leg_type(leg_type).name
        self._leg = get_leg_type(leg_type)
        self.seed = int(seed)
        self._gait = _as_gait(gait)
        self._t0_ns = int(t0_ns)
        self._trial = trial_draw(self.seed)
        self._streams = Streams.for_seed(self.seed)
        self._clock = LegClock(self._gait, t0_s=0.0)
        self._k = 0  # next frame index
        self._run_k = 0  # frames walked (gait-clock time), halts excluded
        self._x = 0.0
        self._halted = False
        self._halt_angles: NDArray[np.float64] | None = None
        # Start of the last advance: (frame, gait-clock frame, distances of its frames).
        self._last: tuple[int, int, NDArray[np.float64]] | None = None

    @property
    def gait(self) -> Gait:
        return self._gait

    @property
    def halted(self) -> bool:
        return self._halted

    @property
    def frame_index(self) -> int:
        """Index of the next frame to be made."""
        return self._k

    @property
    def distance_m(self) -> float:
        """Distance travelled at the next frame (m)."""
        return self._x

    @property
    def t_ns(self) -> int:
        """Time stamp of the next frame (ns)."""
        return self._t0_ns + self._k * FRAME_PERIOD_NS

    def command_gait(self, gait: GaitLike | None) -> None:
        """Walk ``gait`` from the next frame on (phase-continuous); None halts the legs."""
        if gait is None:
            self.halt()
            return
        g = _as_gait(gait)
        self._last = None
        if g != self._gait:
            self._clock.switch(g, self._run_k * DT_S)
            self._gait = g
        self.resume()

    def halt(self) -> None:
        """Stop the legs where they are from the next frame on (the robot stands)."""
        if not self._halted:
            self._halt_angles = self._clock.angles([self._run_k * DT_S])[0]
            self._halted = True
            self._last = None

    def resume(self) -> None:
        """Start the legs again from where they stopped."""
        if self._halted:
            self._halted = False
            self._last = None

    def expected_speed_mps(self) -> float:
        """Cycle-averaged speed of the current gait on the ground under the feet (m/s)."""
        if self._halted:
            return 0.0
        ground = self._ground(self._x)
        if self._gait.mode == "swim":
            return float(np.mean([mean_swim_speed_mps(self._gait, t) for t in ground]))
        return float(np.mean([mean_walk_speed_mps(self._gait, t, self._leg) for t in ground]))

    def _ground(self, x_m: float) -> tuple[Terrain, ...]:
        """The terrain under each foot with the body centre at ``x_m``, in leg order."""
        codes = self.course.terrain_code_at(x_m + _LEG_X)
        return tuple(terrain_by_code(int(c)) for c in codes)

    def advance(self, n_frames: int) -> tuple[FrameBlock, TruthBlock]:
        """Make the next ``n_frames`` frames.

        Returns
        -------
        frames : FrameBlock, n_frames rows
        truth : TruthBlock, n_frames rows
        """
        if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) \
                or n_frames < 0:
            raise ValueError(f"n_frames must be an integer >= 0, got {n_frames!r}")
        remaining = int(n_frames)
        k_start, run_start = self._k, self._run_k
        parts: list[tuple[NDArray[Any], ...]] = []
        while remaining > 0 or not parts:
            m = self._segment_length(remaining)
            parts.append(self._segment(m))
            remaining -= len(parts[-1][0])
            if remaining <= 0:
                break
        frames, truth = self._assemble(parts)
        self._last = (k_start, run_start, truth.x_m)
        return frames, truth

    def rewind(self, n_frames: int) -> None:
        """Take back the last ``n_frames`` frames of the latest ``advance``.

        The next ``advance`` then makes them again (the same bytes unless a command came in
        between): a source that generates ahead uses this to apply a command from the next
        frame it has not yet handed out.
        """
        if self._last is None:
            if n_frames == 0:
                return
            raise ValueError("rewind: nothing to rewind (no advance since the last command)")
        k_start, run_start, xs = self._last
        made = self._k - k_start
        if not 0 <= n_frames <= made:
            raise ValueError(f"rewind: n_frames must be within 0..{made}, got {n_frames}")
        if n_frames == 0:
            return
        keep = made - n_frames
        self._k = k_start + keep
        if not self._halted:
            self._run_k = run_start + keep
        self._x = float(xs[keep])
        self._last = (k_start, run_start, xs[:keep])

    def _segment_length(self, remaining: int) -> int:
        """Frames to synthesize before checking for a terrain boundary again."""
        # The first boundary any foot reaches (front feet first).
        boundary = min(self.course.next_boundary_m(self._x + dx) - dx for dx in _ROW_X)
        v = self.expected_speed_mps()
        if math.isinf(boundary) or v <= 0.0 or remaining <= 64:
            return remaining
        est = (boundary - self._x) / (0.5 * v) / DT_S  # generous: speed varies in a cycle
        return int(min(remaining, max(64, math.ceil(est))))

    def _segment(self, m: int) -> tuple[NDArray[Any], ...]:
        # Truth is the terrain under the body centre (the middle legs' hips); the signals
        # come from the terrain under each foot. A segment ends where any foot's changes.
        code = int(self.course.terrain_code_at(self._x))
        terrain = terrain_by_code(code)
        feet = self.course.terrain_code_at(self._x + _LEG_X)
        seg = synthesize(k0=self._k, n=m, run_k0=self._run_k, clock=self._clock,
                         gait=self._gait, ground=tuple(terrain_by_code(int(c)) for c in feet),
                         leg=self._leg, trial=self._trial, streams=self._streams,
                         x0_m=self._x, halted=self._halted, halt_angles=self._halt_angles,
                         noise_scale=self.noise_scale,
                         irregularity_scale=self.irregularity_scale)
        codes = self.course.terrain_code_at(seg.x_m[:, None] + _LEG_X[None, :])
        changed = np.flatnonzero(np.any(codes != feet[None, :], axis=1))
        keep = int(changed[0]) if changed.size else m
        x_next = float(seg.x_m[keep]) if keep < m else seg.x_next_m
        k0 = self._k
        self._k += keep
        if not self._halted:
            self._run_k += keep
        self._x = x_next
        sl = slice(0, keep)
        t_ns = self._t0_ns + (k0 + np.arange(keep, dtype=np.int64)) * FRAME_PERIOD_NS
        x = seg.x_m[sl]
        depth = (terrain.depth_m + seg.heave_m[sl]) if terrain.wet else np.zeros(keep)
        name = HALT if self._halted else self._gait.name
        return (t_ns, seg.leg_angle_rad[sl], seg.motor_current_a[sl], seg.accel_mps2[sl],
                seg.gyro_radps[sl], seg.battery_v[sl], seg.battery_a[sl],
                np.full(keep, code, dtype=np.int8), x, np.zeros(keep),
                self.course.yaw_at(x), seg.speed_mps[sl], np.maximum(depth, 0.0),
                seg.heave_m[sl], np.full(keep, name))

    @staticmethod
    def _assemble(parts: list[tuple[NDArray[Any], ...]]) -> tuple[FrameBlock, TruthBlock]:
        cols = [np.concatenate([p[i] for p in parts]) if len(parts) > 1 else parts[0][i]
                for i in range(15)]
        frames = FrameBlock(t_ns=cols[0], leg_angle_rad=cols[1], motor_current_a=cols[2],
                            accel_mps2=cols[3], gyro_radps=cols[4], battery_v=cols[5],
                            battery_a=cols[6])
        truth = TruthBlock(t_ns=cols[0], terrain_code=cols[7], x_m=cols[8], y_m=cols[9],
                           yaw_rad=cols[10], speed_mps=cols[11], depth_m=cols[12],
                           heave_m=cols[13], gait=cols[14])
        return frames, truth


def _scale(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _parse_schedule(gait_or_schedule: GaitLike | Schedule
                    ) -> list[tuple[int, Gait | None]]:
    """(frame index, gait or None for halt) switches; the first is at frame 0."""
    if isinstance(gait_or_schedule, (Gait, str)):
        return [(0, _as_gait(gait_or_schedule))]
    try:
        items = list(gait_or_schedule)
    except TypeError:
        raise ValueError("gait_or_schedule must be a Gait, a gait name or a list of "
                         f"(t_s, gait) switches, got {gait_or_schedule!r}") from None
    if not items:
        raise ValueError("schedule must hold at least one (t_s, gait) switch")
    out: list[tuple[int, Gait | None]] = []
    last = -1.0
    for i, item in enumerate(items):
        try:
            t_s, g = item
        except (TypeError, ValueError):
            raise ValueError(f"schedule[{i}] must be (t_s, gait), got {item!r}") from None
        if isinstance(t_s, bool) or not isinstance(t_s, (int, float)) or not math.isfinite(
                t_s) or t_s < 0:
            raise ValueError(f"schedule[{i}].t_s must be a finite time >= 0 s, got {t_s!r}")
        if t_s < last:
            raise ValueError(f"schedule[{i}].t_s must not go back in time ({t_s} < {last})")
        last = float(t_s)
        gait = None if g is None else _as_gait(g, f"schedule[{i}].gait")
        out.append((int(math.ceil(t_s * SENSOR_RATE_HZ - 1e-9)), gait))
    if out[0][0] != 0 or out[0][1] is None:
        raise ValueError("schedule[0] must be a gait at t_s = 0 (the initial gait)")
    return out


def simulate(course: Course | str, gait_or_schedule: GaitLike | Schedule, *, seed: int,
             duration_s: float | None = None, distance_m: float | None = None,
             leg_type: str = "rhex", t0_ns: int = 0, noise_scale: float = 1.0,
             irregularity_scale: float = 1.0) -> SimRun:
    """A whole simulated run, vectorised.

    Parameters
    ----------
    course : Course or str
    gait_or_schedule : Gait, str, or list of (t_s, Gait | str | None)
        One gait, or switches at times ``t_s`` (s; the first at 0). A switch applies from
        the first frame at or after ``t_s``; None halts the legs.
    seed : int
    duration_s : float, optional
        Stop after this long (frames at 0, 20 ms, ... below duration_s).
    distance_m : float, optional
        Stop at the first frame whose distance travelled reaches ``distance_m``.
        At least one of duration_s and distance_m is needed; with both, whichever comes first.
    leg_type : {"rhex", "ninja"}
    noise_scale, irregularity_scale : float
        Multipliers on sensor noise and ground irregularity (``Simulator``; 1 = nominal).

    Returns
    -------
    SimRun
    """
    if duration_s is None and distance_m is None:
        raise ValueError("give duration_s or distance_m (or both)")
    for name, val in (("duration_s", duration_s), ("distance_m", distance_m)):
        if val is not None and (isinstance(val, bool) or not isinstance(val, (int, float))
                                or not math.isfinite(val) or val <= 0):
            raise ValueError(f"{name} must be a finite number > 0, got {val!r}")
    schedule = _parse_schedule(gait_or_schedule)
    first = schedule[0][1]
    assert first is not None
    sim = Simulator(course, first, seed=seed, leg_type=leg_type, t0_ns=t0_ns,
                    noise_scale=noise_scale, irregularity_scale=irregularity_scale)
    max_frames = (int(math.ceil(duration_s * SENSOR_RATE_HZ - 1e-9)) if duration_s is not None
                  else None)
    switches = schedule[1:]
    frames: list[FrameBlock] = []
    truths: list[TruthBlock] = []
    reached = False
    while True:
        target = max_frames
        if switches and (target is None or switches[0][0] < target):
            target = switches[0][0]
        if target is None:  # distance only: go in chunks sized by the expected speed
            v = max(sim.expected_speed_mps(), 0.005)
            need = (distance_m - sim.distance_m) / v / DT_S  # type: ignore[operator]
            target = sim.frame_index + int(min(max(need * 1.05 + 50, 50), 360_000))
        n = target - sim.frame_index
        if n > 0:
            fb, tb = sim.advance(n)
            if distance_m is not None:
                hit = np.flatnonzero(tb.x_m >= distance_m)
                if hit.size:
                    fb, tb, reached = fb.slice(0, hit[0] + 1), tb.slice(0, hit[0] + 1), True
            frames.append(fb)
            truths.append(tb)
        if reached or (max_frames is not None and sim.frame_index >= max_frames):
            break
        if switches and sim.frame_index >= switches[0][0]:
            sim.command_gait(switches.pop(0)[1])
        # Halted for good (no switch left): the distance is never reached; say so now
        # rather than after 10 h of simulated standing still.
        stuck = not switches and sim.expected_speed_mps() <= 0.0
        if max_frames is None and (stuck or sim.frame_index >= MAX_DISTANCE_RUN_FRAMES):
            raise ValueError(f"distance_m={distance_m} m not reached within "
                             f"{MAX_DISTANCE_RUN_FRAMES * DT_S / 3600:.0f} h of simulated time "
                             "(is the robot halted or walking in deep water?)")
    fb = FrameBlock.concat(frames) if len(frames) > 1 else frames[0]
    tb = TruthBlock.concat(truths) if len(truths) > 1 else truths[0]
    return SimRun(frames=fb, truth=tb, course=sim.course, seed=sim.seed,
                  leg_type=sim.leg_type)
