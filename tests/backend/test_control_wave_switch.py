"""Bug 8c (issue 12): an armed wave switch on land says at once that no waves are detected,
and is disarmed with the reason when no trough came within ARM_TIMEOUT_S."""

from __future__ import annotations

from typing import Any

from test_control import FakeClock, FakePlant, cmd, lease

from backend.live.control import Control
from backend.live.modes import ARM_TIMEOUT_S


class LandPlant(FakePlant):
    def __init__(self, waves: bool) -> None:
        super().__init__()
        self.waves = waves
        self.terrain = "surf"
        self.order: list[str] = []

    def waves_detected(self) -> bool:
        return self.waves

    def audit(self, msg: Any) -> None:
        super().audit(msg)
        self.order.append(f"command:{msg.command}")

    def notify(self, kind: str, severity: str, message: str, details: dict[str, Any]) -> None:
        super().notify(kind, severity, message, details)
        self.order.append(f"event:{kind}")


def _arm(control: Control, lid: str) -> None:
    cmd(control, "arm_wave_switch", lambda: control.modes.arm_wave_switch(
        "swim", confirm=False, operator="alice", reason="next trough"), lid)


def test_arming_without_waves_says_so_at_once_after_the_command() -> None:
    plant, clock = LandPlant(waves=False), FakeClock()
    control = Control(plant, token="secret", clock=clock)
    lid = lease(control)
    _arm(control, lid)
    assert plant.order[-2:] == ["command:arm_wave_switch", "event:wave_switch_no_waves"]
    kind, message = plant.events[-1]
    assert "armed swim (swim), but no waves detected" in message
    assert f"{ARM_TIMEOUT_S:.0f} s" in message


def test_arming_with_waves_says_nothing_more() -> None:
    plant, clock = LandPlant(waves=True), FakeClock()
    control = Control(plant, token="secret", clock=clock)
    _arm(control, lease(control))
    assert [k for k, _ in plant.events] == []


def test_an_armed_switch_without_a_trough_is_disarmed_with_the_reason() -> None:
    plant, clock = LandPlant(waves=False), FakeClock()
    control = Control(plant, token="secret", lease_timeout_s=3600, clock=clock)
    _arm(control, lease(control))
    clock.advance(ARM_TIMEOUT_S - 1)
    control.tick()
    assert control.armed is not None
    clock.advance(1.5)
    control.tick()
    assert control.armed is None
    kind, message = plant.events[-1]
    assert kind == "wave_switch_expired"
    assert "disarmed: no wave trough within 60 s" in message and "no waves detected" in message
    assert control.on_wave_trough() is False and plant.gait == "A"
