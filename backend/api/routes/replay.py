"""Replay: load a recording as the source, then play, pause, seek and change speed."""

from __future__ import annotations

import json
import logging
import math
import threading
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, StrictFloat

from backend.api.deps import (
    REFUSALS,
    AuthDep,
    CommandResult,
    CtxDep,
    RefusedHTTP,
    command,
    run_command,
)
from backend.api.fields import CleanStr
from backend.api.routes.recordings import resolve_recording
from backend.core.errors import ModelFileError, Refused, SourceError
from backend.core.schemas import ReplayIndexMsg
from backend.models.store import check_frame_rate, check_recording
from backend.recording.errors import RecordingError
from backend.recording.index import IndexCache
from backend.recording.reader import frames_rate_hz
from backend.sources.replay import SPEED_RANGE, ReplaySource, check_speed

log = logging.getLogger(__name__)

router = APIRouter(prefix="/replay", tags=["replay"], responses=REFUSALS)

# Built indexes of recordings, by (path, size, mtime): one build per file per process.
INDEXES = IndexCache(size=4)


def _prewarm(path: Path) -> None:
    """Build the index of a replay just loaded, so the timeline's first GET finds it."""
    try:
        INDEXES.get(path)
    except Exception:  # the GET says what is wrong; a failed warm-up is only logged
        log.warning("indexing %s for the timeline failed", path, exc_info=True)


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


# Numbers are strict: a JSON string ("5") or a bool (true) is not a number of seconds or a
# rate, and the refusal says what is. Infinity and NaN, which Python's JSON parser reads,
# pass validation on purpose: the command refuses them with the range it accepts (for a
# seek only the loaded recording knows it), and they are audited as text (``_audit_number``)
# so no record carries a value JSON cannot hold.
def _number(accepted: str, *, nullable: bool = False) -> BeforeValidator:
    def check(value: Any) -> Any:
        if value is None and nullable:
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            got = "null" if value is None else json.dumps(value)[:40]
            raise ValueError(f"expected a JSON number: {accepted}; got {got}")
        return value

    return BeforeValidator(check)


SPEED_TEXT = f"{SPEED_RANGE[0]}..{SPEED_RANGE[1]:g} x real time"
Speed = Annotated[StrictFloat, _number(SPEED_TEXT)]
MaybeSpeed = Annotated[StrictFloat | None,
                       _number(f"{SPEED_TEXT} or null (as fast as possible)", nullable=True)]
Seconds = Annotated[StrictFloat, _number("seconds since the start, 0..the recording's duration")]


class LoadRequest(_Body):
    name: CleanStr = Field(description="a recording name from GET /api/v1/recordings")
    speed: MaybeSpeed = Field(1.0, description="0.1..20 x real time, or null for as fast as "
                              "possible")
    paused: bool = Field(False, description="load paused at the start")
    loop: bool = Field(False, description="start again at the end (POST /replay/loop "
                       "changes it)")


class SeekRequest(_Body):
    t_s: Seconds = Field(description="seconds since the start of the recording, 0..its "
                         "duration")


class LoopRequest(_Body):
    on: StrictBool = Field(description="true: the replay starts again at its end")


class StepRequest(_Body):
    cycles: Literal[-1, 1] = Field(description="+1: the next leg cycle boundary, -1: the "
                                   "previous one")


class SpeedRequest(_Body):
    x: Speed = Field(description="playback rate, 0.1..20 x real time")


def _audit_number(value: float | None) -> float | str | None:
    return value if value is None or math.isfinite(value) else str(value)


def _check_model(ctx: Any, source: ReplaySource, name: str) -> None:
    """Refuse (409) a recording the running model cannot classify: another robot profile or
    packet kind, or (a window model) frames slower than it learnt from; the message names
    the model's and the recording's (as ``gaitwise replay``)."""
    bank = getattr(ctx.runtime.engine, "bank", None)
    if bank is None:
        return
    try:
        check_recording(bank, source.metadata, where="the console runs")
        check_frame_rate(bank, frames_rate_hz(source.track.block.t_ns),
                         where="the console runs", source=f"the recording {name}")
    except ModelFileError as exc:
        raise Refused("not_available", f"cannot replay {name} with the running model: {exc}",
                      field="name") from None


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
            check_speed(body.speed)
        except ValueError as exc:
            raise Refused("invalid", str(exc), field="speed") from None
        try:
            path = resolve_recording(ctx.settings.recordings_dir, body.name)
        except HTTPException as exc:
            raise Refused("invalid", str(exc.detail), field="name") from None
        try:
            source = ReplaySource(path, speed=body.speed, loop=body.loop)
        except (ValueError, SourceError, OSError) as exc:
            raise Refused("invalid", f"cannot replay {body.name}: {exc}", field="name") from None
        except Exception as exc:  # the file is untrusted input: its faults are a refusal
            log.exception("reading %s for replay failed", path)
            raise Refused("invalid", f"cannot replay {body.name}: {type(exc).__name__}: {exc}",
                          field="name") from None
        _check_model(ctx, source, body.name)
        if body.paused:
            source.pause()
        ctx.runtime.switch_source(source, source_name=f"replay:{path.name}")
        threading.Thread(target=_prewarm, args=(path,), name="replay-index",
                         daemon=True).start()
        return source.info()

    args = {**body.model_dump(), "speed": _audit_number(body.speed)}
    return run_command(ctx.runtime, auth, "replay_load", act, args=args)


@router.post("/play", response_model=CommandResult, summary="Play (resume) the replay")
@command("replay_play")
def play(ctx: CtxDep, auth: AuthDep) -> CommandResult:
    """A replay at its end (not looping) plays again from the start."""
    def act() -> dict[str, Any]:
        src = _replay(ctx)
        if src.ended or src.info()["finished"]:  # (ended: also if loop was set after)
            ctx.runtime.seek_replay(0)
        src.resume()
        return _replay(ctx).info()

    return run_command(ctx.runtime, auth, "replay_play", act)


@router.post("/loop", response_model=CommandResult, summary="Loop the replay, or not")
@command("replay_loop")
def loop(body: LoopRequest, ctx: CtxDep, auth: AuthDep) -> CommandResult:
    """With ``on`` the replay starts again at its end (the pipeline goes on, it is not
    rebuilt); a replay that already ended plays again on ``POST /replay/play``."""
    def act() -> dict[str, Any]:
        src = _replay(ctx)
        src.set_loop(body.on)
        return src.info()

    return run_command(ctx.runtime, auth, "replay_loop", act, args=body.model_dump())


@router.post("/step", response_model=CommandResult, summary="Step one leg cycle")
@command("replay_step")
def step(body: StepRequest, ctx: CtxDep, auth: AuthDep) -> CommandResult:
    """Pauses the replay and seeks to the next (+1) or previous (-1) boundary of the
    reference leg's cycle (one packet), rebuilding the pipeline there as a seek does."""
    def act() -> dict[str, Any]:
        src = _replay(ctx)
        src.pause()
        ctx.runtime.seek_replay(src.step_target_ns(body.cycles))
        return _replay(ctx).info()

    return run_command(ctx.runtime, auth, "replay_step", act, args=body.model_dump())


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
        src = _replay(ctx)
        duration_s = src.duration_ns / 1e9
        # Checked in seconds before any conversion: 1e308 s or Infinity would overflow ns.
        if not (math.isfinite(body.t_s) and 0 <= body.t_s <= duration_s):
            raise Refused("invalid", f"cannot seek to t_s={body.t_s!r}: {src.path.name} lasts "
                          f"{duration_s:.3f} s; accepted 0..{duration_s:.3f} s since its start",
                          field="t_s")
        try:
            ctx.runtime.seek_replay(min(int(round(body.t_s * 1e9)), src.duration_ns))
        except ValueError as exc:
            raise Refused("invalid", str(exc), field="t_s") from None
        return _replay(ctx).info()

    return run_command(ctx.runtime, auth, "replay_seek", act,
                       args={"t_s": _audit_number(body.t_s)})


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

    return run_command(ctx.runtime, auth, "replay_speed", act, args={"x": _audit_number(body.x)})


@router.get("/index", response_model=ReplayIndexMsg, summary="The loaded recording's index")
def index(ctx: CtxDep) -> ReplayIndexMsg:
    """The whole loaded recording for the timeline: its duration, terrain stretches (truth
    where the recording has it, and the estimate it recorded), gait switches, operator
    commands and events, in seconds since its first frame (the replay's position). Built once
    per file (cached by path, size and mtime) and bounded: at most ``max_bands`` stretches a
    row and 2000 markers (``thinned`` and ``notes`` say when). A damaged file is indexed as
    far as it can be read (``complete``: false, ``problem``). 409 ``no_replay`` when no
    replay is loaded. Anyone may read it."""
    src = ctx.runtime.source
    if not isinstance(src, ReplaySource):
        raise RefusedHTTP(Refused("no_replay", "no replay is loaded, so there is no recording "
                                  "to index: POST /api/v1/replay/load first"))
    builds = INDEXES.builds
    try:
        built = INDEXES.get(src.path)
    except FileNotFoundError:
        raise RefusedHTTP(Refused("not_available", f"the loaded recording {src.path.name} is "
                                  "no longer on disk; load it again")) from None
    except Exception as exc:  # the file is untrusted input: its faults are a refusal
        if not isinstance(exc, RecordingError | OSError | ValueError):
            log.exception("indexing %s failed", src.path)
        raise RefusedHTTP(Refused("not_available", f"cannot index {src.path.name}: {exc}")) \
            from None
    return ReplayIndexMsg.model_validate({**built.to_dict(), "cached": INDEXES.builds == builds})
