"""The thesis's switching-sequence protocol on real data (DogSurf, Unitree Go1 IMU).

The thesis (sec. 5.3.3) learns its separator from unlabelled, time-ordered packets and scores
the decision on sequences whose terrain switches. Here the packets are real: the DogSurf logs
(../shared/data/dogsurf, one run per surface per file; Eterwait/DogSurf, arXiv 2402.03156),
imported with the shipped ``dogsurf`` column map (``backend.sources.csv_import``) and cut into
1 s time-window packets (``pipeline.windows``: the Go1 logs have no leg phase).

Per seed:

- a **training sequence** is built from each surface's first run, a **test sequence** from its
  second run: stretches of 10-40 consecutive windows (uniform, seeded), each from a surface
  drawn at random (never the one before), taken in order from where that run's last stretch
  ended, until a run is used up. Test runs are never seen in training: the scores are on a
  recording the model did not learn from.
- features: ``GaitFeatures`` (standardise the 39 window values, PCA) fitted on the training
  sequence; K = the number of surfaces for every method. The 4 largest principal axes by
  variance are kept (``SELECT``, as the product's window models). Until 2a847f9 the 4 most
  *persistent* in time order were kept (``select="persistence"``, lag-1 autocorrelation): on
  the rate-dependent packets of then, the axis that separated firm from slippery floors was
  only the 6th by variance (r ~0.67, 2nd most persistent). Unsupervised, no constant fitted
  to DogSurf.
- every method is fitted on the training sequence without labels (the supervised logistic
  regression with them: the upper bound); clusters are named by Hungarian matching on the
  training sequence (the thesis's semi-supervised step), then applied to the test sequence.

Scores, per method: ``fit_accuracy`` (Hungarian, on the training sequence it clustered),
``accuracy`` (held-out test sequence, clusters named on training), ``latency`` (median leg...
here windows walked on a new surface until the decision names it; Bayes filter of the engine
over the test posteriors), ``gait_error`` (fraction of test windows whose decided surface maps
to another gait than the true one, ``ASSUMED_GAIT_MAP``), and ``unknown_auroc`` when a reject
option is given (``reject`` hook; None: not measured). The HMM's posteriors are
forward-backward smoothed over the whole sequence (it sees the future; the others do not).

Other robots' logs in the same layout (``<folder>/<surface>/*.csv``, read by the ``dogsurf``
column map or the robot's own, ``columns=``: ``gaitwise experiments --only real --data FOLDER
--columns MAP``; or gaitwise recordings, ``*.mcap``, e.g. ROS 2 bags after ``gaitwise
import-ros2``, whose IMU the windows read) run the same protocol, and nothing they lack is
silent: a run that does not read or has fewer usable windows than one stretch
(``SEG_RANGE[1]``) is left out, a later run of its surface takes its place, a surface with
fewer than two usable runs is left out, runs past the first two are not used; each with its
reason in ``skipped``, printed as a note. Fewer than two surfaces left is
``RealDataMissing``. Windows are cached per folder, map and the runs' sizes and times. A
seed's sequence that misses a surface (a short run ran out first) is in ``missing`` (windows
per surface: ``sequence_windows``); one with fewer than two surfaces cannot be scored and
raises ValueError. The title says DogSurf only for a folder of DogSurf's five surfaces, and
the gait error needs every surface in ``ASSUMED_GAIT_MAP`` (else None, printed n/a: an
unknown name would make it a surface error).

Measured (held-out accuracy, 5 seeds, mean +- sd; wins = seeds on which the TDC variant beats
both k-means and GMM): PCA by variance (before, ec60e4f): TDC linear 42.4 +- 4.9 (2/5), TDC
kNN 42.9 +- 1.7 (2/5), k-means 38.6 +- 5.9, GMM 40.3 +- 6.6. By persistence
(``gaitwise experiments --only real`` on bf5b024): TDC linear 52.1 +- 5.1 (5/5), TDC kNN
46.3 +- 6.5 (5/5; on the sequence it clustered 4/5), k-means 41.9 +- 3.1, GMM 41.3 +- 4.3,
HMM (smoothed) 50.1 +- 4.7, supervised logistic 57.8 +- 5.7.

Those numbers lean on an artifact. DogSurf's concrete is logged at 100 Hz and every other
surface at 50 Hz, and the window packets were then rate-dependent (point samples on the grid:
single frames at 100 Hz, two-frame averages at 50 Hz), so concrete stood apart by processing.
Since 2a847f9 the packets are resampled through a low-pass the same in seconds for every rate
(``pipeline.windows``), and on the same protocol (``gaitwise experiments --only real``):
with the persistent axes TDC linear 35.3 +- 3.8 (2/5), TDC kNN 39.3 +- 3.4 (3/5; on the
sequence it clustered 1/5 and 2/5), k-means 37.1 +- 3.9, GMM 38.6 +- 3.9, HMM (smoothed)
44.3 +- 4.9, supervised logistic 48.7 +- 3.4. The largest axes, kept since, are better for
TDC; on 614ac0f (smoothing width from the frames around each grid point): TDC linear 40.5 +-
6.4 (4/5), TDC kNN 36.2 +- 2.8 (3/5; clustered sequence 3/5 and 4/5), k-means 31.4 +- 4.3,
GMM 34.9 +- 4.5, HMM 38.3 +- 4.5, supervised 51.2 +- 2.5, against the persistent axes' 36.0 /
37.0 / 36.9 / 35.9 (1/5 and 3/5), and on the simulator's window packets (``python -m
backend.experiments.window_ablation --where sim``) TDC linear 90.4 vs 79.6 %. The issue's
target (both TDC variants above k-means and GMM on every seed) is not met.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sklearn.metrics import roc_auc_score

from backend.core.shared_data import dogsurf_dir, missing_text
from backend.experiments import decide
from backend.experiments.tables import Table
from backend.recording import Recording
from backend.recording.errors import RecordingError
from backend.recording.reader import SENSORS
from backend.sources.csv_import import (
    ColumnMap,
    CsvFrames,
    CsvImportError,
    load_map,
    read_csv,
)
from pipeline.clustering.baselines import (
    GaussianMixtureBaseline,
    HMMBaseline,
    KMeansBaseline,
    SupervisedLogistic,
)
from pipeline.clustering.estimator import TimeDependentClustering
from pipeline.clustering.naming import matched_accuracy
from pipeline.features import AXES_SCALING, GaitFeatures
from pipeline.windows import GRID_RATE_HZ, WindowPacketizer, grid_rate_for, log_rate_hz

METHODS: tuple[str, ...] = ("tdc_linear", "tdc_knn", "kmeans", "gmm", "hmm", "supervised")
# The Go1 has no gait table for these floors; an assumed map so gait choice can be scored:
# firm floors walk one gait, slippery ones another (a gait error is naming the wrong group).
ASSUMED_GAIT_MAP: dict[str, str] = {"concreat": "A", "tiles_for_blind_people": "A",
                                    "wood": "A", "ice": "D", "wet_floor": "D"}
# DogSurf's surface folders: the table says "DogSurf" only for a folder of exactly these.
DOGSURF_SURFACES: frozenset[str] = frozenset(ASSUMED_GAIT_MAP)
WINDOW_S = 1.0
# The sensors the Go1's logs have (the other rows of a window packet read 0).
IMU_SENSORS: tuple[str, ...] = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
SEG_RANGE = (10, 40)
# The column map the runs are read by, unless told (``load_windows(columns=...)``).
DEFAULT_COLUMNS = "dogsurf"
# What a surface folder's runs may be: CSV logs (read by the column map) and gaitwise
# recordings (``*.mcap``: recorded, simulated, or imported from ROS 2 or CSV).
RUN_SUFFIXES = (".csv", ".mcap")
# Which principal axes the features keep (``GaitFeatures(select=...)``): the largest by
# variance, as the product's window models (``backend.models.training.FEATURES_BY_PACKETS``;
# "persistence" until 2a847f9, see the module docstring).
SELECT = "variance"

# (n_windows, 13, 3) per run, per surface; cached per folder (parsing is the slow part).
_CACHE: dict[tuple[object, ...], SurfaceWindows] = {}
# The note every IMU-only log has (no legs, no currents): the protocol reads the IMU only.
_ABSENT_NOTE = "not in the log"

# A reject option: (train features, test features) -> unknown score per test window.
RejectHook = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


class RealDataMissing(FileNotFoundError):
    """The real data are not where they should be, or too few of them are usable (the
    message says what was found and what is needed)."""


class SurfaceWindows(dict[str, list[NDArray[np.float64]]]):
    """``load_windows``'s answer: a dict surface -> [array (n, 13, 3), ...] of the runs used,
    with ``folder``, ``columns`` (the column map they were read by, as given), ``rate_hz``
    (the windows' grid), ``found`` (every surface folder's name, used or not), ``skipped``
    ("surface/run: reason" for each run or surface left out, and runs not used) and
    ``notes`` ("surface/run: note" for what reading a used log noted: a header row skipped,
    NaN dropouts)."""

    def __init__(self, runs: Mapping[str, list[NDArray[np.float64]]], *, folder: Path,
                 found: Sequence[str], skipped: Sequence[str],
                 rate_hz: float = GRID_RATE_HZ, columns: str = DEFAULT_COLUMNS,
                 notes: Sequence[str] = ()) -> None:
        super().__init__(runs)
        self.folder = folder
        self.columns = str(columns)
        self.notes = list(notes)
        self.rate_hz = float(rate_hz)
        self.found = tuple(found)
        self.skipped = list(skipped)


def runs_in(folder: Path) -> list[Path]:
    """A surface folder's runs, in name order: CSV logs and gaitwise recordings."""
    return sorted(f for f in folder.iterdir()
                  if f.is_file() and f.suffix.lower() in RUN_SUFFIXES)


def _read(path: Path, cmap: ColumnMap, max_rows: int | None) -> CsvFrames | str:
    """A run's frames, or why it does not read."""
    if path.suffix.lower() == ".mcap":
        return _read_recording(path, max_rows)
    try:
        return read_csv(path, cmap, max_rows=max_rows)
    except CsvImportError as exc:
        return f"unreadable: {exc}"


def _read_recording(path: Path, max_rows: int | None) -> CsvFrames | str:
    """A gaitwise recording's sensor frames (recorded, simulated, or imported by import-csv
    or import-ros2), or why it does not read; its notes (frames the pipeline cannot use)."""
    try:
        track = Recording.open(path, topics={SENSORS}).sensors()
    except (RecordingError, OSError) as exc:  # a ROS 2 bag's error says import-ros2
        return f"unreadable: {exc}"
    block, gaits = track.block, list(track.gaits)
    if max_rows is not None:
        block, gaits = block.slice(0, max_rows), gaits[:max_rows]
    note = track.problems_note()
    return CsvFrames(block, gaits, [note] if note else [])


def _run_windows(frames: CsvFrames | str, *, window_s: float, rate_hz: float,
                 min_windows: int) -> tuple[NDArray[np.float64] | None, str]:
    """A run's usable window packets (n, 13, 3), or None and why it cannot be used."""
    if isinstance(frames, str):
        return None, frames
    pk = WindowPacketizer(window_s=window_s, rate_hz=rate_hz, sensors=IMU_SENSORS)
    packets = pk.push_block(frames.block, frames.gaits)
    good = [p.data for p in packets if p.usable]
    if len(good) < min_windows:
        b = frames.block
        bad = Counter(str(p.reason) for p in packets if not p.usable)
        why = "".join(f", {n} {r}" for r, n in bad.most_common())
        seconds = (int(b.t_ns[-1]) - int(b.t_ns[0])) / 1e9
        n_nan = int(np.sum(~np.isfinite(np.hstack([b.accel_mps2, b.gyro_radps])).all(axis=1)))
        nan = f", {n_nan} of {len(b.t_ns)} frames with a non-finite IMU value" if n_nan else ""
        return None, (f"{len(good)} usable {window_s:g} s windows (of {len(packets)}{why}) in "
                      f"{seconds:.1f} s of log{nan}; fewer than the {min_windows} of the "
                      "longest stretch")
    return np.stack(good), ""


def imu_map(columns: str) -> ColumnMap:
    """The column map ``columns`` (``load_map``: its CsvImportError when it is bad), refused
    (ValueError) unless it gives an IMU field: the windows read the IMU (``IMU_SENSORS``)."""
    cmap = load_map(columns)
    if not set(cmap.fields) & set(IMU_SENSORS):
        raise ValueError(f"column map {cmap.source} gives no IMU field (it maps "
                         f"{', '.join(cmap.fields) or 'nothing'}); the real protocol's window "
                         f"packets read the IMU: map at least one of {', '.join(IMU_SENSORS)}")
    return cmap


def load_windows(folder: Path | None = None, *, columns: str = DEFAULT_COLUMNS,
                 window_s: float = WINDOW_S, max_runs: int = 2, max_rows: int | None = None,
                 min_windows: int = SEG_RANGE[1]) -> SurfaceWindows:
    """Usable window packets of each surface's runs: surface -> [array (n, 13, 3), ...].

    ``columns``: the column map every log is read by (``backend.sources.csv_import.load_map``:
    a shipped name, a TOML file or the inline form); it must give an IMU field (the windows
    read the IMU: ``IMU_SENSORS``), else ValueError. A bad map raises its CsvImportError.

    A run is used when it reads and gives at least ``min_windows`` usable windows (one
    stretch of the longest length); the first ``max_runs`` usable runs of a surface (in file
    name order) are used, later files are not (all are read: their rates set the grid, below).
    A surface with fewer than two usable runs is left out. Everything left out is in
    ``skipped``, with its reason. Fewer than two surfaces left raises RealDataMissing, naming
    what was found. ``max_rows``: only the first rows of each log, for tests.

    The windows' grid is the slowest log's rate, at least 50 Hz (``rate_hz``;
    ``pipeline.windows.grid_rate_for``, as a model trained on the logs picks it): DogSurf's
    slowest logs are 50 Hz, so its grid is the 50 Hz it always was; a faster robot's logs
    keep what they hold above 20 Hz.
    """
    if max_runs < 2:
        raise ValueError(f"max_runs must be >= 2 (train on one run, test on another), got "
                         f"{max_runs}")
    folder = Path(folder) if folder is not None else dogsurf_dir()
    cmap = imu_map(columns)
    if not folder.is_dir():
        raise RealDataMissing(missing_text(folder))
    dirs = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    # The map itself, not its name (two inline maps are both "inline"), every run's size
    # and time and what each surface folder holds: a run (or a bag folder) added, removed
    # or rewritten is read afresh.
    stats = (tuple((str(f), st.st_size, st.st_mtime_ns)
                   for d in dirs for f in runs_in(d) for st in (f.stat(),)),
             tuple(str(e) for d in dirs for e in sorted(d.iterdir())))
    key = (str(folder.resolve()), repr(cmap), window_s, max_rows, max_runs, min_windows, stats)
    if key in _CACHE:
        return _CACHE[key]
    out: dict[str, list[NDArray[np.float64]]] = {}
    skipped: list[str] = []
    notes: list[str] = []
    # Every log read first: the grid is set by all of them (what every log can hold).
    logs = {f: _read(f, cmap, max_rows) for d in dirs for f in runs_in(d)}
    rate = grid_rate_for([log_rate_hz(fr.block.t_ns) for fr in logs.values()
                          if not isinstance(fr, str)])
    for d in dirs:
        files = runs_in(d)
        runs: list[NDArray[np.float64]] = []
        skipped += [f"{d.name}/{b.name}: a ROS 2 bag folder, not read: `gaitwise import-ros2 "
                    f"{b} -o {d / b.name}.mcap` makes a run of it"
                    for b in sorted(d.iterdir()) if (b / "metadata.yaml").is_file()]
        for i, f in enumerate(files):
            if len(runs) == max_runs:
                rest = files[i:]
                skipped.append(f"{d.name}: {len(rest)} more run(s) not used ("
                               + ", ".join(g.name for g in rest[:3])
                               + (", ..." if len(rest) > 3 else "")
                               + f"): only the first {max_runs} usable runs of a surface are")
                break
            X, why = _run_windows(logs[f], window_s=window_s, rate_hz=rate,
                                  min_windows=min_windows)
            if X is None:
                skipped.append(f"{d.name}/{f.name}: left out, {why}")
            else:
                runs.append(X)
                fr = logs[f]
                notes += [f"{d.name}/{f.name}: {n}" for n in getattr(fr, "notes", [])
                          if not n.startswith(_ABSENT_NOTE)]
        if len(runs) >= 2:
            out[d.name] = runs
        else:
            skipped.append(f"{d.name}: left out, {len(runs)} usable run(s) of {len(files)} "
                           "run file(s); 2 are needed (train on the first, test on the "
                           "second)")
    if len(out) < 2:
        raise RealDataMissing(
            f"{folder}: {len(out)} surface(s) with two usable runs "
            f"({', '.join(out) or 'none'}) among {len(dirs)} surface folder(s) found"
            f" ({', '.join(d.name for d in dirs) or 'none'}); the switching protocol needs "
            "at least 2 (<surface>/*.csv or *.mcap, two runs each)"
            + "".join(f"; {s}" for s in skipped).replace("\n", " "))
    windows = SurfaceWindows(out, folder=folder, found=[d.name for d in dirs],
                             skipped=skipped, rate_hz=rate, columns=columns, notes=notes)
    _CACHE[key] = windows
    return windows


def switching_sequence(runs: Mapping[str, NDArray[np.float64]], rng: np.random.Generator, *,
                       seg_range: tuple[int, int] = SEG_RANGE, max_windows: int | None = None
                       ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Stretches of random length from random surfaces (never the same twice in a row),
    until the drawn stretch is longer than what is left of its run (or passes
    ``max_windows``).

    Returns packets (n, 13, 3) and the surface index (sorted names) of each. A sequence
    with fewer than two surfaces (no switch: nothing to score) raises ValueError saying why
    it stopped; one that misses some surface is returned (the caller reports it).
    """
    names = sorted(runs)
    if len(names) < 2:
        raise ValueError(f"a switching sequence needs runs of at least two surfaces, got "
                         f"{len(names)} ({', '.join(names) or 'none'})")
    pos = dict.fromkeys(names, 0)
    parts, ys = [], []
    prev = -1
    total = 0
    while True:
        choices = [i for i in range(len(names)) if i != prev]
        k = choices[int(rng.integers(len(choices)))]
        length = int(rng.integers(seg_range[0], seg_range[1] + 1))
        seg = runs[names[k]][pos[names[k]]:pos[names[k]] + length]
        if len(seg) < length or (max_windows is not None and total + length > max_windows):
            stop = (f"the run of {names[k]} had {len(seg)} windows left for a stretch of "
                    f"{length}" if len(seg) < length else
                    f"a stretch of {length} more would pass max_windows={max_windows}")
            break
        pos[names[k]] += length
        parts.append(seg)
        ys += [k] * length
        total += length
        prev = k
    if len(set(ys)) < 2:
        got = f"{total} windows of {names[ys[0]]}" if ys else "no windows"
        raise ValueError(f"the sequence stopped after {len(parts)} stretch(es), {got}: {stop};"
                         " a switching sequence needs at least two surfaces to score")
    return np.concatenate(parts), np.asarray(ys, dtype=np.int64)


def seed_sequences(seed: int, windows: Mapping[str, list[NDArray[np.float64]]], *,
                   max_windows: int | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64],
                              NDArray[np.float64], NDArray[np.int64]]:
    """One seed's training sequence (each surface's first run) and test sequence (its
    second): packets (n, 13, 3), surface indices (n,), then the same for the test."""
    rng = np.random.default_rng(seed)
    names = sorted(windows)
    seqs: list[tuple[NDArray[np.float64], NDArray[np.int64]]] = []
    for run, what in ((0, "training sequence (first runs)"), (1, "test sequence (second runs)")):
        try:  # the same rng for both, in this order: the test draws follow the training's
            seqs.append(switching_sequence({n: windows[n][run] for n in names}, rng,
                                           max_windows=max_windows))
        except ValueError as exc:
            raise ValueError(f"seed {seed}, {what}: {exc}") from None
    (train, y), (test, yt) = seqs
    return train, y, test, yt


def gait_map_for(names: Sequence[str]) -> dict[str, str] | None:
    """``ASSUMED_GAIT_MAP`` restricted to ``names``, or None when a name has no entry (a
    surface the map does not know: no gait error can be scored)."""
    if not all(n in ASSUMED_GAIT_MAP for n in names):
        return None
    return {n: ASSUMED_GAIT_MAP[n] for n in names}


@dataclass
class Fitted:
    """A method's train / test terrain posteriors (columns = surfaces) and its fit labels."""

    train_labels: NDArray[np.int64]
    train_proba: NDArray[np.float64]
    test_proba: NDArray[np.float64]


def _named(P: NDArray[np.float64], mapping: NDArray[np.int64], k: int) -> NDArray[np.float64]:
    out = np.zeros((P.shape[0], k))
    for c in range(P.shape[1]):
        out[:, mapping[c]] += P[:, c]
    return out


def fit_method(method: str, F: NDArray[np.float64], y: NDArray[np.int64],
               Ft: NDArray[np.float64], k: int, seed: int) -> Fitted:
    """Fit one method on training features F (labels y only to name clusters) -> Fitted."""
    if method == "supervised":
        m = SupervisedLogistic().fit(F, y)
        cols = [int(c) for c in m.classes_]
        P, Pt = np.zeros((len(F), k)), np.zeros((len(Ft), k))
        P[:, cols], Pt[:, cols] = m.predict_proba(F), m.predict_proba(Ft)
        return Fitted(np.argmax(P, axis=1), P, Pt)
    model: Any
    if method == "tdc_linear":
        model = TimeDependentClustering(k, classifier="linear", random_state=seed,
                                        scaling=AXES_SCALING)
    elif method == "tdc_knn":
        model = TimeDependentClustering(k, classifier="knn", random_state=seed,
                                        scaling=AXES_SCALING)
    elif method == "kmeans":
        model = KMeansBaseline(k, random_state=seed)
    elif method == "gmm":
        model = GaussianMixtureBaseline(k, random_state=seed)
    elif method == "hmm":
        model = HMMBaseline(k, random_state=seed)
    else:
        raise ValueError(f"unknown method {method!r}; valid: {list(METHODS)}")
    model.fit(F)
    labels = np.asarray(model.labels_, dtype=np.int64)
    mapping = decide.cluster_mapping(labels, y, k)
    P = _named(np.asarray(model.predict_proba(F)), mapping, k)
    Pt = _named(np.asarray(model.predict_proba(Ft)), mapping, k)
    return Fitted(labels, P, Pt)


def run_seed(seed: int, windows: Mapping[str, list[NDArray[np.float64]]], *,
             methods: tuple[str, ...] = METHODS, n_components: int = 4,
             select: str = SELECT, max_windows: int | None = None,
             reject: RejectHook | None = None) -> dict[str, dict[str, float | None]]:
    """All methods on one seed's training and test sequences -> method -> scores."""
    names = sorted(windows)
    k = len(names)
    train, y, test, yt = seed_sequences(seed, windows, max_windows=max_windows)
    feats = GaitFeatures(n_components, select=select).fit(train)
    F, Ft = feats.transform(train), feats.transform(test)
    gmap = gait_map_for(names)
    # Index -1 (the last entry): no decision yet, which names no gait (counts as an error).
    gait = None if gmap is None else np.array([gmap[n] for n in names] + ["-"])
    out: dict[str, dict[str, float | None]] = {}
    for method in methods:
        fit = fit_method(method, F, y, Ft, k, seed)
        trust = decide.measure_trust(fit.train_proba, y)
        decided = decide.decide("ours", fit.test_proba, trust=trust)
        out[method] = {
            "fit_accuracy": matched_accuracy(fit.train_labels, y),
            "accuracy": float(np.mean(np.argmax(fit.test_proba, axis=1) == yt)),
            "latency": float(np.median(decide.latencies(yt, decided))),
            "gait_error": (None if gait is None
                           else float(np.mean(gait[decided] != gait[yt]))),
            "unknown_auroc": None if reject is None else _auroc(reject, F, y, Ft, yt),
            "n_train": float(len(F)), "n_test": float(len(Ft)),
        }
    return out


def _auroc(reject: RejectHook, F: NDArray[np.float64], y: NDArray[np.int64],
           Ft: NDArray[np.float64], yt: NDArray[np.int64]) -> float:
    """Leave-one-surface-out: the reject option fitted on training windows without surface
    s scores the test windows; AUROC of s's windows (unknown) against the rest, averaged."""
    aucs = []
    for s in np.unique(y):
        if not 0 < np.sum(yt == s) < len(yt):
            continue  # s not in the test sequence (or nothing else is): AUROC undefined
        scores = np.asarray(reject(F[y != s], Ft), dtype=np.float64)
        aucs.append(float(roc_auc_score(yt == s, scores)))
    return float(np.mean(aucs)) if aucs else float("nan")


def describe_data(windows: Mapping[str, object]) -> str:
    """What the runs are, for the table's title: DogSurf only when the folder's surfaces are
    DogSurf's five; else the folder (real data all the same: recorded on a robot)."""
    found = tuple(getattr(windows, "found", sorted(windows)))
    columns = getattr(windows, "columns", DEFAULT_COLUMNS)
    own = "" if columns == DEFAULT_COLUMNS else f"; column map {columns}"
    if set(found) == DOGSURF_SURFACES:
        return f"DogSurf (Eterwait/DogSurf, arXiv 2402.03156), Unitree Go1 IMU{own}, real"
    folder = getattr(windows, "folder", None)
    where = f"in {folder}" if folder is not None else "given in memory"
    how = own[2:] or "read with its column map"
    return f"IMU logs {where} (surfaces {', '.join(found)}: not DogSurf's; {how}), real"


def real_switching(*, seeds: tuple[int, ...] = (0, 1, 2, 3, 4), folder: Path | None = None,
                   methods: tuple[str, ...] = METHODS, max_windows: int | None = None,
                   n_components: int = 4, select: str = SELECT, max_rows: int | None = None,
                   reject: RejectHook | None = None, columns: str = DEFAULT_COLUMNS) -> Table:
    """Every method on every seed: Table ``real_switching`` (one row per method x seed),
    meta ``summary``: method -> score -> {mean, std, min, max}, and ``wins``: seeds on which
    each TDC variant beats both k-means and GMM in held-out and in fit accuracy."""
    windows = load_windows(folder, columns=columns, max_rows=max_rows)
    names = sorted(windows)
    # Windows per surface in each seed's sequences (cheap: the same draws run_seed makes);
    # a run that runs out early can leave a surface out of a sequence: said, not hidden.
    per_seed: list[dict[str, object]] = []
    missing: list[str] = []
    for seed in seeds:
        _, y, _, yt = seed_sequences(seed, windows, max_windows=max_windows)
        row: dict[str, object] = {"seed": seed}
        for what, labels in (("train", y), ("test", yt)):
            counts = dict(zip(names, np.bincount(labels, minlength=len(names)).tolist(),
                              strict=True))
            row[what] = counts
            if absent := [s for s, c in counts.items() if c == 0]:
                missing.append(f"seed {seed}: the {what} sequence ({len(labels)} windows) has "
                               f"no windows of {', '.join(absent)} (it ended first: "
                               + ("another surface's run was used up)" if max_windows is None
                                  else "a run was used up or max_windows was reached)"))
        per_seed.append(row)
    cols: dict[str, list[object]] = {"method": [], "seed": [], "fit_accuracy": [],
                                     "accuracy": [], "latency": [], "gait_error": [],
                                     "unknown_auroc": []}
    per: dict[int, dict[str, dict[str, float | None]]] = {}
    for seed in seeds:
        per[seed] = run_seed(seed, windows, methods=methods, max_windows=max_windows,
                             n_components=n_components, select=select, reject=reject)
        for m, r in per[seed].items():
            cols["method"].append(m)
            cols["seed"].append(seed)
            for key in ("fit_accuracy", "accuracy", "latency", "gait_error", "unknown_auroc"):
                cols[key].append(r[key])
    summary: dict[str, dict[str, dict[str, float] | None]] = {}
    for m in methods:
        summary[m] = {}
        for key in ("fit_accuracy", "accuracy", "latency", "gait_error", "unknown_auroc"):
            vals = [per[s][m][key] for s in seeds]
            if any(v is None for v in vals):
                summary[m][key] = None
                continue
            a = np.asarray(vals, dtype=np.float64)
            summary[m][key] = {"mean": float(a.mean()), "std": float(a.std()),
                               "min": float(a.min()), "max": float(a.max())}
    wins: dict[str, dict[str, int]] = {}
    for m in ("tdc_linear", "tdc_knn"):
        if m not in methods or not {"kmeans", "gmm"} <= set(methods):
            continue
        wins[m] = {key: sum(all(per[s][m][key] > per[s][b][key]  # type: ignore[operator]
                                for b in ("kmeans", "gmm")) for s in seeds)
                   for key in ("fit_accuracy", "accuracy")}
    any_seed = per[seeds[0]][methods[0]]
    unmapped = [n for n in names if n not in ASSUMED_GAIT_MAP]
    meta = {"seeds": list(seeds), "window_s": WINDOW_S,
            "window_rate_hz": getattr(windows, "rate_hz", GRID_RATE_HZ),
            "segment_windows": list(SEG_RANGE),
            "n_components": n_components, "select": select, "surfaces": sorted(windows),
            "n_train": any_seed["n_train"], "n_test": any_seed["n_test"],
            "assumed_gait_map": ASSUMED_GAIT_MAP,
            "gait_error_note": None if gait_map_for(names) is not None else (
                "n/a: the assumed surface -> gait map (DogSurf's floors only) has no entry "
                f"for {', '.join(unmapped)}, so no gait choice can be scored"),
            "summary": summary, "wins": wins,
            "skipped": list(getattr(windows, "skipped", [])), "missing": missing,
            "read_notes": list(getattr(windows, "notes", [])),
            "sequence_windows": per_seed,
            "unknown_detection": ("not in this table: `gaitwise experiments --only unknown` "
                                  "measures the product's unknown-terrain test on these runs "
                                  "(leave one surface out, backend.experiments.unknown)")
            if reject is None
            else "leave-one-surface-out AUROC (unknown_auroc)",
            "columns": getattr(windows, "columns", DEFAULT_COLUMNS),
            "data": describe_data(windows)}
    return Table("real_switching", cols, meta)
