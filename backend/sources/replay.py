"""ReplaySource: a recording's /robot/sensors played back as a SensorSource.

The whole sensor channel is read into columns when the source is made (so a bad file fails at
once with a clear error, and seeking is an index jump). Frames are paced against the wall clock
at ``speed`` x real time (0.1..20) or delivered as fast as possible (``speed=None``); ``pause``,
``resume``, ``seek`` and ``set_speed`` may be called from any thread while another iterates.

Frames the pipeline cannot use (NaN or Inf, unknown gait, time going backwards: see
``backend.recording.frame_check``) are counted when the source is made: ``notes`` carries
one line on them (the runtime turns each note into a warning event) and ``info()`` the counts.

Gait commands: ``command_gait`` is accepted (so the runtime's control path is the same as for
the simulator) and remembered as ``commanded_gait``, but the frames were walked with the gait
that was recorded, and that is the gait each ``Sample`` carries — a replay cannot re-walk the
course. The pipeline therefore sees exactly what it saw live; its decisions are only reported.

Times: ``position_ns``, ``duration_ns`` and ``seek(t_ns)`` count from the first frame of the
recording (0 = start). Samples carry the recorded ``t_ns``; when looping, each further pass
adds ``loop_index * (duration + one frame)`` so time never runs backwards. After ``seek`` the
next sample's time jumps: rebuild the pipeline's state with
``backend.replay.rewind.PipelineRewinder.state_at``
(re-run from the start or from the nearest snapshot), never keep the old state.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from backend.core.samples import Sample, Truth
from backend.recording.reader import Recording, SensorTrack
from pipeline.frames import FRAME_PERIOD_NS
from pipeline.gaits import CATALOGUE, Gait, get_gait
from pipeline.packets import Packetizer

SPEED_RANGE = (0.1, 20.0)


def check_speed(speed: float | None) -> float | None:
    """``speed`` if within 0.1..20 (or None = as fast as possible); ValueError otherwise."""
    if speed is None:
        return None
    lo, hi = SPEED_RANGE
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not lo <= speed <= hi:
        raise ValueError(
            f"replay speed must be within {lo}..{hi} x real time (or None / 'max' for as fast "
            f"as possible), got {speed!r}"
        )
    return float(speed)


def check_replay_file(path: Path | str) -> list[str]:
    """Open and read ``path`` exactly as ``ReplaySource`` would; its notes, or the error.

    ``gaitwise serve --source replay`` calls it before the server starts, so a bad file is
    one line and exit 2, not a traceback from the server's start-up.
    """
    return ReplaySource(path, speed=None).notes


class ReplaySource:
    """Plays a recording's sensor frames.

    Parameters
    ----------
    path : Path or str
        A finished gaitwise recording (``gaitwise recover`` fixes an unfinished one).
    speed : float or None
        Playback rate, 0.1..20 x real time; None delivers frames as fast as possible.
    loop : bool
        Start again at the end instead of stopping.
    clock : callable
        Monotonic seconds used for pacing (tests inject a fake and override ``_wait``).
    """

    def __init__(self, path: Path | str, *, speed: float | None = 1.0, loop: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._speed = check_speed(speed)
        self.path = Path(path)
        self.loop = bool(loop)
        self._clock = clock
        rec = Recording.open(self.path, topics=("/robot/sensors", "/robot/truth"))
        self.recording = rec
        self.metadata = rec.metadata
        self.notes = list(rec.notes)
        self.track: SensorTrack = rec.sensors()
        note = self.track.problems_note()
        if note:  # told at start as a warning event (Runtime), not a silent "0 estimates"
            self.notes.append(note)
        self._truth = self._align_truth(rec.truth())
        t = self.track.block.t_ns
        self.start_ns = int(t[0])
        self.duration_ns = int(t[-1] - t[0])
        self._cond = threading.Condition()
        self._next = 0
        self._loop_index = 0
        self._paused = False
        self._closed = False
        self._ended = False  # the iterator stopped at the end (no loop): a seek revives it
        self.last_seek_revived = False  # whether the latest seek was made after the end
        self._boundaries: np.ndarray | None = None  # leg-cycle boundaries (ns), lazily
        self._anchor: tuple[float, int] | None = None  # (wall s, recording t_ns) for pacing
        self.seek_count = 0
        self._delivered_seek = 0  # seek_count when the last delivered frame was chosen
        self.commanded_gait: Gait | None = None
        self._last_t_ns = self.start_ns
        self._last_gait = self.track.gaits[0]

    def _align_truth(self, truth: list[Truth]) -> list[Truth | None]:
        n = len(self.track)
        if not truth:
            return [None] * n
        tt = np.array([x.t_ns for x in truth], dtype=np.int64)
        idx = np.searchsorted(tt, self.track.block.t_ns).clip(0, len(truth) - 1)
        return [truth[j] if tt[j] == t else None
                for j, t in zip(idx.tolist(), self.track.block.t_ns.tolist(), strict=True)]

    # -- SensorSource ---------------------------------------------------------------------
    def __enter__(self) -> ReplaySource:
        with self._cond:
            self._closed = False
        return self

    def __exit__(self, *exc: object) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __iter__(self) -> Iterator[Sample]:
        block, gaits, n = self.track.block, self.track.gaits, len(self.track)
        period = self.duration_ns + FRAME_PERIOD_NS
        while True:
            with self._cond:
                while self._paused and not self._closed:
                    self._cond.wait(0.1)
                if self._closed:
                    return
                i = self._next
                if i >= n:
                    if not self.loop:
                        self._ended = True
                        return
                    self._next, self._loop_index, self._anchor = 0, self._loop_index + 1, None
                    continue
                t_rec = int(block.t_ns[i])
                if self._speed is not None:
                    if self._anchor is None:
                        self._anchor = (self._clock(), t_rec)
                    wall0, t0 = self._anchor
                    wait = wall0 + (t_rec - t0) / 1e9 / self._speed - self._clock()
                    if wait > 0:
                        # Woken early by pause / seek / speed / close: re-plan this frame.
                        # Also when the wait timed out just as one of them took the lock
                        # (wait() then returns False, though it ran meanwhile): frame i,
                        # read before the wait, would otherwise be delivered after a seek,
                        # under its count, and its i + 1 overwrite the seek's target.
                        woken = self._wait(min(wait, 0.1))
                        if (woken or wait > 0.1 or self._next != i or self._paused
                                or self._closed or self._anchor is None):
                            continue
                self._next = i + 1
                self._delivered_seek = self.seek_count
                offset = self._loop_index * period
                self._last_t_ns, self._last_gait = t_rec, gaits[i]
            frame = block.frame(i)
            truth = self._truth[i]
            if offset:
                frame = _shift(frame, offset)
                truth = _shift(truth, offset) if truth is not None else None
            yield Sample(frame=frame, truth=truth, gait=gaits[i])

    def _wait(self, timeout_s: float) -> bool:
        """Wait (lock held) until notified or ``timeout_s``; True when notified."""
        return self._cond.wait(timeout_s)

    def command_gait(self, gait: Gait) -> None:
        """Remembered only: the recorded gait is what the frames were walked with."""
        self.commanded_gait = gait

    @property
    def gait(self) -> Gait:
        """The recorded gait of the current frame (a catalogue Gait when the name is known)."""
        name = self._last_gait
        if name in CATALOGUE:
            return get_gait(name)
        return self.commanded_gait or get_gait("A")

    # -- transport ------------------------------------------------------------------------
    @property
    def speed(self) -> float | None:
        return self._speed

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def ended(self) -> bool:
        """The iterator stopped at the end of the recording (not looping); a seek revives
        the source (``last_seek_revived``), and the consumer iterates it again."""
        return self._ended

    def set_loop(self, on: bool) -> None:
        """Start again at the end (from the next time the end is reached)."""
        with self._cond:
            self.loop = bool(on)
            self._cond.notify_all()

    @property
    def position_ns(self) -> int:
        """Time of the last delivered frame since the first frame of the recording."""
        return self._last_t_ns - self.start_ns

    @property
    def delivered_seek_count(self) -> int:
        """``seek_count`` when the frame last yielded was chosen.

        Read by the iterating thread right after each ``next``: a frame chosen before a
        seek carries a smaller count than that seek, so a consumer drops exactly the stale
        frames and keeps the first frame after the seek.
        """
        return self._delivered_seek

    @property
    def next_index(self) -> int:
        """Index of the frame the next iteration step delivers."""
        return self._next

    def pause(self) -> None:
        with self._cond:
            self._paused = True
            self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            self._paused, self._anchor = False, None
            self._cond.notify_all()

    def set_speed(self, speed: float | None) -> None:
        """New playback rate (0.1..20, or None = as fast as possible), from the next frame."""
        checked = check_speed(speed)
        with self._cond:
            self._speed, self._anchor = checked, None
            self._cond.notify_all()

    def seek(self, t_ns: int) -> int:
        """Continue from the first frame at or after ``t_ns`` (ns since the recording start).

        Returns the index of that frame. ValueError when ``t_ns`` is outside 0..duration.
        """
        if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
            raise ValueError(f"seek time must be integer ns since the start, got {t_ns!r}")
        if not 0 <= t_ns <= self.duration_ns:
            raise ValueError(
                f"cannot seek to {t_ns / 1e9:.3f} s: {self.path.name} lasts "
                f"{self.duration_ns / 1e9:.3f} s; accepted 0..{self.duration_ns} ns"
            )
        index = self.track.index_at(self.start_ns + int(t_ns))
        with self._cond:
            self._next, self._anchor = index, None
            self.seek_count += 1
            self.last_seek_revived, self._ended = self._ended, False
            self._last_t_ns = int(self.track.block.t_ns[min(index, len(self.track) - 1)])
            self._cond.notify_all()
        return index

    def cycle_boundaries_ns(self) -> np.ndarray:
        """Where the reference leg's cycles start and end (ns since the recording start),
        sorted, found once by the pipeline's packetizer over the whole track."""
        if self._boundaries is None:
            try:
                packets = Packetizer().push_block(self.track.block, list(self.track.gaits))
            except Exception:  # an odd track (unknown gaits): step by the gait's period
                packets = []
            edges = {p.t_start_ns for p in packets} | {p.t_end_ns for p in packets}
            self._boundaries = np.array(sorted(edges), dtype=np.int64) - self.start_ns
        return self._boundaries

    def step_target_ns(self, cycles: int) -> int:
        """The time ``cycles`` leg cycles from the current position (ns since the start):
        the next (+) or previous (-) cycle boundary, clamped to 0..duration. Where the
        recording has no boundary to go to (a leg that never turned), one cycle of the
        recorded gait's period."""
        pos = self.position_ns
        edges = self.cycle_boundaries_ns()
        if cycles > 0:
            ahead = edges[edges > pos]
            target = (int(ahead[min(cycles, len(ahead)) - 1]) if len(ahead)
                      else pos + cycles * _period_ns(self._last_gait))
        else:
            # The current frame is at or just after its boundary: that one is not "back".
            behind = edges[edges <= pos - FRAME_PERIOD_NS]
            target = (int(behind[max(len(behind) + cycles, 0)]) if len(behind)
                      else pos + cycles * _period_ns(self._last_gait))
        return max(0, min(self.duration_ns, target))

    def info(self) -> dict[str, Any]:
        """Replay state for the console (``StateMsg.replay``)."""
        return {
            "path": str(self.path), "name": self.path.name, "position_ns": self.position_ns,
            "duration_ns": self.duration_ns, "speed": self._speed, "paused": self._paused,
            "loop": self.loop, "frames": len(self.track), "next_index": self._next,
            "seek_count": self.seek_count, "loop_index": self._loop_index,
            "finished": self._next >= len(self.track) and not self.loop,
            "ended": self._ended,
            "unusable_frames": self.track.unusable, "frame_problems": dict(self.track.problems),
        }


def _period_ns(gait: str) -> int:
    g = CATALOGUE.get(gait)
    return int(g.period_s * 1e9) if g is not None else int(1e9)


def _shift(obj: Any, offset_ns: int) -> Any:

    return dataclasses.replace(obj, t_ns=obj.t_ns + offset_ns)
