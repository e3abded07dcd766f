"""Sensor frames: what the robot's proprioception delivers, one frame per sample (50 Hz).

``SensorFrame`` is one sample; ``FrameBlock`` is many in columns (for batch simulation,
replay and training), and iterating it gives frames. Times are integer nanoseconds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

SENSOR_RATE_HZ = 50.0
FRAME_PERIOD_NS = 20_000_000


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One proprioceptive sample.

    Attributes
    ----------
    t_ns : int
        Sample time, integer nanoseconds.
    leg_angle_rad : ndarray, shape (6,)
        Encoder angles, wrapped to [-pi, pi), leg order of facts.json.
    motor_current_a : ndarray, shape (6,)
        Leg motor currents in A (signed: negative while the motor brakes).
    accel_mps2 : ndarray, shape (3,)
        Body-frame accelerometer x (forward), y (left), z (up), m/s^2, gravity included.
    gyro_radps : ndarray, shape (3,)
        Body-frame rate gyros (roll, pitch, yaw rate), rad/s.
    battery_v, battery_a : float
        Battery voltage (V) and current (A); power is their product.
    """

    t_ns: int
    leg_angle_rad: NDArray[np.float64]
    motor_current_a: NDArray[np.float64]
    accel_mps2: NDArray[np.float64]
    gyro_radps: NDArray[np.float64]
    battery_v: float
    battery_a: float


@dataclass(frozen=True, slots=True)
class FrameBlock:
    """Frames in columns: n samples of every sensor.

    Attributes
    ----------
    t_ns : ndarray of int64, shape (n,)
    leg_angle_rad, motor_current_a : ndarray, shape (n, 6)
    accel_mps2, gyro_radps : ndarray, shape (n, 3)
    battery_v, battery_a : ndarray, shape (n,)
    """

    t_ns: NDArray[np.int64]
    leg_angle_rad: NDArray[np.float64]
    motor_current_a: NDArray[np.float64]
    accel_mps2: NDArray[np.float64]
    gyro_radps: NDArray[np.float64]
    battery_v: NDArray[np.float64]
    battery_a: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def frame(self, i: int) -> SensorFrame:
        return SensorFrame(
            t_ns=int(self.t_ns[i]),
            leg_angle_rad=self.leg_angle_rad[i],
            motor_current_a=self.motor_current_a[i],
            accel_mps2=self.accel_mps2[i],
            gyro_radps=self.gyro_radps[i],
            battery_v=float(self.battery_v[i]),
            battery_a=float(self.battery_a[i]),
        )

    def __iter__(self) -> Iterator[SensorFrame]:
        for i in range(len(self)):
            yield self.frame(i)

    def slice(self, start: int, stop: int) -> FrameBlock:
        return _block_map(lambda name: getattr(self, name)[start:stop])

    @staticmethod
    def concat(blocks: list[FrameBlock]) -> FrameBlock:
        return _block_map(lambda name: np.concatenate([getattr(b, name) for b in blocks]))

    @staticmethod
    def from_frames(frames: list[SensorFrame]) -> FrameBlock:
        return FrameBlock(
            t_ns=np.array([f.t_ns for f in frames], dtype=np.int64),
            leg_angle_rad=np.array([f.leg_angle_rad for f in frames], dtype=np.float64),
            motor_current_a=np.array([f.motor_current_a for f in frames], dtype=np.float64),
            accel_mps2=np.array([f.accel_mps2 for f in frames], dtype=np.float64),
            gyro_radps=np.array([f.gyro_radps for f in frames], dtype=np.float64),
            battery_v=np.array([f.battery_v for f in frames], dtype=np.float64),
            battery_a=np.array([f.battery_a for f in frames], dtype=np.float64),
        )


def _block_map(column: Callable[[str], NDArray[Any]]) -> FrameBlock:
    """A FrameBlock whose every column is ``column(name)``."""
    return FrameBlock(**{f.name: column(f.name) for f in fields(FrameBlock)})
