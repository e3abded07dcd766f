"""What every source yields: ``Sample`` (frame, ground truth, gait walked) and ``Truth``.

Ground truth travels beside the frame (``truth`` is None for real or imported data), never
inside it, so the pipeline cannot peek.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.frames import SensorFrame


@dataclass(frozen=True, slots=True)
class Truth:
    """Simulator ground truth at one frame: terrain, pose, speed and water depth."""

    t_ns: int
    terrain: str
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    depth_m: float
    heave_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Sample:
    """One step of a source: the frame, ground truth if known, and the gait being walked."""

    frame: SensorFrame
    truth: Truth | None
    gait: str
