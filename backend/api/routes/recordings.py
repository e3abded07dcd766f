"""Recordings: list, start, stop, download (MCAP, and the .rrd saved beside it)."""

from __future__ import annotations

import os
import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import REFUSALS, AuthDep, CommandResult, CtxDep, command, run_command
from backend.api.fields import CleanStr
from backend.core.errors import Refused
from backend.models.engines import model_hash_of as model_hash
from backend.recording.catalogue import describe
from backend.recording.writer import recording_path

router = APIRouter(prefix="/recordings", tags=["recordings"])

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,200}\.(mcap|rrd)$")


class StartRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: CleanStr = Field("", max_length=500)


class StartRecordingRequest(StartRequest):
    folder: CleanStr | None = Field(
        None, max_length=1024,
        description="record into this existing, writable folder (an absolute path on the "
        "console's machine) instead of the recordings folder, e.g. another disk when that "
        "one is full; the recordings list and downloads still show only the recordings "
        "folder")


def recording_folder(default: Path, folder: str | None) -> Path:
    """The folder a new recording goes to: ``default``, or ``folder`` if it is an absolute
    path to an existing folder this process can write (``Refused`` naming the problem)."""
    if folder is None:
        return default
    path = Path(folder)
    if not path.is_absolute():
        raise Refused("invalid", f"folder must be an absolute path to an existing folder, "
                      f"got {folder!r}")
    try:
        is_dir = path.is_dir()
    except OSError as exc:
        raise Refused("cannot_record", f"cannot use folder {folder!r}: {exc.strerror}") from None
    if not is_dir:
        raise Refused("cannot_record", f"folder {folder!r} does not exist or is not a folder")
    if not os.access(path, os.W_OK | os.X_OK):
        raise Refused("cannot_record", f"folder {folder!r} is not writable by the console")
    return path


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


_STAMP = re.compile(r"^\d{8}T\d{6}Z")


def _started(path: Path) -> str:
    """Sort key: the UTC start stamp a recording's name begins with (``recording_path``);
    for other names (imports, copies) the file's modification time in the same format."""
    m = _STAMP.match(path.name)
    if m:
        return m.group(0)
    try:
        mtime = path.stat().st_mtime
    except OSError:
        return ""
    return datetime.fromtimestamp(mtime, UTC).strftime("%Y%m%dT%H%M%SZ")


def recording_files(folder: Path) -> list[Path]:
    """Every *.mcap in ``folder`` and its direct subfolders (as ``list_recordings`` finds
    them), newest first."""
    files = [f for f in {*folder.glob("*.mcap"), *folder.glob("*/*.mcap")} if f.is_file()]
    return sorted(files, key=lambda q: (_started(q), q.name, str(q)), reverse=True)


@router.get("", summary="List recorded runs, newest first")
def list_runs(ctx: CtxDep,
              limit: Annotated[int, Query(ge=1, le=500, description="rows per page, 1..500")] = 50,
              offset: Annotated[int, Query(ge=0, description="rows to skip (0 = newest)")] = 0,
              ) -> dict[str, Any]:
    """One page of the *.mcap files in the recordings folder, newest first (by the start
    time in the name, else the file's time), each with course, seed, duration, terrains,
    gaits, switches and operator commands; ``status`` is ok, unfinished or broken.
    ``{"items": [...], "total": N, "offset": k, "limit": n}``; only the page's files are
    read (their summaries), so a large folder lists as fast as a small one."""

    folder = ctx.settings.recordings_dir
    files = recording_files(folder) if folder.is_dir() else []
    current = ctx.runtime.recorder_sink
    rows = []
    for path in files[offset:offset + limit]:
        info = describe(path)
        row = info.to_dict()
        row["recording_now"] = bool(current and current.path
                                    and Path(current.path).resolve() == path.resolve())
        rrd = path.with_suffix(".rrd")
        row["rrd"] = rrd.name if rrd.is_file() else None
        rows.append(row)
    return {"items": rows, "total": len(files), "offset": offset, "limit": limit}


@router.post("/start", response_model=CommandResult, responses=REFUSALS,
             summary="Start a new recording")
@command("recording_start")
def start(ctx: CtxDep, auth: AuthDep,
          body: StartRecordingRequest | None = None) -> CommandResult:
    """A new file in the recordings folder (or in ``folder``). After a recording failed
    (disk full: ``recorder.status`` is ``failed`` in the state) this starts a new one."""
    rt = ctx.runtime

    def act() -> dict[str, Any]:
        folder = recording_folder(ctx.settings.recordings_dir, body.folder if body else None)
        try:
            path = new_recording_path(ctx, folder=folder)
            sink = rt.start_recording(path, recording_metadata(ctx))
        except RuntimeError as exc:  # a recording is running (and has not failed)
            raise Refused("busy", f"{exc}; stop it first") from None
        except OSError as exc:
            raise Refused("cannot_record", f"cannot record to {folder}: {exc}") from None
        return {"name": sink.path.name if sink.path else None,
                "path": str(sink.path) if sink.path else None}

    args = {"folder": body.folder} if body and body.folder is not None else None
    return run_command(rt, auth, "recording_start", act, args=args,
                       reason=body.reason if body else "")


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


def new_recording_path(ctx: Any, *, folder: Path | None = None) -> Path:

    s = ctx.settings
    # The name says what is recorded now: the simulator's course, a replay (also one loaded
    # over REST) or the live robot (its runs were named "replay").
    kind = str(ctx.runtime.source_name).split(":", 1)[0]
    course = s.course if kind == "sim" else kind if kind in ("replay", "robot") else "run"
    return recording_path(folder or s.recordings_dir, course=course, seed=s.seed)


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
    out = {"config": config, "course": s.course, "seed": s.seed, "leg_type": s.leg_type,
           "source": ctx.runtime.source_name,
           "initial_gait": getattr(engine, "current_gait", None),
           "model_hash": digest or ctx.services.get("model_hash")}
    # the source's (the runtime's reading, following a replay load): a model trained on it fits
    profile = getattr(ctx.runtime, "profile", None)
    if profile:  # the live robot's (or a replayed log's) joints and sensors
        out["joint_names"] = list(profile["joint_names"])
        # None: not known (a replayed CSV import made before imports named them), and so
        # read back (``robot_profile``), not taken for all 13
        out["sensors"] = list(profile["sensors"]) if "sensors" in profile else None
    return out
