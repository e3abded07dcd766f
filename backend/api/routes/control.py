"""Control endpoints: lease, gait override, auto, walk/swim, wave-timed switch, halt, resume.

Every command needs ``Authorization: Bearer <token>``; all but halt (and taking the lease)
need ``X-Lease-Id`` of the current lease. Every one — accepted or refused — is audited as an
``OperatorCommandMsg`` (recorded, and sent on /ws as ``command``).

These handlers run on the event loop itself: a control command only flips state under
``Control``'s lock (held for microseconds at a time by the loop thread) and tells the source,
so a thread-pool hop would only add latency to the command round trip.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import (
    REFUSALS,
    AuthDep,
    CommandResult,
    RuntimeDep,
    command,
)
from backend.api.deps import run_command_async as run
from backend.api.fields import CleanStr
from backend.core.text import safe
from pipeline.gaits import CATALOGUE
from pipeline.learning import bank_gaits

router = APIRouter(prefix="/control", tags=["control"], responses=REFUSALS)


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class LeaseRequest(_Body):
    operator: CleanStr = Field(min_length=1, max_length=64, description="your name (audit)")
    force: bool = Field(False, description="take the lease from its current holder")
    reason: CleanStr = Field("", max_length=500, description="why (required with force)")


class OverrideRequest(_Body):
    gait: CleanStr = Field(description="a gait name from GET /api/v1/gaits")
    reason: CleanStr = Field("", max_length=500)
    expires_s: float | None = Field(None, description="back to auto after this many seconds")
    confirm: bool = Field(False, description="confirm a walk -> swim change on land")


class ReasonRequest(_Body):
    reason: CleanStr = Field("", max_length=500)


class ModeRequest(_Body):
    mode: CleanStr = Field(description="walk or swim")
    confirm: bool = Field(False, description="confirm swim while the terrain estimate is "
                          "not surf or water (or walk in deep water)")
    gait: CleanStr | None = Field(None, description="the gait to switch to (default: swim, or "
                             "the estimated terrain's gait)")
    reason: CleanStr = Field("", max_length=500)


def _args(body: BaseModel) -> dict[str, Any]:
    return body.model_dump(exclude={"reason"}, exclude_none=True)


@router.post("/lease", response_model=CommandResult, summary="Take (or renew) the control lease")
@command("lease")
async def take_lease(body: LeaseRequest, runtime: RuntimeDep,
                     auth: AuthDep) -> CommandResult:
    """Returns ``result.lease_id``: send it as ``X-Lease-Id`` with every command. One
    operator at a time; taking it from another needs ``force`` and a ``reason``. The lease
    expires when its holder sends nothing (commands or heartbeats) for lease_timeout_s."""
    control = runtime.control

    def act() -> dict[str, Any]:
        lease = control.take_lease(body.operator, lease_id=auth.lease_id, force=body.force,
                                   reason=body.reason)
        info = control.lease_info()
        return {"lease_id": lease.lease_id, "holder": lease.holder,
                "expires_ns": info.expires_ns if info else None,
                "timeout_s": control.leases.timeout_ns / 1e9}

    # The audit names who asks for the lease (the body), not a header.
    asking = dataclasses.replace(auth, operator=body.operator)
    return await run(runtime, asking, "lease", act, needs_lease=False, reason=body.reason,
                     args={"operator": body.operator, "force": body.force})


@router.post("/lease/heartbeat", response_model=CommandResult, summary="Keep the lease alive")
@command("lease")
async def heartbeat(runtime: RuntimeDep, auth: AuthDep) -> CommandResult:
    """Renews the lease (any accepted command does too). Send it every few seconds while the
    console is open; an accepted heartbeat is not written to the audit trail (a refused one
    is)."""
    return await run(runtime, auth, "lease", args={"heartbeat": True}, quiet=True)


@router.delete("/lease", response_model=CommandResult, summary="Give the lease back")
@command("release")
async def release_lease(runtime: RuntimeDep, auth: AuthDep) -> CommandResult:
    return await run(runtime, auth, "release", runtime.control.release_lease)


@router.post("/override", response_model=CommandResult, summary="Override the gait")
@command("override")
async def override(body: OverrideRequest, runtime: RuntimeDep,
                   auth: AuthDep) -> CommandResult:
    """The robot walks ``gait`` until ``auto`` (or until ``expires_s``, shown as a countdown
    in the state's ``override_remaining_s``). Unknown gaits: 422 listing the valid ones. A
    walking gait the running model has no classifier for is accepted (the operator decides)
    with ``result.note`` saying that the terrain is not identified while it walks."""

    def act() -> dict[str, Any]:
        runtime.control.modes.override(body.gait, expires_s=body.expires_s,
                                       confirm=body.confirm)
        return _unclassified_note(runtime, body.gait)

    return await run(runtime, auth, "override", act, args=_args(body), reason=body.reason)


def _unclassified_note(runtime: Any, gait: str) -> dict[str, Any]:
    """``{"note": ...}`` when the running model has no classifier for walking ``gait`` (its
    packets are dropped, "no_classifier": the terrain card would freeze on the last
    estimate without saying why), else {}."""
    if CATALOGUE[gait].mode != "walk":
        return {}
    gaits = bank_gaits(getattr(runtime.engine, "bank", None))
    if gaits is None or gait in gaits:
        return {}
    return {"note": f"the model has no classifier for gait {gait} (it has "
                    f"{', '.join(sorted(gaits)) or 'none'}): the terrain is not identified "
                    f"while the robot walks {gait}"}


@router.post("/auto", response_model=CommandResult, summary="Back to the pipeline's gait")
@command("auto")
async def auto(runtime: RuntimeDep, auth: AuthDep,
               body: ReasonRequest | None = None) -> CommandResult:
    return await run(runtime, auth, "auto", runtime.control.modes.to_auto,
                       reason=body.reason if body else "")


@router.post("/mode", response_model=CommandResult, summary="Surf entry / exit: walk or swim")
@command("mode")
async def mode(body: ModeRequest, runtime: RuntimeDep, auth: AuthDep) -> CommandResult:
    """Switch between walking and swimming now (an override without expiry). Switching to
    swim while the terrain estimate is not surf or water answers 409 "needs confirmation"
    until sent with ``confirm: true``. A walking gait the model has no classifier for (surf
    exit picks the estimate's, or wet sand's) comes with ``result.note``, as an override."""

    def act() -> dict[str, Any]:
        modes = runtime.control.modes
        # one target: the estimate the loop thread updates could change between two reads
        target = modes.mode_target(body.mode, body.gait)
        modes.switch_mode(body.mode, gait=target.name, confirm=body.confirm)
        return _unclassified_note(runtime, target.name)

    return await run(runtime, auth, "mode", act, args=_args(body), reason=body.reason)


@router.post("/arm-wave-switch", response_model=CommandResult,
             summary="Switch walk/swim at the next wave trough")
@command("arm_wave_switch")
async def arm_wave_switch(body: ModeRequest, runtime: RuntimeDep,
                          auth: AuthDep) -> CommandResult:
    """Arms the switch; it fires at the next trough of the heave (state ``heave_m``) and is
    audited then as a ``mode`` command. The state's ``wave_switch_armed`` shows it."""
    control = runtime.control

    def act() -> dict[str, Any]:
        who = control.operator_for(auth.lease_id, auth.operator)
        armed = control.modes.arm_wave_switch(body.mode, gait=body.gait, confirm=body.confirm,
                                        operator=who, reason=body.reason)
        return {"armed": f"{armed.mode}:{armed.gait}",
                **_unclassified_note(runtime, armed.gait)}

    return await run(runtime, auth, "arm_wave_switch", act, args=_args(body),
                       reason=body.reason)


@router.delete("/arm-wave-switch", response_model=CommandResult,
               summary="Disarm the wave-timed switch")
@command("arm_wave_switch")
async def disarm_wave_switch(runtime: RuntimeDep, auth: AuthDep) -> CommandResult:
    return await run(runtime, auth, "arm_wave_switch", runtime.control.modes.disarm,
                       args={"disarm": True})


@router.post("/halt", response_model=CommandResult, summary="Halt the legs (always accepted)",
             openapi_extra={"requestBody": {"required": False, "content": {
                 "application/json": {"schema": ReasonRequest.model_json_schema()}}}})
@command("halt")
async def halt(request: Request, runtime: RuntimeDep, auth: AuthDep) -> CommandResult:
    """Needs the token but not the lease: anyone with the token can stop the robot. The body
    (``{"reason": ...}``) is optional and never a reason to refuse: a malformed one is
    ignored, and text that other commands refuse (a lone surrogate, control characters) is
    kept with U+FFFD in its place, so a halt cannot fail on a typo."""
    reason = ""
    with contextlib.suppress(ValueError, UnicodeDecodeError):
        body = json.loads(await request.body() or b"{}")
        if isinstance(body, dict) and isinstance(body.get("reason"), str):
            reason = safe(body["reason"], 500)
    return await run(runtime, auth, "halt", runtime.control.modes.halt, needs_lease=False,
                       reason=reason)


@router.post("/resume", response_model=CommandResult, summary="Resume after a halt")
@command("resume")
async def resume(runtime: RuntimeDep, auth: AuthDep,
                 body: ReasonRequest | None = None) -> CommandResult:
    return await run(runtime, auth, "resume", runtime.control.modes.resume,
                       reason=body.reason if body else "")
