"""Who may reach the console: the Host and Origin checks against DNS rebinding.

A web page the operator opens elsewhere can make the browser talk to the console two ways:

- DNS rebinding: its own name (``evil.example``) is made to resolve to 127.0.0.1, so the
  browser treats the console as that page's own origin and lets it read every answer. The
  request still says ``Host: evil.example``: ``HostGuard`` (Starlette's
  ``TrustedHostMiddleware``) answers only Host names of this console (``Allowed``), else 400.
- Cross-origin requests: any page may POST to 127.0.0.1 (the browser only hides the answer)
  and open a WebSocket to it (not covered by CORS at all). The browser says who asks in
  ``Origin``: ``OriginGuard`` refuses every mutating request (POST, PUT, PATCH, DELETE) whose
  Origin is not the console's own with 403 (audited like any refused command when it is
  one), and ``/ws`` does the same (``backend/api/routes/ws.py``). A request without Origin
  is not from a browser page (curl, the CLI, scripts, tests) and is let through: it still
  needs the operator token for commands.

``Allowed``: 127.0.0.1, localhost and [::1], the bound ``--host``, and every
``--allowed-host`` (GAITWISE_ALLOWED_HOSTS), with any port. Bound to every interface
(0.0.0.0 or ::), also any IP address: a rebound request always carries the attacker's *name*,
never an address, so an address Host is safe to answer; a LAN *name* needs --allowed-host.
"""

from __future__ import annotations

import asyncio
import ipaddress
from collections.abc import Iterable
from urllib.parse import urlsplit

from fastapi import APIRouter
from fastapi.routing import APIRoute
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import HTTPConnection
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.api.deps import auth_of_request, refusal_response
from backend.core.errors import Refused
from backend.core.settings import Settings
from backend.core.text import safe

LOOPBACK = ("127.0.0.1", "localhost", "[::1]")
WILDCARD_BINDS = ("0.0.0.0", "::", "[::]", "")
MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
_DEFAULT_PORT = {"http": 80, "https": 443, "ws": 80, "wss": 443}
_HOST_OK = "gaitwise.host_ok"  # scope key: HostGuard let this request through


class Allowed:
    """The host names this console answers to (see the module docstring)."""

    def __init__(self, settings: Settings) -> None:
        self.any_ip = settings.host.strip().lower() in WILDCARD_BINDS
        names = [*LOOPBACK, *settings.allowed_hosts]
        if not self.any_ip:
            names.append(_bracketed(settings.host.strip().lower()))
        self.names: tuple[str, ...] = tuple(dict.fromkeys(names))

    def __contains__(self, host: str) -> bool:
        """``host`` (lower case, an IPv6 address in brackets) is one of the console's."""
        if self.any_ip and _is_ip(host):
            return True
        # The same rule as TrustedHostMiddleware: exact, or "*.domain" for its subdomains.
        return any(host == p or (p.startswith("*") and host.endswith(p[1:]))
                   for p in self.names)

    def hosts(self) -> str:
        extra = " and any IP address (bound to every interface)" if self.any_ip else ""
        return ", ".join(self.names) + extra

    def describe(self) -> str:
        return self.hosts() + " (with any port)"


def _bracketed(host: str) -> str:
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return False
    return True


def split_host(value: str) -> tuple[str, int | None] | None:
    """``Host`` header -> (host as compared, port), or None when it is not one."""
    try:
        parts = urlsplit("//" + value)
        port = parts.port
    except ValueError:
        return None
    if not parts.hostname or parts.netloc != value or parts.username is not None:
        return None
    return _bracketed(parts.hostname), port


def origin_refusal(conn: HTTPConnection, allowed: Allowed) -> str | None:
    """Why ``conn``'s Origin is not the console's own, or None when it is (or is absent).

    The console's own origin is ``http(s)://HOST:PORT`` with HOST an allowed host and PORT
    the one this request was sent to (the Host header's, checked by HostGuard first).
    """
    origin = conn.headers.get("origin")
    if origin is None:
        return None
    target = split_host(conn.headers.get("host", ""))
    own = f"http(s)://HOST:{target[1]}" if target and target[1] else "http(s)://HOST"
    why = (f"Origin {safe(origin, 200)!r} is not this console's own: commands and /ws are "
           f"accepted from the console's pages ({own} with HOST one of "
           f"{allowed.hosts()}) or from clients that send no Origin (curl, scripts)")
    try:
        parts = urlsplit(origin)
        port = parts.port or _DEFAULT_PORT.get(parts.scheme)
    except ValueError:
        return why
    if (parts.scheme not in ("http", "https") or not parts.hostname
            or parts.path or parts.query or parts.username is not None
            or _bracketed(parts.hostname) not in allowed):
        return why
    wanted = target[1] if target and target[1] else _DEFAULT_PORT.get(conn.url.scheme)
    return None if port == wanted else why


class HostGuard:
    """``TrustedHostMiddleware`` over the allowed hosts, answering a bad Host in JSON.

    TrustedHostMiddleware decides; its own refusal (plain "Invalid host header") is replaced
    by one that names the host and what is accepted, since the operator who typed a LAN name
    needs to learn about --allowed-host.
    """

    def __init__(self, app: ASGIApp, *, allowed: Allowed) -> None:
        self.app = app
        self.allowed = allowed
        self._trusted = TrustedHostMiddleware(self._passed, allowed_hosts=list(allowed.names),
                                              www_redirect=False)

    async def _passed(self, scope: Scope, receive: Receive, send: Send) -> None:
        scope[_HOST_OK] = True
        await self.app(scope, receive, send)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        host = HTTPConnection(scope).headers.get("host", "")
        parsed = split_host(host)
        if self.allowed.any_ip and parsed is not None and _is_ip(parsed[0]):
            await self._passed(scope, receive, send)
            return
        refused = False

        async def guarded(message: Message) -> None:
            nonlocal refused
            if scope.get(_HOST_OK):
                await send(message)
            elif not refused:  # TrustedHostMiddleware's refusal: answer ours instead
                refused = True
                await self._refusal(host)(scope, receive, send)

        await self._trusted(scope, receive, guarded)

    def _refusal(self, host: str) -> JSONResponse:
        return JSONResponse(status_code=400, content={
            "code": "bad_host",
            "detail": f"Host {safe(host, 200)!r} is not a name of this console (a guard "
                      f"against DNS rebinding); accepted: {self.allowed.describe()}. To "
                      "reach it by another name, serve with --allowed-host NAME "
                      "(GAITWISE_ALLOWED_HOSTS)."})


class CommandRoutes:
    """Which operator command (``deps.command``) a request is for, found before routing: the
    Origin check runs before the body is parsed, so a malformed body cannot hide it."""

    def __init__(self, routers: Iterable[APIRouter], *, prefix: str) -> None:
        self._prefix = prefix
        self._routes = [(route.path_regex, route.methods or set(), name)
                        for router in routers for route in router.routes
                        if isinstance(route, APIRoute)
                        and (name := getattr(route.endpoint, "__gaitwise_command__", None))]

    def name_of(self, method: str, path: str) -> str | None:
        if not path.startswith(self._prefix):
            return None
        rest = path[len(self._prefix):]
        for regex, methods, name in self._routes:
            if method in methods and regex.match(rest):
                return str(name)
        return None


class OriginGuard:
    """403 for a mutating request from a page that is not the console's (audited when it is
    an operator command: without the token named unauthenticated and kept apart)."""

    def __init__(self, app: ASGIApp, *, allowed: Allowed, commands: CommandRoutes) -> None:
        self.app = app
        self.allowed = allowed
        self.commands = commands

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in MUTATING:
            await self.app(scope, receive, send)
            return
        conn = HTTPConnection(scope)
        why = origin_refusal(conn, self.allowed)
        if why is None:
            await self.app(scope, receive, send)
            return
        ctx = getattr(getattr(scope.get("app"), "state", None), "ctx", None)
        name = self.commands.name_of(scope["method"], scope["path"])
        command_id = None
        if ctx is not None and name is not None:
            auth = auth_of_request(conn)
            msg = await asyncio.to_thread(
                ctx.runtime.control.refuse, name, Refused("cross_origin", why),
                token=auth.token, lease_id=auth.lease_id, operator=auth.operator,
                args={"origin": conn.headers.get("origin", "")})
            command_id = msg.command_id
        response = refusal_response(403, why, code="cross_origin", command_id=command_id)
        await response(scope, receive, send)
