"""Training from the console: start a job, watch its progress, read its result.

One job at a time runs in a background thread (training takes seconds to minutes and must not
hold up the loop or the server). ``POST /training/start`` calls
``backend.models.store.train_default`` (retrains the default model on the simulated set and
saves it; ``progress(fraction, message)``); ``POST /training/name-stretch`` names a stretch of
a recording (the one the pipeline called unknown) as a terrain and retrains the running model
with it (``backend.models.stretch``), saved to the model file the console loaded. When a job
is done the live pipeline switches to the new model (an ``/operator/event`` ``model_updated``
says so, with the model hash). ``GET /training/status`` (or ``/progress``) follows the job.
"""

from __future__ import annotations

import copy
import json
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field, StrictFloat

from backend.api.deps import REFUSALS, AuthDep, CommandResult, CtxDep, command, run_command
from backend.api.fields import CleanStr
from backend.api.routes.recordings import resolve_recording
from backend.core.errors import Refused
from backend.models import store as training
from backend.models.engines import engine_for, model_hash_of
from backend.models.learn import measured_utility, rename_terrain
from backend.models.stretch import (
    known_clusters,
    read_stretch,
    retrain_with_stretch,
    stretch_share_unknown,
)
from backend.sources.replay import ReplaySource
from pipeline.bank import ClassifierBank
from pipeline.engine import GaitAdaptation

log = logging.getLogger(__name__)
router = APIRouter(prefix="/training", tags=["training"])


class TrainingRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: CleanStr = Field("", max_length=500)


class NameRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    terrain: CleanStr = Field(min_length=1, max_length=40,
                              description="the cluster's current name, e.g. 'terrain 2'")
    name: CleanStr = Field(min_length=1, max_length=40, description="its new name, e.g. "
                           "dry_sand (a letter, then letters, digits, '_', '-', spaces)")
    gait: CleanStr | None = Field(None, max_length=40, description="only this gait's "
                                  "cluster (default: every gait with a cluster of that name)")
    start_s: float | None = Field(None, description="the stretch of the timeline the "
                                  "operator picked (recorded with the name)")
    end_s: float | None = None
    reason: CleanStr = Field("", max_length=500)


class StretchRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: CleanStr = Field(min_length=1, max_length=40, description="the terrain the stretch "
                           "is, e.g. gravel (a letter, then letters, digits, '_', '-', spaces); "
                           "a new name adds a terrain, a known one adds the stretch to it")
    start_s: StrictFloat = Field(description="start of the stretch, seconds since the "
                                 "recording's first sensor frame")
    end_s: StrictFloat = Field(description="its end (after start_s)")
    recording: CleanStr | None = Field(None, max_length=200, description="a recording name "
                                       "from GET /api/v1/recordings (default: the replay "
                                       "loaded, else the run being recorded)")
    reason: CleanStr = Field("", max_length=500)


class TrainingStatus(BaseModel):
    job: str = Field("train", description="train (the simulated set) or name_stretch")
    state: str = Field(description="idle, running, done or failed")
    progress: float = Field(0.0, description="0..1")
    message: str = ""
    started_s: float | None = None
    elapsed_s: float | None = None
    error: str | None = None


def _summary(result: Any) -> dict[str, Any]:
    if isinstance(result, ClassifierBank):
        return {**_bank_names(result),
                "training": dict(getattr(result, "training", None) or {})}
    for name in ("summary", "to_dict"):
        fn = getattr(result, name, None)
        if callable(fn):
            try:
                out = fn()
                if isinstance(out, dict):
                    return out
            except Exception:  # a summary is a nicety; never fail the job over it
                log.exception("training result %s() failed", name)
    if isinstance(result, dict):
        return result
    return {"type": type(result).__name__, "repr": repr(result)[:500]}


def _bank_names(bank: ClassifierBank) -> dict[str, Any]:
    """A bank's hash, gaits and cluster names: per gait (``classes``) and all (``terrains``).
    (Until 5c3c975 ``terrains`` read an attribute banks do not have: always [].)"""
    classes = {g: list(bank.model(g).class_names) for g in bank.gaits}
    return {"model_hash": bank.model_hash(), "gaits": list(bank.gaits), "classes": classes,
            "terrains": sorted({n for names in classes.values() for n in names})}


class TrainingJob:
    """One background training run and what the console may ask about it."""

    def __init__(self, work: Callable[[Callable[[float, str], None]], Any], *,
                 on_done: Callable[[Any], None] | None = None, kind: str = "train") -> None:
        self._work = work
        self._on_done = on_done
        self.kind = kind
        self._lock = threading.Lock()
        self.state = "idle"
        self.progress = 0.0
        self.message = ""
        self.error: str | None = None
        self.result: Any = None
        self._t0: float | None = None
        self._t1: float | None = None
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self.state == "running"

    def start(self) -> None:
        with self._lock:
            if self.state == "running":
                raise Refused("busy", "a training job is already running; watch "
                              "GET /api/v1/training/progress")
            self.state, self.progress, self.message, self.error = "running", 0.0, "starting", None
            self.result, self._t0, self._t1 = None, time.monotonic(), None
        self._thread = threading.Thread(target=self._run, name="gaitwise-training", daemon=True)
        self._thread.start()

    def _report(self, fraction: float, message: str = "") -> None:
        self.progress = min(max(float(fraction), 0.0), 1.0)
        self.message = message

    def _run(self) -> None:
        try:
            result = self._work(self._report)
        except Exception as exc:
            log.exception("training failed")
            self.state, self.error, self._t1 = "failed", f"{type(exc).__name__}: {exc}", \
                time.monotonic()
            return
        self.result, self.progress, self.message = result, 1.0, "done"
        if self._on_done is not None:
            try:
                self._on_done(result)
            except Exception as exc:
                log.exception("using the trained model failed")
                self.error = f"trained, but not put to use: {type(exc).__name__}: {exc}"
        self.state, self._t1 = "done", time.monotonic()

    def status(self) -> TrainingStatus:
        end = self._t1 if self._t1 is not None else time.monotonic()
        return TrainingStatus(job=self.kind, state=self.state, progress=self.progress,
                              message=self.message,
                              started_s=self._t0,
                              elapsed_s=None if self._t0 is None else end - self._t0,
                              error=self.error)

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)


def default_training_work(settings: Any) -> Callable[[Callable[[float, str], None]], Any]:
    """The job's work: ``backend.models.store.train_default`` or ``default_model``."""

    def work(progress: Callable[[float, str], None]) -> Any:

        train = getattr(training, "train_default", None)
        if callable(train):
            return train(settings, progress=progress)
        progress(0.0, "training the default model")
        return training.default_model(settings)

    return work


def _put_to_use(ctx: Any) -> Callable[[Any], None]:
    """After training: the live pipeline switches to the new model (and says so)."""

    def use(model: Any) -> None:

        engine = engine_for(model)
        ctx.runtime.replace_engine(engine)
        ctx.services["model_hash"] = model_hash_of(engine)
        # Names given from now on go to the file the new model was saved to (none: not saved).
        ctx.services["model_path"] = getattr(model, "model_path", None)
        ctx.runtime.notify("model_updated", "info", "the pipeline now runs the new model",
                           {"model_hash": ctx.services["model_hash"]})

    return use


def _job(ctx: Any) -> TrainingJob:
    job = ctx.services.get("training")
    if job is None:
        job = ctx.services["training"] = TrainingJob(default_training_work(ctx.settings),
                                                     on_done=_put_to_use(ctx))
    return job


def _default_job(ctx: Any) -> TrainingJob:
    """The simulated-set training job (the last job may have been another kind)."""
    job = _job(ctx)
    if job.kind != "train" and not job.running:
        job = ctx.services["training"] = TrainingJob(default_training_work(ctx.settings),
                                                     on_done=_put_to_use(ctx))
    return job


@router.post("/start", response_model=CommandResult, responses=REFUSALS,
             summary="Start training")
@command("training_start")
def start(ctx: CtxDep, auth: AuthDep, body: TrainingRequest | None = None) -> CommandResult:
    """Trains the per-gait classifiers (409 if a job already runs)."""
    job = _default_job(ctx)
    return run_command(ctx.runtime, auth, "training_start", job.start,
                       reason=body.reason if body else "")


@router.get("/progress", response_model=TrainingStatus, summary="Training progress")
def progress(ctx: CtxDep) -> TrainingStatus:
    return _job(ctx).status()


@router.get("/status", response_model=TrainingStatus, summary="Training status")
def status(ctx: CtxDep) -> TrainingStatus:
    """The running or last job (the same as ``/progress``): which job, its state, progress
    0..1 and message, and the error of a failed one."""
    return _job(ctx).status()


@router.get("/model", summary="The running model's clusters")
def running_model(ctx: CtxDep) -> dict[str, Any]:
    """The model the live pipeline runs: its hash, gaits, cluster names per gait (what
    ``POST /training/name`` names and the estimates say), the file it saves to, and what it
    was trained on (packets, window). ``GET /api/v1/terrains`` is the simulator's catalogue,
    not this."""
    bank = getattr(ctx.runtime.engine, "bank", None)
    if not isinstance(bank, ClassifierBank):
        return {"model_hash": None, "gaits": [], "classes": {}, "terrains": [],
                "model_path": None, "packets": None}
    notes = dict(getattr(bank, "training", None) or {})
    path = ctx.services.get("model_path")
    return {**_bank_names(bank), "model_path": None if path is None else str(path),
            "packets": notes.get("packets") or "cycle", "window_s": notes.get("window_s")}


@router.get("/result", summary="The last training result")
def result(ctx: CtxDep) -> dict[str, Any]:
    """The summary of the last finished job (409-free: ``state`` says if there is none)."""
    job = _job(ctx)
    status = job.status().model_dump()
    if job.state != "done":
        return {**status, "result": None}
    return {**status, "result": _summary(job.result)}


def _rename(ctx: Any, body: NameRequest) -> dict[str, Any]:
    """Name a cluster of the running model, and run the renamed model from the next frame."""
    engine = ctx.runtime.engine
    bank = getattr(engine, "bank", None)
    if not isinstance(bank, ClassifierBank) or not isinstance(engine, GaitAdaptation):
        raise Refused("not_available", "the running pipeline has no trained classifier bank "
                      "whose clusters could be named")
    if body.gait is not None and not bank.has_gait(body.gait):
        raise Refused("invalid", f"the model has no classifier for gait {body.gait!r}",
                      valid=bank.gaits)
    gaits = [body.gait] if body.gait is not None else bank.gaits
    gaits = [g for g in gaits if body.terrain in bank.model(g).class_names]
    if not gaits:
        names = sorted({t for g in bank.gaits for t in bank.model(g).class_names})
        raise Refused("invalid", f"no cluster is named {body.terrain!r}", valid=names)
    path = _apply_names(ctx, bank, engine, {g: body.terrain for g in gaits}, body.name,
                        start_s=body.start_s, end_s=body.end_s)
    return {"terrain": body.terrain, "name": body.name, "gaits": gaits,
            "model_hash": ctx.services["model_hash"], "saved_to": None if path is None
            else str(path)}


def _apply_names(ctx: Any, bank: ClassifierBank, engine: GaitAdaptation,
                 clusters: dict[str, str], name: str, *, start_s: float | None,
                 end_s: float | None, extra: dict[str, Any] | None = None) -> Path | None:
    """Name cluster ``clusters[gait]`` of each gait ``name`` in a copy of the running bank,
    save it to the model file the console loaded and run it from the next frame; the file."""
    # A copy: the loop may be classifying with the running bank right now.
    new = copy.deepcopy(bank)
    try:
        for g, old in clusters.items():
            rename_terrain(new, g, new.model(g).class_names.index(old), name)
    except ValueError as exc:
        raise Refused("invalid", str(exc)) from None
    notes = new.training = dict(getattr(new, "training", None) or {})  # type: ignore[attr-defined]
    olds = sorted(set(clusters.values()))
    notes["labels"] = [*(notes.get("labels") or []), {
        "source": "console", "terrain": olds[0] if len(olds) == 1 else olds, "name": name,
        "gaits": list(clusters), "start_s": start_s, "end_s": end_s, **(extra or {})}]
    new.measured = measured_utility(new)  # type: ignore[attr-defined]
    renamed = GaitAdaptation(new, engine.config, initial_gait=engine.current_gait,
                             trust=getattr(new, "trust", None))
    path = ctx.services.get("model_path")
    if path is not None:  # the model file the console loaded keeps the names
        # Saved first (atomically: a temp file renamed over it), so a failed write changes
        # neither the file nor the running model.
        _check_unchanged(Path(path), bank)
        try:
            training.save_bank(new, path)
        except OSError as exc:
            raise Refused("not_available", f"the name was not given: cannot write the model "
                          f"file {path}: {exc.strerror or exc}") from None
        renamed.model_path = path  # type: ignore[attr-defined]
    ctx.runtime.replace_engine(renamed)
    ctx.services["model_hash"] = model_hash_of(renamed)
    return None if path is None else Path(path)


def _check_unchanged(path: Path, running: ClassifierBank) -> None:
    """Refuse to overwrite a model file that no longer holds the running model (trained again
    since the console loaded it): its new model would be lost."""
    if not path.exists():
        return
    try:
        stored = json.loads(path.read_bytes()).get("model_hash")
    except (OSError, ValueError, AttributeError):
        stored = None  # unreadable or damaged: the running model's save repairs it
    if stored is not None and stored != running.model_hash():
        raise Refused("not_available", f"the model file {path} no longer holds the running "
                      "model (it was trained again since the console loaded it); the name "
                      "was not given, so that model is kept: restart the console to run it")


@router.post("/name", response_model=CommandResult, responses=REFUSALS,
             summary="Name a terrain cluster")
@command("name_terrain")
def name_terrain(ctx: CtxDep, auth: AuthDep, body: NameRequest) -> CommandResult:
    """Names a cluster of the running model ("terrain 2" -> "dry_sand"), in every gait that
    has a cluster of that name or in ``gait`` only; the live pipeline runs the renamed model
    from the next frame. Needs the token and the lease; audited."""
    args = body.model_dump(exclude={"reason"}, exclude_none=True)
    return run_command(ctx.runtime, auth, "name_terrain", lambda: _rename(ctx, body),
                       args=args, reason=body.reason)


# -- naming a stretch (the unknown terrain) as a terrain, and retraining -----------------------


def _stretch_recording(ctx: Any, name: str | None) -> Path:
    """The recording that holds the stretch: ``name``, else the replay, else the recording."""
    if name is not None:
        try:
            return resolve_recording(ctx.settings.recordings_dir, name)
        except HTTPException as exc:
            raise Refused("invalid", str(exc.detail), field="recording") from None
    source = ctx.runtime.source
    if isinstance(source, ReplaySource):
        return Path(source.path)
    sink = ctx.runtime.recorder_sink
    if sink is not None and sink.path is not None:
        sink.recorder.flush()  # the stretch just walked is in the file
        return Path(sink.path)
    raise Refused("not_available", "no recording holds the stretch: load a replay, record "
                  "the run, or give 'recording' (GET /api/v1/recordings)", field="recording")


def _name_stretch(ctx: Any, body: StretchRequest) -> dict[str, Any]:
    engine = ctx.runtime.engine
    bank = getattr(engine, "bank", None)
    if not isinstance(bank, ClassifierBank):
        raise Refused("not_available", "the running pipeline has no trained classifier bank "
                      "to teach a terrain")
    job = _job(ctx)
    if job.running:
        raise Refused("busy", "a training job is already running; watch "
                      "GET /api/v1/training/status")
    path = _stretch_recording(ctx, body.recording)
    try:
        stretch = read_stretch(bank, path, body.start_s, body.end_s, body.name)
    except ValueError as exc:
        raise Refused("invalid", str(exc)) from None
    except Exception as exc:  # the recording is untrusted input: its faults are a refusal
        log.exception("reading the stretch of %s failed", path)
        raise Refused("invalid", f"cannot read {path.name}: {type(exc).__name__}: {exc}",
                      field="recording") from None
    flagged = stretch_share_unknown(bank, stretch)
    known = known_clusters(bank, stretch, flagged)
    if known is not None and isinstance(engine, GaitAdaptation):
        # Ground the model knows as one cluster ("this was gravel" over terrain 2): the
        # operator names that cluster. Retraining would add a second cluster for the same
        # ground, which then never wins (the old one holds its packets).
        renames = {g: c for g, (c, _share) in known.items() if c != stretch.name}
        where = {g: {"cluster": c, "share": round(share, 3)} for g, (c, share) in known.items()}
        path_saved = None
        if renames:
            path_saved = _apply_names(ctx, bank, engine, renames, stretch.name,
                                      start_s=stretch.start_s, end_s=stretch.end_s,
                                      extra={"recording": path.name, "named_by": "stretch"})
        return {"name": stretch.name, "recording": path.name, "start_s": stretch.start_s,
                "end_s": stretch.end_s, "packets": stretch.gaits(), "flagged_unknown": flagged,
                "named_cluster": where, "retrained": False,
                "saved_to": None if path_saved is None else str(path_saved),
                "note": (f"the stretch is known ground: {_shares_text(known)}; "
                         + (f"named {stretch.name!r}, no retraining" if renames else
                            f"already named {stretch.name!r}, nothing changed"))}
    model_path = ctx.services.get("model_path")
    seed = int(getattr(ctx.settings, "seed", 0) or 0)

    def work(progress: Callable[[float, str], None]) -> Any:
        return retrain_with_stretch(bank, stretch, seed=seed, progress=progress)

    def use(model: Any) -> None:
        if model_path is not None:  # the model file the console loaded keeps the terrain
            _check_unchanged(Path(model_path), bank)
            training.save_bank(model, model_path)
            model.model_path = model_path
        _put_to_use(ctx)(model)

    new_job = TrainingJob(work, on_done=use, kind="name_stretch")
    ctx.services["training"] = new_job
    new_job.start()
    return {"name": stretch.name, "recording": path.name, "start_s": stretch.start_s,
            "end_s": stretch.end_s, "packets": stretch.gaits(),
            "flagged_unknown": flagged, "retrained": True,
            "saves_to": None if model_path is None else str(model_path),
            "status": "GET /api/v1/training/status"}


def _shares_text(known: dict[str, tuple[str, float]]) -> str:
    return ", ".join(f"{100 * share:.0f} % of its gait {g} packets are {c!r}"
                     for g, (c, share) in known.items())


@router.post("/name-stretch", response_model=CommandResult, responses=REFUSALS,
             summary="Name a stretch (e.g. the unknown one) and retrain")
@command("name_stretch")
def name_stretch(ctx: CtxDep, auth: AuthDep, body: StretchRequest) -> CommandResult:
    """Names seconds ``start_s..end_s`` of a recording (default: the replay loaded, else the
    run being recorded) as terrain ``name`` and retrains the running model with it in the
    background: the model's own training packets keep its names, the stretch gets ``name``.
    The stretch is checked now (422: bad name or times, too few packets; 409: a job runs or
    no recording holds it); the job's progress is ``GET /training/status``. When it is done
    the model is saved to the file the console loaded (with the stretch in its training
    notes) and the live pipeline runs it. Needs the token and the lease; audited."""
    args = body.model_dump(exclude={"reason"}, exclude_none=True)
    return run_command(ctx.runtime, auth, "name_stretch", lambda: _name_stretch(ctx, body),
                       args=args, reason=body.reason)
