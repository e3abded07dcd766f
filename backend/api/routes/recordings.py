"""Recordings: list, start, stop, download (MCAP, and the .rrd saved beside it)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import REFUSALS, AuthDep, CommandResult, CtxDep, command, run_command
from backend.api.fields import CleanStr
from backend.core.errors import Refused
from backend.models.engines import model_hash_of as model_hash
from backend.recording.catalogue import list_recordings
from backend.recording.writer import recording_path

router = APIRouter(prefix="/recordings", tags=["recordings"])

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,200}\.(mcap|rrd)$")


class StartRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: CleanStr = Field("", max_length=500)


def resolve_recording(folder: Path, name: str) -> Path:
    """The file ``name`` directly in ``folder`` (or one subfolder); 404 otherwise.

    Only plain file names are accepted, so a request cannot reach outside the folder.
    """
    if not _NAME.match(name):
        raise HTTPException(404, f"no recording {name!r}: names are plain *.mcap / *.rrd "
                            "file names as listed by GET /api/v1/recordings")
    root = folder.resolve()
    for candidate in (root / name, *root.glob(f"*/{name}")):
        if candidate.is_file() and candidate.resolve().parent in (root, *root.iterdir()):
            return candidate
    raise HTTPException(404, f"no recording {name!r} in {folder}")


@router.get("", summary="List recorded runs")
def list_runs(ctx: CtxDep) -> list[dict[str, Any]]:
    """Every *.mcap in the recordings folder with course, seed, duration, terrains, gaits,
    switches and operator commands; ``status`` is ok, unfinished or broken."""

    folder = ctx.settings.recordings_dir
    if not folder.is_dir():
        return []
    current = ctx.runtime.recorder_sink
    rows = []
    for info in list_recordings(folder):
        row = info.to_dict()
        row["recording_now"] = bool(current and current.path and current.path.name == info.name)
        rrd = Path(info.path).with_suffix(".rrd")
        row["rrd"] = rrd.name if rrd.is_file() else None
        rows.append(row)
    return rows


@router.post("/start", response_model=CommandResult, responses=REFUSALS,
             summary="Start a new recording")
@command("recording_start")
def start(ctx: CtxDep, auth: AuthDep, body: StartRequest | None = None) -> CommandResult:
    rt = ctx.runtime

    def act() -> dict[str, Any]:
        current = rt.recorder_sink
        if current is not None:
            raise Refused("busy", f"already recording to {current.path or '?'}; stop it first")
        path = new_recording_path(ctx)
        try:
            sink = rt.start_recording(path, recording_metadata(ctx))
        except OSError as exc:
            raise Refused("cannot_record", f"cannot record to {path}: {exc}") from None
        return {"name": sink.path.name if sink.path else None}

    return run_command(rt, auth, "recording_start", act, reason=body.reason if body else "")


@router.post("/stop", response_model=CommandResult, responses=REFUSALS,
             summary="Finish the current recording")
@command("recording_stop")
def stop(ctx: CtxDep, auth: AuthDep, body: StartRequest | None = None) -> CommandResult:
    rt = ctx.runtime

    def act() -> dict[str, Any]:
        if rt.recorder_sink is None:
            raise Refused("not_recording", "not recording")
        path = rt.recorder_sink.path
        # Audit first so the stop command itself is the last message in the file.
        return {"name": path.name if path else None}

    result = run_command(rt, auth, "recording_stop", act, reason=body.reason if body else "")
    rt.stop_recording()
    rt.publish_state()
    return result


@router.get("/download/{name}", summary="Download a recording (MCAP or .rrd)",
            response_class=FileResponse)
def download(name: str, ctx: CtxDep) -> FileResponse:
    path = resolve_recording(ctx.settings.recordings_dir, name)
    media = "application/octet-stream"
    return FileResponse(path, media_type=media, filename=path.name)


def new_recording_path(ctx: Any) -> Path:

    s = ctx.settings
    course = s.course if s.source == "sim" else "replay"
    return recording_path(s.recordings_dir, course=course, seed=s.seed)


def recording_metadata(ctx: Any) -> dict[str, Any]:
    """The metadata of a recording the runtime makes (at serve startup or over REST).

    ``config`` is the Settings dump plus ``config["pipeline"]``, the engine's
    ``PipelineConfig.to_dict()`` (None without a pipeline): what ``backend.replay.whatif.
    recorded_config`` reads back, so ``gaitwise replay`` re-runs the recording with the
    configuration it was made with. ``model_hash`` is the running engine's model (it changes
    when a freshly trained model replaces the engine).
    """

    s = ctx.settings
    engine = ctx.runtime.engine
    config = s.model_dump(mode="json", exclude={"token"})
    to_dict = getattr(getattr(engine, "config", None), "to_dict", None)
    config["pipeline"] = to_dict() if callable(to_dict) else None
    digest = model_hash(engine) if engine is not None else None
    return {"config": config, "course": s.course, "seed": s.seed, "leg_type": s.leg_type,
            "source": ctx.runtime.source_name,
            "initial_gait": getattr(engine, "current_gait", None),
            "model_hash": digest or ctx.services.get("model_hash")}
