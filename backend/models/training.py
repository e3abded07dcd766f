"""Training and storing the classifier bank (issue 3, sec. 2: ``gaitwise train``).

- ``default_model(settings)``: the bank the console runs with. Loaded from
  ``settings.models_dir / "default.json"``; when there is none (a fresh clone), trained from a
  simulated training set in seconds, with a progress bar, and saved, so ``make run`` needs no
  setup.
- ``simulated_training_runs``: walks on changing terrain (patchwork courses of the thesis's
  four terrains, and a walk into the sea) for each walking gait of Table 5-1, plus a swim
  from deep water up the beach for the swim gait.
- ``train_from_recordings``: the same from recorded runs with ground truth.
- ``save_bank`` / ``load_bank``: a JSON file holding the bank (``ClassifierBank.to_dict``),
  the per-gait likelihood calibration the Bayes filter uses, how it was trained, and the model
  hash, checked on load so a damaged or hand-edited file is refused with a clear message.
- ``training_fingerprint``: a hash of the training recipe (the simulated training set's
  description, the simulator's parameter constants, the bank format), stored in the model's
  training notes; ``default_model`` retrains a cached model whose fingerprint differs, so a
  recalibrated simulator or a new training set does not keep serving a stale model.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from backend.core.settings import Settings
from pipeline.bank import ClassifierBank
from pipeline.identify.trust import GaitCalibration
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.frames import FrameBlock

log = logging.getLogger(__name__)

MODEL_FILE = "default.json"
WALK_GAITS: tuple[str, ...] = ("A", "B", "C", "D")
LAND_TERRAINS: tuple[str, ...] = ("concrete", "grass", "dry_sand", "wet_sand")
# Patches of 15 leg cycles, as the classification experiments use: long enough for the
# time-dependent cost to see each terrain, short enough for every terrain to recur.
PATCH_CYCLES = 15.0
PATCHES_PER_WALK = 36
SWIM_ASHORE_S = 90.0
# Walking into the sea: without it the walking classifiers cannot name surf or water, so
# the robot would never switch to swimming (on the beach course it then wades for minutes).
WADE_IN_S = 40.0
Run = tuple[FrameBlock, Sequence[str], Sequence[str]]
ProgressCallback = Callable[[float, str], None]


# Bump when the training code changes what it learns from the same recipe (the fingerprint
# cannot see code, only the constants below, the simulator's parameters and the bank format).
RECIPE_VERSION = 1


class ModelFileError(ValueError):
    """A model file cannot be used (missing, corrupt, another version, hash mismatch)."""


# ---------------------------------------------------------------- training sets


def simulated_training_runs(
    *,
    seed: int = 0,
    gaits: Sequence[str] | None = None,
    n_patches: int | None = None,
    terrains: Sequence[str] = LAND_TERRAINS,
    swim: bool = True,
    wade: bool = True,
    leg_type: str = "rhex",
    progress: ProgressCallback | None = None,
) -> list[Run]:
    """Labelled simulated walks: per walking gait a patchwork walk and a walk into the sea;
    and a swim ashore.

    Parameters
    ----------
    seed : int
        Base seed; run i uses ``seed + i`` for the course and the simulator.
    gaits : sequence of str, optional
        Walking gaits to train (default ``WALK_GAITS``: Table 5-1's A..D).
    n_patches : int, optional
        Patches per patchwork course, each ``PATCH_CYCLES`` leg cycles (default
        ``PATCHES_PER_WALK``).
    terrains : sequence of str
        Terrains of the patchwork courses.
    swim : bool
        Also swim from deep water through the surf onto wet sand, for the swim classifier
        (classes water, surf, wet sand) that tells the robot when it is ashore.
    wade : bool
        Per walking gait, also walk from wet sand through the surf into deep water
        (``WADE_IN_S`` seconds), so the walking classifiers know surf and water.

    Returns
    -------
    list of (FrameBlock, gaits per frame, terrain per frame)
    """
    from backend.sim.courses import Course, get_course
    from backend.sim.simulate import simulate

    gaits = tuple(WALK_GAITS if gaits is None else gaits)
    n_patches = PATCHES_PER_WALK if n_patches is None else n_patches
    runs: list[Run] = []
    total = len(gaits) + (1 if swim else 0)
    sea = Course(name="wade-in", patches=(("wet_sand", 3.0), ("surf", 6.0), ("water", 30.0)))
    for i, gait in enumerate(gaits):
        course = get_course(
            "patchwork",
            seed=seed + i,
            transition_cycles=PATCH_CYCLES,
            n_patches=n_patches,
            terrains=tuple(terrains),
        )
        run = simulate(course, gait, seed=seed + i, distance_m=course.length_m, leg_type=leg_type)
        runs.append((run.frames, run.truth.gait.tolist(), run.truth.terrain.tolist()))
        if wade:
            # Its own run (no temporal difference across runs), with its own seed.
            run = simulate(sea, gait, seed=seed + 1000 + i, duration_s=WADE_IN_S, leg_type=leg_type)
            runs.append((run.frames, run.truth.gait.tolist(), run.truth.terrain.tolist()))
        if progress is not None:
            progress((i + 1) / total, f"simulated {gait} on {course.name}")
    if swim:
        ashore = Course(name="ashore", patches=(("water", 8.0), ("surf", 6.0), ("wet_sand", 30.0)))
        run = simulate(
            ashore, "swim", seed=seed + len(gaits), duration_s=SWIM_ASHORE_S, leg_type=leg_type
        )
        runs.append((run.frames, run.truth.gait.tolist(), run.truth.terrain.tolist()))
        if progress is not None:
            progress(1.0, "simulated swim ashore")
    return runs


def recording_runs(paths: Sequence[Path | str]) -> list[Run]:
    """Labelled runs from recordings (``backend.recording``); each needs ground truth."""
    from backend.recording.reader import SENSORS, TRUTH, Recording

    runs: list[Run] = []
    for path in paths:
        rec = Recording.open(path, topics={SENSORS, TRUTH})
        track = rec.sensors()
        truth = rec.messages(TRUTH)
        if not truth:
            raise ValueError(
                f"recording {path} has no ground truth ({TRUTH}); training names the "
                "clusters from true terrain labels, so use simulated runs or labelled data"
            )
        t_truth = np.array([int(m["t_ns"]) for m in truth], dtype=np.int64)
        names = [str(m["terrain"]) for m in truth]
        # The truth sample at or before each frame (truth travels beside every frame).
        idx = np.clip(
            np.searchsorted(t_truth, track.block.t_ns, side="right") - 1, 0, len(names) - 1
        )
        runs.append((track.block, track.gaits, [names[i] for i in idx]))
    return runs


# ---------------------------------------------------------------- training


def train_bank(
    runs: Sequence[Run],
    *,
    classifier: str = "linear",
    seed: int = 0,
    progress: ProgressCallback | None = None,
    source: str = "simulated",
    n_components: int = 2,
) -> ClassifierBank:
    """A bank (one classifier per gait) with its likelihood calibration attached.

    The calibration (``GaitAdaptation.train``) is stored on the bank as ``bank.calibration``
    so ``save_bank`` writes it and ``GaitAdaptation(bank)`` uses it. ``n_components`` is the
    number of PCA features per gait (thesis: 2).
    """
    cfg = PipelineConfig(classifier=classifier)

    def on_gait(done: int, total: int, gait: str) -> None:
        if progress is not None:
            progress(done / max(total, 1), f"trained the {gait} classifier")

    engine = GaitAdaptation.train(
        runs, config=cfg, random_state=seed, progress=on_gait, n_components=n_components
    )
    bank = engine.bank
    assert isinstance(bank, ClassifierBank)
    bank.calibration = engine.calibration  # type: ignore[attr-defined]
    bank.training = {  # type: ignore[attr-defined]
        "source": source,
        "classifier": classifier,
        "seed": seed,
        "n_runs": len(runs),
        "n_components": n_components,
        "gaits": list(bank.gaits),
        "skipped": dict(bank.skipped),
    }
    return bank


def train_simulated(
    *,
    classifier: str = "linear",
    seed: int = 0,
    progress: bool | ProgressCallback = True,
    n_components: int = 2,
    n_patches: int | None = None,
) -> ClassifierBank:
    """Train on the simulated training set, with a rich progress bar (or a callback)."""
    with _progress(progress) as report:
        runs = simulated_training_runs(
            seed=seed, n_patches=n_patches, progress=lambda f, m: report(0.3 * f, m)
        )
        bank = train_bank(
            runs,
            classifier=classifier,
            seed=seed,
            n_components=n_components,
            progress=lambda f, m: report(0.3 + 0.7 * f, m),
        )
    kw: dict[str, Any] = {"seed": seed, "classifier": classifier,
                          "n_components": n_components, "n_patches": n_patches}
    bank.training["n_patches"] = n_patches  # type: ignore[attr-defined]
    bank.training["fingerprint"] = training_fingerprint(**kw)  # type: ignore[attr-defined]
    bank.training["fingerprint_parts"] = fingerprint_parts(**kw)  # type: ignore[attr-defined]
    return bank


def train_from_recordings(
    paths: Sequence[Path | str],
    *,
    classifier: str = "linear",
    seed: int = 0,
    progress: bool | ProgressCallback = True,
    n_components: int = 2,
) -> ClassifierBank:
    """Train on recorded runs that carry ground truth (simulated recordings)."""
    if not paths:
        raise ValueError("give at least one recording to train from")
    with _progress(progress) as report:
        report(0.0, f"reading {len(paths)} recording(s)")
        runs = recording_runs(paths)
        return train_bank(
            runs,
            classifier=classifier,
            seed=seed,
            source="recordings",
            n_components=n_components,
            progress=lambda f, m: report(0.1 + 0.9 * f, m),
        )


# ---------------------------------------------------------------- fingerprint


def _digest(obj: object) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def _module_constants(module: Any) -> dict[str, Any]:
    """A module's public UPPER_CASE constants (numbers, strings, tuples, dicts, arrays)."""
    out: dict[str, Any] = {}
    for name in sorted(vars(module)):
        if not name.isupper() or name.startswith("_"):
            continue
        value = getattr(module, name)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if isinstance(value, (bool, int, float, str, tuple, list, dict, frozenset)):
            out[name] = sorted(value) if isinstance(value, frozenset) else value
    return out


def fingerprint_parts(
    *,
    seed: int = 0,
    classifier: str = "linear",
    n_components: int = 2,
    n_patches: int | None = None,
) -> dict[str, str]:
    """The hashed parts of the training recipe of ``train_simulated``.

    Returns
    -------
    dict with keys ``training_set`` (the simulated training set's description and the
    training options), ``simulator_params`` (``backend.sim.params``'s constants) and
    ``bank_format`` (``pipeline.bank``'s format and version), each a SHA-256 hex digest.
    """
    from backend.sim import params
    from pipeline import bank as bank_module

    training_set = {
        "recipe_version": RECIPE_VERSION,
        "walk_gaits": list(WALK_GAITS),
        "land_terrains": list(LAND_TERRAINS),
        "patch_cycles": PATCH_CYCLES,
        "patches_per_walk": PATCHES_PER_WALK if n_patches is None else n_patches,
        "swim_ashore_s": SWIM_ASHORE_S,
        "wade_in_s": WADE_IN_S,
        "seed": seed,
        "classifier": classifier,
        "n_components": n_components,
    }
    return {
        "training_set": _digest(training_set),
        "simulator_params": _digest(_module_constants(params)),
        "bank_format": _digest([bank_module.FORMAT, bank_module.VERSION]),
    }


def training_fingerprint(
    *,
    seed: int = 0,
    classifier: str = "linear",
    n_components: int = 2,
    n_patches: int | None = None,
) -> str:
    """SHA-256 of ``fingerprint_parts``: equal iff the simulated model would be trained the
    same way (same training set, simulator parameters and bank format)."""
    return _digest(fingerprint_parts(seed=seed, classifier=classifier,
                                     n_components=n_components, n_patches=n_patches))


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


# ---------------------------------------------------------------- files


def model_hash(bank: ClassifierBank) -> str:
    """The bank's SHA-256 (``ClassifierBank.model_hash``), recorded in MCAP metadata."""
    return bank.model_hash()


def save_bank(bank: ClassifierBank, path: Path | str) -> str:
    """Write the bank, its calibration and training notes to ``path`` atomically.

    Returns the model hash. A crash mid-write leaves the previous file intact (the JSON is
    written to a temporary file in the same directory and renamed over it).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    calibration = getattr(bank, "calibration", None) or {}
    doc = bank.to_dict()
    digest = bank.model_hash()
    doc["model_hash"] = digest
    doc["calibration"] = {g: c.to_dict() for g, c in sorted(calibration.items())}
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


def load_bank(path: Path | str) -> ClassifierBank:
    """Read a model file written by ``save_bank``; ``ModelFileError`` says what is wrong."""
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
        calibration = {
            str(g): GaitCalibration.from_dict(c) for g, c in (doc.get("calibration") or {}).items()
        }
    except (AttributeError, TypeError, ValueError) as exc:
        raise ModelFileError(
            f"model file {p} has a malformed calibration ({exc}); {hint}"
        ) from None
    bank.calibration = calibration  # type: ignore[attr-defined]
    bank.training = dict(doc.get("training") or {})  # type: ignore[attr-defined]
    return bank


def default_model_path(settings: Settings) -> Path:
    return Path(settings.models_dir) / MODEL_FILE


def default_model(
    settings: Settings, *, progress: bool | ProgressCallback = True
) -> ClassifierBank:
    """The console's model: loaded if saved, else trained on the simulated set and saved.

    A saved file that cannot be used (an older version, corrupt) is moved aside to
    ``default.json.bad`` and a new model is trained, so the console always starts. A saved
    simulated model whose training-recipe fingerprint (``training_fingerprint``) differs
    from the current recipe's (``stale_reason``) is retrained with its own options and
    overwritten, with a one-line warning saying what changed.
    """
    path = default_model_path(settings)
    if path.exists():
        try:
            cached = load_bank(path)
        except ModelFileError as exc:
            bad = path.with_name(path.name + ".bad")
            log.warning("%s; moved it to %s and training a new default model", exc, bad)
            os.replace(path, bad)
        else:
            why = stale_reason(cached)
            if why is None:
                return cached
            log.warning("default model %s is stale (%s); retraining it", path, why)
            bank = train_simulated(progress=progress, **_recipe_options(cached))
            save_bank(bank, path)
            return bank
    bank = train_simulated(seed=settings.seed, progress=progress)
    save_bank(bank, path)
    return bank


def train_default(
    settings: Settings, *, progress: ProgressCallback | None = None
) -> ClassifierBank:
    """Retrain the default model and save it (the console's "train" button)."""
    bank = train_simulated(seed=settings.seed, progress=progress if progress is not None else False)
    save_bank(bank, default_model_path(settings))
    return bank


# ---------------------------------------------------------------- progress


class _progress:
    """Context manager giving ``report(fraction, message)``: a rich bar, a callback, or nothing."""

    def __init__(self, progress: bool | ProgressCallback) -> None:
        self._given = progress
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> ProgressCallback:
        if callable(self._given):
            return self._given
        if not self._given:
            return lambda fraction, message: None
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            transient=False,
        )
        self._bar.start()
        self._task = self._bar.add_task("training the classifier bank", total=1.0)

        def report(fraction: float, message: str) -> None:
            self._bar.update(
                self._task, completed=min(max(fraction, 0.0), 1.0), description=message
            )

        return report

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()
