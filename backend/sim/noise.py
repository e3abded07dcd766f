"""Seeded random numbers that do not depend on how a run is cut into chunks.

Row ``k`` of a stream is always the same numbers for a given seed, whether frames are made
one at a time, in chunks, or all at once: rows come in fixed blocks, each drawn from its own
``SeedSequence([seed, stream, block])``. That is what makes the stepwise simulator byte-equal
to the batch run.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

BLOCK_ROWS = 1024


class BlockedNormal:
    """Standard normal rows ``z[k, :width]`` addressable by row index ``k >= 0``.

    Parameters
    ----------
    seed : int
    stream : int
        Separates independent streams of the same seed (sensor noise, per-cycle terrain...).
    width : int
        Numbers per row.
    """

    def __init__(self, seed: int, stream: int, width: int) -> None:
        self._seed = int(seed)
        self._stream = int(stream)
        self._width = int(width)
        self._cache: dict[int, NDArray[np.float64]] = {}

    def _block(self, b: int) -> NDArray[np.float64]:
        blk = self._cache.get(b)
        if blk is None:
            rng = np.random.default_rng([self._seed, self._stream, b])
            blk = rng.standard_normal((BLOCK_ROWS, self._width))
            if len(self._cache) > 8:  # runs move forward: keep only recent blocks
                self._cache.pop(min(self._cache))
            self._cache[b] = blk
        return blk

    def rows(self, start: int, stop: int) -> NDArray[np.float64]:
        """Rows ``start..stop-1``, shape (stop - start, width)."""
        if start < 0 or stop < start:
            raise ValueError(f"bad row range {start}..{stop}")
        if stop == start:
            return np.empty((0, self._width))
        b0, b1 = start // BLOCK_ROWS, (stop - 1) // BLOCK_ROWS
        if b0 == b1:
            off = b0 * BLOCK_ROWS
            return self._block(b0)[start - off:stop - off]
        parts = [self._block(b) for b in range(b0, b1 + 1)]
        whole = np.concatenate(parts)
        off = b0 * BLOCK_ROWS
        return whole[start - off:stop - off]

    def take(self, index: NDArray[np.int64]) -> NDArray[np.float64]:
        """Rows at arbitrary non-negative indices, shape (len(index), width)."""
        idx = np.asarray(index, dtype=np.int64)
        if idx.size == 0:
            return np.empty((0, self._width))
        lo, hi = int(idx.min()), int(idx.max()) + 1
        return self.rows(lo, hi)[idx - lo]
