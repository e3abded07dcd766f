"""Results of a simulated run: ground truth in columns (``TruthBlock``) and ``SimRun``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.samples import Truth
from backend.sim.courses import Course
from backend.sim.physics import DT_S
from backend.sim.terrains import TERRAINS
from pipeline.frames import FrameBlock


@dataclass(frozen=True, slots=True)
class TruthBlock:
    """Ground truth for n frames, in columns.

    Attributes
    ----------
    t_ns : ndarray of int64, shape (n,)
    terrain_code : ndarray of int8, shape (n,)
        Index into ``terrain_names`` (= ``TERRAINS``).
    x_m : ndarray, shape (n,)
        Distance travelled along the course (m).
    y_m, yaw_rad, speed_mps, depth_m, heave_m : ndarray, shape (n,)
        Lateral offset (m), heading (rad; pi on the way back), ground speed (m/s), water
        depth at the robot (m, 0 on land) and wave heave of the body (m).
    gait : ndarray of str, shape (n,)
        Gait name walked at each frame (``"halt"`` while the legs are stopped).
    """

    t_ns: NDArray[np.int64]
    terrain_code: NDArray[np.int8]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    speed_mps: NDArray[np.float64]
    depth_m: NDArray[np.float64]
    heave_m: NDArray[np.float64]
    gait: NDArray[np.str_]
    terrain_names: tuple[str, ...] = TERRAINS

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def terrain(self) -> NDArray[np.str_]:
        """Terrain name per frame, shape (n,)."""
        return np.asarray(self.terrain_names)[self.terrain_code]

    def truth(self, i: int) -> Truth:
        """Frame ``i``'s truth as the source protocol's ``Truth``."""
        return Truth(
            t_ns=int(self.t_ns[i]), terrain=self.terrain_names[int(self.terrain_code[i])],
            x_m=float(self.x_m[i]), y_m=float(self.y_m[i]), yaw_rad=float(self.yaw_rad[i]),
            speed_mps=float(self.speed_mps[i]), depth_m=float(self.depth_m[i]),
            heave_m=float(self.heave_m[i]),
        )

    def slice(self, start: int, stop: int) -> TruthBlock:
        return _truth_map(lambda f: getattr(self, f)[start:stop])

    @staticmethod
    def concat(blocks: Sequence[TruthBlock]) -> TruthBlock:
        return _truth_map(lambda f: np.concatenate([getattr(b, f) for b in blocks]))


def _truth_map(col: Callable[[str], NDArray[Any]]) -> TruthBlock:
    """A TruthBlock whose every column is ``col(name)``."""
    return TruthBlock(t_ns=col("t_ns"), terrain_code=col("terrain_code"), x_m=col("x_m"),
                      y_m=col("y_m"), yaw_rad=col("yaw_rad"), speed_mps=col("speed_mps"),
                      depth_m=col("depth_m"), heave_m=col("heave_m"), gait=col("gait"))


_TRUTH_COLS = ("t_ns", "terrain_code", "x_m", "y_m", "yaw_rad", "speed_mps", "depth_m",
               "heave_m", "gait")


@dataclass(frozen=True, slots=True)
class SimRun:
    """A finished simulated run: frames, truth and the run's settings."""

    frames: FrameBlock
    truth: TruthBlock
    course: Course
    seed: int
    leg_type: str

    @property
    def duration_s(self) -> float:
        """Time from the first frame to the last (s)."""
        n = len(self.frames)
        return (n - 1) * DT_S if n > 1 else 0.0

    @property
    def distance_m(self) -> float:
        """Distance travelled by the last frame (m)."""
        return float(self.truth.x_m[-1]) if len(self.truth) else 0.0

    @property
    def energy_j(self) -> float:
        """Battery energy drawn over the run (J): sum of V * I * dt."""
        return float(np.sum(self.frames.battery_v * self.frames.battery_a) * DT_S)
