"""The model store: trained classifier banks on disk, and the console's default model.

- ``save_bank`` / ``load_bank``: a JSON file holding the bank (``ClassifierBank.to_dict``),
  the per-gait trust the Bayes filter uses, how it was trained, and the model hash, checked
  on load so a damaged or hand-edited file is refused with a clear message.
- ``training_fingerprint``: a hash of the training recipe (the simulated training set's
  description, the simulator's parameter constants, the bank format), stored in the model's
  training notes.
- ``console_model(settings, profile=...)``: the bank the console (serve, replay) runs, checked
  against the source's robot profile, and the file names given from the console go to.
- ``default_model(settings)``: the bank the console runs with by default. When there is none
  (a fresh clone), trained from the simulated training set with a progress bar, and saved, so
  ``make run`` needs no setup; a cached model whose recipe changed is retrained.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import platformdirs

from backend.core.errors import ModelFileError
from backend.core.settings import Settings
from backend.models.learn import measured_utility
from backend.models.training import (
    ProgressCallback,
    fingerprint_parts,
    train_simulated,
    training_fingerprint,
)
from backend.models.training_sets import profiles_agree, robot_profile
from pipeline.bank import ClassifierBank
from pipeline.frames import FRAME_PERIOD_NS
from pipeline.identify.trust import GaitTrust
from pipeline.windows import GRID_RATE_HZ

log = logging.getLogger(__name__)

MODEL_FILE = "default.json"
# The model file around the bank: 2 added the robot profile, cluster names from labels and
# measured terrain properties (in "training"); 3 the profile's sensors are those the training
# logs had (2 listed all 13 even for an IMU-only log, so a 2 file from recordings is checked
# on joint names only). Files without the key are version 1 and load (they have none of
# those); a newer version is refused.
MODEL_FILE_VERSION = 3
# What the stderr notice promises (measured: `gaitwise train --simulated`, 2-core machine).
TRAINING_ESTIMATE_S = 20


def _recipe_options(bank: ClassifierBank) -> dict[str, Any]:
    """The ``train_simulated`` options a bank was trained with (from its training notes)."""
    notes = getattr(bank, "training", None) or {}
    n_patches = notes.get("n_patches")
    return {
        "seed": int(notes.get("seed", 0)),
        "classifier": str(notes.get("classifier", "linear")),
        "n_components": int(notes.get("n_components", 2)),
        "n_patches": None if n_patches is None else int(n_patches),
    }


def stale_reason(bank: ClassifierBank) -> str | None:
    """Why a saved simulated model is not what ``train_simulated`` would now train with its
    own options (seed, classifier, components, patches), or None if it is current.

    Only models trained on the simulated set are judged: one trained from recordings has no
    recipe this code could repeat, so it is never called stale.
    """
    notes = getattr(bank, "training", None) or {}
    if notes.get("source", "simulated") != "simulated":
        return None
    stored = notes.get("fingerprint")
    if stored is None:
        return "it has no training-recipe fingerprint (saved by an older gaitwise)"
    options = _recipe_options(bank)
    if stored == training_fingerprint(**options):
        return None
    now = fingerprint_parts(**options)
    before = notes.get("fingerprint_parts") or {}
    labels = {"training_set": "the simulated training set",
              "simulator_params": "the simulator parameters",
              "bank_format": "the bank format"}
    changed = [labels[k] for k, v in now.items() if before.get(k) != v]
    return (", ".join(changed) if changed else "the training recipe") + " changed since"


def model_hash(bank: ClassifierBank) -> str:
    """The bank's SHA-256 (``ClassifierBank.model_hash``), recorded in MCAP metadata."""
    return bank.model_hash()


def save_bank(bank: ClassifierBank, path: Path | str) -> str:
    """Write the bank, its trust and training notes to ``path`` atomically.

    Returns the model hash. A crash mid-write leaves the previous file intact (the JSON is
    written to a temporary file in the same directory and renamed over it).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    trust = getattr(bank, "trust", None) or {}
    doc = bank.to_dict()
    digest = bank.model_hash()
    doc["model_hash"] = digest
    doc["model_file_version"] = MODEL_FILE_VERSION
    doc["trust"] = {g: c.to_dict() for g, c in sorted(trust.items())}
    doc["training"] = getattr(bank, "training", None) or {}
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, separators=(",", ":"))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return digest


TRAIN_ON_THIS_ROBOT = "train one on this robot's logs with `gaitwise train --recordings ...`"
TRAIN_FOR_THE_SIMULATOR = ("the simulator is the hexapod: give --model a model trained on it "
                           "(`gaitwise train --simulated -o FILE`)")


def check_profile(bank: ClassifierBank, profile: dict[str, Any], *, where: str = "",
                  advice: str = TRAIN_ON_THIS_ROBOT) -> None:
    """ModelFileError unless the bank was trained on this robot profile (sensors, joints).

    A model without a profile is the simulator's (all 13 sensors, gaitwise's joints); one
    whose profile has no sensors (from recordings, saved before they were recorded), or a
    profile without them (a CSV import made before imports named them), is checked on joint
    names only.
    """
    trained = (getattr(bank, "training", None) or {}).get("profile") or robot_profile()
    _refuse_other_profile(trained, profile, where=where, advice=advice)


def _refuse_other_profile(trained: dict[str, Any], profile: dict[str, Any], *, where: str,
                          advice: str) -> None:
    """``check_profile`` on a model's profile (``trained``) itself."""
    differs = profiles_agree(trained, profile)
    if differs is not None:
        key = "sensors" if differs == "sensors" else "joint_names"
        raise ModelFileError(
            f"model {where or 'file'} was trained on another robot profile: its {differs} "
            f"are {list(trained[key])}, this robot's are {list(profile[key])}; {advice}")


def model_packets(bank: Any) -> tuple[str, float]:
    """(packets, window_s) the bank was trained on: "cycle" (leg cycles, the default and
    every model saved before the option) or "window" with its window length in seconds."""
    notes = getattr(bank, "training", None) or {}
    kind = str(notes.get("packets") or "cycle")
    window_s = notes.get("window_s")
    return kind, float(window_s) if isinstance(window_s, (int, float)) and window_s > 0 else 1.0


def model_window_rate(bank: Any) -> float:
    """The window grid's rate (Hz) the bank's window packets were cut on: 50 Hz for every
    model saved before it was stored (all were cut on 50 Hz) and for leg-cycle models."""
    notes = getattr(bank, "training", None) or {}
    rate = notes.get("window_rate_hz")
    return float(rate) if isinstance(rate, (int, float)) and not isinstance(rate, bool) \
        and rate > 0 else GRID_RATE_HZ


# The simulator's frames are on the 50 Hz grid:
# (rate, how a refusal names the source), for ``check_frame_rate``.
SIMULATOR_FRAMES = (1e9 / FRAME_PERIOD_NS, "the simulator (its frames are on a 50 Hz grid)")


def link_frames(grid_hz: float) -> tuple[float, str]:
    """The live link's frames on a robot profile's ``link.grid_hz`` (50 Hz unless set), for
    ``check_frame_rate``: its refusal then says where the rate is set."""
    return float(grid_hz), (f"the live link (its frames are on a {grid_hz:g} Hz grid: the "
                            "robot profile's link.grid_hz, which can be set to the rate the "
                            "model learnt from)")


# A source whose frames come this much slower than the model's window grid is refused: its
# windows read smoother than the ones the model learnt (``pipeline.windows``: a log slower
# than the grid). 10 %: a 200 Hz IMU logged at 196 Hz is still on its grid.
RATE_TOLERANCE = 0.9


def check_frame_rate(bank: Any, frame_rate_hz: float | None, *, where: str = "",
                     source: str = "this source") -> None:
    """ModelFileError when ``bank`` learnt its time windows from frames faster than the
    source's (``frame_rate_hz``; None or NaN: not known, not checked).

    A window model trained on a 200 Hz IMU (``import-ros2`` keeps the IMU's rate) learnt the
    vibration up to 100 Hz; a 50 Hz source (the live link's grid, the simulator, a 50 Hz log)
    has none above 25 Hz, so every window would read smoother than any it was trained on and
    be named by that difference, silently. What it learnt from is the slower of its grid and
    its slowest training log (a 30 Hz log trains on the 50 Hz grid, reading smoother there,
    and replays on it alike). A model saved before it stored its logs' rate is checked only
    when its grid is faster than 50 Hz (every slower log trained on 50). Leg-cycle models
    resample each cycle onto its own points and are not checked.
    """
    if model_packets(bank)[0] != "window" or frame_rate_hz is None \
            or not frame_rate_hz == frame_rate_hz:  # NaN: a source too short to tell
        return
    grid = model_window_rate(bank)
    logs = (getattr(bank, "training", None) or {}).get("log_rate_hz")
    if isinstance(logs, (int, float)) and not isinstance(logs, bool) and logs > 0:
        learnt = min(grid, float(logs))
    elif grid > GRID_RATE_HZ:
        learnt = grid
        logs = None
    else:
        return
    if frame_rate_hz >= RATE_TOLERANCE * learnt:
        return
    raise ModelFileError(
        f"model {where or 'file'} learnt its windows from frames at {learnt:.3g} Hz (on a "
        f"{grid:g} Hz grid), but {source} gives frames at {frame_rate_hz:.3g} Hz: its "
        "windows would read smoother than any it learnt; train a model on a grid this slow "
        "(`gaitwise train --recordings ... --packets window --window-rate "
        f"{max(1, int(frame_rate_hz)):d}`)"
        + ("" if logs is not None else "; this model was saved before gaitwise stored its "
           "logs' rate: if they were as slow as this source, retraining it stores it"))


def _packets_text(kind: str, window_s: float) -> str:
    return "leg-cycle packets" if kind == "cycle" else f"{window_s:g} s window packets"


def check_packets(bank: Any, packets: str, window_s: float, *, where: str = "",
                  theirs: str = "the pipeline asks for") -> None:
    """ModelFileError unless the bank was trained on this packet kind (and window length):
    its matrices are laid out for one kind (13 x 30 samples over phase, or 13 x 3 window
    statistics), so the other cannot be classified. (The windows' grid rate is not
    checked: an engine for the model always runs on the model's, ``engine_factory``.)"""
    kind, ws = model_packets(bank)
    if kind != packets or (kind == "window" and abs(ws - window_s) > 1e-9):
        raise ModelFileError(
            f"model {where or 'file'} was trained on {_packets_text(kind, ws)}, but {theirs} "
            f"{_packets_text(packets, window_s)}; train one for them with "
            "`gaitwise train --recordings ... --packets "
            f"{packets}{f' --window-s {window_s:g}' if packets == 'window' else ''}`")


def recording_packets(metadata: dict[str, Any]) -> tuple[str, float] | None:
    """(packets, window_s) of the pipeline a recording was made with, if its metadata says."""
    cfg = metadata.get("config")
    table = cfg.get("pipeline", cfg) if isinstance(cfg, dict) else None
    if not isinstance(table, dict) or "packets" not in table:
        return None
    window_s = table.get("window_s", 1.0)
    return str(table["packets"]), float(window_s) if isinstance(window_s, (int, float)) \
        else 1.0


def check_recording(bank: Any, metadata: dict[str, Any], *, where: str = "") -> None:
    """ModelFileError unless ``bank`` can run on a recording with this metadata: the same
    robot profile (sensors, joint names) and, when the recording states the pipeline it was
    made with, the same packet kind. Each message names the model's and the recording's."""
    check_profile(bank, robot_profile(metadata), where=where)
    made = recording_packets(metadata)
    if made is not None:
        check_packets(bank, *made, where=where, theirs="the recording was made with")


def load_bank(path: Path | str, *, profile: dict[str, Any] | None = None) -> ClassifierBank:
    """Read a model file written by ``save_bank``; ``ModelFileError`` says what is wrong.

    With ``profile`` (``training_sets.robot_profile``), a model trained on another robot
    profile is refused.
    """
    p = Path(path)
    hint = "retrain it with `gaitwise train`"
    if not p.is_file():
        raise ModelFileError(f"model file {p} does not exist; {hint}")
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"model file {p} is corrupt ({exc}); {hint}") from None
    if not isinstance(doc, dict):
        raise ModelFileError(f"model file {p} is not a gaitwise model (not a JSON object); {hint}")
    version = doc.get("model_file_version", 1)
    if not isinstance(version, int) or not 1 <= version <= MODEL_FILE_VERSION:
        raise ModelFileError(f"model file {p} has model file version {version!r}; this "
                             f"gaitwise reads versions 1..{MODEL_FILE_VERSION}; {hint} or "
                             "upgrade gaitwise")
    try:
        bank = ClassifierBank.from_dict(doc)
    except ValueError as exc:
        raise ModelFileError(f"model file {p} cannot be used: {exc}; {hint}") from None
    stored = doc.get("model_hash")
    if stored is not None and stored != bank.model_hash():
        raise ModelFileError(
            f"model file {p} was changed after it was saved (model hash mismatch); {hint}"
        )
    try:
        trust = {
            str(g): GaitTrust.from_dict(c) for g, c in (doc.get("trust") or {}).items()
        }
    except (AttributeError, TypeError, ValueError) as exc:
        raise ModelFileError(
            f"model file {p} has a malformed trust ({exc}); {hint}"
        ) from None
    bank.trust = trust  # type: ignore[attr-defined]
    bank.training = dict(doc.get("training") or {})  # type: ignore[attr-defined]
    trained_on = bank.training.get("profile")  # type: ignore[attr-defined]
    if version < 3 and isinstance(trained_on, dict) and "sensors" in trained_on:
        # Its sensors are the 13 packet rows, not what the logs had: unknown, not compared
        # (and not written back as known when the file is saved again).
        bank.training["profile"] = {  # type: ignore[attr-defined]
            k: v for k, v in trained_on.items() if k != "sensors"}
    try:
        bank.measured = measured_utility(bank)  # type: ignore[attr-defined]
    except (AttributeError, TypeError, ValueError) as exc:
        raise ModelFileError(
            f"model file {p} has malformed terrain properties ({exc}); {hint}") from None
    if profile is not None:
        check_profile(bank, profile, where=f"file {p}")
    for note in bank.notes:  # e.g. an older file without the unknown-terrain test
        log.warning("model file %s: %s", p, note)
    return bank


def models_dir(settings: Settings) -> Path:
    """Where trained models live: ``settings.models_dir``, else the per-user cache folder."""
    if settings.models_dir is not None:
        return Path(settings.models_dir)
    return Path(platformdirs.user_cache_dir("gaitwise", appauthor=False)) / "models"


def default_model_path(settings: Settings) -> Path:
    """The operator's chosen model (``gaitwise train`` writes it); may not exist."""
    return models_dir(settings) / MODEL_FILE


def simulated_model_path(settings: Settings) -> Path:
    """The cached model of the simulated training set, keyed by its recipe's fingerprint.

    A changed recipe (training set, simulator parameters, bank format) is another file, so
    a stale model is never served and never overwritten by a different one.
    """
    digest = training_fingerprint(seed=settings.seed)
    return models_dir(settings) / f"simulated-seed{settings.seed}-{digest[:16]}.json"


def default_model(
    settings: Settings, *, progress: bool | ProgressCallback = True
) -> ClassifierBank:
    """The console's model: the operator's chosen one, else the simulated set's (cached).

    The chosen model (``default_model_path``) is used when it loads; one that cannot be used
    (an older version, corrupt) is moved aside to ``default.json.bad`` with a warning; a
    chosen simulated model whose recipe changed (``stale_reason``) is retrained with its own
    options. Without a chosen model the simulated training set's model is loaded from the
    cache, or trained once and cached; training says so on stderr, terminal or not.
    """
    path = default_model_path(settings)
    if path.exists():
        try:
            chosen = load_bank(path)
        except ModelFileError as exc:
            bad = path.with_name(path.name + ".bad")
            log.warning("%s; moved it to %s and using the simulated training set's model",
                        exc, bad)
            os.replace(path, bad)
        else:
            why = stale_reason(chosen)
            if why is None:
                return chosen
            log.warning("gaitwise: the model %s is stale (%s); retraining it with its own "
                        "options", path, why)
            bank = train_simulated(progress=progress, **_recipe_options(chosen))
            save_bank(bank, path)
            return bank
    cached = simulated_model_path(settings)
    if cached.exists():
        try:
            return load_bank(cached)
        except ModelFileError as exc:
            log.warning("%s; training it again", exc)
    log.warning("gaitwise: training the default model from the simulated training set "
                "(about %d s, once; cached in %s)", TRAINING_ESTIMATE_S, cached.parent)
    bank = train_simulated(seed=settings.seed, progress=progress)
    save_bank(bank, cached)
    return bank


def console_model(
    settings: Settings, *, profile: dict[str, Any] | None = None,
    progress: bool | ProgressCallback = True, advice: str = TRAIN_ON_THIS_ROBOT,
    frames: tuple[float | None, str] | None = None,
) -> tuple[ClassifierBank, Path]:
    """The bank ``serve`` / ``replay`` run and the file the console saves names to.

    ``settings.model`` when given (it must load), else ``default_model``; the file is then
    the per-user default model (``default_model_path``), so names given in the console make
    the named model the operator's chosen one. With ``profile`` (the source's
    ``training_sets.robot_profile``) a model of another robot profile is refused
    (``ModelFileError``, one line saying which sensors or joint names differ), and with
    ``frames`` (the source's frame rate in Hz and how to name the source: ``SIMULATOR_FRAMES``,
    ``link_frames``, ``api.app.source_frame_rate``) a window model that learnt from faster
    frames (``check_frame_rate``).
    """
    rate, source = frames if frames is not None else (None, "this source")
    if settings.model is not None:
        path = Path(settings.model)
        bank = load_bank(path)
        if profile is not None:
            check_profile(bank, profile, where=f"file {path}", advice=advice)
        check_frame_rate(bank, rate, where=f"file {path}", source=source)
        return bank, path
    path = default_model_path(settings)
    if profile is not None and not path.exists():
        # the simulated training set's model has the simulator's profile: a recording of
        # another robot is refused before that model is trained for it (~10 s, for nothing)
        _refuse_other_profile(robot_profile(), profile,
                              where="(the simulated training set's)", advice=advice)
    bank = default_model(settings, progress=progress)
    if profile is not None:
        check_profile(bank, profile, where=f"file {path}" if path.exists() else
                      "(the simulated training set's)", advice=advice)
    check_frame_rate(bank, rate, where=f"file {path}" if path.exists() else
                     "(the simulated training set's)", source=source)
    return bank, path


def train_default(
    settings: Settings, *, progress: ProgressCallback | None = None
) -> ClassifierBank:
    """Retrain the simulated training set's model and cache it (the console's "train" button).

    The operator's chosen model, if any, is left alone; the console runs the new model.
    """
    bank = train_simulated(seed=settings.seed, progress=progress if progress is not None else False)
    path = simulated_model_path(settings)
    save_bank(bank, path)
    bank.model_path = path  # type: ignore[attr-defined]  # where console names go now
    return bank
