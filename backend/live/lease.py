"""The operator token and the control lease: who may command the robot now.

Anyone who can reach the console may watch; a command needs the operator token, and all but
halt need the control lease: one operator at a time, renewed by every accepted command or
heartbeat, expiring after ``timeout_s`` of silence. Taking it from another operator needs
``force`` and a reason. Secrets (token, lease id) are compared in constant time.

``LeaseKeeper`` is not thread-safe on its own: ``Control`` calls it under its lock.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass

from backend.core.errors import Refused
from backend.core.schemas import LeaseInfo


@dataclass
class Lease:
    lease_id: str
    holder: str
    since_wall_ns: int
    last_seen_ns: int  # monotonic


def same_secret(given: str | None, expected: str) -> bool:
    """``given == expected`` in constant time; None (not sent) never matches."""
    if given is None:
        return False
    return secrets.compare_digest(given.encode("utf-8", "replace"),
                                  expected.encode("utf-8", "replace"))


class LeaseKeeper:
    """The token and the one control lease.

    Parameters
    ----------
    token : str
        The operator token (``Authorization: Bearer <token>``).
    timeout_s : float
        A lease whose holder sent nothing for this long expires.
    clock : callable () -> int
        Monotonic nanoseconds.
    """

    def __init__(self, *, token: str, timeout_s: float,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.token = token
        self.timeout_ns = int(timeout_s * 1e9)
        self._clock = clock
        self.lease: Lease | None = None

    def check_token(self, token: str | None) -> bool:
        return same_secret(token, self.token)

    def live(self) -> Lease | None:
        """The lease if it has not timed out (``expire`` removes it for good)."""
        lease = self.lease
        if lease is not None and self._clock() - lease.last_seen_ns > self.timeout_ns:
            return None
        return lease

    def holds(self, lease_id: str | None) -> Lease | None:
        """The live lease if ``lease_id`` is its id, else None."""
        lease = self.live()
        if lease is not None and same_secret(lease_id, lease.lease_id):
            return lease
        return None

    def check(self, lease_id: str | None) -> Lease:
        """The live lease if ``lease_id`` holds it; else refuse, saying who holds it."""
        lease = self.live()
        if lease is None:
            raise Refused("no_lease", "no operator holds the control lease; take it first with "
                          "POST /api/v1/control/lease and send its id as X-Lease-Id",
                          holder=None)
        if not same_secret(lease_id, lease.lease_id):
            raise Refused("lease_held", f"the control lease is held by {lease.holder!r} "
                          f"(expires in {self.expires_in_s(lease):.1f} s unless renewed); send "
                          "its X-Lease-Id, or take it with force and a reason",
                          holder=lease.holder)
        return lease

    def expires_in_s(self, lease: Lease) -> float:
        return max(0.0, (lease.last_seen_ns + self.timeout_ns - self._clock()) / 1e9)

    def renew(self, lease: Lease) -> None:
        lease.last_seen_ns = self._clock()

    def take(self, operator: str, *, lease_id: str | None, force: bool,
             reason: str) -> tuple[Lease, str | None]:
        """Grant, renew or (with force and a reason) take the lease.

        Returns (the lease, the previous holder if it was taken from someone).
        """
        name = operator.strip()
        if not name:
            raise Refused("invalid", "operator must be a non-empty name", field="operator")
        lease = self.live()
        now = self._clock()
        if lease is not None and same_secret(lease_id, lease.lease_id):
            lease.last_seen_ns = now
            return lease, None
        if lease is not None and not force:
            raise Refused("lease_held", f"the control lease is held by {lease.holder!r}; take "
                          "it with force=true and a reason", holder=lease.holder)
        if lease is not None and not reason.strip():
            raise Refused("invalid", "taking the lease from another operator needs a reason",
                          field="reason")
        previous = lease.holder if lease is not None else None
        self.lease = Lease(secrets.token_urlsafe(12), name, time.time_ns(), now)
        return self.lease, previous

    def release(self) -> None:
        self.lease = None

    def expire(self) -> Lease | None:
        """Drop a lease that timed out; returns it (for the notice), else None."""
        lease = self.lease
        if lease is not None and self._clock() - lease.last_seen_ns > self.timeout_ns:
            self.lease = None
            return lease
        return None

    def info(self, wall_at: Callable[[int], int]) -> LeaseInfo | None:
        """What the console shows: holder, a 4-character id hint, since and expiry (wall ns)."""
        lease = self.live()
        if lease is None:
            return None
        return LeaseInfo(holder=lease.holder, lease_id_hint=lease.lease_id[:4],
                         since_ns=lease.since_wall_ns,
                         expires_ns=wall_at(lease.last_seen_ns + self.timeout_ns))
