"""Operator control that is safe to hand to a field team: token, lease, override, halt, audit.

Anyone who can reach the console may watch; every command needs the operator token and (all
but halt) the control lease. Every command — accepted or refused, with who, when, what,
from -> to, reason and why it was refused — becomes an ``OperatorCommandMsg`` audit event that
the runtime records and sends to every console (``Plant.audit``).

``Control`` is the state machine; it acts on the robot only through a ``Plant`` (the runtime,
or a test double)::

    REST ──execute(command, token, lease id, action)──▶ Control ──apply_gait/halt/resume──▶ Plant
                                                           │ audit(OperatorCommandMsg)
    runtime thread ──tick() / on_wave_trough() / auto_decision()──▶ (expiries, armed switch)

Control modes: ``auto`` (the pipeline's gait decisions are applied), ``override`` (the
operator's gait; optionally expiring back to auto), ``halted`` (legs stopped; only resume
leaves it). Expiries run on a monotonic clock; times shown to the console are wall-clock ns.
All methods are thread-safe (one re-entrant lock); a Plant call never calls back into Control.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from backend.core.schemas import LeaseInfo, OperatorCommandMsg
from pipeline.config import DEFAULT_GAIT_MAP
from pipeline.gaits import CATALOGUE, Gait

WATER_TERRAINS = frozenset({"surf", "water"})
MODES = ("walk", "swim")
SWIM_GAIT = "swim"
# Walking out of the surf lands on wet sand: its Table 5-1 gait unless the estimate says else.
SURF_EXIT_GAIT = "D"
MAX_OVERRIDE_S = 3600.0


class Plant(Protocol):
    """What control acts on (the runtime)."""

    def now_ns(self) -> int: ...

    def current_gait(self) -> str: ...

    def terrain_estimate(self) -> str | None: ...

    def auto_gait(self) -> str | None: ...

    def apply_gait(self, gait: Gait) -> None: ...

    def apply_halt(self) -> None: ...

    def apply_resume(self) -> None: ...

    def audit(self, msg: OperatorCommandMsg) -> None: ...

    def notify(self, kind: str, severity: str, message: str, details: dict[str, Any]) -> None: ...


class Refused(Exception):
    """An action refuses a command: HTTP ``status``, a message that says what to do."""

    def __init__(self, status: int, message: str, **extra: Any) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.extra = extra


class CommandRefused(Refused):
    """A refused command after it was audited; ``audit`` is its OperatorCommandMsg."""

    def __init__(self, refused: Refused, audit: OperatorCommandMsg) -> None:
        super().__init__(refused.status, refused.message, **refused.extra)
        self.audit = audit


@dataclass
class Lease:
    lease_id: str
    holder: str
    since_wall_ns: int
    last_seen_ns: int  # monotonic


@dataclass(frozen=True)
class ArmedSwitch:
    mode: str
    gait: str
    operator: str
    reason: str


def _check_gait(name: Any) -> Gait:
    if not isinstance(name, str) or name not in CATALOGUE:
        raise Refused(422, f"unknown gait {name!r}; valid gaits: {sorted(CATALOGUE)}",
                      field="gait", valid=sorted(CATALOGUE))
    return CATALOGUE[name]


def _check_mode(mode: Any) -> str:
    if mode not in MODES:
        raise Refused(422, f"unknown mode {mode!r}; valid modes: {list(MODES)}",
                      field="mode", valid=list(MODES))
    return str(mode)


class Control:
    """Token, lease and control-mode state machine with an audit trail.

    Parameters
    ----------
    plant : Plant
        What commands act on.
    token : str
        The operator token (``Authorization: Bearer <token>``).
    lease_timeout_s : float
        A lease whose holder sent nothing for this long expires.
    clock : callable () -> int
        Monotonic nanoseconds (injectable for tests).
    """

    def __init__(self, plant: Plant, *, token: str, lease_timeout_s: float = 10.0,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.plant = plant
        self.token = token
        self.lease_timeout_ns = int(lease_timeout_s * 1e9)
        self._clock = clock
        self._lock = threading.RLock()
        self.control = "auto"
        self._before_halt = "auto"
        self.override_gait: str | None = None
        self._override_expires: int | None = None
        self.lease: Lease | None = None
        self.armed: ArmedSwitch | None = None
        self.audit_log: list[OperatorCommandMsg] = []
        self._seq = 0

    @property
    def lock(self) -> threading.RLock:
        """The re-entrant lock every command holds (the runtime publishes state under it)."""
        return self._lock

    # -- time ---------------------------------------------------------------------------------

    def _wall_at(self, mono_ns: int) -> int:
        return time.time_ns() + (mono_ns - self._clock())

    def override_remaining_s(self) -> float | None:
        with self._lock:
            if self.control != "override" or self._override_expires is None:
                return None
            return max(0.0, (self._override_expires - self._clock()) / 1e9)

    def override_expires_wall_ns(self) -> int | None:
        with self._lock:
            if self.control != "override" or self._override_expires is None:
                return None
            return self._wall_at(self._override_expires)

    def lease_info(self) -> LeaseInfo | None:
        with self._lock:
            lease = self._live_lease()
            if lease is None:
                return None
            return LeaseInfo(holder=lease.holder, lease_id_hint=lease.lease_id[:4],
                             since_ns=lease.since_wall_ns,
                             expires_ns=self._wall_at(lease.last_seen_ns + self.lease_timeout_ns))

    def describe(self) -> str:
        """The control state as audit text, e.g. ``auto:A``, ``override:swim``, ``halted``."""
        if self.control == "halted":
            return "halted"
        return f"{self.control}:{self.plant.current_gait()}"

    # -- auth and lease -----------------------------------------------------------------------

    def check_token(self, token: str | None) -> bool:
        return token is not None and secrets.compare_digest(token.encode(), self.token.encode())

    def _live_lease(self) -> Lease | None:
        lease = self.lease
        if lease is not None and self._clock() - lease.last_seen_ns > self.lease_timeout_ns:
            return None
        return lease

    def operator_for(self, lease_id: str | None, hint: str | None = None) -> str:
        """Who sent a command: the lease holder if the lease id is valid, else ``hint``."""
        with self._lock:
            lease = self._live_lease()
            if lease is not None and lease_id is not None and lease_id == lease.lease_id:
                return lease.holder
            return (hint or "").strip()[:64] or "anonymous"

    def _check_lease(self, lease_id: str | None) -> Lease:
        lease = self._live_lease()
        if lease is None:
            raise Refused(409, "no operator holds the control lease; take it first with "
                          "POST /api/v1/control/lease and send its id as X-Lease-Id",
                          holder=None)
        if lease_id != lease.lease_id:
            expires_s = (lease.last_seen_ns + self.lease_timeout_ns - self._clock()) / 1e9
            raise Refused(409, f"the control lease is held by {lease.holder!r} (expires in "
                          f"{max(expires_s, 0):.1f} s unless renewed); send its X-Lease-Id, "
                          "or take it with force and a reason", holder=lease.holder)
        return lease

    # -- the one entry point for commands -----------------------------------------------------

    def execute(self, command: str, action: Callable[[], Any] | None = None, *,
                token: str | None, lease_id: str | None, operator: str | None = None,
                args: dict[str, Any] | None = None, reason: str = "",
                needs_lease: bool = True, quiet: bool = False) -> tuple[OperatorCommandMsg, Any]:
        """Authorize, run ``action`` and audit the result.

        Returns (audit message, the action's result). Raises ``CommandRefused`` (already
        audited) when the token or lease is wrong or the action raises ``Refused``; then the
        action changed nothing. ``quiet``: an accepted command that changes nothing (a lease
        heartbeat) is not sent to the audit trail; a refused one always is.
        """
        with self._lock:
            who = self.operator_for(lease_id, operator)
            before = self.describe()
            try:
                if not self.check_token(token):
                    raise Refused(401, "missing or invalid operator token: send "
                                  "'Authorization: Bearer <token>' (printed by gaitwise serve)")
                lease = self._check_lease(lease_id) if needs_lease else None
                result = action() if action is not None else None
                if lease is not None:
                    lease.last_seen_ns = self._clock()  # any command renews the lease
            except Refused as exc:
                msg = self._audit(command, who, args, reason, before, before, False, exc.message,
                                  exc.status)
                raise CommandRefused(exc, msg) from None
            msg = self._audit(command, who, args, reason, before, self.describe(), True, None, 200,
                              emit=not quiet)
            return msg, result

    def refuse(self, command: str, status: int, message: str, *, token: str | None = None,
               lease_id: str | None = None, operator: str | None = None,
               args: dict[str, Any] | None = None) -> OperatorCommandMsg:
        """Audit a command refused before it reached ``execute`` (e.g. malformed JSON)."""
        with self._lock:
            if status != 401 and not self.check_token(token):
                status, message = 401, "missing or invalid operator token"
            state = self.describe()
            return self._audit(command, self.operator_for(lease_id, operator), args, "", state,
                               state, False, message, status)

    def _audit(self, command: str, who: str, args: dict[str, Any] | None, reason: str,
               before: str, after: str, accepted: bool, refusal: str | None,
               status: int, *, emit: bool = True) -> OperatorCommandMsg:
        self._seq += 1
        msg = OperatorCommandMsg(
            t_ns=self.plant.now_ns(), command_id=f"c{self._seq:06d}-{secrets.token_hex(3)}",
            operator=who, command=command, args=dict(args or {}), reason=reason,
            from_state=before, to_state=after, accepted=accepted, refusal=refusal,
            http_status=status)
        if emit:
            self.audit_log.append(msg)
            del self.audit_log[:-1000]  # bounded: the recording keeps them all
            self.plant.audit(msg)
        return msg

    # -- actions (called inside execute) -------------------------------------------------------

    def take_lease(self, operator: str, *, lease_id: str | None, force: bool,
                   reason: str) -> Lease:
        """Grant, renew or (with force and a reason) take the lease."""
        name = operator.strip()
        if not name:
            raise Refused(422, "operator must be a non-empty name", field="operator")
        lease = self._live_lease()
        now = self._clock()
        if lease is not None and lease_id == lease.lease_id:
            lease.last_seen_ns = now
            return lease
        if lease is not None and not force:
            raise Refused(409, f"the control lease is held by {lease.holder!r}; take it with "
                          "force=true and a reason", holder=lease.holder)
        if lease is not None and not reason.strip():
            raise Refused(422, "taking the lease from another operator needs a reason",
                          field="reason")
        previous = lease.holder if lease is not None else None
        self.lease = Lease(secrets.token_urlsafe(12), name, time.time_ns(), now)
        if previous is not None:
            self.plant.notify("lease_taken", "warning",
                              f"{name} took the control lease from {previous}: {reason}",
                              {"from": previous, "to": name, "reason": reason})
        return self.lease

    def release_lease(self) -> None:
        self.lease = None

    def override(self, gait_name: Any, *, expires_s: float | None, confirm: bool) -> None:
        gait = _check_gait(gait_name)
        if expires_s is not None and not 0 < expires_s <= MAX_OVERRIDE_S:
            raise Refused(422, f"expires_s must be in (0, {MAX_OVERRIDE_S:.0f}] s, got "
                          f"{expires_s}", field="expires_s")
        self._not_halted()
        self._check_mode_change(gait.mode, confirm)
        self.control = "override"
        self.override_gait = gait.name
        self._override_expires = (None if expires_s is None
                                  else self._clock() + int(expires_s * 1e9))
        self.armed = None
        if gait.name != self.plant.current_gait():
            self.plant.apply_gait(gait)

    def to_auto(self) -> None:
        self._not_halted()
        self._back_to_auto()

    def _back_to_auto(self) -> None:
        self.control = "auto"
        self.override_gait = None
        self._override_expires = None
        name = self.plant.auto_gait()
        if name is not None and name in CATALOGUE and name != self.plant.current_gait():
            self.plant.apply_gait(CATALOGUE[name])

    def mode_target(self, mode: Any, gait_name: Any = None) -> Gait:
        """The gait a mode switch goes to: ``gait_name``, else swim / the estimate's gait."""
        mode = _check_mode(mode)
        if gait_name is not None:
            gait = _check_gait(gait_name)
            if gait.mode != mode:
                raise Refused(422, f"gait {gait.name!r} is a {gait.mode} gait, not {mode}",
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
        self._not_halted()
        self._check_mode_change(target.mode, confirm)
        self.control = "override"
        self.override_gait = target.name
        self._override_expires = None
        self.armed = None
        if target.name != self.plant.current_gait():
            self.plant.apply_gait(target)

    def arm_wave_switch(self, mode: Any, *, gait: Any = None, confirm: bool, operator: str,
                        reason: str) -> ArmedSwitch:
        """Arm a mode switch for the next wave trough (``on_wave_trough`` fires it)."""
        target = self.mode_target(mode, gait)
        self._not_halted()
        self._check_mode_change(target.mode, confirm)
        self.armed = ArmedSwitch(target.mode, target.name, operator, reason)
        return self.armed

    def disarm(self) -> None:
        if self.armed is None:
            raise Refused(409, "no wave switch is armed")
        self.armed = None

    def halt(self) -> None:
        if self.control != "halted":
            self._before_halt = self.control
            self.control = "halted"
        self.armed = None
        self.plant.apply_halt()

    def resume(self) -> None:
        if self.control != "halted":
            raise Refused(409, f"not halted (control is {self.control}); nothing to resume")
        self.control = self._before_halt
        self.plant.apply_resume()
        if self.control == "auto":
            self._back_to_auto()

    def _not_halted(self) -> None:
        if self.control == "halted":
            raise Refused(409, "the robot is halted: resume first")

    def _check_mode_change(self, mode: str, confirm: bool) -> None:
        current = CATALOGUE.get(self.plant.current_gait())
        if current is None or current.mode == mode or confirm:
            return
        terrain = self.plant.terrain_estimate()
        if mode == "swim" and terrain not in WATER_TERRAINS:
            raise Refused(409, f"needs confirmation: switching to swim while the terrain "
                          f"estimate is {terrain or 'unknown'}, not surf or water; send "
                          "confirm=true", needs_confirmation=True, terrain=terrain)
        if mode == "walk" and terrain == "water":
            raise Refused(409, "needs confirmation: switching to walk while the terrain "
                          "estimate is deep water; send confirm=true",
                          needs_confirmation=True, terrain=terrain)

    # -- runtime side ---------------------------------------------------------------------------

    def tick(self) -> None:
        """Expire an override and a silent lease (the runtime calls this every frame)."""
        with self._lock:
            now = self._clock()
            if (self.control == "override" and self._override_expires is not None
                    and now >= self._override_expires):
                before = self.describe()
                gait = self.override_gait
                self._back_to_auto()
                self._audit("auto", "system", {"expired_override": gait}, "override expired",
                            before, self.describe(), True, None, 200)
            lease = self.lease
            if lease is not None and now - lease.last_seen_ns > self.lease_timeout_ns:
                self.lease = None
                self.plant.notify("lease_expired", "warning",
                                  f"the control lease of {lease.holder} expired (silent for "
                                  f"{self.lease_timeout_ns / 1e9:.1f} s)", {"holder": lease.holder})

    def on_wave_trough(self) -> bool:
        """Fire an armed switch at a wave trough; True if one fired."""
        with self._lock:
            armed = self.armed
            if armed is None or self.control == "halted":
                return False
            before = self.describe()
            self.armed = None
            self.control = "override"
            self.override_gait = armed.gait
            self._override_expires = None
            if armed.gait != self.plant.current_gait():
                self.plant.apply_gait(CATALOGUE[armed.gait])
            self._audit("mode", armed.operator, {"mode": armed.mode, "gait": armed.gait,
                                                 "armed": True},
                        armed.reason or "armed switch at the wave trough", before,
                        self.describe(), True, None, 200)
            return True

    def auto_decision(self, gait_name: str) -> bool:
        """Apply a pipeline gait decision if control is auto; True if applied."""
        with self._lock:
            if self.control != "auto" or gait_name not in CATALOGUE:
                return False
            if gait_name != self.plant.current_gait():
                self.plant.apply_gait(CATALOGUE[gait_name])
            return True
