"""Learning terrains from a robot's own unlabelled logs: naming, properties, scoring.

- ``Label`` / ``parse_label`` / ``apply_labels``: ``START:END=name`` stretches of a recording;
  in each gait walked there, the cluster holding most of the stretch gets the name.
- ``measure_properties``: per (gait, cluster) the measured ground speed and energy per metre,
  with counts and spread; ``measured_utility`` turns them into the pipeline's
  ``MeasuredUtility`` under the clusters' current names.
- ``rename_terrain``: rename one gait's cluster everywhere it is named (bank, trust).
- ``match_across_gaits`` / ``unify_names`` / ``propagate_names``: which unnamed cluster of
  one gait is the same ground as one of another (from the cycles around gait switches,
  ``pipeline.clustering.cross_gait``), and one name for each such group.
- ``score_against_truth``: Hungarian accuracy of the clusters against /robot/truth, beside
  k-means on the same features. Truth is read for this only; training never sees it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from backend.models.training_sets import LoggedRun
from pipeline.adapt import UNKNOWN_TERRAIN, MeasuredUtility
from pipeline.bank import UNNAMED, ClassifierBank
from pipeline.identify.trust import GaitTrust
from pipeline.learning import packet_terrains
from pipeline.packets import Packet

if TYPE_CHECKING:
    from pipeline.clustering.cross_gait import CrossGaitMatch

_LABEL = re.compile(r"^(?:(\d+)/)?([0-9.]+):([0-9.]+)=(.+)$")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_ -]{0,39}$")
_UNNAMED = re.compile("^" + UNNAMED.format(r"\d+") + "$")
# Below this many metres a packet's energy per metre is not measured (the robot stood).
MIN_PACKET_DISTANCE_M = 1e-3


@dataclass(frozen=True)
class Label:
    """``name`` for the stretch ``start_s``..``end_s`` (seconds from the recording's first
    sensor frame) of recording ``recording`` (0-based index in the training list)."""

    start_s: float
    end_s: float
    name: str
    recording: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"recording": self.recording, "start_s": self.start_s, "end_s": self.end_s,
                "name": self.name}


# Names gaitwise itself shows: the pipeline's reject option (the recent packets fit no
# trained terrain) and the what-if's placeholder before a first estimate. A cluster named
# so would read as one of them on the console, in replays and in the experiments' scores.
RESERVED_NAMES: tuple[str, ...] = (UNKNOWN_TERRAIN, "none yet")


def check_name(name: str) -> str:
    """A terrain name: a letter, then letters, digits, ``_``, ``-`` or spaces (<= 40), and
    none of ``RESERVED_NAMES`` (in any case)."""
    name = name.strip()
    if not _NAME.match(name):
        raise ValueError(f"terrain name {name!r} must start with a letter and use letters, "
                         "digits, '_', '-' or spaces (at most 40)")
    if " ".join(name.lower().split()) in RESERVED_NAMES:
        raise ValueError(f"terrain name {name!r} is reserved (gaitwise shows "
                         f"{' and '.join(repr(n) for n in RESERVED_NAMES)} itself); "
                         "pick another name")
    return name


def parse_label(text: str) -> Label:
    """``[N/]START:END=NAME`` (N: 1-based recording, default 1; times in seconds)."""
    m = _LABEL.match(text.strip())
    if m is None:
        raise ValueError(f"--label {text!r}: expected [N/]START:END=NAME, e.g. 12.5:40=dry_sand "
                         "(seconds of the recording; N picks the N-th --recordings file)")
    n, a, b, name = m.groups()
    try:
        start, end = float(a), float(b)
    except ValueError:
        raise ValueError(f"--label {text!r}: START and END must be numbers of seconds") from None
    if not end > start:
        raise ValueError(f"--label {text!r}: END must be after START")
    index = int(n) - 1 if n is not None else 0
    if index < 0:
        raise ValueError(f"--label {text!r}: recordings are numbered from 1")
    return Label(start, end, check_name(name), index)


def span_s(t_ns: Any) -> float:
    """How many seconds a recording covers, for a stretch named on it: first to last frame,
    plus one (median) frame step, since the last frame stands for one (0:180 names the whole
    of a 180 s log at 200 Hz, whose last frame is at 179.995 s)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2:
        return 0.0
    return float(t[-1] - t[0]) / 1e9 + float(np.median(np.diff(t))) / 1e9


def check_labels(labels: Sequence[Label], runs: Sequence[LoggedRun]) -> None:
    """ValueError (one line) for a label outside its recording or overlapping another."""
    for lab in labels:
        if lab.recording >= len(runs):
            raise ValueError(f"label {lab.name!r} names recording {lab.recording + 1}, but only "
                             f"{len(runs)} {'was' if len(runs) == 1 else 'were'} given")
        run = runs[lab.recording]
        span = span_s(run.block.t_ns)
        if lab.end_s > span + 1e-9:
            raise ValueError(f"label {lab.name!r} {lab.start_s:g}:{lab.end_s:g} s is outside "
                             f"recording {lab.recording + 1} ({run.path.name}, "
                             f"0:{span:.6g} s)")
    ordered = sorted(labels, key=lambda la: (la.recording, la.start_s))
    for a, b in zip(ordered, ordered[1:], strict=False):
        if a.recording == b.recording and b.start_s < a.end_s:
            raise ValueError(f"labels {a.start_s:g}:{a.end_s:g}={a.name} and "
                             f"{b.start_s:g}:{b.end_s:g}={b.name} overlap (recording "
                             f"{a.recording + 1}); give each second one name")


def rename_terrain(bank: ClassifierBank, gait: str, cluster: int, name: str) -> str:
    """Name ``cluster`` of ``gait``'s classifier, in the bank and its trust; the old name."""
    model = bank.model(gait)
    old = model.rename(cluster, check_name(name))
    trust: dict[str, GaitTrust] = getattr(bank, "trust", None) or {}
    if gait in trust and old != name:
        t = trust[gait]

        def swap(key: str) -> str:
            return name if key == old else key

        prior = None if t.class_prior is None else {swap(k): v for k, v in
                                                   t.class_prior.items()}
        conf = None if t.confusion is None else {
            swap(k): {swap(j): v for j, v in row.items()} for k, row in t.confusion.items()}
        trust[gait] = GaitTrust(temperature=t.temperature, class_prior=prior, confusion=conf)
    return old


def clusters_of(bank: ClassifierBank, packets: Sequence[Packet]) -> list[int]:
    """The cluster index of each packet (-1 for a gait without a classifier)."""
    out = [-1] * len(packets)
    for gait in {p.gait for p in packets}:
        if not bank.has_gait(gait):
            continue
        m = bank.model(gait)
        idx = [i for i, p in enumerate(packets) if p.gait == gait]
        X = np.stack([packets[i].data for i in idx]).reshape(len(idx), -1)
        post = m.class_posteriors(X @ m.matrix - m.offset)
        for i, c in zip(idx, np.argmax(post, axis=1).tolist(), strict=True):
            out[i] = int(c)
    return out


def apply_labels(bank: ClassifierBank, labels: Sequence[Label], runs: Sequence[LoggedRun],
                 packets: Sequence[Sequence[Packet]]) -> list[dict[str, Any]]:
    """Name clusters by labelled stretches; returns what each label named.

    ``packets[i]`` are run i's training packets. A packet belongs to a stretch when its
    middle lies in it. Per gait walked in the stretch, its most frequent cluster takes the
    name (a stretch walked in two gaits names a cluster of each, which is how one name comes
    to mean the same ground in every gait). ValueError if a stretch has no usable cycle, or
    two labels give one cluster different names.
    """
    check_labels(labels, runs)
    done: dict[tuple[str, int], str] = {}
    out: list[dict[str, Any]] = []
    for lab in labels:
        run, pk = runs[lab.recording], packets[lab.recording]
        lo = run.t0_ns + int(lab.start_s * 1e9)
        hi = run.t0_ns + int(lab.end_s * 1e9)
        inside = [p for p in pk if lo <= (p.t_start_ns + p.t_end_ns) // 2 <= hi]
        clusters = clusters_of(bank, inside)
        named: dict[str, Any] = {}
        for gait in sorted({p.gait for p in inside}):
            cs = [c for p, c in zip(inside, clusters, strict=True) if p.gait == gait and c >= 0]
            if not cs:
                continue
            counts = np.bincount(cs)
            c = int(np.argmax(counts))
            prev = done.get((gait, c))
            if prev is not None and prev != lab.name:
                k = len(bank.model(gait).class_names)
                raise ValueError(f"labels {prev!r} and {lab.name!r} both fall mostly in cluster "
                                 f"{c + 1} of gait {gait}: its {k} cluster"
                                 f"{'s do' if k != 1 else ' does'} not tell them apart (try "
                                 f"--terrains {k + 1} or more)")
            rename_terrain(bank, gait, c, lab.name)
            done[(gait, c)] = lab.name
            named[gait] = {"cluster": c, "share": round(float(counts[c]) / len(cs), 3),
                           "cycles": len(cs)}
        if not named:
            kinds = {p.kind for run_packets in packets for p in run_packets[:1]}
            word = "window" if kinds == {"window"} else "leg cycle"
            raise ValueError(f"label {lab.start_s:g}:{lab.end_s:g}={lab.name}: no usable "
                             f"{word} of a trained gait lies in that stretch of recording "
                             f"{lab.recording + 1}")
        out.append({**lab.to_dict(), "named": named})
    return out


def is_unnamed(name: str) -> bool:
    """Whether ``name`` is a cluster's placeholder ("terrain 3"), not a given name."""
    return bool(_UNNAMED.match(name))


def match_across_gaits(bank: ClassifierBank, packets: Sequence[Sequence[Packet]]
                       ) -> CrossGaitMatch:
    """Clusters of different gaits that are the same ground, from the gait switches in each
    recording's packets (``packets[i]``: run i's, in time order)."""
    # Training only (scipy.optimize): the model store imports this module on serve's path.
    from pipeline.clustering.cross_gait import match_clusters, switch_counts

    counts: dict[Any, int] = {}
    total = medium = 0
    for pk in packets:
        clusters = clusters_of(bank, pk)
        c, n, m = switch_counts([p.gait for p in pk], clusters, [p.t_start_ns for p in pk],
                                [p.t_end_ns for p in pk])
        for k, v in c.items():
            counts[k] = counts.get(k, 0) + v
        total += n
        medium += m
    return match_clusters(counts, {g: len(bank.model(g).class_names) for g in bank.gaits},
                          switches=total, medium_changes=medium)


def _rename_many(bank: ClassifierBank, names: dict[tuple[str, int], str]) -> None:
    """Rename several clusters at once (through unique temporary names, so a swap of two
    names within one gait never collides)."""
    for (g, c) in names:
        rename_terrain(bank, g, c, f"tmp_{g}_{c}")
    for (g, c), name in names.items():
        rename_terrain(bank, g, c, name)


def unify_names(bank: ClassifierBank, match: CrossGaitMatch) -> None:
    """Give each group of same-ground clusters one placeholder name, "terrain 1", ... (groups
    in ``match.groups`` order), so a cluster keeps its name across a gait switch. Clusters
    already given a name keep it."""
    names: dict[tuple[str, int], str] = {}
    for i, group in enumerate(match.groups):
        for g, c in group:
            if bank.has_gait(g) and is_unnamed(bank.model(g).class_names[c]):
                names[(g, c)] = UNNAMED.format(i + 1)
    _rename_many(bank, names)


def propagate_names(bank: ClassifierBank, match: CrossGaitMatch) -> list[dict[str, Any]]:
    """A name given to one cluster of a group (``--label``) names its unnamed partners in
    the other gaits too; returns what was named. A group whose clusters were given two
    different names is left as it is (the labels disagree with the matching)."""
    out: list[dict[str, Any]] = []
    for group in match.groups:
        given = {bank.model(g).class_names[c] for g, c in group if bank.has_gait(g)}
        real = sorted(n for n in given if not is_unnamed(n))
        if len(real) != 1:
            continue
        for g, c in group:
            if bank.has_gait(g) and is_unnamed(bank.model(g).class_names[c]):
                try:
                    rename_terrain(bank, g, c, real[0])
                except ValueError:  # another cluster of that gait has the name already
                    continue
                out.append({"gait": g, "cluster": c, "name": real[0]})
    return out


def measure_properties(bank: ClassifierBank, runs: Sequence[LoggedRun],
                       packets: Sequence[Sequence[Packet]]) -> dict[str, list[dict[str, Any]]]:
    """Per gait, per cluster: cycles, speed (mean, std), power and energy per metre.

    Speed is the mean ground speed over each packet's frames (``LoggedRun.speed_mps``), power
    the mean battery V x A; energy per metre is the cluster's total energy over its total
    distance, and its spread the standard deviation of the per-cycle values. Without a speed
    source only power is measured (speed and energy per metre are None). A run whose battery
    reads 0 throughout (a log without voltage and current: an import fills absent columns
    with 0) has no power source: its cycles measure speed only, never a power of 0 W (which
    would price the ground at 0 J/m).
    """
    acc: dict[str, dict[int, list[tuple[float, float, float]]]] = {}
    for run, pk in zip(runs, packets, strict=True):
        t = run.block.t_ns
        power = np.asarray(run.block.battery_v) * np.asarray(run.block.battery_a)
        has_power = _reads_power(power)
        for p, c in zip(pk, clusters_of(bank, pk), strict=True):
            if c < 0:
                continue
            a = int(np.searchsorted(t, p.t_start_ns, side="left"))
            b = int(np.searchsorted(t, p.t_end_ns, side="right"))
            if b - a < 2:
                continue
            # per cycle (power W, duration s, speed m/s), NaN where not measured
            acc.setdefault(p.gait, {}).setdefault(c, []).append((
                float(np.mean(power[a:b])) if has_power else math.nan,
                float(t[b - 1] - t[a]) / 1e9,
                float(np.mean(run.speed_mps[a:b])) if run.speed_mps is not None else math.nan))
    out: dict[str, list[dict[str, Any]]] = {}
    for gait in bank.gaits:
        rows = []
        for c in range(len(bank.model(gait).class_names)):
            cyc = acc.get(gait, {}).get(c)
            if not cyc:
                rows.append({"cycles": 0})
                continue
            pw, dts, v = (np.array(col) for col in zip(*cyc, strict=True))
            entry: dict[str, Any] = {"cycles": int(dts.size)}
            has_pw, has_v = np.isfinite(pw), np.isfinite(v)
            if has_pw.any():
                entry.update({"power_w": round(float(pw[has_pw].mean()), 4),
                              "power_w_std": round(float(pw[has_pw].std()), 4)})
            else:
                entry.update({"power_w": None, "power_w_std": None})
            if has_v.all():
                entry.update({"speed_mps": round(float(v.mean()), 5),
                              "speed_mps_std": round(float(v.std()), 5)})
                both = has_pw & has_v
                dist = float(np.sum(v[both] * dts[both]))
                moving = both & (v * dts > MIN_PACKET_DISTANCE_M)
                per = pw[moving] / v[moving]
                entry.update({
                    "energy_per_metre_j": (round(float(np.sum(pw[both] * dts[both])) / dist, 4)
                                           if dist > MIN_PACKET_DISTANCE_M else None),
                    "energy_per_metre_j_std": (round(float(per.std()), 4) if per.size else None),
                })
            rows.append(entry)
        out[gait] = rows
    return out


def has_power_source(run: LoggedRun) -> bool:
    """Whether the run's battery voltage x current reads anything but 0 (a log without a
    battery reads 0 in every frame)."""
    return _reads_power(np.asarray(run.block.battery_v) * np.asarray(run.block.battery_a))


def _reads_power(power: NDArray[np.float64]) -> bool:
    return bool(np.any(np.isfinite(power) & (power != 0.0)))


def measured_utility(bank: ClassifierBank) -> MeasuredUtility | None:
    """The bank's measured properties under its clusters' current names, or None."""
    props = (getattr(bank, "training", None) or {}).get("properties") or {}
    speed: dict[str, dict[str, float]] = {}
    energy: dict[str, dict[str, float]] = {}
    for gait, rows in props.items():
        if not bank.has_gait(gait):
            continue
        names = bank.model(gait).class_names
        for c, row in enumerate(rows[: len(names)]):
            v, e = row.get("speed_mps"), row.get("energy_per_metre_j")
            if isinstance(v, (int, float)) and v > 0:
                speed.setdefault(names[c], {})[gait] = float(v)
            if isinstance(e, (int, float)) and e > 0:
                energy.setdefault(names[c], {})[gait] = float(e)
    if not speed and not energy:
        return None
    return MeasuredUtility(speed_mps=speed, energy_per_metre_j=energy)


def score_links(bank: ClassifierBank, runs: Sequence[LoggedRun],
                packets: Sequence[Sequence[Packet]], match: CrossGaitMatch
                ) -> dict[str, Any] | None:
    """How many cross-gait links join clusters whose cycles lie mostly on the same true
    terrain (/robot/truth; read for this only); None without truth or links."""
    votes: dict[tuple[str, int], dict[str, int]] = {}
    for run, pk in zip(runs, packets, strict=True):
        if run.terrain is None:
            continue
        t = np.asarray(run.block.t_ns, dtype=np.int64)
        for p, c, name in zip(pk, clusters_of(bank, pk), packet_terrains(pk, t, run.terrain),
                              strict=True):
            if name is not None and c >= 0:
                row = votes.setdefault((p.gait, c), {})
                row[name] = row.get(name, 0) + 1
    if not votes or not match.links:
        return None
    truth = {k: max(v, key=v.__getitem__) for k, v in votes.items()}
    right = sum(1 for lk in match.links
                if lk.a in truth and lk.b in truth and truth[lk.a] == truth[lk.b])
    return {"links": len(match.links), "same_true_terrain": right,
            "against": "/robot/truth", "used_to_train": False}


def score_against_truth(bank: ClassifierBank, runs: Sequence[LoggedRun],
                        packets: Sequence[Sequence[Packet]], *, seed: int = 0
                        ) -> dict[str, Any] | None:
    """Per gait, the Hungarian accuracy of the clusters against /robot/truth, beside k-means
    (same features, same K); None when no recording has ground truth."""
    # Training only: scoring loads scikit-learn and scipy (start-up time of serve, whose
    # model store imports this module for measured_utility).
    from pipeline.clustering.baselines import KMeansBaseline
    from pipeline.clustering.naming import matched_accuracy

    per_gait: dict[str, tuple[list[Packet], list[str]]] = {}
    for run, pk in zip(runs, packets, strict=True):
        if run.terrain is None:
            continue
        t = np.asarray(run.block.t_ns, dtype=np.int64)
        for p, name in zip(pk, packet_terrains(pk, t, run.terrain), strict=True):
            if name is not None and bank.has_gait(p.gait):
                ps, ys = per_gait.setdefault(p.gait, ([], []))
                ps.append(p)
                ys.append(name)
    if not per_gait:
        return None
    out: dict[str, Any] = {}
    total, right, right_km = 0, 0.0, 0.0
    for gait, (ps, ys) in sorted(per_gait.items()):
        m = bank.model(gait)
        F = np.stack([p.data for p in ps]).reshape(len(ps), -1) @ m.matrix - m.offset
        pred = np.argmax(m.class_posteriors(F), axis=1)
        acc = matched_accuracy(pred, ys)
        K = len(m.class_names)
        km_acc = None
        if K == 1:  # k-means with one cluster is the one partition there is
            km_acc = matched_accuracy(np.zeros(len(ps), dtype=np.int64), ys)
        elif len(ps) >= max(10, 3 * K):
            km = KMeansBaseline(K, random_state=seed).fit(F)
            km_acc = matched_accuracy(km.labels_, ys)
        out[gait] = {"packets": len(ps), "terrains": sorted(set(ys)), "accuracy": acc,
                     "kmeans_accuracy": km_acc}
        total += len(ps)
        right += acc * len(ps)
        right_km += (km_acc if km_acc is not None else 0.0) * len(ps)
    return {"against": "/robot/truth", "used_to_train": False, "gaits": out,
            "accuracy": right / total, "kmeans_accuracy": right_km / total}
