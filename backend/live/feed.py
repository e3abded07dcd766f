"""The runtime's reader side: a thread that pulls samples from a source into a bounded queue.

A paced source sleeps in its ``__next__`` and a stalled one blocks there, so the pulling is
done on a thread of its own and the runtime loop (``backend/live/runtime.py``) always wakes in
time to publish state and to notice a stall. Two counters say which samples are stale:

- the *generation*, bumped when the source is switched (or the runtime stops): a reader of an
  older generation exits, and what it queued is ignored;
- the *epoch*, bumped by a seek: a sample read before the seek is dropped. A replay source
  also tags each sample with the seek it was chosen after (``delivered_seek_count``), which
  is exact where the epoch alone would also drop the first frame after a seek made while the
  reader waited inside ``next()``.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from backend.sources.base import Seekable, SensorSource

log = logging.getLogger(__name__)

END = object()
"""What ``SampleFeed.get`` returns once the current source has no more samples."""


class SampleFeed:
    """Samples of the current source, read on a thread, handed out by ``get``.

    Parameters
    ----------
    stop : threading.Event
        Set when the runtime stops: every reader exits.
    on_error : callable (Exception) -> None
        Called on the reader thread when the current source raises (the run then ends).
    maxsize : int
        Queue bound: a reader waits when the loop is this many samples behind.
    """

    def __init__(self, stop: threading.Event, *, on_error: Callable[[Exception], None],
                 maxsize: int = 64) -> None:
        self._stop = stop
        self._on_error = on_error
        self._queue: queue.Queue[tuple[int, Any]] = queue.Queue(maxsize=maxsize)
        self.gen = 0
        self._epoch = 0  # bumped by a seek: samples read before it are dropped
        self._seek_floor = 0  # a replay's seek_count after our last seek (see stale)
        self._reader: threading.Thread | None = None

    def start(self, source: SensorSource, *, new_source: bool = False) -> None:
        """Start a reader of ``source`` (iterated from where it is)."""
        if new_source:
            self._seek_floor = 0
        gen = self.gen
        self._reader = threading.Thread(target=self._read, args=(gen, source),
                                        name=f"gaitwise-reader-{gen}", daemon=True)
        self._reader.start()

    def invalidate(self) -> None:
        """Make the running reader and everything it queued stale (source switch, stop)."""
        self.gen += 1

    def seeked(self, seek_count: int) -> None:
        """A seek happened: drop what was read before it; ``seek_count`` is the source's."""
        self._epoch += 1
        self._seek_floor = seek_count
        with contextlib.suppress(queue.Empty):
            while True:
                self._queue.get_nowait()

    def get(self, timeout_s: float) -> Any:
        """The next item of the current generation within ``timeout_s``, else None.

        An item is ``END`` or ``(gen, epoch, tag, sample, read_ns)``; check it with ``stale``
        under the lock that guards seeks and switches before acting on it.
        """
        try:
            gen, item = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if gen != self.gen:
            return None
        return item if item is END else (gen, *item)

    def stale(self, gen: int, epoch: int, tag: int | None) -> bool:
        """Whether a sample was read before a source switch or chosen before a seek."""
        if gen != self.gen:
            return True
        if isinstance(tag, int):
            return tag < self._seek_floor
        return epoch != self._epoch

    def _read(self, gen: int, source: SensorSource) -> None:
        try:
            it = iter(source)
            while True:
                # The epoch is taken before the sample is read: one read across a seek is
                # dropped rather than a pre-seek frame slipping through.
                epoch = self._epoch
                try:
                    sample = next(it)
                except StopIteration:
                    break
                tag = source.delivered_seek_count if isinstance(source, Seekable) else None
                while gen == self.gen and not self._stop.is_set():
                    try:
                        self._queue.put((gen, (epoch, tag, sample, time.monotonic_ns())),
                                        timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if gen != self.gen or self._stop.is_set():
                    return
        except Exception as exc:  # a source that fails ends the run, visibly
            if gen == self.gen:
                log.exception("source failed")
                self._on_error(exc)
        if gen == self.gen and not self._stop.is_set():
            with contextlib.suppress(queue.Full):
                self._queue.put((gen, END), timeout=1.0)
