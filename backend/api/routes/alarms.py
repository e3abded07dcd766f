"""Alarm acknowledgements shared by every console page.

The alarms themselves are worked out in each page from the state it receives (low battery,
link lost, failed sensor, unknown terrain, command not acknowledged); what is shared is who
acknowledged which. ``POST /alarms/ack`` needs the operator token (not the lease: a second
operator may silence an alarm without taking control from the one driving) and is an audited
command like any other: its ``alarm_ack`` record goes to the recording, the log and /ws, so
every page greys the alarm at once. Watchers (no token) cannot acknowledge. ``GET
/alarms/acks`` gives a page that opens (or reconnects) the latest acknowledgement of each
alarm; they live in memory until the server stops.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, StrictInt

from backend.api.deps import REFUSALS, AuthDep, CommandResult, CtxDep, command, run_command
from backend.core.schemas import AlarmAckMsg

router = APIRouter(prefix="/alarms", tags=["alarms"], responses=REFUSALS)

MAX_ACKS = 64  # alarm ids kept (the console has about six kinds; sensors add one each)
ALARM_ID = r"^[a-z][a-z0-9_.:\-]{0,79}$"


class AckRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    alarm: str = Field(pattern=ALARM_ID, description="the console's alarm id, e.g. "
                       "``battery``, ``sensor:imu``, ``robot-link``, ``nack``, ``terrain``")
    raised_at_ns: StrictInt | None = Field(None, ge=0, description="run time (state t_ns) "
                                           "at which this page saw the alarm raised")


class AlarmAcks:
    """The latest acknowledgement per alarm id, at most ``MAX_ACKS`` (oldest dropped)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._acks: OrderedDict[str, AlarmAckMsg] = OrderedDict()

    def add(self, ack: AlarmAckMsg) -> None:
        with self._lock:
            self._acks.pop(ack.alarm, None)
            self._acks[ack.alarm] = ack
            while len(self._acks) > MAX_ACKS:
                self._acks.popitem(last=False)

    def all(self) -> list[AlarmAckMsg]:
        with self._lock:
            return list(self._acks.values())


def _acks(ctx: Any) -> AlarmAcks:
    acks = ctx.services.get("alarm_acks")
    if acks is None:
        acks = ctx.services.setdefault("alarm_acks", AlarmAcks())
    return acks  # type: ignore[no-any-return]


@router.post("/ack", response_model=CommandResult, summary="Acknowledge an alarm for all pages")
@command("alarm_ack")
def ack(body: AckRequest, ctx: CtxDep, auth: AuthDep) -> CommandResult:
    """Greys ``alarm`` in every console while it stays active (it still shows, and is raised
    again if it clears and returns). Needs the operator token, not the lease."""
    args = body.model_dump()
    result = run_command(ctx.runtime, auth, "alarm_ack", lambda: dict(args), args=args,
                         needs_lease=False)
    _acks(ctx).add(AlarmAckMsg(alarm=body.alarm, raised_at_ns=body.raised_at_ns,
                               t_ns=int(ctx.runtime.now_ns()), operator=result.operator,
                               command_id=result.command_id))
    return result


@router.get("/acks", response_model=list[AlarmAckMsg], summary="The latest acknowledgements")
def acks(ctx: CtxDep) -> list[AlarmAckMsg]:
    """The latest acknowledgement of each alarm id (oldest first). Anyone may read it."""
    return _acks(ctx).all()
