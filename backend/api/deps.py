"""Shared API dependencies: the app context, the caller's credentials, command execution.

The dependencies are ``async`` (they only read request state), so FastAPI resolves them on
the event loop instead of hopping to its thread pool for each one.

Routers declare what they need with ``Annotated`` dependencies (``SettingsDep``,
``RuntimeDep``, ``AuthDep``...). Commands go through ``run_command``, which authorizes
(token, lease), runs the action under ``Control``'s lock, audits accepted and refused commands
alike, publishes a fresh state at once and turns a refusal into its HTTP answer.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, Header, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.requests import HTTPConnection

from backend.api.hub import Hub
from backend.core.errors import Refused
from backend.core.settings import Settings
from backend.core.text import safe_args
from backend.live.control import CommandRefused
from backend.live.runtime import Runtime


@dataclass
class AppContext:
    """Everything the routers share; built by the lifespan in ``backend/api/app.py``."""

    settings: Settings
    runtime: Runtime
    hub: Hub
    token: str
    started_mono: float = field(default_factory=time.monotonic)
    services: dict[str, Any] = field(default_factory=dict)


async def get_ctx(request: Request) -> AppContext:
    ctx = getattr(request.app.state, "ctx", None)
    if ctx is None:
        raise RuntimeError("the app is not running: use it inside its lifespan "
                           "(`with TestClient(app)` or a server)")
    return ctx


async def get_settings(ctx: Annotated[AppContext, Depends(get_ctx)]) -> Settings:
    return ctx.settings


async def get_runtime(ctx: Annotated[AppContext, Depends(get_ctx)]) -> Runtime:
    return ctx.runtime


@dataclass(frozen=True)
class Auth:
    """The caller's credentials as sent: bearer token, lease id, self-declared name."""

    token: str | None
    lease_id: str | None
    operator: str | None


def parse_auth(authorization: str | None, lease_id: str | None, operator: str | None) -> Auth:
    token = None
    if authorization:
        scheme, _, value = authorization.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            token = value.strip()
    return Auth(token, lease_id.strip() if lease_id else None, operator)


async def get_auth(
    authorization: Annotated[str | None, Header(description="`Bearer <operator token>`")] = None,
    x_lease_id: Annotated[str | None, Header(description="the control lease id")] = None,
    x_operator: Annotated[str | None, Header(description="who you are (audit)")] = None,
) -> Auth:
    return parse_auth(authorization, x_lease_id, x_operator)


def auth_of_request(request: HTTPConnection) -> Auth:
    """The same credentials, read straight from a request's headers (for exception handlers
    and middleware)."""
    h = request.headers
    return parse_auth(h.get("authorization"), h.get("x-lease-id"), h.get("x-operator"))


CtxDep = Annotated[AppContext, Depends(get_ctx)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
AuthDep = Annotated[Auth, Depends(get_auth)]


class CommandResult(BaseModel):
    """The answer to an accepted command (its audit record is on /ws and in the recording)."""

    accepted: bool = True
    command_id: str
    command: str
    operator: str
    from_state: str
    to_state: str
    result: dict[str, Any] = Field(default_factory=dict)


class ErrorBody(BaseModel):
    """The answer to a refused command: what was wrong and what to do."""

    detail: str | list[Any]
    code: str | None = Field(None, description="why, as a stable code (backend.core.errors)")
    command_id: str | None = None
    holder: str | None = None
    valid: list[str] | None = None
    needs_confirmation: bool | None = None


REFUSALS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "missing or invalid operator token"},
    409: {"model": ErrorBody, "description": "lease held by another operator / needs "
          "confirmation / not possible in this state"},
    422: {"model": ErrorBody, "description": "unknown gait or mode (valid ones listed), "
          "malformed JSON or fields"},
}


class RefusedHTTP(Exception):
    """Raised by routers; answered by ``refused_handler`` with an ``ErrorBody``."""

    def __init__(self, refused: Refused, command_id: str | None = None) -> None:
        self.refused = refused
        self.command_id = command_id


def refusal_response(status: int, detail: Any, *, code: str | None = None,
                     command_id: str | None = None, **extra: Any) -> JSONResponse:
    body: dict[str, Any] = {"detail": safe_args(detail), "code": code,
                            "command_id": command_id}
    body.update({k: v for k, v in extra.items() if k in ErrorBody.model_fields})
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    return JSONResponse(status_code=status, content=body, headers=headers)


def command(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Mark an endpoint as the operator command ``name`` (so a 422 on it is audited too)."""

    def mark(fn: Callable[..., Any]) -> Callable[..., Any]:
        fn.__gaitwise_command__ = name  # type: ignore[attr-defined]
        return fn

    return mark


def run_command(runtime: Runtime, auth: Auth, name: str, action: Callable[[], Any] | None = None,
                *, args: dict[str, Any] | None = None, reason: str = "",
                needs_lease: bool = True, quiet: bool = False) -> CommandResult:
    """Authorize, act, audit and publish; raises ``RefusedHTTP`` when refused."""
    try:
        msg, result = runtime.control.execute(
            name, action, token=auth.token, lease_id=auth.lease_id, operator=auth.operator,
            args=args, reason=reason, needs_lease=needs_lease, quiet=quiet)
    except CommandRefused as exc:
        runtime.publish_state()
        raise RefusedHTTP(exc, exc.audit.command_id) from None
    runtime.publish_state()
    return CommandResult(command_id=msg.command_id, command=name, operator=msg.operator,
                         from_state=msg.from_state, to_state=msg.to_state,
                         result=result if isinstance(result, dict) else {})


async def run_command_async(runtime: Runtime, auth: Auth, name: str,
                            action: Callable[[], Any] | None = None, **kwargs: Any
                            ) -> CommandResult:
    """``run_command`` from an async handler: on the event loop when Control's lock is free
    (the usual case: no thread hop on the command round trip), else in a worker thread so a
    long command (a replay seek re-running the pipeline) never blocks the event loop."""
    lock = runtime.control.lock
    if lock.acquire(blocking=False):
        try:
            return run_command(runtime, auth, name, action, **kwargs)
        finally:
            lock.release()
    return await asyncio.to_thread(run_command, runtime, auth, name, action, **kwargs)
