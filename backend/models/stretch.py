"""Naming a stretch of a recording as a terrain, and retraining the model with it.

The console's "name this unknown stretch": the operator picks seconds ``start_s..end_s`` of a
recording (the replay loaded, or the run being recorded) that the pipeline called unknown and
names the ground ("gravel"). ``read_stretch`` cuts that stretch into the model's packets (at
request time, so a bad stretch is refused at once); ``retrain_with_stretch`` (a background
job) gathers the model's own training packets again (its recordings, or the simulated
training set it was trained on), labels them with the model's own names, adds the stretch
under its name, and refits (``pipeline.extend.refit_gaits``). The new model's training notes
keep every named stretch, so the next retrain includes it again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.models import learn
from backend.models.store import check_frame_rate, model_packets, model_window_rate
from backend.models.training_sets import logged_runs, simulated_training_runs
from backend.recording.reader import Recording, frames_rate_hz
from pipeline.bank import UNNAMED, ClassifierBank
from pipeline.config import PipelineConfig
from pipeline.extend import MIN_STRETCH_PACKETS, refit_gaits
from pipeline.learning import (
    measure_trust,
    packetize_runs,
    packetize_unlabelled,
    self_labels,
)
from pipeline.packets import Packet

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class Stretch:
    """Seconds ``start_s..end_s`` (from the first sensor frame) of ``path``, named ``name``;
    ``packets`` are its usable packets of gaits the model has."""

    path: Path
    start_s: float
    end_s: float
    name: str
    packets: tuple[Packet, ...]

    def gaits(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for p in self.packets:
            out[p.gait] = out.get(p.gait, 0) + 1
        return dict(sorted(out.items()))

    def to_dict(self) -> dict[str, Any]:
        return {"recording": str(self.path), "start_s": self.start_s, "end_s": self.end_s,
                "name": self.name, "packets": self.gaits()}


def read_stretch(bank: ClassifierBank, path: Path, start_s: float, end_s: float, name: str, *,
                 allow_unfinished: bool = True) -> Stretch:
    """The usable packets of ``start_s..end_s`` of a recording, cut as the model was trained.

    A packet belongs to the stretch when its middle lies in it. The whole recording is cut
    (cycle and window boundaries fall where they fall on line). ValueError (one line) for a
    bad name or times, times outside the recording, or too few packets for any trained gait;
    ``ModelFileError`` (a ValueError) for frames slower than a window model learnt from.
    """
    name = learn.check_name(name)
    if not (math.isfinite(start_s) and math.isfinite(end_s) and 0 <= start_s < end_s):
        raise ValueError(f"the stretch {start_s!r}..{end_s!r} s must be finite, start at 0 s "
                         "or later and end after it starts")
    rec = Recording.open(path, topics={"/robot/sensors"}, allow_unfinished=allow_unfinished)
    track = rec.sensors()
    # a recording slower than the model learnt from would teach it the smoothness
    check_frame_rate(bank, frames_rate_hz(track.block.t_ns), where="the console runs",
                     source=f"the recording {path.name}")
    t = track.block.t_ns
    duration_s = learn.span_s(t)  # to the last frame's step, as for --label
    if end_s > duration_s + 1e-6:
        raise ValueError(f"the stretch {start_s:g}..{end_s:g} s is outside {path.name} "
                         f"(0..{duration_s:.6g} s so far)")
    packets, window_s = model_packets(bank)
    cut = packetize_unlabelled([(track.block, list(track.gaits))], packets=packets,
                               window_s=window_s, rate_hz=model_window_rate(bank))
    lo, hi = int(t[0]) + int(start_s * 1e9), int(t[0]) + int(end_s * 1e9)
    inside = tuple(p for p in cut if lo <= (p.t_start_ns + p.t_end_ns) // 2 <= hi
                   and bank.has_gait(p.gait))
    counts: dict[str, int] = {}
    for p in inside:
        counts[p.gait] = counts.get(p.gait, 0) + 1
    kept = {g: n for g, n in counts.items() if n >= MIN_STRETCH_PACKETS}
    unit = "leg cycles" if packets == "cycle" else f"{window_s:g} s windows"
    if not kept:
        had = ", ".join(f"{n} of gait {g}" for g, n in sorted(counts.items())) or "none"
        raise ValueError(f"the stretch {start_s:g}..{end_s:g} s of {path.name} holds too few "
                         f"usable {unit} of a trained gait ({had}; gaits {bank.gaits}) to "
                         f"learn a terrain from: it needs at least {MIN_STRETCH_PACKETS}")
    return Stretch(path=path, start_s=float(start_s), end_s=float(end_s), name=name,
                   packets=tuple(p for p in inside if p.gait in kept))


def _old_packets(bank: ClassifierBank, seed: int, report: Progress) -> tuple[
        list[Packet], list[str], str]:
    """The packets the model was trained on, labelled with the model's own (smoothed) names,
    and where they came from."""
    notes = getattr(bank, "training", None) or {}
    packets, window_s = model_packets(bank)
    rate = model_window_rate(bank)
    if notes.get("source") == "recordings":
        paths = [Path(p) for p in notes.get("recordings") or []]
        gone = [str(p) for p in paths if not p.is_file()]
        if not paths or gone:
            raise ValueError("the model's training recordings are not there any more ("
                             + (", ".join(gone) or "none listed") + "): retrain needs them")
        report(0.05, f"reading the model's {len(paths)} training recording(s)")
        found = [p for r in logged_runs(paths) for p in packetize_unlabelled(
            [(r.block, r.gaits)], packets=packets, window_s=window_s, rate_hz=rate)]
        where = "its training recordings"
    else:
        n_patches = notes.get("n_patches")
        report(0.05, "simulating the model's training set again")
        runs = simulated_training_runs(
            seed=int(notes.get("seed", seed)),
            n_patches=None if n_patches is None else int(n_patches),
            progress=lambda f, m: report(0.05 + 0.45 * f, m))
        found, _ = packetize_runs(runs, packets=packets, window_s=window_s, rate_hz=rate)
        where = "the simulated training set"
    kept, labels = self_labels(bank, found)
    return kept, labels, where


def _earlier_stretches(bank: ClassifierBank) -> list[Stretch]:
    """The stretches named before (training notes), read again (skipped when gone)."""
    out = []
    for s in (getattr(bank, "training", None) or {}).get("stretches") or []:
        try:
            out.append(read_stretch(bank, Path(s["recording"]), float(s["start_s"]),
                                    float(s["end_s"]), str(s["name"])))
        except (OSError, ValueError, KeyError, TypeError):
            continue  # a gone recording: the name lives on in the old packets' labels
    return out


def retrain_with_stretch(bank: ClassifierBank, stretch: Stretch, *, seed: int = 0,
                         progress: Progress | None = None) -> ClassifierBank:
    """A new bank that knows ``stretch`` as terrain ``stretch.name`` (see the module doc).

    The running ``bank`` is not changed. The new bank carries its trust (measured on its own
    smoothed labels), the training notes with the stretch added to ``stretches`` and
    ``labels``, and the measured properties re-keyed by name.
    """
    report: Progress = progress if progress is not None else (lambda f, m: None)
    old, labels, where = _old_packets(bank, seed, report)
    report(0.55, "labelling the named stretches")
    stretches = [s for s in _earlier_stretches(bank)
                 if not (s.path == stretch.path and s.start_s == stretch.start_s
                         and s.end_s == stretch.end_s)] + [stretch]
    packets: list[Packet] = list(old)
    names: list[str] = list(labels)
    for s in stretches:
        packets += s.packets
        names += [s.name] * len(s.packets)
    report(0.6, f"refitting gait(s) {sorted(stretch.gaits())} with {stretch.name!r}")
    gaits = set(stretch.gaits())
    sel = [i for i, p in enumerate(packets) if p.gait in gaits]
    new = refit_gaits(bank, [packets[i] for i in sel], [names[i] for i in sel],
                      random_state=seed)
    report(0.9, "measuring the new model's trust")
    floor = PipelineConfig().likelihood_floor
    trust = dict(getattr(bank, "trust", None) or {})
    trust.update({g: t for g, t in measure_trust(new, *self_labels(new, packets),
                                                 floor=floor).items() if g in gaits})
    new.trust = trust  # type: ignore[attr-defined]
    notes = dict(getattr(bank, "training", None) or {})
    notes["stretches"] = [s.to_dict() for s in stretches]
    notes["labels"] = [*(notes.get("labels") or []),
                       {"source": "console", "kind": "stretch", **stretch.to_dict(),
                        "retrained_on": where}]
    notes["properties"] = _properties_by_name(bank, new, notes.get("properties") or {})
    new.training = notes  # type: ignore[attr-defined]
    new.measured = learn.measured_utility(new)  # type: ignore[attr-defined]
    report(1.0, "done")
    return new


def _properties_by_name(old: ClassifierBank, new: ClassifierBank,
                        props: dict[str, Sequence[dict[str, Any]]]) -> dict[str, list[Any]]:
    """Measured properties per cluster, moved to the refitted clusters of the same name (a
    new terrain has none measured yet)."""
    out: dict[str, list[Any]] = {}
    for gait, rows in props.items():
        if not new.has_gait(gait) or not old.has_gait(gait):
            continue
        by_name = dict(zip(old.model(gait).class_names, rows, strict=False))
        out[gait] = [by_name.get(n, {"cycles": 0}) for n in new.model(gait).class_names]
    return out


# A stretch is known ground (``known_clusters``) when fewer than this share of its packets are
# flagged unknown and, in each gait, at least KNOWN_SHARE of them fall in one cluster.
KNOWN_FLAGGED_MAX = 0.5
KNOWN_SHARE = 0.6


def known_clusters(bank: ClassifierBank, stretch: Stretch, flagged: float | None = None
                   ) -> dict[str, tuple[str, float]] | None:
    """Per gait, the cluster (name) most of the stretch's packets fall in and its share,
    when the stretch is ground the model knows as one cluster that naming it can name: still
    unnamed ("terrain N"), or already of the stretch's name, and no other cluster of the gait
    holding that name. Else None: new ground, a mix, or a cluster the operator named
    otherwise (renaming it would lose that name; "this is gravel" over "sand" says the model
    lumps two grounds together): retrain with the stretch as a terrain of its own.
    ``flagged``: ``stretch_share_unknown``'s answer, when the caller has it already."""
    if flagged is None:
        flagged = stretch_share_unknown(bank, stretch)
    if flagged is not None and flagged >= KNOWN_FLAGGED_MAX:
        return None
    clusters = learn.clusters_of(bank, stretch.packets)
    out: dict[str, tuple[str, float]] = {}
    for gait in stretch.gaits():
        cs = [c for p, c in zip(stretch.packets, clusters, strict=True)
              if p.gait == gait and c >= 0]
        if not cs:
            return None
        top = max(set(cs), key=cs.count)
        share = cs.count(top) / len(cs)
        names = bank.model(gait).class_names
        if share < KNOWN_SHARE:
            return None
        if names[top] != stretch.name and (not _unnamed(names[top]) or stretch.name in names):
            return None
        out[gait] = (names[top], share)
    return out


def _unnamed(name: str) -> bool:
    """Whether a cluster still has the name training gave it ("terrain 3")."""
    head, _, number = name.rpartition(" ")
    return head == UNNAMED.split(" ")[0] and number.isdigit() and name == UNNAMED.format(number)


def stretch_share_unknown(bank: ClassifierBank, stretch: Stretch) -> float | None:
    """Share of the stretch's packets the running model's unknown-terrain test flags."""
    flags = []
    for p in stretch.packets:
        got = bank.novelty(p)
        if got is not None:
            flags.append(got[0] > got[1])
    return float(np.mean(flags)) if flags else None
