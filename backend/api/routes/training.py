"""Training from the console: start a job, watch its progress, read its result.

One job at a time runs in a background thread (training takes seconds to minutes and must not
hold up the loop or the server). The job calls ``backend.models.store.train_default`` (retrains
the default model on the simulated set and saves it; ``progress(fraction, message)``); when
it is done the live pipeline switches to the new model (an ``/operator/event``
``model_updated`` says so, with the model hash).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import REFUSALS, AuthDep, CommandResult, CtxDep, command, run_command
from backend.api.fields import CleanStr
from backend.core.errors import Refused
from backend.models import store as training
from backend.models.engines import engine_for, model_hash_of

log = logging.getLogger(__name__)
router = APIRouter(prefix="/training", tags=["training"])


class TrainingRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: CleanStr = Field("", max_length=500)


class TrainingStatus(BaseModel):
    state: str = Field(description="idle, running, done or failed")
    progress: float = Field(0.0, description="0..1")
    message: str = ""
    started_s: float | None = None
    elapsed_s: float | None = None
    error: str | None = None


def _summary(result: Any) -> dict[str, Any]:
    if callable(getattr(result, "model_hash", None)):  # a ClassifierBank
        return {"model_hash": result.model_hash(),
                "gaits": list(getattr(result, "gaits", ()) or ()),
                "terrains": list(getattr(result, "terrains", ()) or ()),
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


class TrainingJob:
    """One background training run and what the console may ask about it."""

    def __init__(self, work: Callable[[Callable[[float, str], None]], Any], *,
                 on_done: Callable[[Any], None] | None = None) -> None:
        self._work = work
        self._on_done = on_done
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
        return TrainingStatus(state=self.state, progress=self.progress, message=self.message,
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
        ctx.runtime.notify("model_updated", "info", "the pipeline now runs the new model",
                           {"model_hash": ctx.services["model_hash"]})

    return use


def _job(ctx: Any) -> TrainingJob:
    job = ctx.services.get("training")
    if job is None:
        job = ctx.services["training"] = TrainingJob(default_training_work(ctx.settings),
                                                     on_done=_put_to_use(ctx))
    return job


@router.post("/start", response_model=CommandResult, responses=REFUSALS,
             summary="Start training")
@command("training_start")
def start(ctx: CtxDep, auth: AuthDep, body: TrainingRequest | None = None) -> CommandResult:
    """Trains the per-gait classifiers (409 if a job already runs)."""
    job = _job(ctx)
    return run_command(ctx.runtime, auth, "training_start", job.start,
                       reason=body.reason if body else "")


@router.get("/progress", response_model=TrainingStatus, summary="Training progress")
def progress(ctx: CtxDep) -> TrainingStatus:
    return _job(ctx).status()


@router.get("/result", summary="The last training result")
def result(ctx: CtxDep) -> dict[str, Any]:
    """The summary of the last finished job (409-free: ``state`` says if there is none)."""
    job = _job(ctx)
    status = job.status().model_dump()
    if job.state != "done":
        return {**status, "result": None}
    return {**status, "result": _summary(job.result)}
