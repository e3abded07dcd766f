"""Courses: the ground the simulated robot walks, as a sequence of terrain patches.

The robot's path is modelled as distance along the course: ``x_m`` is the distance travelled
and ``terrain_at(x_m)`` is the patch under the robot. A course that comes back the way it
went (``beach``: out into the water and back; ``surf-drill``: the short surf entry and exit
drill) marks where it turns (``turn_at_m``); after the
turn the robot's yaw is flipped by pi. Past the last patch the last terrain continues, unless
the course loops (``loop``: ``surf-drill``): then the distance wraps round the course length,
and a course that came back to its start walks it again, lap after lap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.sim.targets import FC_HZ, GROUND_SPEED_MPS
from backend.sim.terrains import TERRAINS, get_terrain

COURSES: tuple[str, ...] = ("thesis-trials", "beach", "patchwork", "surf-drill")
TRIAL_LENGTH_M = 20.0  # the thesis's flag-post runs (sec. 3.3)
# Metres per leg cycle for terrains without a thesis speed table (patchwork lengths).
STRIDE_M_PER_CYCLE = 0.38
PATCH_FC_HZ = 1.332  # default fc for turning a patch length in leg cycles into metres
# The surf drill's way out (it comes back the same way, then loops).
SURF_DRILL_OUT: tuple[tuple[str, float], ...] = (
    ("dry_sand", 3.0), ("wet_sand", 5.0), ("surf", 10.0), ("water", 10.0))


def stride_m_per_cycle(terrain: str, fc_hz: float = PATCH_FC_HZ) -> float:
    """Distance (m) the robot covers per leg cycle on ``terrain`` at ``fc_hz``.

    From the thesis's calibrated ground speeds (speed / fc, facts.json) for its four
    terrains; ``STRIDE_M_PER_CYCLE`` for the others.
    """

    if terrain not in GROUND_SPEED_MPS:
        get_terrain(terrain)
        return STRIDE_M_PER_CYCLE
    return float(np.interp(fc_hz, FC_HZ, GROUND_SPEED_MPS[terrain])) / fc_hz


@dataclass(frozen=True, slots=True)
class Course:
    """A course of terrain patches.

    Parameters
    ----------
    name : str
    patches : tuple of (str, float)
        ``(terrain, length_m)`` in the order the robot meets them; lengths > 0.
    turn_at_m : float or None
        Distance (m) at which the robot turns round and walks back (yaw + pi); None = never.
    loop : bool
        Start again at the end: every query takes the distance modulo ``length_m``.
    """

    name: str
    patches: tuple[tuple[str, float], ...]
    turn_at_m: float | None = None
    loop: bool = False
    _ends: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _codes: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Course.name must be a non-empty string, got {self.name!r}")
        patches = tuple(tuple(p) for p in self.patches)
        if not patches:
            raise ValueError("Course.patches must hold at least one (terrain, length_m) patch")
        ends: list[float] = []
        codes: list[int] = []
        clean: list[tuple[str, float]] = []
        total = 0.0
        for i, p in enumerate(patches):
            if len(p) != 2:
                raise ValueError(f"Course.patches[{i}] must be (terrain, length_m), got {p!r}")
            terrain, length = p
            if terrain not in TERRAINS:
                raise ValueError(
                    f"Course.patches[{i}].terrain: unknown terrain {terrain!r}; "
                    f"valid terrains: {list(TERRAINS)}"
                )
            if isinstance(length, bool) or not isinstance(length, (int, float)):
                raise ValueError(
                    f"Course.patches[{i}].length_m must be a number > 0, got {length!r}")
            if not math.isfinite(length) or length <= 0:
                raise ValueError(
                    f"Course.patches[{i}].length_m must be a finite number > 0, got {length!r}")
            total += float(length)
            clean.append((str(terrain), float(length)))
            ends.append(total)
            codes.append(get_terrain(terrain).code)
        if self.turn_at_m is not None and (
            not isinstance(self.turn_at_m, (int, float)) or not math.isfinite(self.turn_at_m)
            or not 0 < self.turn_at_m <= total
        ):
            raise ValueError(
                f"Course.turn_at_m must be None or within (0, {total}] m, got {self.turn_at_m!r}")
        object.__setattr__(self, "patches", tuple(clean))
        object.__setattr__(self, "_ends", tuple(ends))
        object.__setattr__(self, "_codes", tuple(codes))

    @property
    def length_m(self) -> float:
        """Total length of all patches (m)."""
        return self._ends[-1]

    def _lap(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """Distance into the current lap (m): ``x_m`` itself unless the course loops."""
        x = np.asarray(x_m, dtype=np.float64)
        return np.mod(x, self.length_m) if self.loop else x

    def patch_index(self, x_m: ArrayLike) -> NDArray[np.intp]:
        """Patch index under distance ``x_m`` (m); past the end the last patch continues
        (or, on a looping course, the first one comes again)."""
        x = self._lap(x_m)
        idx = np.searchsorted(np.asarray(self._ends), x, side="right")
        return np.minimum(idx, len(self._ends) - 1)

    def terrain_code_at(self, x_m: ArrayLike) -> NDArray[np.int64]:
        """Terrain codes (index into ``TERRAINS``) at distances ``x_m``, same shape."""
        return np.asarray(self._codes, dtype=np.int64)[self.patch_index(x_m)]

    def terrain_at(self, x_m: float) -> str:
        """Name of the terrain at distance ``x_m`` (m) travelled along the course."""
        if not math.isfinite(x_m) or x_m < 0:
            raise ValueError(f"x_m must be a finite distance >= 0, got {x_m!r}")
        return self.patches[int(self.patch_index(x_m))][0]

    def next_boundary_m(self, x_m: float) -> float:
        """Distance (m) where the patch under ``x_m`` ends (inf on the last patch)."""
        i = int(self.patch_index(x_m))
        if self.loop:
            lap_start = float(x_m) - float(self._lap(x_m))
            return lap_start + self._ends[i]
        return math.inf if i == len(self._ends) - 1 else self._ends[i]

    def yaw_at(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """Heading (rad): 0 on the way out, pi after ``turn_at_m``."""
        x = self._lap(x_m)
        if self.turn_at_m is None:
            return np.zeros_like(x)
        return np.where(x >= self.turn_at_m, math.pi, 0.0)

    def position_at(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """World position (m) along the course axis: folds back after the turn."""
        x = self._lap(x_m)
        if self.turn_at_m is None:
            return np.array(x, copy=True)
        return np.where(x >= self.turn_at_m, 2 * self.turn_at_m - x, x)

    @staticmethod
    def single(terrain: str, length_m: float = TRIAL_LENGTH_M) -> Course:
        """One terrain alone (a thesis flag-post trial)."""
        return Course(name=f"single-{terrain}", patches=((terrain, length_m),))


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def get_course(
    name: str,
    *,
    seed: int = 0,
    transition_cycles: float | None = None,
    terrain: str | None = None,
    terrains: tuple[str, ...] | None = None,
    n_patches: int = 20,
    length_m: float = TRIAL_LENGTH_M,
    fc_hz: float = PATCH_FC_HZ,
) -> Course:
    """A built-in course.

    Parameters
    ----------
    name : {"thesis-trials", "beach", "patchwork", "surf-drill"}
        ``thesis-trials``: each of the four thesis terrains for ``length_m`` (default 20 m),
        one after the other, or only ``terrain`` if given. ``beach``: concrete, grass, dry
        sand, wet sand, surf, water, and back. ``patchwork``: ``n_patches`` random patches
        of ``terrains`` (default the thesis four), each ``transition_cycles`` leg cycles long
        (default 20; the distance per cycle of each terrain at ``fc_hz``, see
        ``stride_m_per_cycle``), no terrain twice in a row, drawn with ``seed``.
        ``surf-drill``: practice for surf entry and exit — dry sand 3 m, wet sand 5 m, surf
        10 m, water 10 m, turn, water 10 m, surf 10 m, wet sand 5 m, dry sand 3 m (56 m,
        back where it started), and round again (it loops): the surf is reached after
        12.5 s (gait D) to 19 s (gait A) of walking, where ``beach`` has ~40 s of land.
    seed : int
        Seed of the patchwork draw (other courses ignore it).
    transition_cycles : float, optional
        Patch length in leg cycles (patchwork; the thesis's transition step length Ts).

    Raises
    ------
    ValueError
        Unknown course or terrain names, non-positive lengths or counts.
    """
    if name == "thesis-trials":
        length = _positive("length_m", length_m)
        if terrain is not None:
            get_terrain(terrain)
            return Course(name="thesis-trials", patches=((terrain, length),))
        return Course(name="thesis-trials",
                      patches=tuple((t, length) for t in ("concrete", "grass", "dry_sand",
                                                          "wet_sand")))
    if name == "beach":
        # The robot turns half-way through the 12 m of water, so the way back retraces the
        # ground of the way out (turning at the far end would put the return surf over water).
        out: tuple[tuple[str, float], ...] = (
            ("concrete", 8.0), ("grass", 8.0), ("dry_sand", 8.0), ("wet_sand", 6.0),
            ("surf", 6.0), ("water", 6.0))
        return Course(name="beach", patches=out + tuple(reversed(out)),
                      turn_at_m=sum(ln for _, ln in out))
    if name == "surf-drill":
        # From the beach (a stretch of walking first, so the surf comes after the console is
        # up and the operator ready) out through the surf into the water and back over the
        # same ground (the turn is half-way through the water), then again: one surf entry
        # and one exit per lap, lap after lap, to practise.
        out = SURF_DRILL_OUT
        return Course(name="surf-drill", patches=out + tuple(reversed(out)),
                      turn_at_m=sum(ln for _, ln in out), loop=True)
    if name == "patchwork":
        cycles = _positive("transition_cycles", 20.0 if transition_cycles is None
                           else transition_cycles)
        if isinstance(n_patches, bool) or not isinstance(n_patches, int) or n_patches < 1:
            raise ValueError(f"n_patches must be an integer >= 1, got {n_patches!r}")
        pool = tuple(terrains) if terrains is not None else ("concrete", "grass", "dry_sand",
                                                             "wet_sand")
        if len(pool) < 1:
            raise ValueError("terrains must name at least one terrain")
        for t in pool:
            get_terrain(t)
        rng = np.random.default_rng([int(seed), 0xC0]) if seed >= 0 else None
        if rng is None:
            raise ValueError(f"seed must be >= 0, got {seed!r}")
        seq: list[str] = []
        for _ in range(n_patches):
            choices = [t for t in pool if not seq or t != seq[-1]] or list(pool)
            seq.append(choices[int(rng.integers(len(choices)))])
        fc = _positive("fc_hz", fc_hz)
        return Course(name="patchwork",
                      patches=tuple((t, cycles * stride_m_per_cycle(t, fc)) for t in seq))
    raise ValueError(f"unknown course {name!r}; valid courses: {list(COURSES)}")
