"""The FastAPI app: ``create_app(settings)``; its lifespan runs the whole console.

Startup (lifespan): the source (simulator on ``settings.course``, or a replay), the pipeline
engine (``backend.models.engines.default_engine``), the WebSocket hub, the recorder
(``settings.record``), the runtime threads, and — concurrently with the running loop — the
viser and rerun sinks (``backend.viz.*.make_sink`` via ``VizStarter``; each joins the loop's
sinks when it is up, one that fails to start is reported and left out). Shutdown stops the
loop, exits the source and closes every sink, which finishes the recording.

Routes: REST under ``/api/v1`` (OpenAPI at ``/api/v1/openapi.json``, docs at ``/api/docs``),
the WebSocket ``/ws``, and the console's static files at ``/``; only for this console's host
names, and commands and /ws only from its own pages or from clients that send no Origin
(``backend/api/guards.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import importlib
import logging
import math
import secrets
import threading
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket

from backend.api.deps import AppContext, RefusedHTTP, auth_of_request, refusal_response
from backend.api.fields import ACCEPTED
from backend.api.guards import Allowed, CommandRoutes, HostGuard, OriginGuard
from backend.api.hub import Hub
from backend.api.routes import (
    alarms,
    catalogue,
    control,
    health,
    history,
    recordings,
    replay,
    state,
    training,
    ws,
)
from backend.core.errors import Refused
from backend.core.settings import Settings
from backend.core.text import safe_args
from backend.live.runtime import Runtime, source_robot_profile
from backend.live.sinks import RuntimeInfo, Sink
from backend.models.engines import default_engine, model_hash_of
from backend.models.store import SIMULATOR_FRAMES, link_frames
from backend.models.training_sets import robot_profile
from backend.recording.reader import frames_rate_hz
from backend.sim.courses import get_course
from backend.sources.replay import ReplaySource
from backend.sources.sim import SimSource
from pipeline.gaits import get_gait

log = logging.getLogger(__name__)

CONSOLE_DIR = Path(__file__).resolve().parents[2] / "console"
API_PREFIX = "/api/v1"
WS_PATH = "/ws"  # routes/ws.py
INITIAL_GAIT = "A"
VIZ_SINKS: dict[str, str] = {"viser": "backend.viz.viser_scene",
                             "rerun": "backend.viz.rerun_stream"}

SourceFactory = Callable[[Settings], tuple[Any, str]]
EngineFactory = Callable[[Settings], Any]


def resolve_replay_path(settings: Settings) -> Path:
    """``settings.recording`` as a path, or as a name inside ``recordings_dir``."""
    if settings.recording is None:
        raise ValueError("--source replay needs --recording FILE (or GAITWISE_RECORDING)")
    path = Path(settings.recording)
    if not path.is_file() and (settings.recordings_dir / path).is_file():
        path = settings.recordings_dir / path
    if not path.is_file():
        raise FileNotFoundError(f"recording {settings.recording} not found (also looked in "
                                f"{settings.recordings_dir})")
    return path


def default_source(settings: Settings) -> tuple[Any, str]:
    """The simulator paced in real time on ``settings.course``, a replay, or the robot."""
    if settings.source == "robot":
        return robot_source(settings)
    if settings.source == "replay":

        path = resolve_replay_path(settings)
        return ReplaySource(path), f"replay:{path.name}"

    course = get_course(settings.course, seed=settings.seed)
    source = SimSource(course, get_gait(INITIAL_GAIT), seed=settings.seed,
                       leg_type=settings.leg_type, realtime=True, duration_s=None)
    return source, f"sim:{settings.course}"


def robot_source(settings: Settings) -> tuple[Any, str]:
    """The live robot over Zenoh (``backend/sources/robot.py``), named by its endpoints."""
    from backend.sources.robot import RobotSource  # start-up time: zenoh, rosbags
    from backend.sources.robot_profile import load_profile

    profile = load_profile(settings.robot_profile)
    source = RobotSource(profile, connect=settings.connect, listen=settings.listen,
                         zenoh_config=settings.zenoh_config, initial_gait=INITIAL_GAIT)
    where = ",".join(settings.listen or settings.connect or ["tcp/127.0.0.1:7447"])
    return source, f"robot:{profile.name}@{where}"


def source_profile(settings: Settings, source: Any = None) -> dict[str, Any]:
    """The robot profile (``training_sets.robot_profile``) of the source's data: the
    simulator's is gaitwise's own (all 13 sensors, so an IMU-only model is refused on it).

    The live link's comes from its robot profile (joint names); a replay's from the
    recording's metadata (an imported or live-recorded log names its joints there). With the
    source at hand, the runtime's reading of it (``source_robot_profile``); without (the
    serve command's check before anything starts), from the settings.
    """
    if source is not None:
        return source_robot_profile(source)
    if settings.source == "robot":
        from backend.sources.robot_profile import load_profile  # start-up time: pydantic

        return robot_profile({"joint_names": list(load_profile(settings.robot_profile)
                                                  .joints.names)})
    if settings.source == "replay":
        from backend.recording.reader import Recording

        return robot_profile(Recording.open(resolve_replay_path(settings), topics=set())
                             .metadata)
    return robot_profile()


def source_frame_rate(settings: Settings, source: Any = None) -> tuple[float, str]:
    """(the source's frame rate in Hz, how to name the source): what a window model's grid
    is checked against (``store.check_frame_rate``). A replay's is measured on its first
    frames (NaN: too few to tell, or a source that has none: not checked); the simulator is
    50 Hz, the live link its robot profile's ``link.grid_hz`` (50 Hz unless set)."""
    if settings.source == "robot":
        profile = getattr(source, "profile", None)
        if profile is None:
            from backend.sources.robot_profile import load_profile  # start-up time: pydantic

            profile = load_profile(settings.robot_profile)
        return link_frames(profile.link.grid_hz)
    if settings.source == "replay":
        name = f"the recording {Path(str(settings.recording)).name}"
        if source is None:
            from backend.recording.reader import SENSORS, Recording

            path = resolve_replay_path(settings)
            return Recording.open(path, topics={SENSORS}).frame_rate_hz(), name
        track = getattr(source, "track", None)  # (a test's stand-in may have none)
        return (math.nan if track is None else frames_rate_hz(track.block.t_ns)), name
    return SIMULATOR_FRAMES


class VizStarter:
    """Starts the viser and rerun sinks concurrently with the running loop.

    Each renderer imports its library (viser ~0.5 s, rerun ~1 s) and starts its server (the
    rerun binary is a child process) in a thread of its own, and joins the runtime's sinks
    when it is up; the console and the loop do not wait for them (issue 9 §5: start-up).
    A renderer that cannot start is reported (operator event, one log line) and left out.
    ``pending`` names the ones still starting (``/api/v1/health`` shows it); ``wait`` blocks
    until none is; ``close`` stops waiting and closes any that come up after it.
    """

    def __init__(self, settings: Settings, info: RuntimeInfo, runtime: Runtime) -> None:
        self._settings, self._info, self._runtime = settings, info, runtime
        self._lock = threading.Lock()
        self._closed = False
        self.pending: list[str] = [f for f in VIZ_SINKS if getattr(settings, f)]
        self._threads = [threading.Thread(target=self._start_one, args=(flag,),
                                          name=f"gaitwise-start-{flag}", daemon=True)
                         for flag in self.pending]
        self._done = threading.Event()
        if not self._threads:
            self._done.set()

    def start(self) -> VizStarter:
        for thread in self._threads:
            thread.start()
        return self

    def wait(self, timeout_s: float) -> bool:
        """True once every renderer is attached or given up on (bounded)."""
        return self._done.wait(timeout_s)

    def close(self, *, timeout_s: float = 20.0) -> None:
        with self._lock:
            self._closed = True
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout_s)

    def _start_one(self, flag: str) -> None:
        sink: Sink | None = None
        try:
            sink = importlib.import_module(VIZ_SINKS[flag]).make_sink(
                self._settings, runtime_info=self._info)
        except Exception as exc:  # a renderer that cannot start must not stop the console
            # One line, not a traceback: these are mostly a busy port or a missing binary,
            # and the message says which and what to do (the traceback is at debug level).
            log.error("%s could not start: %s", flag, exc)
            log.debug("%s start-up failure", flag, exc_info=True)
            self._runtime.notify("sink_failed", "error", f"{flag} could not start: {exc}",
                                 {"sink": flag, "error": repr(exc)})
        with self._lock:
            if sink is not None and not self._closed:
                self._runtime.add_sink(sink)
                sink = None
            self.pending.remove(flag)
            if not self.pending:
                self._done.set()
        if sink is not None:  # came up after shutdown began
            sink.close()


def create_app(settings: Settings, *, source_factory: SourceFactory | None = None,
               engine_factory: EngineFactory | None = None,
               clock: Callable[[], int] | None = None) -> FastAPI:
    """The console app; nothing starts until its lifespan runs.

    Parameters
    ----------
    settings : Settings
        Everything configurable (host, ports, token, source, course, recording...).
    source_factory : callable(settings) -> (source, name), optional
        Default: the simulator or a replay (``default_source``). Tests pass doubles.
    engine_factory : callable(settings) -> engine or None, optional
        Default: ``default_engine``; an engine that fails to build runs the console without
        a pipeline (reported as an operator event).
    clock : callable () -> int, optional
        Monotonic ns for lease and override expiry (tests drive expiries with it).
    """

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        token = settings.token or secrets.token_urlsafe(16)
        source, source_name = (source_factory or default_source)(settings)
        engine, engine_error, profile = None, None, None
        try:
            profile = source_profile(settings, source)
            if engine_factory is not None:
                engine = engine_factory(settings)
            else:
                engine = default_engine(settings, profile=profile,
                                        frames=source_frame_rate(settings, source))
        except Exception as exc:
            log.exception("the pipeline could not be built")
            engine_error = f"{type(exc).__name__}: {exc}"
        # The model, the modules and the settings live as long as the process: move them out
        # of the cyclic collector's view, so its full collections (which stall the event
        # loop that answers /ws and /api/v1/health) scan only what the run allocates.
        # `python -m bench ws`, health p99 with 100 clients: 93-106 ms with, 132-152 without.
        gc.collect()
        gc.freeze()
        hub = Hub(queue_size=settings.ws_queue_size, stall_s=settings.ws_stall_s)
        hub.attach(asyncio.get_running_loop())
        kwargs: dict[str, Any] = {} if clock is None else {"control_clock": clock}
        runtime = Runtime(settings, source, engine=engine, token=token,
                          source_name=source_name, sinks=(hub,), **kwargs)
        runtime.client_count = hub.client_count
        ctx = AppContext(settings=settings, runtime=runtime, hub=hub, token=token)
        ctx.services["model_hash"] = model_hash_of(engine)
        # Where names given in the console are saved (the file the model came from).
        ctx.services["model_path"] = getattr(engine, "model_path", None)
        app.state.ctx = ctx
        meta = getattr(source, "metadata", None) or {}
        course = settings.course if settings.source == "sim" else meta.get("course")
        recording_path = None
        if settings.record:
            recording_path = recordings.new_recording_path(ctx)
            try:
                runtime.start_recording(recording_path, recordings.recording_metadata(ctx))
            except OSError as exc:
                runtime.notify("recording_failed", "error", f"not recording: {exc}", {})
                recording_path = None
        if engine_error is not None:
            runtime.notify("pipeline_unavailable", "error",
                           f"running without the pipeline: {engine_error}", {})
        info = RuntimeInfo(source=source_name, course=course, seed=settings.seed,
                           leg_type=settings.leg_type, recording_path=recording_path)
        runtime.start()
        viz = VizStarter(settings, info, runtime).start()
        ctx.services["viz"] = viz
        try:
            yield
        finally:
            await asyncio.to_thread(viz.close)
            await asyncio.to_thread(runtime.stop)
            job = ctx.services.get("training")
            if job is not None:
                job.join(timeout=0.1)
            app.state.ctx = None

    app = FastAPI(
        title="gaitwise console", version="1", lifespan=lifespan,
        description="Live terrain identification and gait adaptation for an amphibious "
        "hexapod. Anyone may watch (GET, /ws); every command needs `Authorization: Bearer "
        "<token>` and (all but halt) the control lease's `X-Lease-Id`; every command, "
        "accepted or refused, is audited (recorded, and sent on /ws as `command`).\n\n"
        "WebSocket `/ws`: `{\"type\", \"data\"}` JSON (`WsMessage`); `state` at "
        "`state_rate_hz` (>= 10 Hz) and every event (`packet`, `terrain`, `gait`, `command`, "
        "`event`); `?types=` picks (add `sensors`, `truth`, `power`, or `all`).",
        openapi_url=f"{API_PREFIX}/openapi.json", docs_url="/api/docs", redoc_url=None,
    )
    # DNS rebinding and cross-origin commands (backend/api/guards.py): Host checked first,
    # then the Origin of mutating requests; /ws checks its Origin itself.
    routers = [m.router for m in (state, history, catalogue, control, recordings, replay,
                                  training, health, alarms)]
    allowed = Allowed(settings)
    app.state.allowed = allowed
    app.add_middleware(OriginGuard, allowed=allowed,
                       commands=CommandRoutes(routers, prefix=API_PREFIX))
    app.add_middleware(HostGuard, allowed=allowed)
    app.add_middleware(WsLane, allowed=allowed)  # outermost: /ws skips the rest
    for router in routers:
        app.include_router(router, prefix=API_PREFIX)
    app.include_router(ws.router)
    _install_handlers(app)
    if (CONSOLE_DIR / "index.html").is_file():
        app.mount("/", StaticFiles(directory=CONSOLE_DIR, html=True), name="console")
    else:
        @app.get("/", include_in_schema=False)
        def _no_console() -> RedirectResponse:
            return RedirectResponse("/api/docs")
    return app


class WsLane:
    """/ws straight to its endpoint (``routes/ws.py``), behind the same Host check.

    A /ws handshake through the whole stack (every middleware, then the router matching
    the path against every route, then FastAPI's dependency solving) was ~60 % of the
    event loop's cost of a connection; clients that reconnect in a loop (issue 9 §2's 20
    of 100) made it the largest single cost of the loop that also answers
    ``/api/v1/health``. The route it skips to is the one the router would pick, and
    ``HostGuard`` answers its Host first as it does for every request; the Origin check is
    the endpoint's own. Everything else goes down the whole stack.
    """

    def __init__(self, app: ASGIApp, *, allowed: Allowed) -> None:
        self.app = app
        self._ws = HostGuard(self._endpoint, allowed=allowed)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket" and scope["path"] == WS_PATH \
                and not scope.get("root_path"):
            await self._ws(scope, receive, send)
        else:
            await self.app(scope, receive, send)

    @staticmethod
    async def _endpoint(scope: Scope, receive: Receive, send: Send) -> None:
        await ws.ws(WebSocket(scope, receive, send))


def _install_handlers(app: FastAPI) -> None:
    @app.exception_handler(RefusedHTTP)
    async def _refused(request: Request, exc: RefusedHTTP) -> JSONResponse:
        r = exc.refused
        return refusal_response(r.status, r.message, code=r.code, command_id=exc.command_id,
                                **r.extra)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return await _malformed(request, [_error(e) for e in exc.errors()[:20]])

    @app.exception_handler(HTTPException)  # Starlette's: FastAPI raises that one here
    async def _http(request: Request, exc: HTTPException) -> Response:
        # FastAPI answers a JSON body it cannot even decode (bytes that are not UTF-8) with a
        # bare 400; on a command that is a malformed command like any other: 422, audited.
        if exc.status_code == 400 and exc.detail == _UNPARSABLE_BODY:
            return await _malformed(request, [{
                "loc": ["body"], "type": "json_invalid",
                "msg": f"the body is not JSON text in UTF-8; accepted: a JSON object of "
                       f"{ACCEPTED}"}])
        return await http_exception_handler(request, exc)


_UNPARSABLE_BODY = "There was an error parsing the body"  # FastAPI's wording (routing.py)


def _error(e: Any) -> dict[str, Any]:
    msg = e.get("msg", "")
    if e.get("type") == "string_unicode":  # pydantic's words for a lone surrogate
        msg = f"text has a lone surrogate or is not Unicode; accepted: {ACCEPTED}"
    elif e.get("type") == "json_invalid":  # FastAPI's bare "JSON decode error"
        ctx = e.get("ctx") or {}
        where = f" ({ctx['error']})" if isinstance(ctx, dict) and ctx.get("error") else ""
        msg = f"the body is not valid JSON{where}; accepted: a JSON object of {ACCEPTED}"
    return {"loc": list(e.get("loc", ())), "msg": msg, "type": e.get("type", "")}


async def _malformed(request: Request, raw_errors: list[dict[str, Any]]) -> JSONResponse:
    """422 for a malformed request; on a command, refused and audited like any other."""
    # Made safe: a location may be a key the client sent (a lone surrogate in a field
    # name must not turn a 422 into a 500).
    errors = safe_args(raw_errors)
    endpoint = request.scope.get("endpoint")
    name = getattr(endpoint, "__gaitwise_command__", None)
    ctx = getattr(request.app.state, "ctx", None)
    if name is None or ctx is None:
        return JSONResponse(status_code=422, content={"detail": errors})
    # Without a valid token the answer is 401 whatever the body says.
    auth = auth_of_request(request)
    text = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in errors)
    msg = await asyncio.to_thread(
        ctx.runtime.control.refuse, name, Refused("invalid", f"malformed request: {text}"),
        token=auth.token, lease_id=auth.lease_id, operator=auth.operator,
        args={"errors": errors[:5]})
    if msg.code == "unauthenticated":
        return refusal_response(401, msg.refusal, code=msg.code, command_id=msg.command_id)
    return refusal_response(422, errors, code="invalid", command_id=msg.command_id)
