"""Who chooses the gait: the pipeline (auto), the operator (override), or nobody (halted).

``GaitModes`` is the state machine behind the operator's gait commands; it acts on the robot
only through a ``Plant`` (the runtime, or a test double)::

    auto ──override / mode──▶ override ──auto / expiry──▶ auto
      │                          │
      └────────halt──────────────┴──▶ halted ──resume──▶ (the mode before the halt)

A wave-timed switch (surf entry / exit) is armed in auto or override and fires at the next
wave trough (``on_wave_trough``). Expiries run on a monotonic clock. Refusals are
``backend.core.errors.Refused`` with a code; nothing here knows about HTTP.

Not thread-safe on its own: ``Control`` calls it under its lock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from backend.core.errors import Refused
from pipeline.adapt import WATER_TERRAINS
from pipeline.config import DEFAULT_GAIT_MAP
from pipeline.gaits import CATALOGUE, Gait

MODES = ("walk", "swim")
SWIM_GAIT = "swim"
# Walking out of the surf lands on wet sand: its Table 5-1 gait unless the estimate says else.
SURF_EXIT_GAIT = "D"
MAX_OVERRIDE_S = 3600.0
# An armed wave switch that saw no trough for this long is disarmed, with the reason.
ARM_TIMEOUT_S = 60.0


class Plant(Protocol):
    """What control acts on (the runtime)."""

    def now_ns(self) -> int: ...

    def current_gait(self) -> str: ...

    def terrain_estimate(self) -> str | None: ...

    def auto_gait(self) -> str | None: ...

    def apply_gait(self, gait: Gait) -> None: ...

    def apply_halt(self) -> None: ...

    def apply_resume(self) -> None: ...

    def audit(self, msg: Any) -> None: ...

    def audit_refused(self, msg: Any) -> None: ...

    def notify(self, kind: str, severity: str, message: str, details: dict[str, Any]) -> None: ...


@dataclass(frozen=True)
class ArmedSwitch:
    mode: str
    gait: str
    operator: str
    reason: str
    expires_ns: int | None = None  # monotonic: disarmed then, with the reason


def waves_seen(plant: Any) -> bool | None:
    """Whether the plant's heave tracker has found waves lately (None: it cannot tell)."""
    probe = getattr(plant, "waves_detected", None)
    return bool(probe()) if callable(probe) else None


def check_gait(name: Any) -> Gait:
    if not isinstance(name, str) or name not in CATALOGUE:
        raise Refused("invalid", f"unknown gait {name!r}; valid gaits: {sorted(CATALOGUE)}",
                      field="gait", valid=sorted(CATALOGUE))
    return CATALOGUE[name]


def check_mode(mode: Any) -> str:
    if mode not in MODES:
        raise Refused("invalid", f"unknown mode {mode!r}; valid modes: {list(MODES)}",
                      field="mode", valid=list(MODES))
    return str(mode)


class GaitModes:
    """auto / override / halted, the override's expiry and the armed wave switch.

    Parameters
    ----------
    plant : Plant
        What the modes act on.
    clock : callable () -> int
        Monotonic nanoseconds (injectable for tests).
    """

    def __init__(self, plant: Plant, *, clock: Callable[[], int] = time.monotonic_ns,
                 link_check: Callable[[], str | None] | None = None) -> None:
        self.plant = plant
        self._clock = clock
        # Says why the robot link is down (None: up, or no link): gait commands are then
        # refused; HALT is always accepted.
        self._link_check = link_check
        self.control = "auto"
        self._before_halt = "auto"
        self.override_gait: str | None = None
        self.override_expires_ns: int | None = None  # monotonic
        self.armed: ArmedSwitch | None = None
        # Events a command gave rise to, told after its audit record (``Control.execute``).
        self.notices: list[tuple[str, str, str, dict[str, Any]]] = []

    def describe(self) -> str:
        """The control state as audit text, e.g. ``auto:A``, ``override:swim``, ``halted``."""
        if self.control == "halted":
            return "halted"
        return f"{self.control}:{self.plant.current_gait()}"

    def override_remaining_s(self) -> float | None:
        if self.control != "override" or self.override_expires_ns is None:
            return None
        return max(0.0, (self.override_expires_ns - self._clock()) / 1e9)

    # -- operator commands ------------------------------------------------------------------

    def override(self, gait_name: Any, *, expires_s: float | None, confirm: bool) -> None:
        gait = check_gait(gait_name)
        self._link_ok()
        if expires_s is not None and not 0 < expires_s <= MAX_OVERRIDE_S:
            raise Refused("invalid", f"expires_s must be in (0, {MAX_OVERRIDE_S:.0f}] s, got "
                          f"{expires_s}", field="expires_s")
        self._not_halted()
        self._check_mode_change(gait.mode, confirm)
        self._hold(gait, expires_ns=None if expires_s is None
                   else self._clock() + int(expires_s * 1e9))

    def to_auto(self) -> None:
        self._link_ok()
        self._not_halted()
        self._back_to_auto()

    def mode_target(self, mode: Any, gait_name: Any = None) -> Gait:
        """The gait a mode switch goes to: ``gait_name``, else swim / the estimate's gait."""
        mode = check_mode(mode)
        if gait_name is not None:
            gait = check_gait(gait_name)
            if gait.mode != mode:
                raise Refused("invalid", f"gait {gait.name!r} is a {gait.mode} gait, not {mode}",
                              field="gait", valid=sorted(n for n, g in CATALOGUE.items()
                                                         if g.mode == mode))
            return gait
        if mode == "swim":
            return CATALOGUE[SWIM_GAIT]
        # The pipeline's terrain -> gait map (Table 5-1 plus tile); a terrain it maps to
        # swimming (the estimate still says surf) or does not know lands on wet sand's gait.
        mapped = DEFAULT_GAIT_MAP.get(self.plant.terrain_estimate() or "")
        if mapped is None or CATALOGUE[mapped].mode != "walk":
            mapped = SURF_EXIT_GAIT
        return CATALOGUE[mapped]

    def switch_mode(self, mode: Any, *, gait: Any = None, confirm: bool) -> None:
        """Surf entry (walk -> swim) or exit (swim -> walk): an override without expiry."""
        target = self.mode_target(mode, gait)
        self._link_ok()
        self._not_halted()
        self._check_mode_change(target.mode, confirm)
        self._hold(target, expires_ns=None)

    def arm_wave_switch(self, mode: Any, *, gait: Any = None, confirm: bool, operator: str,
                        reason: str) -> ArmedSwitch:
        """Arm a mode switch for the next wave trough (``on_wave_trough`` fires it)."""
        target = self.mode_target(mode, gait)
        self._link_ok()
        self._not_halted()
        self._check_mode_change(target.mode, confirm)
        self.armed = ArmedSwitch(target.mode, target.name, operator, reason,
                                 expires_ns=self._clock() + int(ARM_TIMEOUT_S * 1e9))
        if waves_seen(self.plant) is False:  # said at once, after the command's own record
            self.notices.append(("wave_switch_no_waves", "warning",
                                 f"armed {target.mode} ({target.name}), but no waves detected: "
                                 "it fires at the next wave trough; with none within "
                                 f"{ARM_TIMEOUT_S:.0f} s it is disarmed",
                                 {"mode": target.mode, "gait": target.name,
                                  "timeout_s": ARM_TIMEOUT_S}))
        return self.armed

    def disarm(self) -> None:
        if self.armed is None:
            raise Refused("not_armed", "no wave switch is armed")
        self.armed = None

    def halt(self) -> None:
        if self.control != "halted":
            self._before_halt = self.control
            self.control = "halted"
        self.armed = None
        self.plant.apply_halt()

    def resume(self) -> None:
        if self.control != "halted":
            raise Refused("not_halted", f"not halted (control is {self.control}); nothing to "
                          "resume")
        self._link_ok()
        self.control = self._before_halt
        self.plant.apply_resume()
        if self.control == "auto":
            self._back_to_auto()

    # -- the runtime's side -----------------------------------------------------------------

    def expire_override(self) -> str | None:
        """Back to auto if the override's time is up; the gait that was held, else None."""
        if (self.control == "override" and self.override_expires_ns is not None
                and self._clock() >= self.override_expires_ns):
            gait = self.override_gait
            self._back_to_auto()
            return gait
        return None

    def expire_armed(self) -> ArmedSwitch | None:
        """Disarm a wave switch whose time is up; it, or None."""
        armed = self.armed
        if armed is None or armed.expires_ns is None or self._clock() < armed.expires_ns:
            return None
        self.armed = None
        return armed

    def fire_armed(self) -> ArmedSwitch | None:
        """At a wave trough: apply the armed switch; it, or None if nothing fired."""
        armed = self.armed
        if armed is None or self.control == "halted":
            return None
        self._hold(CATALOGUE[armed.gait], expires_ns=None)
        return armed

    def auto_decision(self, gait_name: str) -> bool:
        """Apply a pipeline gait decision if control is auto; True if applied."""
        if self.control != "auto" or gait_name not in CATALOGUE:
            return False
        if gait_name != self.plant.current_gait():
            self.plant.apply_gait(CATALOGUE[gait_name])
        return True

    # -- helpers ------------------------------------------------------------------------------

    def _hold(self, gait: Gait, *, expires_ns: int | None) -> None:
        """The operator holds ``gait`` (an override), cancelling any armed switch."""
        self.control = "override"
        self.override_gait = gait.name
        self.override_expires_ns = expires_ns
        self.armed = None
        if gait.name != self.plant.current_gait():
            self.plant.apply_gait(gait)

    def _back_to_auto(self) -> None:
        self.control = "auto"
        self.override_gait = None
        self.override_expires_ns = None
        name = self.plant.auto_gait()
        if name is not None and name in CATALOGUE and name != self.plant.current_gait():
            self.plant.apply_gait(CATALOGUE[name])

    def _link_ok(self) -> None:
        why = self._link_check() if self._link_check is not None else None
        if why:
            raise Refused("link_lost", f"{why}: gait commands are refused until the robot is "
                          "back; HALT is always accepted")

    def _not_halted(self) -> None:
        if self.control == "halted":
            raise Refused("halted", "the robot is halted: resume first")

    def _check_mode_change(self, mode: str, confirm: bool) -> None:
        current = CATALOGUE.get(self.plant.current_gait())
        if current is None or current.mode == mode or confirm:
            return
        terrain = self.plant.terrain_estimate()
        if mode == "swim" and terrain not in WATER_TERRAINS:
            raise Refused("needs_confirmation", f"needs confirmation: switching to swim while "
                          f"the terrain estimate is {terrain or 'unknown'}, not surf or water; "
                          "send confirm=true", needs_confirmation=True, terrain=terrain)
        if mode == "walk" and terrain == "water":
            raise Refused("needs_confirmation", "needs confirmation: switching to walk while "
                          "the terrain estimate is deep water; send confirm=true",
                          needs_confirmation=True, terrain=terrain)
