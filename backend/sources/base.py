"""The SensorSource protocol: where frames come from (simulator, replay, ROS 2 import).

A source is a context manager that yields ``Sample``s in time order and accepts gait commands
while it runs. Ground truth travels beside the frame (``truth`` is None for real or imported
data), never inside it, so the pipeline cannot peek.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from pipeline.frames import SensorFrame
from pipeline.gaits import Gait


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


class SourceError(Exception):
    """A source cannot deliver: bad file, bad parameters. The message says what to do."""


@runtime_checkable
class SensorSource(Protocol):
    """Iterates ``Sample``s in time order; ``command_gait`` applies from the next frame on."""

    def __enter__(self) -> SensorSource: ...

    def __exit__(self, *exc: object) -> None: ...

    def __iter__(self) -> Iterator[Sample]: ...

    def command_gait(self, gait: Gait) -> None: ...

    @property
    def gait(self) -> Gait: ...
