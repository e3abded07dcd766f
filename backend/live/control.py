"""Operator commands, safe to hand to a field team: authorize, act, audit.

Anyone who can reach the console may watch; every command needs the operator token and (all
but halt) the control lease (``backend/live/lease.py``). Every command — accepted or refused,
with who, when, what, from -> to, reason and why it was refused — becomes an
``OperatorCommandMsg`` audit record::

    REST ──execute(command, token, lease id, action)──▶ Control ──▶ GaitModes ──▶ Plant
                                                          │ audit(OperatorCommandMsg)
    runtime thread ──tick() / on_wave_trough() / auto_decision()──▶ (expiries, armed switch)

A command refused for a missing or wrong token is not the operator's: it is named
``unauthenticated`` (not by the name it sent), kept apart from the operator's log on
``/operator/refused`` (still recorded), and rate-limited (``RefusalThrottle``), so a flood of
them can neither push the real commands out of the log nor fill the disk.

Text a client sent (reason, names, arguments) is made safe before it is audited
(``backend.core.text.safe``): one unencodable character must never stop a recording.

All methods are thread-safe (one re-entrant lock); a Plant call never calls back into
Control.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from backend.core.errors import Refused
from backend.core.schemas import LeaseInfo, OperatorCommandMsg
from backend.core.text import safe, safe_args
from backend.live.lease import Lease, LeaseKeeper
from backend.live.modes import ARM_TIMEOUT_S, ArmedSwitch, GaitModes, Plant, waves_seen

UNAUTHENTICATED = "unauthenticated"
# Refusals checked before the token, so kept as they are for a caller without one.
BEFORE_TOKEN = frozenset({"cross_origin"})


class LinkPort(Protocol):
    """The robot link as the audit sees it (the runtime; absent without a link)."""

    def link_command_seq(self) -> int | None: ...

    def label_link_command(self, seq: int, command: str, command_id: str) -> None: ...


MAX_AWAITING = 200  # audit records waiting for a robot ack (older ones are forgotten)


class CommandRefused(Refused):
    """A refused command after it was audited; ``audit`` is its OperatorCommandMsg."""

    def __init__(self, refused: Refused, audit: OperatorCommandMsg) -> None:
        super().__init__(refused.code, refused.message, **refused.extra)
        self.audit = audit


class RefusalThrottle:
    """At most ``burst`` records, refilled at ``rate_per_s``; the rest are only counted.

    ``admit()`` says whether to write this one, and how many were suppressed since the last
    one written (so the record can say so).
    """

    def __init__(self, *, burst: int = 20, rate_per_s: float = 2.0,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.burst = burst
        self.rate_per_s = rate_per_s
        self._clock = clock
        self._tokens = float(burst)
        self._last = clock()
        self.total = 0
        self.suppressed = 0
        self._pending = 0

    def admit(self) -> tuple[bool, int]:
        now = self._clock()
        self._tokens = min(float(self.burst),
                           self._tokens + (now - self._last) / 1e9 * self.rate_per_s)
        self._last = now
        self.total += 1
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            pending, self._pending = self._pending, 0
            return True, pending
        self._pending += 1
        self.suppressed += 1
        return False, 0


class Control:
    """The one entry point for operator commands, with an audit trail.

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

    Attributes
    ----------
    leases : LeaseKeeper
        The token and the control lease.
    modes : GaitModes
        auto / override / halted, the override's expiry, the armed wave switch. Its command
        methods (``override``, ``switch_mode``, ``halt``...) are the actions ``execute`` runs.
    audit_log : list of OperatorCommandMsg
        The latest 1000 audited commands of authenticated callers.
    refusals : RefusalThrottle
        Counts of commands refused for the token (``total``, ``suppressed``).
    """

    def __init__(self, plant: Plant, *, token: str, lease_timeout_s: float = 10.0,
                 clock: Callable[[], int] = time.monotonic_ns,
                 link_check: Callable[[], str | None] | None = None,
                 link: LinkPort | None = None) -> None:
        self.plant = plant
        self._clock = clock
        self._lock = threading.RLock()
        self.leases = LeaseKeeper(token=token, timeout_s=lease_timeout_s, clock=clock)
        self.modes = GaitModes(plant, clock=clock, link_check=link_check)
        self.audit_log: list[OperatorCommandMsg] = []
        self.refusals = RefusalThrottle(clock=clock)
        self._seq = 0
        self._link = link
        self._awaiting: dict[int, OperatorCommandMsg] = {}  # link seq -> its audit record

    @property
    def lock(self) -> threading.RLock:
        """The re-entrant lock every command holds (the runtime publishes state under it)."""
        return self._lock

    # -- what the state shows -------------------------------------------------------------------

    @property
    def control(self) -> str:
        """``auto``, ``override`` or ``halted``."""
        return self.modes.control

    @property
    def armed(self) -> ArmedSwitch | None:
        return self.modes.armed

    def _wall_at(self, mono_ns: int) -> int:
        return time.time_ns() + (mono_ns - self._clock())

    def override_remaining_s(self) -> float | None:
        with self._lock:
            return self.modes.override_remaining_s()

    def override_expires_wall_ns(self) -> int | None:
        with self._lock:
            expires = self.modes.override_expires_ns
            if self.modes.control != "override" or expires is None:
                return None
            return self._wall_at(expires)

    def lease_info(self) -> LeaseInfo | None:
        with self._lock:
            return self.leases.info(self._wall_at)

    def describe(self) -> str:
        return self.modes.describe()

    def operator_for(self, lease_id: str | None, hint: str | None = None) -> str:
        """Who sent a command: the lease holder if the lease id is valid, else ``hint``."""
        with self._lock:
            lease = self.leases.holds(lease_id)
            if lease is not None:
                return lease.holder
            return safe(hint or "", 64).strip() or "anonymous"

    # -- commands -------------------------------------------------------------------------------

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
            before = self.describe()
            sent = self._link_seq()
            if not self.leases.check_token(token):
                refused = Refused("unauthenticated", "missing or invalid operator token: send "
                                  "'Authorization: Bearer <token>' (printed by gaitwise serve)")
                msg = self._audit(command, UNAUTHENTICATED, args, reason, before, before,
                                  refused, apart=True)
                raise CommandRefused(refused, msg)
            who = self.operator_for(lease_id, operator)
            try:
                lease = self.leases.check(lease_id) if needs_lease else None
                result = action() if action is not None else None
                if lease is not None:
                    self.leases.renew(lease)  # any command renews the lease
            except Refused as exc:
                self.modes.notices.clear()
                msg = self._audit(command, who, args, reason, before, before, exc)
                raise CommandRefused(exc, msg) from None
            msg = self._audit(command, who, args, reason, before, self.describe(), None,
                              emit=not quiet, link_seq_before=sent)
            self._tell_notices()
            return msg, result

    def _tell_notices(self) -> None:
        notices, self.modes.notices = self.modes.notices, []
        for kind, severity, message, details in notices:
            self.plant.notify(kind, severity, message, details)

    def refuse(self, command: str, refused: Refused, *, token: str | None = None,
               lease_id: str | None = None, operator: str | None = None,
               args: dict[str, Any] | None = None) -> OperatorCommandMsg:
        """Audit a command refused before it reached ``execute`` (malformed JSON, an Origin
        that is not the console's).

        Without a valid token the caller is named unauthenticated and the record is kept
        apart and rate-limited like every unauthenticated one. Its refusal is unauthenticated
        whatever else was wrong, except for what is checked before the token
        (``BEFORE_TOKEN``: a foreign Origin is refused 403 token or not).
        """
        with self._lock:
            state = self.describe()
            if not self.leases.check_token(token):
                if refused.code not in BEFORE_TOKEN:
                    refused = Refused("unauthenticated", "missing or invalid operator token")
                return self._audit(command, UNAUTHENTICATED, args, "", state, state, refused,
                                   apart=True)
            return self._audit(command, self.operator_for(lease_id, operator), args, "", state,
                               state, refused)

    def _audit(self, command: str, who: str, args: dict[str, Any] | None, reason: str,
               before: str, after: str, refused: Refused | None, *,
               emit: bool = True, apart: bool = False,
               link_seq_before: int | None = None) -> OperatorCommandMsg:
        """Build (and unless ``emit`` is False, send) the audit record. ``apart``: a caller
        without a valid token, recorded on /operator/refused, rate-limited, not in the log.
        ``link_seq_before``: the link's command seq before the action; if the action sent a
        command to the robot, the record carries its seq and waits for the ack."""
        self._seq += 1
        link_seq: int | None = None
        if link_seq_before is not None and refused is None:
            now_seq = self._link_seq()
            if now_seq is not None and now_seq > link_seq_before:
                link_seq = now_seq
        extra: dict[str, Any] = {}
        if apart:
            write, suppressed = self.refusals.admit()
            emit = emit and write
            if suppressed:
                extra["suppressed_before"] = suppressed
        msg = OperatorCommandMsg(
            t_ns=self.plant.now_ns(), command_id=f"c{self._seq:06d}-{secrets.token_hex(3)}",
            operator=safe(who, 64), command=safe(command, 64),
            args={**safe_args(args or {}), **extra}, reason=safe(reason, 500),
            from_state=before, to_state=after, accepted=refused is None,
            refusal=safe(refused.message, 1000) if refused is not None else None,
            code=refused.code if refused is not None else "ok",
            http_status=refused.status if refused is not None else 200,
            link_seq=link_seq, ack="pending" if link_seq is not None else None)
        if link_seq is not None and self._link is not None:
            self._awaiting[link_seq] = msg
            for old in sorted(self._awaiting)[:-MAX_AWAITING]:
                del self._awaiting[old]
            self._link.label_link_command(link_seq, msg.command, msg.command_id)
        if not emit:
            return msg
        if apart:
            self.plant.audit_refused(msg)
        else:
            self.audit_log.append(msg)
            del self.audit_log[:-1000]  # bounded: the recording keeps them all
            self.plant.audit(msg)
        return msg

    def _link_seq(self) -> int | None:
        return None if self._link is None else self._link.link_command_seq()

    def link_ack(self, seq: int, status: str,
                 latency_ms: float | None) -> OperatorCommandMsg | None:
        """Audit what the robot made of the operator command sent as ``seq``: an ``ack``
        record naming it (``args.of``), with the outcome and the latency. None if ``seq`` was
        no operator command (the pipeline's gait decisions are on /pipeline/gait)."""
        with self._lock:
            original = self._awaiting.get(seq)
            if original is None:
                return None
            if status != "not_acknowledged":  # an ack may still follow a late one
                del self._awaiting[seq]
            state = self.describe()
            self._seq += 1
            text = {"acknowledged": f"robot acknowledged {original.command} (seq {seq})"
                    + (f" in {latency_ms:.0f} ms" if latency_ms is not None else ""),
                    "not_acknowledged": f"NOT ACKNOWLEDGED: {original.command} (seq {seq}) "
                    "has no ack from the robot yet",
                    "superseded": f"{original.command} (seq {seq}) was superseded by a later "
                    "command before the robot acked it"}.get(status, status)
            msg = OperatorCommandMsg(
                t_ns=self.plant.now_ns(), command_id=f"c{self._seq:06d}-{secrets.token_hex(3)}",
                operator="robot", command="ack",
                args={"of": original.command_id, "command": original.command, "seq": seq,
                      **({"gait": original.args["gait"]} if "gait" in original.args else {})},
                reason=text, from_state=state, to_state=state, accepted=True,
                link_seq=seq, ack=status,  # type: ignore[arg-type]
                ack_latency_ms=latency_ms)
            self.audit_log.append(msg)
            del self.audit_log[:-1000]
            self.plant.audit(msg)
            return msg

    # -- lease actions (called inside execute) --------------------------------------------------

    def take_lease(self, operator: str, *, lease_id: str | None, force: bool,
                   reason: str) -> Lease:
        """Grant, renew or (with force and a reason) take the lease."""
        lease, previous = self.leases.take(safe(operator, 64), lease_id=lease_id, force=force,
                                           reason=reason)
        if previous is not None:
            reason = safe(reason, 500)
            self.plant.notify("lease_taken", "warning",
                              f"{lease.holder} took the control lease from {previous}: {reason}",
                              {"from": previous, "to": lease.holder, "reason": reason})
        return lease

    def release_lease(self) -> None:
        self.leases.release()

    # -- runtime side ---------------------------------------------------------------------------

    def tick(self) -> None:
        """Expire an override and a silent lease (the runtime calls this every frame)."""
        with self._lock:
            before = self.describe()
            sent = self._link_seq()
            gait = self.modes.expire_override()
            if gait is not None:
                self._audit("auto", "system", {"expired_override": gait}, "override expired",
                            before, self.describe(), None, link_seq_before=sent)
            expired = self.modes.expire_armed()
            if expired is not None:
                self.plant.notify(
                    "wave_switch_expired", "warning",
                    f"wave switch to {expired.mode} ({expired.gait}) disarmed: no wave trough "
                    f"within {ARM_TIMEOUT_S:.0f} s of arming it"
                    + ("" if waves_seen(self.plant) is not False else " (no waves detected)")
                    + "; arm it again in the surf",
                    {"mode": expired.mode, "gait": expired.gait, "operator": expired.operator,
                     "timeout_s": ARM_TIMEOUT_S})
            lease = self.leases.expire()
            if lease is not None:
                self.plant.notify("lease_expired", "warning",
                                  f"the control lease of {lease.holder} expired (silent for "
                                  f"{self.leases.timeout_ns / 1e9:.1f} s)",
                                  {"holder": lease.holder})

    def on_wave_trough(self) -> bool:
        """Fire an armed switch at a wave trough; True if one fired."""
        with self._lock:
            before = self.describe()
            sent = self._link_seq()
            armed = self.modes.fire_armed()
            if armed is None:
                return False
            self._audit("mode", armed.operator, {"mode": armed.mode, "gait": armed.gait,
                                                 "armed": True},
                        armed.reason or "armed switch at the wave trough", before,
                        self.describe(), None, link_seq_before=sent)
            return True

    def auto_decision(self, gait_name: str) -> bool:
        """Apply a pipeline gait decision if control is auto; True if applied."""
        with self._lock:
            return self.modes.auto_decision(gait_name)
