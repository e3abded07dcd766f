"""Report figures (matplotlib, Agg backend): one function per thesis figure, Table in, PNG out.

Every decision figure draws the thesis's rule and ours on the same data. Functions take the
Table an experiment returned and a path, write the PNG, and return the path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from backend.experiments.decide import LABELS
from backend.experiments.tables import Table

TERRAIN_COLOURS = {"concrete": "tab:gray", "grass": "tab:green", "dry_sand": "goldenrod",
                   "wet_sand": "tab:brown", "tile": "tab:blue", "surf": "tab:cyan",
                   "water": "navy"}
METHOD_STYLE = {"thesis_block": dict(color="tab:red", marker="o"),
                "thesis_block_walked": dict(color="tab:brown", marker="D"),
                "raw": dict(color="tab:gray", marker="x"),
                "thesis": dict(color="tab:orange", marker="s"),
                "ours": dict(color="tab:blue", marker="^"),
                "oracle": dict(color="black", marker="*"),
                "kmeans": dict(color="tab:purple", marker="x"),
                "gmm": dict(color="tab:pink", marker="+"),
                "hmm": dict(color="tab:olive", marker="d"),
                "supervised": dict(color="tab:gray", marker="v"),
                "tdc": dict(color="tab:blue", marker="^")}


def _plt() -> Any:
    # Imported here: the Agg backend must be chosen before pyplot is imported, and
    # matplotlib (~0.5 s) is only needed when a figure is drawn.
    import matplotlib

    matplotlib.use("Agg")  # headless; must precede pyplot
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def decision_timeline(ax: Any, truth: np.ndarray, classified: np.ndarray,
                      gaits: dict[str, np.ndarray], *, names: tuple[str, str],
                      title: str) -> None:
    """The thesis's timeline plot: terrain, class and gait as stacked two-level traces.

    Levels from the bottom: ground truth (0/1), classifier output (2/3), then one pair of
    levels per method's gait (4/5, 6/7, ...), as in Figs 5-9 .. 5-12 and 5-16 .. 5-18.
    """
    t = np.arange(truth.shape[0])
    ax.step(t, truth, where="post", color="black", label="ground truth")
    ax.plot(t, classified + 2, ".", color="tab:gray", ms=3, label="classifier output")
    ticks, labels = [0, 1, 2, 3], [names[0], names[1], "class A", "class B"]
    for i, (m, g) in enumerate(gaits.items()):
        base = 4 + 2 * i
        style = METHOD_STYLE.get(m, {})
        ax.step(t, g + base, where="post", color=style.get("color"), label=LABELS.get(m, m))
        wrong = g != truth
        ax.plot(t[wrong], g[wrong] + base, "x", color="red", ms=4)
        ticks += [base, base + 1]
        labels += [f"gait A ({m})", f"gait B ({m})"]
    ax.set_yticks(ticks, labels, fontsize=7)
    ax.set_xlabel("traversal in time (packets = leg cycles)")
    ax.set_title(title, fontsize=9)
    ax.set_ylim(-0.5, ticks[-1] + 0.5)


def fig_scatter(table: Table, path: Path, *, x: str = "f1", y: str = "f2",
                names: list[str] | None = None, title: str = "") -> Path:
    """Fig 5-8 / 5-15: samples of each terrain in feature space."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    lab = table.col("terrain")
    for c in np.unique(lab):
        name = names[int(c)] if names else str(c)
        sel = lab == c
        ax.scatter(table.col(x)[sel], table.col(y)[sel], s=6, alpha=0.6, label=name,
                   color=TERRAIN_COLOURS.get(name))
    ax.set_xlabel("feature 1")
    ax.set_ylabel("feature 2")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def fig_timelines(table: Table, path: Path, *, names: tuple[str, str],
                  methods: tuple[str, ...] = ("thesis_block", "thesis_block_walked", "ours"),
                  title: str = "") -> Path:
    """Figs 5-9 .. 5-12 (and 5-16 .. 5-18): one timeline panel per Ts."""
    plt = _plt()
    ts_values = list(dict.fromkeys(table.columns["ts"]))
    fig, axes = plt.subplots(len(ts_values), 1, figsize=(10, 2.6 * len(ts_values)),
                             squeeze=False)
    errors = table.meta.get("gait_choice_error", {})
    for ax, ts in zip(axes[:, 0], ts_values, strict=True):
        sub = table.where(ts=ts)
        gaits = {m: sub.col(f"gait_{m}") for m in methods}
        err = ", ".join(f"{m} {100 * errors[m][ts]:.0f} %" for m in methods
                        if m in errors and ts in errors[m])
        decision_timeline(ax, sub.col("terrain"), sub.col("classified"), gaits, names=names,
                          title=f"{title} Ts = {ts}   gait-choice error: {err}")
    axes[-1, 0].legend(fontsize=7, loc="upper center", ncol=4, bbox_to_anchor=(0.5, -0.35))
    return _save(fig, path)


def fig_error_vs_ts(table: Table, path: Path, *, title: str = "Fig 5-13") -> Path:
    """Fig 5-13: gait-choice error (%) vs transition step length Ts, per method.

    Left: changes aligned to multiples of Ts (the thesis's setup); right: random phase.
    """
    plt = _plt()
    phases = list(dict.fromkeys(table.columns["phase"]))
    fig, axes = plt.subplots(1, len(phases), figsize=(5.5 * len(phases), 4), squeeze=False)
    dps = table.meta.get("dps")
    for ax, phase in zip(axes[0], phases, strict=True):
        sub = table.where(phase=phase)
        for m in dict.fromkeys(sub.columns["method"]):
            rows = sub.where(method=m)
            ts = rows.col("ts")
            pos = np.arange(ts.shape[0])
            ax.errorbar(pos, 100 * rows.col("error"), yerr=100 * rows.col("error_std"),
                        label=LABELS.get(m, m), capsize=2, **METHOD_STYLE.get(m, {}))
            ax.set_xticks(pos, [str(v) for v in ts])
            if dps in ts.tolist():
                ax.axvline(ts.tolist().index(dps), color="gray", ls=":")
        ax.set_xlabel(f"transition step length Ts (packets); dotted: Ts = DPs = {dps}")
        ax.set_ylabel("error in gait adaptation (%)")
        ax.set_ylim(0, 100)
        ax.legend(fontsize=7)
        ax.set_title(f"{title}: terrain changes {phase}", fontsize=9)
    return _save(fig, path)


def fig_error_vs_distance(table: Table, path: Path) -> Path:
    """Fig 5-14: classification error (%) vs distance between the Gaussians' means."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    d = table.col("distance")
    ax.plot(d, 100 * table.col("classification_error"), "o-", color="black",
            label="learnt linear separator (classification)")
    ax.plot(d, 100 * table.col("bayes_error"), ":", color="gray", label="optimal classifier")
    for name in table.columns:
        if name.startswith("gait_error_"):
            m = name.removeprefix("gait_error_")
            ax.plot(d, 100 * table.col(name), "--", label=f"gait choice, {LABELS.get(m, m)}",
                    **METHOD_STYLE.get(m, {}))
    ax.set_xlabel("distance between the means of the Gaussians")
    ax.set_ylabel("error (%)")
    ax.set_ylim(0, 90)
    ax.legend(fontsize=7)
    ax.set_title("Fig 5-14", fontsize=9)
    return _save(fig, path)
