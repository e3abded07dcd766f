"""Training the classifier bank (``gaitwise train``): one classifier per gait.

- ``train_bank``: a bank from labelled runs (``backend.models.training_sets``), with the
  per-gait trust (temperature, prior, confusion) the Bayes filter uses attached.
- ``train_simulated``: on the simulated training set, with a progress bar.
- ``train_from_recordings``: on any recordings, without ground truth (unsupervised, the
  clusters "terrain 1..K" until ``--label`` names them; truth, when present, only scores).

Saving, loading and the console's default model are ``backend.models.store``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from backend.models import learn
from backend.models import training_sets as ts
from backend.models.training_sets import (
    LoggedRun,
    ProgressCallback,
    Run,
    logged_runs,
    simulated_training_runs,
)
from backend.recording.reader import frames_rate_hz
from backend.sim import params
from pipeline import bank as bank_module
from pipeline.bank import ClassifierBank
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.learning import measure_trust, packetize_unlabelled, self_labels
from pipeline.windows import (
    GRID_RATE_HZ,
    PACKET_WORDS,
    WindowPacketizer,
    grid_rate_for,
    log_rate_hz,
)

__all__ = ["ProgressCallback", "fingerprint_parts", "train_bank", "train_from_recordings",
           "train_simulated", "training_fingerprint"]

# Bump when the training code changes what it learns from the same recipe (the fingerprint
# cannot see code, only the training set's constants, the simulator's parameters and the
# bank format).
RECIPE_VERSION = 1

# Features per packet kind when the caller does not say: (principal axes kept, which ones).
# Leg-cycle packets keep the thesis's two largest axes; time windows (robots without a leg
# phase: 13 x 3 statistics, not 390 samples) the four largest. Windows kept the four most
# persistent in time until the window packets were made rate-independent (2a847f9): that choice
# had been measured on DogSurf packets whose concrete stood apart by its sample rate. On the
# corrected packets the largest axes do better for TDC linear on real and simulated windows
# (backend.experiments.window_ablation --select, on 614ac0f: real held-out 40.5 vs 36.0 %,
# beating k-means and GMM on 4 vs 1 of 5 seeds; simulator 90.4 vs 79.6 %, 5 vs 2 of 5).
FEATURES_BY_PACKETS: dict[str, tuple[int, str]] = {"cycle": (2, "variance"),
                                                   "window": (4, "variance")}


def train_bank(
    runs: Sequence[Run],
    *,
    classifier: str = "linear",
    seed: int = 0,
    progress: ProgressCallback | None = None,
    source: str = "simulated",
    n_components: int = 2,
) -> ClassifierBank:
    """A bank (one classifier per gait) with its likelihood trust attached.

    The trust (``GaitAdaptation.train``) is stored on the bank as ``bank.trust``
    so ``save_bank`` writes it and ``GaitAdaptation(bank)`` uses it. ``n_components`` is the
    number of PCA features per gait (thesis: 2).
    """
    cfg = PipelineConfig(classifier=classifier)

    def on_gait(done: float, total: int, gait: str) -> None:
        if progress is not None:
            progress(done / max(total, 1), f"trained the {gait} classifier")

    engine = GaitAdaptation.train(
        runs, config=cfg, random_state=seed, progress=on_gait, n_components=n_components
    )
    bank = engine.bank
    assert isinstance(bank, ClassifierBank)
    bank.trust = engine.trust  # type: ignore[attr-defined]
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
    n_components: int | None = None,
    n_terrains: int | None = None,
    labels: Sequence[learn.Label] = (),
    min_packets: int = 20,
    packets: str = "cycle",
    window_s: float = 1.0,
    window_rate_hz: float | None = None,
    select: str | None = None,
    min_gaits: int = 1,
) -> ClassifierBank:
    """Train on any recordings without ground truth (thesis sec. 5.1.3, unsupervised).

    Per gait the packets are clustered by the time-dependent cost into ``n_terrains``
    clusters (None: K chosen per gait, ``pipeline.clustering.choose_k``), named
    "terrain 1..K" unless ``labels`` name them. ``packets``/``window_s`` are
    ``PipelineConfig``'s: one packet per leg cycle, or per time window (robots without a leg
    phase); the model stores them, and an engine built from it cuts packets the same way.
    ``window_rate_hz`` is the windows' grid rate (None: picked from the recordings,
    ``pipeline.windows.grid_rate_for``: the slowest one's frame rate, at least 50 Hz), stored
    too.
    ``n_components``/``select`` (None: by packet kind, ``FEATURES_BY_PACKETS``): cycles keep the
    thesis's 2 largest principal axes; windows the 4 largest, the setting measured on real
    switching sequences (``backend.experiments.real``).
    The bank's training notes hold the K scan,
    the labelling, the measured terrain properties per (gait, cluster), the robot profile,
    and, when a recording has /robot/truth, the score against it (never used to train).
    ``min_gaits``: recordings that walk fewer gaits are refused before any clustering (the
    CLI asks for 2 unless --single-gait: a one-gait model can never switch gait).

    Raises
    ------
    ValueError
        No gait could be trained (each gait's reason: cycles it had vs needs, constant
        signals), recordings of different robot profiles, bad labels, or fewer gaits
        walked than ``min_gaits``.
    """
    if not paths:
        raise ValueError("give at least one recording to train from")
    if n_terrains is not None and n_terrains < 1:
        raise ValueError(f"--terrains must be >= 1, got {n_terrains}")
    # The same checks as the pipeline's (window_s in (0, 60] s, a known packet kind, a rate
    # in (0, 1000] Hz).
    PipelineConfig(packets=packets, window_s=window_s,
                   window_rate_hz=GRID_RATE_HZ if window_rate_hz is None else window_rate_hz)
    default_nc, default_select = FEATURES_BY_PACKETS[packets]
    n_components = default_nc if n_components is None else n_components
    select = default_select if select is None else select
    unit = "leg cycles" if packets == "cycle" else f"{window_s:g} s windows"
    word = PACKET_WORDS[packets]  # what a packet is, in messages
    with _progress(progress) as report:
        report(0.0, f"reading {len(paths)} recording(s)")
        runs = logged_runs(paths)
        profile, differs = runs[0].profile, None
        for r in runs[1:]:  # against what the recordings so far have said
            differs = ts.profiles_agree(profile, r.profile)
            if differs is not None:
                break
            profile = ts.common_profile([profile, r.profile])
        if differs is not None:
            raise ValueError(f"the recordings come from different robot profiles ({differs} "
                             "differ): " + "; ".join(
                                 f"{r.path.name}: joints {r.profile['joint_names']}, sensors "
                                 f"{r.profile.get('sensors', 'not recorded')}" for r in runs))
        learn.check_labels(labels, runs)
        rate = GRID_RATE_HZ
        slowest: float | None = None  # the slowest log's frame rate (Hz), window models
        if packets == "window":
            _check_window_holds_samples(window_s, runs)
            # measured as the checks measure a source (its first frames), so a log is
            # never refused on the model it trained
            firsts = [frames_rate_hz(r.block.t_ns) for r in runs]
            finite = [x for x in firsts if math.isfinite(x)]
            slowest = round(min(finite), 3) if finite else None
            rate = (grid_rate_for([log_rate_hz(r.block.t_ns) for r in runs])
                    if window_rate_hz is None else float(window_rate_hz))
        report(0.15, f"read {len(runs)} recording(s)")
        per_run = []
        for i, r in enumerate(runs):
            per_run.append(packetize_unlabelled([(r.block, r.gaits)], packets=packets,
                                                window_s=window_s, rate_hz=rate))
            report(0.15 + 0.15 * (i + 1) / len(runs), f"cut {r.path.name} into {unit}")
        found = [p for pk in per_run for p in pk]
        if not found:
            raise ValueError(
                "the recordings gave no usable leg cycles (too short, or the legs never "
                "turned; a robot without a leg encoder trains with --packets window)"
                if packets == "cycle" else
                f"the recordings gave no usable {window_s:g} s windows (shorter than a window, "
                "or every window has gaps or bad samples)")
        walked = sorted({p.gait for p in found})
        n = sum(p.gait == walked[0] for p in found)
        # (a gait with too few packets is left to the bank, whose message says how many)
        if len(walked) < min_gaits and n >= bank_module.packets_needed(
                n_terrains, classifier=classifier, min_packets=min_packets):
            raise ValueError(one_gait_refusal(walked[0], f"{n} {word}",
                                              "the recordings walk no other gait"))

        def on_gait(done: float, total: int, gait: str) -> None:
            what = "clustered" if done == int(done) else "clustering"
            report(0.3 + 0.6 * done / max(total, 1), f"{what} the {gait} {word}")

        bank = ClassifierBank().fit(found, classifier=classifier, n_classes=n_terrains,
                                    random_state=seed, progress=on_gait,
                                    n_components=n_components, min_packets=min_packets,
                                    select=select)
        report(0.9, "matching clusters across gait switches")
        match = learn.match_across_gaits(bank, per_run)
        learn.unify_names(bank, match)
        named = learn.apply_labels(bank, labels, runs, per_run)
        propagated = learn.propagate_names(bank, match)
        floor = PipelineConfig().likelihood_floor
        bank.trust = measure_trust(bank, *self_labels(bank, found), floor=floor)  # type: ignore[attr-defined]
        report(0.92, "measuring terrain properties")
        without_power = [r.path.name for r in runs if not learn.has_power_source(r)]
        properties = learn.measure_properties(bank, runs, per_run)
        score = learn.score_against_truth(bank, runs, per_run, seed=seed)
        links_score = learn.score_links(bank, runs, per_run, match)
        if score is not None and links_score is not None:
            score["cross_gait_links"] = links_score
        report(1.0, "done")
    bank.training = {  # type: ignore[attr-defined]
        "source": "recordings",
        "unsupervised": True,
        "recordings": [str(r.path) for r in runs],
        "classifier": classifier,
        "seed": seed,
        "n_runs": len(runs),
        "n_components": n_components,
        "axes": select,
        "n_terrains": n_terrains,
        "packets": packets,
        "window_s": window_s if packets == "window" else None,
        "window_rate_hz": rate if packets == "window" else None,
        # what a source's frames are checked against (store.check_frame_rate)
        "log_rate_hz": slowest,
        "k_criterion": "largest K before the first whose shortest cluster dwell is under "
                       f"3 consecutive {word} (or a cluster under 2 % of the {word}); K = 1 "
                       "when K = 2 fails",
        "k_scan": {g: bank.model(g).info.get("k_scan") for g in bank.gaits},
        "gaits": list(bank.gaits),
        "skipped": dict(bank.skipped),
        "labels": named,
        "cross_gait": {**match.to_dict(), "names_propagated": propagated},
        "properties": properties,
        "speed_source": ("/robot/truth speed_mps" if any(r.speed_mps is not None for r in runs)
                         else None),
        "power_source": "battery V x A" if len(without_power) < len(runs) else None,
        "recordings_without_power": without_power,
        "profile": profile,
        "score": score,
    }
    bank.measured = learn.measured_utility(bank)  # type: ignore[attr-defined]
    return bank


def one_gait_refusal(gait: str, had: str, others: str) -> str:
    """Why a model of one gait is refused (``had``: what it was trained on; ``others``: why
    no other gait was)."""
    return (f"only gait {gait} could be trained ({had}; {others}): a model with one gait can "
            "never switch gait; record the other gaits too, or pass --single-gait to train it "
            "for terrain identification only")


def _check_window_holds_samples(window_s: float, runs: Sequence[LoggedRun]) -> None:
    """Refuse, before any cutting, a window too short to hold a usable packet's samples at a
    recording's own rate (else every window is dropped, found out only after the whole cut:
    over a minute for an hour of logs at 1 ms windows)."""
    pk = WindowPacketizer()
    need = pk.min_samples
    intervals = []
    for r in runs:
        t = np.asarray(r.block.t_ns, dtype=np.int64)
        if t.size >= 2:
            intervals.append((float(np.median(np.diff(t))) / 1e9, r))
    if intervals:  # the slowest recording's: a window it holds, every recording holds
        dt, r = max(intervals, key=lambda p: p[0])
        if dt * 1e9 > pk.max_gap_ns:
            # every step would be a data gap (no window usable, whatever its length)
            raise ValueError(
                f"{r.path.name} has a frame every {dt:.3g} s, further apart than the "
                f"{pk.max_gap_ns / 1e9:g} s that window packets bridge (a longer step is a "
                f"data gap): window packets need a log of at least "
                f"{1e9 / pk.max_gap_ns:g} Hz")
        if dt > 0 and window_s < need * dt * (1 - 1e-9):  # (3 x 0.003 is 0.009000...01)
            # the shortest window said, rounded *up* to 3 digits, so it is itself accepted
            digits = 2 - math.floor(math.log10(need * dt))
            least = math.ceil(need * dt * 10 ** digits - 1e-6) / 10 ** digits
            raise ValueError(
                f"--window-s {window_s:g} s holds fewer than {need} samples of {r.path.name} "
                f"(one every {dt:.3g} s): give --window-s of at least {least:g} s")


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
    training_set = {
        "recipe_version": RECIPE_VERSION,
        "walk_gaits": list(ts.WALK_GAITS),
        "land_terrains": list(ts.LAND_TERRAINS),
        "patch_cycles": ts.PATCH_CYCLES,
        "patches_per_walk": ts.PATCHES_PER_WALK if n_patches is None else n_patches,
        "swim_ashore_s": ts.SWIM_ASHORE_S,
        "wade_in_s": ts.WADE_IN_S,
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


# ---------------------------------------------------------------- progress


class _progress:
    """Context manager giving ``report(fraction, message)``: a callback, nothing (False), or
    (True) progress on stderr: a rich bar on a terminal, else one line every ~10 % (so a log
    or a CI job still sees that training is alive and how far it got)."""

    STEP = 0.1

    def __init__(self, progress: bool | ProgressCallback) -> None:
        self._given = progress
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> ProgressCallback:
        if callable(self._given):
            return self._given
        if not self._given:
            return lambda fraction, message: None
        if not sys.stderr.isatty():
            return _LineProgress(self.STEP)
        # Only when a bar is shown: rich is ~0.1-0.3 s of imports that `gaitwise serve` on a
        # trained model (which imports this module via the store) never needs.
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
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


class _LineProgress:
    """``report(fraction, message)`` printing a line to stderr each time another ``step`` of
    the work is done: ``gaitwise: training 30 % (clustered the B cycles, 12 s)``."""

    def __init__(self, step: float) -> None:
        self._step = step
        self._next = step
        self._t0 = time.monotonic()

    def __call__(self, fraction: float, message: str) -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        if fraction + 1e-9 < self._next:
            return
        self._next = (int(fraction / self._step + 1e-9) + 1) * self._step
        print(f"gaitwise: training {100 * fraction:3.0f} % ({message}, "
              f"{time.monotonic() - self._t0:.0f} s)", file=sys.stderr, flush=True)
