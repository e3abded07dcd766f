"""Replay: load a recording as the source, then play, pause, seek and change speed."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import REFUSALS, AuthDep, CommandResult, CtxDep, command, run_command
from backend.api.fields import CleanStr
from backend.api.routes.recordings import resolve_recording
from backend.core.errors import Refused, SourceError
from backend.sources.replay import ReplaySource

router = APIRouter(prefix="/replay", tags=["replay"], responses=REFUSALS)


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class LoadRequest(_Body):
    name: CleanStr = Field(description="a recording name from GET /api/v1/recordings")
    speed: float | None = Field(1.0, description="0.1..20 x real time")
    paused: bool = Field(False, description="load paused at the start")


class SeekRequest(_Body):
    t_s: float = Field(ge=0, description="seconds since the start of the recording")


class SpeedRequest(_Body):
    x: float = Field(description="playback rate, 0.1..20 x real time")


def _replay(ctx: Any) -> Any:

    src = ctx.runtime.source
    if not isinstance(src, ReplaySource):
        raise Refused("no_replay", "no replay is loaded: POST /api/v1/replay/load first")
    return src


@router.post("/load", response_model=CommandResult, summary="Replay a recording")
@command("replay_load")
def load(body: LoadRequest, ctx: CtxDep, auth: AuthDep) -> CommandResult:
    """Stops the current source (the simulator or another replay) and plays ``name`` through
    the pipeline. Unknown names: 404-style refusal (422) listing how to find them."""


    def act() -> dict[str, Any]:
        try:
            path = resolve_recording(ctx.settings.recordings_dir, body.name)
        except HTTPException as exc:
            raise Refused("invalid", str(exc.detail), field="name") from None
        try:
            source = ReplaySource(path, speed=body.speed)
        except (ValueError, SourceError, OSError) as exc:
            raise Refused("invalid", f"cannot replay {body.name}: {exc}", field="name") from None
        if body.paused:
            source.pause()
        ctx.runtime.switch_source(source, source_name=f"replay:{path.name}")
        return source.info()

    return run_command(ctx.runtime, auth, "replay_load", act, args=body.model_dump())


@router.post("/play", response_model=CommandResult, summary="Play (resume) the replay")
@command("replay_play")
def play(ctx: CtxDep, auth: AuthDep) -> CommandResult:
    def act() -> dict[str, Any]:
        src = _replay(ctx)
        src.resume()
        return src.info()

    return run_command(ctx.runtime, auth, "replay_play", act)


@router.post("/pause", response_model=CommandResult, summary="Pause the replay")
@command("replay_pause")
def pause(ctx: CtxDep, auth: AuthDep) -> CommandResult:
    def act() -> dict[str, Any]:
        src = _replay(ctx)
        src.pause()
        return src.info()

    return run_command(ctx.runtime, auth, "replay_pause", act)


@router.post("/seek", response_model=CommandResult, summary="Jump to a time")
@command("replay_seek")
def seek(body: SeekRequest, ctx: CtxDep, auth: AuthDep) -> CommandResult:
    """The pipeline is rebuilt to the state it had at ``t_s`` (re-run from the start or the
    nearest snapshot), so its estimates after the jump are the ones it made live."""
    def act() -> dict[str, Any]:
        _replay(ctx)
        try:
            ctx.runtime.seek_replay(int(round(body.t_s * 1e9)))
        except ValueError as exc:
            raise Refused("invalid", str(exc), field="t_s") from None
        return _replay(ctx).info()

    return run_command(ctx.runtime, auth, "replay_seek", act, args=body.model_dump())


@router.post("/speed", response_model=CommandResult, summary="Set the playback rate")
@command("replay_speed")
def speed(body: SpeedRequest, ctx: CtxDep, auth: AuthDep) -> CommandResult:
    def act() -> dict[str, Any]:
        src = _replay(ctx)
        try:
            src.set_speed(body.x)
        except ValueError as exc:
            raise Refused("invalid", str(exc), field="x") from None
        return src.info()

    return run_command(ctx.runtime, auth, "replay_speed", act, args=body.model_dump())
