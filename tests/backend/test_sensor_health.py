"""A sensor that goes NaN for good: warned about once, within one expected leg cycle, shown
as failed in the state, and said when it recovers (the pipeline alone would go silent)."""

from __future__ import annotations

import math

import numpy as np
from runtime_doubles import FakeEngine, FakeSource, ListSink
from runtime_doubles import wait as wait_for

from backend.core.settings import Settings
from backend.live.runtime import Runtime
from backend.live.sensor_health import SENSOR_NAMES, SensorHealth, cycle_ns
from pipeline.frames import FRAME_PERIOD_NS, SensorFrame
from pipeline.gaits import CATALOGUE


def frame(t_ns: int, *, current0: float = 0.5, accel: float = 9.81,
          battery_v: float = 24.0) -> SensorFrame:
    currents = np.full(6, 0.5)
    currents[0] = current0
    return SensorFrame(t_ns=t_ns, leg_angle_rad=np.zeros(6), motor_current_a=currents,
                       accel_mps2=np.array([0.0, 0.0, accel]), gyro_radps=np.zeros(3),
                       battery_v=battery_v, battery_a=1.0)


def test_names_cover_every_reading_of_a_frame() -> None:
    assert len(SENSOR_NAMES) == 20 and len(set(SENSOR_NAMES)) == 20
    assert SENSOR_NAMES[6] == "motor_current_a[left_front]"
    assert cycle_ns("A") == int(CATALOGUE["A"].period_s * 1e9)


def test_failed_once_after_one_cycle_and_recovered_when_finite_again() -> None:
    health, cycle = SensorHealth(), 100_000_000  # 0.1 s: 5 frames of 20 ms
    assert health.update(frame(0), cycle) == []
    changes = [health.update(frame(k * FRAME_PERIOD_NS, current0=math.nan), cycle)
               for k in range(1, 10)]
    # Bad from t = 20 ms; 100 ms later (t = 120 ms, the 6th frame) it has failed: once.
    assert [bool(c) for c in changes] == [False] * 5 + [True] + [False] * 3
    (failed,) = changes[5]
    assert failed.failed and failed.sensors == ("motor_current_a[left_front]",)
    assert failed.t_ns == 120_000_000 and failed.bad_s == 0.1 and failed.value == "nan"
    assert health.failed == ["motor_current_a[left_front]"]
    (back,) = health.update(frame(200_000_000), cycle)
    assert not back.failed and back.sensors == failed.sensors and back.bad_s == 0.18
    assert health.failed == []


def test_a_blip_shorter_than_a_cycle_says_nothing_and_sensors_failing_together_are_one_change(
        ) -> None:
    health, cycle = SensorHealth(), 100_000_000
    out = [health.update(frame(t, current0=math.nan), cycle) for t in (0, 20_000_000)]
    out.append(health.update(frame(40_000_000), cycle))
    assert out == [[], [], []] and health.failed == []
    out = [health.update(frame(t, accel=math.inf, battery_v=math.nan), cycle)
           for t in range(100_000_000, 220_000_000, 20_000_000)]
    (change,) = out[-1]
    assert change.sensors == ("accel_mps2[z]", "battery_v") and change.value == "inf"


def test_runtime_warns_within_one_cycle_marks_the_sensor_failed_and_says_when_it_recovers(
        ) -> None:
    settings = Settings(viser=False, rerun=False, record=False, stall_timeout_s=5.0,
                        state_rate_hz=50.0)
    source, sink = FakeSource(gait="A"), ListSink()
    rt = Runtime(settings, source, engine=FakeEngine(), token="t", source_name="fake",
                 sinks=(sink,))

    def events(kind: str) -> list[object]:
        return [m for m in sink.of("/operator/event") if m.kind == kind]

    with rt:
        wait_for(lambda: rt.frames > 10)
        source.nan = ("motor_current_a", 0)
        (failed,) = wait_for(lambda: events("sensor_failed"))
        assert failed.severity == "warning"  # type: ignore[attr-defined]
        assert "motor_current_a[left_front]" in failed.message  # type: ignore[attr-defined]
        assert failed.details["sensors"] == ["motor_current_a[left_front]"]  # type: ignore[attr-defined]
        # Warned at the first frame a whole expected cycle of gait A after the first NaN.
        assert source.nan_since_t_ns is not None
        late_ns = failed.t_ns - source.nan_since_t_ns  # type: ignore[attr-defined]
        assert cycle_ns("A") <= late_ns < cycle_ns("A") + FRAME_PERIOD_NS
        assert rt.state().failed_sensors == ["motor_current_a[left_front]"]
        wait_for(lambda: sink.of("state")[-1].failed_sensors == ["motor_current_a[left_front]"])
        frames = rt.frames
        wait_for(lambda: rt.frames > frames + 2 * 33)  # two more cycles of NaN: still one
        assert len(events("sensor_failed")) == 1
        source.nan = None
        (back,) = wait_for(lambda: events("sensor_recovered"))
        assert back.severity == "info"  # type: ignore[attr-defined]
        wait_for(lambda: sink.of("state")[-1].failed_sensors == [])


def test_opposite_infinities_are_caught_and_huge_finite_values_are_not_failures() -> None:
    cycle = 40_000_000
    health = SensorHealth()
    for t in range(0, 100_000_000, 20_000_000):  # sums to inf, but every value is finite
        assert health.update(frame(t, current0=1e308, accel=1e308), cycle) == []
    health = SensorHealth()
    out = [health.update(frame(t, current0=math.inf, accel=-math.inf), cycle)
           for t in range(0, 60_000_000, 20_000_000)]
    assert out[-1][0].sensors == ("motor_current_a[left_front]", "accel_mps2[z]")
