"""Unknown terrain: leave-one-terrain-out on the simulator and on real IMU runs (issue 10 §3).

Simulator (``simulator_unknown``): per seed and per held-out thesis terrain, a classifier
bank is trained (the product path, ``ClassifierBank.fit``, which fits and calibrates the
unknown-terrain test on held-out training cycles) on a patchwork walk of the other three
terrains at gait ``speed_0.4`` (1.332 Hz); it is tested on another seed's patchwork walk of
all four thesis terrains and tile, and on a walk on *injected gravel* (concrete with random
stone strikes added to the frames, ``inject_gravel``: the simulator has no gravel). Scored:
AUROC of the test's score, unknown (held-out terrain, tile, gravel) vs known packets, per
packet and per stretch (the ``min_flagged``-th largest score of the last ``window`` packets:
what the engine's stretch rule thresholds, ``PipelineConfig``'s default 3 of 3), and the
fraction of known packets (and stretches) flagged at the calibrated threshold. As a
reference for tile, a *supervised* tile-vs-concrete classifier's AUROC (``tile_vs_concrete``).

Real data (``real_unknown``): the DogSurf runs (a Unitree Go1's leg IMU on five surfaces,
../shared/data/dogsurf, arXiv 2402.03156). They have no leg phase, so packets are the
product's own 1 s window packets (``backend.experiments.real.load_windows``, the path an
imported log takes: per axis mean, std and mean |rate| on the 50 Hz grid, ``pipeline.windows``).
Per held-out surface and per direction (train on run 0, test on run 1 and the reverse):
clusters from TimeDependentClustering on the four known surfaces' windows (no labels), the
test fitted and calibrated on them, scored on the other run of all five. (Until 1d39fc1 this
part had features of its own, 50 raw samples a window with 3 band energies: on concrete,
logged at 100 Hz where the rest is 50 Hz, a window was 0.5 s and its bands reached 50 Hz, so
held-out concrete stood apart by its sample rate: AUROC 0.95-0.99 there.)

A stretch of real windows is scored too (issue 10 §3's "a packet or a stretch"): the
running mean of the test's score over the last ``n`` windows of one run
(``STRETCH_WINDOWS``), thresholded at the per-window threshold (calibrated on held-out
training windows only). Its cost is detection latency: on every known -> unknown sequence
(the end of a known surface's test run, then the held-out surface's), the windows (= s)
from the change until the stretch is flagged, summarised over the folds where it is flagged
on at least half the unknown windows. As a reference, not the method: a *supervised*
logistic regression trained with the labels of the held-out surface and of each known one
(one run), scored on the other run; the smallest of these AUROCs says how far apart the
features put the held-out surface from its nearest known one at all. The same on the running
means of ``n`` windows (``auroc_supervised_nearest_mean{n}``) is the reference for a stretch.
A label-free reference beside it (``auroc_density_mean{n}``, ``_density_auroc``): a Gaussian
mixture (components by BIC) fitted on the known surfaces' training-run means of ``n``
windows, its negative log-likelihood as the score: what a standard density detector gets
from the same stretch means without any labels.

The engine's default stretch rule ("shift", ``ShiftStretch``: the last 5 packets' mean
against their own spread, or their median score ``unknown_spread_factor`` x the training
median; a stretch the classifier names differently is not tested) is scored on both:
``auroc_shift*`` (tested stretches), ``flagged_shift_*``, and ``known_flagged_shift``: the
fraction of known packets the rule, stateful as in the engine (``shift_stretch_flags``),
calls unknown. Measured after bf9499d (``simulator_unknown(seed=0)``, ``real_unknown(seed=0)``;
5 seeds x 4 held-out terrains, and 5 surfaces x 2 directions), mean +- sd over folds:

- simulator: held-out terrain AUROC 0.973 +- 0.043 (min 0.799; per packet 0.937 +- 0.096,
  min 0.749), tile 0.830 +- 0.132 (per packet 0.480), injected gravel 0.998; held-out
  stretches flagged 89 % (3 of 3: 60 %); known packets called unknown 2.4 % +- 2.3 (3 of 3:
  0.9 %; per packet 6.1 %).
- real DogSurf, before 1d39fc1 (the part's own features, with the sample-rate artifact
  above): AUROC 0.750 +- 0.135 (min 0.573; per window 0.675, 3 of 3 0.690, mean of 10
  0.718); known windows called unknown 3.6 % +- 2.0 (per window 6.6 %, 3 of 3 3.2 %).
- real DogSurf on the product's window packets (``real_unknown(seed=0)`` on 614ac0f, 146-336 s):
  the engine's rule AUROC 0.611 +- 0.169 (min 0.314; per window 0.543 +- 0.132, below 0.5
  for held-out ice and wet floor: the known surfaces' other runs lie farther from their
  training runs than the unknown surface does); known windows called unknown 1.9 % +- 1.3
  (per window 6.4 %). References on the same folds: label-free density on 10-window means
  0.740 +- 0.095, supervised nearest pair 0.872 +- 0.057 (per window 0.752).
- Before the stretch quantile 0.99 and the named-alike condition (a check at quick sizes,
  2 seeds): at quantile 0.95, 7.7 %
  (sim) and 8.6 % (real) of known stretches were flagged; nearly all flagged known
  stretches on the simulator spanned a change of terrain (78 of 79, 2 seeds x 4 folds).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from sklearn.linear_model import LogisticRegression
from sklearn.mixture import GaussianMixture

from backend.experiments.real import (
    DEFAULT_COLUMNS,
    WINDOW_S,
    RealDataMissing,
    describe_data,
    load_windows,
)
from backend.experiments.tables import Table
from backend.sim.courses import Course, get_course
from backend.sim.simulate import simulate
from pipeline.bank import ClassifierBank
from pipeline.clustering.estimator import TimeDependentClustering
from pipeline.config import PipelineConfig
from pipeline.features import AXES_SCALING, GaitFeatures
from pipeline.frames import FrameBlock
from pipeline.identify.unknown import DEFAULT_STRETCH, UnknownTest, fit_unknown_test
from pipeline.packets import Packet, Packetizer

THESIS_FOUR: tuple[str, ...] = ("concrete", "grass", "dry_sand", "wet_sand")
GAIT = "speed_0.4"
PATCH_CYCLES = 15.0
_RULE = PipelineConfig()  # the engine's stretch rule (unknown_window, unknown_min_flagged)
STRETCH_WINDOWS: tuple[int, ...] = (5, 10)  # running-mean stretches on real data (windows)
DENSITY_MAX_COMPONENTS = 8  # the label-free density reference's mixture (``_density_auroc``)


# ---------------------------------------------------------------- scoring


def auroc(unknown: NDArray[np.float64], known: NDArray[np.float64]) -> float:
    """P(score of an unknown > score of a known), ties count half (Mann-Whitney)."""
    u, k = np.asarray(unknown, dtype=float), np.asarray(known, dtype=float)
    if u.size == 0 or k.size == 0:
        return float("nan")
    allv = np.concatenate([u, k])
    order = allv.argsort(kind="mergesort")
    ranks = np.empty(allv.size)
    ranks[order] = np.arange(1, allv.size + 1)
    # average ranks of ties
    _, inv, counts = np.unique(allv, return_inverse=True, return_counts=True)
    sums = np.bincount(inv, weights=ranks)
    ranks = (sums / counts)[inv]
    r_u = ranks[: u.size].sum()
    return float((r_u - u.size * (u.size + 1) / 2) / (u.size * k.size))


def stretch_scores(scores: NDArray[np.float64], groups: NDArray[np.int64], *,
                   window: int = _RULE.unknown_window,
                   min_flagged: int = _RULE.unknown_min_flagged) -> NDArray[np.float64]:
    """Per packet, the ``min_flagged``-th largest score of the last ``window`` (same group):
    above the threshold exactly when ``UnknownStretch`` says unknown."""
    out = np.empty_like(scores)
    for i in range(scores.size):
        lo = i
        while lo > 0 and i - lo + 1 < window and groups[lo - 1] == groups[i]:
            lo -= 1
        last = np.sort(scores[lo:i + 1])[::-1]
        out[i] = last[min_flagged - 1] if last.size >= min_flagged else -np.inf
    return out


def running_mean(scores: NDArray[np.float64], groups: NDArray[np.int64], n: int
                 ) -> NDArray[np.float64]:
    """Per packet, the mean score of the last ``n`` packets of its group (-inf before ``n``)."""
    s = np.asarray(scores, dtype=np.float64)
    g = np.asarray(groups)
    out = np.full(s.shape, -np.inf)
    start = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    for a, b in zip(start, np.r_[start[1:], s.size], strict=True):
        if b - a >= n:
            c = np.cumsum(np.r_[0.0, s[a:b]])
            out[a + n - 1:b] = (c[n:] - c[:-n]) / n
    return out


def stretch_mean_scores(test: UnknownTest, data: NDArray[np.float64],
                        groups: NDArray[np.int64], n: int) -> NDArray[np.float64]:
    """A stretch test of the *mean* (offline, not what the engine runs): per packet, the
    projection's mean over the last ``n`` packets of its group, its Mahalanobis distance to
    the nearest cluster with that cluster's covariance over ``n`` (a mean of n is n times
    surer), over k. Ground a little off a trained cluster but inside its spread (tile by
    concrete) moves the mean of a stretch, not single packets. -inf before ``n``."""
    A = np.asarray(data, dtype=np.float64).reshape(len(data), -1)
    Y = A @ test.matrix - test.offset
    M = np.stack([running_mean(Y[:, j], groups, n) for j in range(Y.shape[1])], axis=1)
    out = np.full(len(A), -np.inf)
    ok = np.all(np.isfinite(M), axis=1)
    diff = M[ok][:, None, :] - test.centers[None, :, :]
    W = np.einsum("cij,ncj->nci", test.whiteners, diff)
    out[ok] = n * np.einsum("nci,nci->nc", W, W).min(axis=1) / test.centers.shape[1]
    return out


def shift_stretch_scores(test: UnknownTest, data: NDArray[np.float64],
                         groups: NDArray[np.int64], *,
                         labels: Sequence[object] | None = None,
                         spread_factor: float = _RULE.unknown_spread_factor
                         ) -> NDArray[np.float64]:
    """The engine's default stretch rule ("shift", ``ShiftStretch``) as one score per packet:
    over the last ``test.stretch_window`` packets of its group, the larger of the shift
    ratio over the test's ``stretch_threshold`` and the level over ``spread_factor``; above 1
    exactly when the engine calls the stretch unknown. -inf before a full stretch, for a
    stretch whose ``labels`` (the classifier's names) differ (the engine does not test it),
    or for a test without a stretch calibration."""
    A = np.asarray(data, dtype=np.float64).reshape(len(data), -1)
    g = np.asarray(groups)
    w = int(test.stretch_window)
    out = np.full(len(A), -np.inf)
    if w < 2:
        return out
    for i in range(w - 1, len(A)):
        if g[i - w + 1] != g[i]:
            continue
        if labels is not None and len(set(labels[i - w + 1:i + 1])) > 1:
            continue
        ratio, level = test.stretch_score(A[i - w + 1:i + 1])
        out[i] = max(ratio / test.stretch_threshold, level / spread_factor)
    return out


def shift_stretch_flags(test: UnknownTest, data: NDArray[np.float64],
                        groups: NDArray[np.int64], labels: Sequence[object],
                        shift: NDArray[np.float64] | None = None) -> NDArray[np.bool_]:
    """Per packet, whether the engine's "shift" rule calls the ground unknown there: the
    verdict of a tested stretch (``shift_stretch_scores`` > 1); where the stretch is not
    tested (filling, or named differently) the state before, kept only while the packet is
    flagged on its own (score > threshold; the engine's level factor, >= 1, is taken as 1,
    so this flags at least as often). ``shift``: the scores if already computed."""
    A = np.asarray(data, dtype=np.float64).reshape(len(data), -1)
    g = np.asarray(groups)
    sh = shift_stretch_scores(test, A, g, labels=labels) if shift is None else shift
    s = test.scores(A)
    out = np.zeros(len(A), dtype=bool)
    state = False
    for i in range(len(A)):
        if i == 0 or g[i] != g[i - 1]:
            state = False
        state = bool(sh[i] > 1.0) if np.isfinite(sh[i]) else state and bool(s[i] > test.threshold)
        out[i] = state
    return out


def detection_latency(before: NDArray[np.float64], after: NDArray[np.float64],
                      threshold: float, *, n: int = 1, window: int = 1, min_flagged: int = 1,
                      ) -> float:
    """Packets after a change to unknown ground until the stretch is flagged (nan: never).

    ``before`` are the known packets' scores up to the change, ``after`` the unknown ones';
    the stretch is the running mean of ``n`` (``n > 1``) or the ``min_flagged`` of
    ``window`` rule, spanning the change. 1 = flagged on the first unknown packet.
    """
    tail = max(n, window) - 1
    seq = np.concatenate([np.asarray(before, dtype=float)[len(before) - tail:] if tail else
                          np.empty(0), np.asarray(after, dtype=float)])
    g = np.zeros(seq.size, dtype=np.int64)
    st = (running_mean(seq, g, n) if n > 1 else
          stretch_scores(seq, g, window=window, min_flagged=min_flagged))
    hit = np.flatnonzero(st[seq.size - len(after):] > threshold)
    return float(hit[0] + 1) if hit.size else float("nan")


def _median_finite(values: Sequence[float]) -> float:
    """Median of the finite values (nan when none is: never detected)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def _summary(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": float("nan"), "sd": float("nan"), "min": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "sd": float(v.std()), "min": float(v.min()),
            "n": int(v.size)}


# ---------------------------------------------------------------- simulator


def inject_gravel(block: FrameBlock, *, seed: int, rate: float = 0.15) -> FrameBlock:
    """Loose stones under the feet, added to simulated frames (the simulator has no gravel).

    In a fraction ``rate`` of frames a stone strike: a vertical-acceleration jolt (sd
    2.5 m/s^2, sideways 1 m/s^2), a body rotation jolt (sd 0.3 rad/s) and extra current on
    one random leg (|N(0, 1 A)|). Legs, clock and battery stay as simulated.
    """
    rng = np.random.default_rng(seed)
    n = len(block)
    hit = rng.random(n) < rate
    accel = block.accel_mps2.copy()
    gyro = block.gyro_radps.copy()
    current = block.motor_current_a.copy()
    m = int(hit.sum())
    accel[hit] += rng.normal(0.0, 1.0, (m, 3)) * np.array([1.0, 1.0, 2.5])
    gyro[hit] += rng.normal(0.0, 0.3, (m, 3))
    legs = rng.integers(0, 6, m)
    current[np.flatnonzero(hit), legs] += np.abs(rng.normal(0.0, 1.0, m))
    return FrameBlock(t_ns=block.t_ns, leg_angle_rad=block.leg_angle_rad,
                      motor_current_a=current, accel_mps2=accel, gyro_radps=gyro,
                      battery_v=block.battery_v, battery_a=block.battery_a)


def _walk(course: Course, *, seed: int, gravel: bool = False,
          ) -> tuple[list[Packet], list[str]]:
    run = simulate(course, GAIT, seed=seed, distance_m=course.length_m)
    frames = inject_gravel(run.frames, seed=seed) if gravel else run.frames
    packets = [p for p in Packetizer().push_block(frames, GAIT) if p.usable]
    t = np.asarray(frames.t_ns)
    mid = np.array([(p.t_start_ns + p.t_end_ns) // 2 for p in packets], dtype=np.int64)
    idx = np.clip(np.searchsorted(t, mid), 0, len(t) - 1)
    terrain = ["gravel" if gravel else str(x) for x in run.truth.terrain[idx]]
    return packets, terrain


def _fold(held: str, seed: int, *, n_patches: int, quick: bool) -> dict[str, object]:
    known = tuple(t for t in THESIS_FOUR if t != held)
    course = get_course("patchwork", seed=seed, transition_cycles=PATCH_CYCLES,
                        terrains=known, n_patches=n_patches)
    train, labels = _walk(course, seed=seed)
    bank = ClassifierBank().fit(train, terrain_labels=labels, random_state=seed,
                                n_restarts=2 if quick else None)
    test_terrains = THESIS_FOUR + ("tile",)
    tcourse = get_course("patchwork", seed=seed + 100, transition_cycles=PATCH_CYCLES,
                         terrains=test_terrains, n_patches=n_patches)
    test, tlab = _walk(tcourse, seed=seed + 100)
    gravel, glab = _walk(Course.single("concrete", 30.0 if quick else 60.0), seed=seed + 200,
                         gravel=True)
    test_unknown = bank.model(GAIT).unknown
    assert test_unknown is not None, "the bank was fitted without an unknown-terrain test"
    data = np.stack([p.data for p in test + gravel])
    names = np.array(tlab + glab)
    groups = np.array([0] * len(test) + [1] * len(gravel))
    s = test_unknown.scores(data)
    st = stretch_scores(s, groups)
    thr = test_unknown.threshold
    is_known = np.isin(names, known)
    out: dict[str, object] = {"held_out": held, "seed": seed, "threshold": thr,
                              "n_known": int(is_known.sum())}
    for kind in (held, "tile", "gravel"):
        sel = names == kind
        key = "held_out" if kind == held else kind
        out[f"auroc_{key}"] = auroc(s[sel], s[is_known])
        out[f"auroc_stretch_{key}"] = auroc(st[sel], st[is_known])
        out[f"flagged_{key}"] = float(np.mean(s[sel] > thr))
        out[f"flagged_stretch_{key}"] = float(np.mean(st[sel] > thr))
    out["known_flagged"] = float(np.mean(s[is_known] > thr))
    out["known_flagged_stretch"] = float(np.mean(st[is_known] > thr))
    _, _, named_all = bank.classify_batch(GAIT, data)
    sh = shift_stretch_scores(test_unknown, data, groups, labels=named_all)
    ok = np.isfinite(sh)
    for kind in (held, "tile", "gravel"):
        key = "held_out" if kind == held else kind
        sel = ok & (names == kind)
        out[f"auroc_shift_{key}"] = auroc(sh[sel], sh[ok & is_known])
        out[f"flagged_shift_{key}"] = float(np.mean(sh[sel] > 1.0))
    out["known_flagged_shift"] = float(np.mean(
        shift_stretch_flags(test_unknown, data, groups, named_all, sh)[is_known]))
    n = STRETCH_WINDOWS[-1]
    sm = stretch_mean_scores(test_unknown, data, groups, n)
    ok = np.isfinite(sm)
    for kind in (held, "tile", "gravel"):
        key = "held_out" if kind == held else kind
        out[f"auroc_mean_stretch_{key}"] = auroc(sm[ok & (names == kind)], sm[ok & is_known])
    # What the classifier said about the never-trained terrains (today: concrete, confident).
    _, Q, named = bank.classify_batch(GAIT, data[names == "tile"])
    # sorted: a tie in the counts goes to the first name, not to the set's (hash seed) order.
    out["tile_named_mostly"] = max(sorted(set(named)), key=named.count) if named else None
    out["tile_mean_max_posterior"] = float(Q.max(axis=1).mean()) if len(named) else float("nan")
    return out


def tile_vs_concrete(seed: int, *, distance_m: float = 40.0) -> float:
    """AUROC of a *supervised* tile-vs-concrete classifier at ``GAIT`` (trained on seed
    ``seed``'s walks, scored on seed ``seed + 1``'s): whether the simulator's tile differs
    from concrete at all in the packets, however the reject test weighs it."""
    walks: dict[tuple[int, str], NDArray[np.float64]] = {}
    for sd in (seed, seed + 1):
        for ter in ("tile", "concrete"):
            run = simulate(Course.single(ter, distance_m), GAIT, seed=sd, distance_m=distance_m)
            walks[(sd, ter)] = np.stack([p.data.reshape(-1) for p in
                                         Packetizer().push_block(run.frames, GAIT) if p.usable])
    tr = [walks[(seed, "tile")], walks[(seed, "concrete")]]
    te = [walks[(seed + 1, "tile")], walks[(seed + 1, "concrete")]]
    return _supervised_pair_auroc([tr[0], te[0]], [tr[1], te[1]], 0)


def simulator_unknown(*, seed: int = 0, quick: bool = False, n_seeds: int | None = None
                      ) -> Table:
    """Leave-one-terrain-out on the simulator (see the module docstring); one row per fold."""
    n_seeds = (2 if quick else 5) if n_seeds is None else n_seeds
    n_patches = 12 if quick else 24
    rows = [_fold(held, seed + s, n_patches=n_patches, quick=quick)
            for s in range(n_seeds) for held in THESIS_FOUR]
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    meta: dict[str, object] = {"gait": GAIT, "n_seeds": n_seeds, "n_patches": n_patches,
                               "protocol": "train on 3 thesis terrains, test on all 4 + tile "
                               "+ injected gravel (another seed)"}
    for key in ("auroc_held_out", "auroc_tile", "auroc_gravel", "auroc_stretch_held_out",
                "auroc_stretch_tile", "auroc_stretch_gravel", "known_flagged",
                "known_flagged_stretch", "flagged_stretch_held_out", "flagged_stretch_tile",
                "flagged_stretch_gravel", "auroc_mean_stretch_held_out",
                "auroc_mean_stretch_tile", "auroc_mean_stretch_gravel",
                "auroc_shift_held_out", "auroc_shift_tile", "auroc_shift_gravel",
                "flagged_shift_held_out", "flagged_shift_tile", "flagged_shift_gravel",
                "known_flagged_shift"):
        meta[key] = _summary([float(r[key]) for r in rows])  # type: ignore[arg-type]
    for held in THESIS_FOUR:
        meta[f"auroc_held_out_{held}"] = _summary(
            [float(r["auroc_held_out"]) for r in rows if r["held_out"] == held])  # type: ignore[arg-type]
    meta["auroc_supervised_tile_vs_concrete"] = _summary(
        [tile_vs_concrete(seed + s) for s in range(n_seeds)])
    return Table("unknown_sim", cols, meta=meta)


# ---------------------------------------------------------------- real data (DogSurf)


def packet_features(runs: list[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
    """The product's window packets of each run, (n, 13, 3), flattened to the values a
    sensor the Go1 has fills: the rows it lacks and the angle row (no leg encoder) are 0 in
    every packet of every run, and dropped."""
    flat = [r.reshape(len(r), -1) for r in runs]
    used = np.any(np.concatenate(flat) != 0.0, axis=0)
    return [f[:, used] for f in flat]


# Leave one surface out: the others are clustered, and clustering needs two classes.
MIN_SURFACES = 3


def real_unknown(*, seed: int = 0, quick: bool = False, root: Path | None = None,
                 columns: str = DEFAULT_COLUMNS) -> Table:
    """Leave-one-surface-out on the DogSurf runs, or the per-surface runs in ``root`` read by
    column map ``columns`` (see the module docstring); one row per fold."""
    packets = load_windows(root, columns=columns)
    surfaces = list(packets)
    if len(surfaces) < MIN_SURFACES:
        raise RealDataMissing(
            f"{packets.folder}: {len(surfaces)} surfaces with two usable runs "
            f"({', '.join(surfaces)}); leaving one out needs at least {MIN_SURFACES} (the "
            "model clusters the others: two at least)")
    flat = packet_features([r for s in surfaces for r in packets[s][:2]])
    feats = {s: flat[2 * i:2 * i + 2] for i, s in enumerate(surfaces)}
    window_means_of = {n: {s: [window_means(f, n) for f in feats[s]] for s in surfaces}
                       for n in STRETCH_WINDOWS}
    rows: list[dict[str, object]] = []
    for held in surfaces:
        known = [s for s in surfaces if s != held]
        for train_run in (0, 1):
            test_run = 1 - train_run
            Xtr = np.concatenate([feats[s][train_run] for s in known])
            groups = np.concatenate([np.full(len(feats[s][train_run]), i)
                                     for i, s in enumerate(known)])
            F = GaitFeatures(min(4, Xtr.shape[1])).fit(Xtr).transform(Xtr)
            tdc = TimeDependentClustering(len(known), n_restarts=2 if quick else None,
                                          random_state=seed + train_run,
                                          scaling=AXES_SCALING).fit(F, groups=groups)
            test = fit_unknown_test(Xtr, tdc.labels_)
            Xte = np.concatenate([feats[s][test_run] for s in surfaces])
            names = np.concatenate([np.full(len(feats[s][test_run]), s) for s in surfaces])
            gte = np.concatenate([np.full(len(feats[s][test_run]), i)
                                  for i, s in enumerate(surfaces)])
            s_ = test.scores(Xte)
            st = stretch_scores(s_, gte)
            is_known = names != held
            thr = test.threshold
            row: dict[str, object] = {
                "held_out": held, "train_run": train_run, "threshold": thr,
                "auroc": auroc(s_[~is_known], s_[is_known]),
                "auroc_stretch": auroc(st[~is_known], st[is_known]),
                "known_flagged": float(np.mean(s_[is_known] > thr)),
                "known_flagged_stretch": float(np.mean(st[is_known] > thr)),
                "unknown_flagged_stretch": float(np.mean(st[~is_known] > thr)),
            }
            named = tdc.predict(GaitFeatures(min(4, Xtr.shape[1])).fit(Xtr).transform(Xte))
            sh = shift_stretch_scores(test, Xte, gte, labels=list(named))
            ok = np.isfinite(sh)
            row["auroc_shift"] = auroc(sh[ok & ~is_known], sh[ok & is_known])
            row["known_flagged_shift"] = float(np.mean(
                shift_stretch_flags(test, Xte, gte, list(named), sh)[is_known]))
            row["unknown_flagged_shift"] = float(np.mean(sh[ok & ~is_known] > 1.0))
            unk = s_[~is_known]
            row["latency_stretch"] = _median_finite([
                detection_latency(s_[names == k], unk, thr, window=_RULE.unknown_window,
                                  min_flagged=_RULE.unknown_min_flagged) for k in known])
            for n in STRETCH_WINDOWS:
                rm = running_mean(s_, gte, n)
                ok = np.isfinite(rm)
                row[f"auroc_mean{n}"] = auroc(rm[ok & ~is_known], rm[ok & is_known])
                row[f"known_flagged_mean{n}"] = float(np.mean(rm[ok & is_known] > thr))
                row[f"unknown_flagged_mean{n}"] = float(np.mean(rm[ok & ~is_known] > thr))
                row[f"latency_mean{n}"] = _median_finite(
                    [detection_latency(s_[names == k], unk, thr, n=n) for k in known])
            n = STRETCH_WINDOWS[-1]
            sm = stretch_mean_scores(test, Xte, gte, n)
            ok = np.isfinite(sm)
            row["auroc_mean_stretch"] = auroc(sm[ok & ~is_known], sm[ok & is_known])
            row["auroc_supervised_nearest"] = min(
                _supervised_pair_auroc(feats[held], feats[k], train_run) for k in known)
            # The same bound for a stretch: the classifier on the running means of n windows
            # (what the stretch rules see), so a stretch's AUROC has its own reference.
            for n, means in window_means_of.items():
                row[f"auroc_supervised_nearest_mean{n}"] = min(
                    _supervised_pair_auroc(means[held], means[k], train_run) for k in known)
                row[f"auroc_density_mean{n}"] = _density_auroc(
                    [means[k][train_run] for k in known], means[held][test_run],
                    [means[k][test_run] for k in known], seed=seed)
            rows.append(row)
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    meta: dict[str, object] = {
        "data": f"{describe_data(packets)}, 2 runs per surface",
        "window_s": WINDOW_S,
        "features": "the product's window packets (pipeline.windows): per axis mean, std, "
                    "mean |rate| on the 50 Hz grid",
        "protocol": "train on one run of 4 surfaces (TDC clusters, no labels), test on the "
                    "other run of all 5"}
    meta["stretch_windows"] = list(STRETCH_WINDOWS)
    keys = ["auroc", "auroc_stretch", "known_flagged", "known_flagged_stretch",
            "unknown_flagged_stretch"]
    for n in STRETCH_WINDOWS:
        keys += [f"auroc_mean{n}", f"known_flagged_mean{n}", f"unknown_flagged_mean{n}"]
    keys += [f"auroc_supervised_nearest_mean{n}" for n in STRETCH_WINDOWS]
    keys += [f"auroc_density_mean{n}" for n in STRETCH_WINDOWS]
    keys += ["auroc_mean_stretch", "auroc_supervised_nearest", "auroc_shift",
             "known_flagged_shift", "unknown_flagged_shift"]
    for key in keys:
        meta[key] = _summary([float(r[key]) for r in rows])  # type: ignore[arg-type]
    # Latency means something only where the stretch is detected at all (a fold whose
    # unknown windows are mostly not flagged "detects" on a stray high window).
    for lat, hit in [("latency_stretch", "unknown_flagged_stretch")] + [
            (f"latency_mean{n}", f"unknown_flagged_mean{n}") for n in STRETCH_WINDOWS]:
        meta[f"{lat}_where_detected"] = _summary(
            [float(r[lat]) for r in rows if float(r[hit]) >= 0.5])  # type: ignore[arg-type]
    for held in surfaces:
        meta[f"auroc_{held}"] = _summary(
            [float(r["auroc"]) for r in rows if r["held_out"] == held])  # type: ignore[arg-type]
    return Table("unknown_real", cols, meta=meta)


def window_means(feats: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Per window of one run (rows, in time order), the mean of it and the n - 1 before it
    (the first n - 1 windows have none)."""
    c = np.cumsum(np.vstack([np.zeros((1, feats.shape[1])), feats]), axis=0)
    out: NDArray[np.float64] = (c[n:] - c[:-n]) / n
    return out


def _supervised_pair_auroc(a: list[NDArray[np.float64]], b: list[NDArray[np.float64]],
                           train_run: int) -> float:
    """AUROC of a logistic regression trained *with labels* on surface a vs b (run
    ``train_run``), scored on the other run: how separable the two are in these features."""
    test_run = 1 - train_run
    X = np.concatenate([a[train_run], b[train_run]])
    y = np.r_[np.ones(len(a[train_run])), np.zeros(len(b[train_run]))]
    mean, sd = X.mean(axis=0), X.std(axis=0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    model = LogisticRegression(max_iter=2000).fit((X - mean) / sd, y)
    pa = model.decision_function((a[test_run] - mean) / sd)
    pb = model.decision_function((b[test_run] - mean) / sd)
    return auroc(pa, pb)


def _density_auroc(train: list[NDArray[np.float64]], unknown: NDArray[np.float64],
                   known: list[NDArray[np.float64]], *, seed: int) -> float:
    """AUROC of a label-free density reference: a Gaussian mixture (full covariances, 1 to
    ``DENSITY_MAX_COMPONENTS`` components by BIC) fitted on the known surfaces' training
    rows (standardised on them), its negative log-likelihood scoring the unknown surface's
    test rows against the known ones'. Of the standard unsupervised novelty detectors tried
    on these folds (kNN distance, Gaussian mixtures, isolation forest, LOF, one-class SVM,
    per window and on window means; on the part's features before 1d39fc1), this one on
    10-window means scored highest."""
    X = np.concatenate(train)
    mean, sd = X.mean(axis=0), X.std(axis=0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    Z = (X - mean) / sd
    fits = [GaussianMixture(c, covariance_type="full", random_state=seed, reg_covar=1e-6).fit(Z)
            for c in range(1, DENSITY_MAX_COMPONENTS + 1)]
    best = min(fits, key=lambda g: float(g.bic(Z)))
    return auroc(-best.score_samples((unknown - mean) / sd),
                 -best.score_samples((np.concatenate(known) - mean) / sd))


def real_unknown_or_skip(*, seed: int = 0, quick: bool = False, root: Path | None = None,
                         columns: str = DEFAULT_COLUMNS) -> Table:
    """``real_unknown``, or an empty table saying why when the data are not there."""
    try:
        return real_unknown(seed=seed, quick=quick, root=root, columns=columns)
    except FileNotFoundError as exc:
        return Table("unknown_real", {}, meta={"skipped": str(exc)})


# ---------------------------------------------------------------- headline


_SIM_KEYS = ("auroc_held_out", "auroc_stretch_held_out", "auroc_tile", "auroc_gravel",
             "known_flagged", "known_flagged_stretch", "flagged_stretch_held_out",
             "flagged_stretch_gravel", "auroc_held_out_concrete", "auroc_held_out_grass",
             "auroc_held_out_dry_sand", "auroc_held_out_wet_sand",
             "auroc_supervised_tile_vs_concrete", "auroc_mean_stretch_held_out",
             "auroc_mean_stretch_tile", "auroc_mean_stretch_gravel",
             "auroc_shift_held_out", "auroc_shift_tile", "auroc_shift_gravel",
             "flagged_shift_held_out", "flagged_shift_gravel", "known_flagged_shift")


def headline(sim: Table | None, real: Table | None) -> dict[str, object]:
    """The unknown-terrain numbers for ``gaitwise experiments`` (mean, sd, min over folds)."""
    out: dict[str, object] = {}
    if sim is not None:
        m = sim.meta
        out["simulator"] = {k: m[k] for k in _SIM_KEYS if k in m}
        out["simulator"]["n_seeds"] = m["n_seeds"]  # type: ignore[index]
        # Tile is unknown only where concrete was not trained: elsewhere it walks (and
        # reads) like concrete, the terrain facts.json aliases it to.
        rows = [(h, a) for h, a in zip(sim.columns["held_out"], sim.columns["auroc_tile"],
                                       strict=True)]
        out["simulator"]["auroc_tile_concrete_held_out"] = _summary(  # type: ignore[index]
            [float(a) for h, a in rows if h == "concrete"])
        out["simulator"]["auroc_tile_concrete_trained"] = _summary(  # type: ignore[index]
            [float(a) for h, a in rows if h != "concrete"])
        if "auroc_mean_stretch_tile" in sim.columns:
            out["simulator"]["auroc_mean_stretch_tile_concrete_trained"] = _summary(  # type: ignore[index]
                [float(a) for h, a in zip(sim.columns["held_out"],
                                          sim.columns["auroc_mean_stretch_tile"], strict=True)
                 if h != "concrete"])
    if real is not None:
        m = real.meta
        out["real"] = ({"skipped": m["skipped"]} if "skipped" in m else
                       {k: v for k, v in m.items()
                        if k.startswith(("auroc", "known", "unknown", "latency"))})
    return out


def targets(u: dict[str, object]) -> list[tuple[str, str, bool]]:
    """Issue 10 §3's targets: AUROC unknown vs known >= 0.9, known flagged <= 5 %."""
    out: list[tuple[str, str, bool]] = []
    for where, key, flag in (("simulator", "auroc_held_out", "known_flagged_stretch"),
                             ("real", "auroc", "known_flagged_stretch")):
        m = u.get(where)
        if not isinstance(m, dict) or key not in m:
            continue
        a, f = m[key], m[flag]
        out.append((f"unknown terrain ({where}, leave one out): AUROC >= 0.9",
                    f"{a['mean']:.3f} +- {a['sd']:.3f} (min {a['min']:.3f}, {a['n']} folds)",
                    a["mean"] >= 0.9))
        out.append((f"unknown terrain ({where}): known-terrain packets flagged <= 5 %",
                    f"{100 * f['mean']:.1f} % +- {100 * f['sd']:.1f} (stretch rule "
                    f"{_RULE.unknown_min_flagged} of {_RULE.unknown_window})",
                    f["mean"] <= 0.05))
    # The engine's default rule ("shift", W packets of one gait).
    for where, key, flag in (("simulator", "auroc_shift_held_out", "known_flagged_shift"),
                             ("real", "auroc_shift", "known_flagged_shift")):
        m = u.get(where)
        if not isinstance(m, dict) or key not in m or flag not in m:
            continue
        a, f = m[key], m[flag]
        out.append((f"unknown terrain ({where}, the engine's stretch test): AUROC >= 0.9",
                    f"{a['mean']:.3f} +- {a['sd']:.3f} (min {a['min']:.3f}, {a['n']} folds)",
                    a["mean"] >= 0.9))
        out.append((f"unknown terrain ({where}, the engine's stretch test): known flagged "
                    "<= 5 %", f"{100 * f['mean']:.1f} % +- {100 * f['sd']:.1f} (known packets "
                    f"the rule calls unknown; stretches of {DEFAULT_STRETCH})",
                    f["mean"] <= 0.05))
    # Real data, a stretch: the running mean over the longest STRETCH_WINDOWS.
    n = STRETCH_WINDOWS[-1]
    m = u.get("real")
    if isinstance(m, dict) and f"auroc_mean{n}" in m:
        a, f = m[f"auroc_mean{n}"], m[f"known_flagged_mean{n}"]
        lat = m.get(f"latency_mean{n}_where_detected", {})
        out.append((f"unknown terrain (real, stretch: mean of {n} windows): AUROC >= 0.9",
                    f"{a['mean']:.3f} +- {a['sd']:.3f} (min {a['min']:.3f}, {a['n']} folds; "
                    f"latency {_fmt(lat.get('mean'), '.1f')} windows where detected, "
                    f"{lat.get('n', 0)} folds)",
                    a["mean"] >= 0.9))
        out.append((f"unknown terrain (real, stretch: mean of {n} windows): known flagged "
                    "<= 5 %", f"{100 * f['mean']:.1f} % +- {100 * f['sd']:.1f}",
                    f["mean"] <= 0.05))
    return out


def _fmt(x: object, spec: str) -> str:
    """A summary's number, or "n/a" where it has none: a summary over no finite value (no
    fold detected the unknown, say) is NaN, and None once the headline is made JSON-safe."""
    if isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x):
        return format(x, spec)
    return "n/a"


def format_lines(u: dict[str, object]) -> list[str]:
    """Terminal lines for ``format_headline``."""
    lines: list[str] = []
    for where, m in u.items():
        if not isinstance(m, dict):
            continue
        if "skipped" in m:
            lines.append(f"unknown terrain ({where}): skipped: {m['skipped']}")
            continue
        lines.append(f"unknown terrain ({where}), leave one out, mean +- sd over folds:")
        for k, v in m.items():
            if isinstance(v, dict) and "mean" in v:
                lines.append(f"    {k:<32} {_fmt(v['mean'], '.3f')} +- {_fmt(v['sd'], '.3f')} "
                             f"(min {_fmt(v['min'], '.3f')})")
    return lines
