"""RunLedger: the per-frame sensors/truth/power messages and the energy and distance sums."""

from __future__ import annotations

import numpy as np
import pytest

from backend.core.samples import Truth
from backend.live.ledger import RunLedger
from pipeline.frames import SensorFrame


def frame(t_ns: int, *, v: float = 24.0, a: float = 2.0) -> SensorFrame:
    z6, z3 = np.zeros(6), np.zeros(3)
    return SensorFrame(t_ns=t_ns, leg_angle_rad=z6, motor_current_a=z6, accel_mps2=z3,
                       gyro_radps=z3, battery_v=v, battery_a=a)


def truth(t_ns: int, speed_mps: float) -> Truth:
    return Truth(t_ns=t_ns, terrain="grass", x_m=0.0, y_m=0.0, yaw_rad=0.0,
                 speed_mps=speed_mps, depth_m=0.0)


def test_energy_and_distance_by_hand() -> None:
    led = RunLedger()
    first = led.messages(frame(0), truth(0, 0.5), "B")
    assert [t for t, _ in first] == ["/robot/sensors", "/robot/truth", "/power"]
    assert led.energy_j == 0.0 and led.distance_m == 0.0  # no time has passed yet
    led.messages(frame(20_000_000), truth(20_000_000, -0.5), "B")  # 20 ms; speed sign ignored
    assert led.energy_j == pytest.approx(48.0 * 0.02)
    assert led.distance_m == pytest.approx(0.01)
    assert led.energy_per_metre_j is None  # under 0.1 m: not meaningful yet
    # A 3 s gap (pause, stall) counts as at most MAX_GAP_S = 0.5 s.
    (_, sensors), (_, power) = led.messages(frame(3_020_000_000, a=1.0), None, "B")
    assert sensors.gait == "B"  # type: ignore[attr-defined]
    assert led.energy_j == pytest.approx(0.96 + 24.0 * 0.5) and led.distance_m == 0.01
    assert power.energy_j == led.energy_j and power.power_w == 24.0  # type: ignore[attr-defined]


def test_a_gap_adds_no_time_and_reset_starts_over() -> None:
    led = RunLedger()
    led.messages(frame(0), truth(0, 1.0), "A")
    led.messages(frame(100_000_000), truth(100_000_000, 1.0), "A")
    assert led.distance_m == pytest.approx(0.1)
    led.gap()  # a seek: the next frame does not follow the last
    led.messages(frame(50_000_000_000), truth(50_000_000_000, 1.0), "A")
    assert led.distance_m == pytest.approx(0.1) and led.energy_j == pytest.approx(4.8)
    led.messages(frame(50_400_000_000), truth(50_400_000_000, 1.0), "A")
    assert led.distance_m == pytest.approx(0.5)
    assert led.energy_per_metre_j == pytest.approx((4.8 + 48 * 0.4) / 0.5)
    led.reset()
    assert led.energy_j == 0.0 and led.distance_m == 0.0 and led.energy_per_metre_j is None


def test_a_battery_dropout_adds_no_energy_and_does_not_spoil_the_sum() -> None:
    led = RunLedger()
    led.messages(frame(0), None, "B")
    led.messages(frame(20_000_000, v=float("nan")), None, "B")  # a NaN battery reading
    assert led.energy_j == 0.0
    led.messages(frame(40_000_000), None, "B")
    assert led.energy_j == pytest.approx(48.0 * 0.02)
