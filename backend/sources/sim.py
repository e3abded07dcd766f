"""The simulated robot as a ``SensorSource``: paced at 50 Hz or as fast as possible.

Frames are made ahead in small chunks by ``backend.sim.Simulator``. A gait command (from any
thread) is applied from the next frame not yet handed out: the frames made ahead are taken
back (``Simulator.rewind``) and made again with the new gait, so a run's frames depend only
on the seed and the frame at which each command landed, and match ``simulate`` with the same
schedule byte for byte.

Paced mode sleeps to an absolute deadline per frame (``start + k * 20 ms`` on the monotonic
clock), so timing errors do not accumulate; if the consumer falls more than half a second
behind, the schedule restarts from now instead of bursting to catch up.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

from backend.core.errors import SourceError
from backend.core.samples import Sample
from backend.sim.courses import Course
from backend.sim.simulate import HALT, GaitLike, Simulator, TruthBlock, _as_gait
from pipeline.frames import FRAME_PERIOD_NS, FrameBlock
from pipeline.gaits import Gait

_PERIOD_S = FRAME_PERIOD_NS / 1e9
_MAX_LAG_S = 0.5


class SimSource:
    """Sensor source backed by the simulator.

    Parameters
    ----------
    course : Course or str
    gait : Gait or str
        Initial gait.
    seed : int
    leg_type : {"rhex", "ninja"}
    realtime : bool
        True: one frame every 20 ms of wall time (paced); False: as fast as possible.
    duration_s : float, optional
        Stop after this much simulated time; None runs until ``stop()`` or the consumer
        stops iterating.
    chunk_frames : int, optional
        Frames made ahead per chunk (default 5 paced, 250 as fast as possible).
    t0_ns : int
        Time stamp of the first frame.
    """

    def __init__(self, course: Course | str, gait: GaitLike, *, seed: int = 0,
                 leg_type: str = "rhex", realtime: bool = False,
                 duration_s: float | None = None, chunk_frames: int | None = None,
                 t0_ns: int = 0) -> None:
        if duration_s is not None and (isinstance(duration_s, bool) or not isinstance(
                duration_s, (int, float)) or not duration_s > 0):
            raise ValueError(f"duration_s must be None or a number > 0, got {duration_s!r}")
        if chunk_frames is not None and (not isinstance(chunk_frames, int) or chunk_frames < 1):
            raise ValueError(f"chunk_frames must be an integer >= 1, got {chunk_frames!r}")
        # Validate now so bad input fails at construction, not inside a thread later.
        self._sim = Simulator(course, gait, seed=seed, leg_type=leg_type, t0_ns=t0_ns)
        self.realtime = bool(realtime)
        self._n_max = None if duration_s is None else int(round(duration_s * 50.0))
        self._chunk = chunk_frames or (5 if realtime else 250)
        self._lock = threading.Lock()
        self._pending: list[tuple[str, Gait | None]] = []
        self._gait: Gait = self._sim.gait
        self._halted = False
        self._stop = threading.Event()
        self._iterating = False

    # -- protocol -------------------------------------------------------------------------
    def __enter__(self) -> SimSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def gait(self) -> Gait:
        """The gait most recently commanded (walked from the next frame on)."""
        with self._lock:
            return self._gait

    @property
    def halted(self) -> bool:
        """Whether the legs are (or are commanded to be) stopped."""
        with self._lock:
            return self._halted

    @property
    def course(self) -> Course:
        return self._sim.course

    @property
    def seed(self) -> int:
        return self._sim.seed

    def command_gait(self, gait: GaitLike | None) -> None:
        """Walk ``gait`` from the next frame on; None halts. Thread-safe.

        Raises
        ------
        ValueError
            Unknown gait name or not a Gait.
        """
        if gait is None:
            self.halt()
            return
        g = _as_gait(gait)
        with self._lock:
            self._pending.append(("gait", g))
            self._gait = g
            self._halted = False

    def halt(self) -> None:
        """Stop the legs from the next frame on (the robot stands; frames keep coming)."""
        with self._lock:
            self._pending.append(("halt", None))
            self._halted = True

    def resume(self) -> None:
        """Start the legs again with the current gait from the next frame on."""
        with self._lock:
            self._pending.append(("resume", None))
            self._halted = False

    def stop(self) -> None:
        """End the iteration after the frame being handed out (any thread)."""
        self._stop.set()

    def __iter__(self) -> Iterator[Sample]:
        if self._iterating:
            raise SourceError("SimSource can be iterated only once; make a new source")
        self._iterating = True
        return self._run()

    # -- internals ------------------------------------------------------------------------
    def _apply_pending(self, unread: int) -> bool:
        """Apply queued commands; first take back the ``unread`` frames made ahead."""
        with self._lock:
            cmds, self._pending = self._pending, []
        if not cmds:
            return False
        self._sim.rewind(unread)
        for kind, g in cmds:
            if kind == "gait":
                self._sim.command_gait(g)
            elif kind == "halt":
                self._sim.halt()
            else:
                self._sim.resume()
        return True

    def _want(self, made: int) -> int:
        return self._chunk if self._n_max is None else min(self._chunk, self._n_max - made)

    def _run(self) -> Iterator[Sample]:
        frames: FrameBlock | None = None
        truth: TruthBlock | None = None
        i = n_buf = 0
        made = 0  # frames handed out
        start = time.monotonic()
        while not self._stop.is_set() and (self._n_max is None or made < self._n_max):
            if self._apply_pending(n_buf - i) or i >= n_buf:
                frames, truth = self._sim.advance(self._want(made))
                i, n_buf = 0, len(frames)
            assert frames is not None and truth is not None
            if self.realtime:
                due = start + made * _PERIOD_S
                now = time.monotonic()
                if now - due > _MAX_LAG_S:  # consumer stalled: restart the schedule
                    start, due = now - made * _PERIOD_S, now
                if due > now:
                    time.sleep(due - now)
                # A command may have come in while sleeping: it applies to this frame.
                if self._apply_pending(n_buf - i):
                    frames, truth = self._sim.advance(self._want(made))
                    i, n_buf = 0, len(frames)
            gait_name = str(truth.gait[i])
            yield Sample(frame=frames.frame(i), truth=truth.truth(i),
                         gait=gait_name if gait_name else HALT)
            i += 1
            made += 1
