"""Figures of the simulator-based experiments (chapters 3-5, courses), Table in, PNG out.

The thesis's values (calibration tables of Figs 3-4 / 3-5, stated numbers) are drawn beside
ours where the thesis gives them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from backend.experiments.figures import METHOD_STYLE, TERRAIN_COLOURS, _plt, _save
from backend.experiments.tables import Table
from backend.experiments.thesis_values import FC_HZ, THESIS
from pipeline.adapt import CALIBRATION_ENERGY_J_PER_M, CALIBRATION_SPEED_MPS


def fig_speed_energy(table: Table, path: Path) -> Path:
    """Figs 3-4 / 3-5: speed and J/m vs fc per terrain; thesis (calibration) dashed."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for terrain in dict.fromkeys(table.columns["terrain"]):
        sub = table.where(terrain=terrain)
        c = TERRAIN_COLOURS.get(terrain)
        axes[0].errorbar(sub.col("fc_hz"), sub.col("speed_mps"), yerr=sub.col("speed_sd"),
                         marker="o", color=c, label=f"{terrain} (sim)", capsize=2)
        axes[0].plot(FC_HZ, CALIBRATION_SPEED_MPS[terrain], "--", color=c, alpha=0.6)
        axes[1].errorbar(sub.col("fc_hz"), sub.col("energy_j_per_m"),
                         yerr=sub.col("energy_sd"), marker="o", color=c, capsize=2,
                         label=f"{terrain} (sim)")
        axes[1].plot(FC_HZ, CALIBRATION_ENERGY_J_PER_M[terrain], "--", color=c, alpha=0.6)
    _speed_energy_axes(axes, ("Fig 3-4", "Fig 3-5"), "simulator (solid) vs thesis (dashed)",
                       legend_size=7)
    return _save(fig, path)


def fig_legs(table: Table, path: Path) -> Path:
    """Figs 4-7 / 4-8: RHex vs Ninja legs on tile."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for leg, colour in (("rhex", "tab:red"), ("ninja", "tab:blue")):
        sub = table.where(leg_type=leg)
        axes[0].plot(sub.col("fc_hz"), sub.col("speed_mps"), "o-", color=colour, label=leg)
        axes[1].plot(sub.col("fc_hz"), sub.col("energy_j_per_m"), "o-", color=colour,
                     label=leg)
    _speed_energy_axes(axes, ("Fig 4-7", "Fig 4-8"), "legs on tile", legend_size=8)
    return _save(fig, path)


def _speed_energy_axes(axes: Any, figures: tuple[str, str], what: str, *,
                       legend_size: int) -> None:
    """Label a (speed, energy per metre) vs fc pair of axes as thesis ``figures``."""
    axes[0].set_ylabel("ground speed (m/s)")
    axes[1].set_ylabel("energy per metre (J/m)")
    for ax, name in zip(axes, figures, strict=True):
        ax.set_xlabel("cycle frequency fc (Hz)")
        ax.set_title(f"{name}: {what}", fontsize=9)
        ax.legend(fontsize=legend_size)


def fig_sit_to_stand(table: Table, path: Path) -> Path:
    """Fig 4-10: leg current while standing up; the thesis's peaks as dotted lines."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for leg, colour, key in (("rhex", "tab:red", "rhex_sit_to_stand_current_a"),
                             ("ninja", "tab:blue", "ninja_sit_to_stand_current_a")):
        sub = table.where(leg_type=leg)
        ax.plot(sub.col("t_s"), sub.col("current_a"), color=colour, label=f"{leg} (sim)")
        ax.axhline(THESIS[key].value, color=colour, ls=":",
                   label=f"{leg} thesis {THESIS[key].value} A")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("leg motor current (A)")
    ax.legend(fontsize=8)
    ax.set_title("Fig 4-10: sit to stand", fontsize=9)
    return _save(fig, path)


def fig_buehler_wheel(table: Table, path: Path) -> Path:
    """Fig 4-12: leg current of the Buehler tripod vs the wheel-mode tripod."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for pattern, colour in (("buehler_tripod", "tab:red"), ("wheel_tripod", "tab:blue")):
        sub = table.where(pattern=pattern)
        ax.plot(sub.col("t_s"), sub.col("current_a"), color=colour, label=pattern, lw=1)
    v = THESIS["buehler_current_peak_a"].value
    ax.axhline(v, color="gray", ls=":", label=f"thesis ~+-{v:g} A (Buehler)")
    ax.axhline(-v, color="gray", ls=":")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("leg motor current (A)")
    ax.legend(fontsize=8)
    ax.set_title("Fig 4-12: Buehler-clock vs wheel-mode tripod", fontsize=9)
    return _save(fig, path)


def fig_angle_profiles(table: Table, path: Path) -> Path:
    """Fig 5-4 (I0, Az vs leg angle, class distance) and Fig 5-5 ((I0, Az) per fc)."""
    plt = _plt()
    prof = table.meta["profile"]
    best = table.meta["best_angle_rad"]
    fcs = list(dict.fromkeys(table.columns["fc_hz"]))
    fig, axes = plt.subplots(2, max(3, len(fcs)), figsize=(3.4 * max(3, len(fcs)), 7))
    grid = np.asarray(prof["grid_rad"])
    for terrain, i0 in prof["mean_i0_a"].items():
        c = TERRAIN_COLOURS.get(terrain)
        axes[0, 0].plot(grid, np.asarray(i0, dtype=float), color=c, label=terrain)
        axes[0, 1].plot(grid, np.asarray(prof["mean_az_mps2"][terrain], dtype=float), color=c)
    axes[0, 2].plot(prof["angles_rad"], prof["score"], color="black")
    for ax, lab in zip(axes[0, :3], ("leg motor current I0 (A)", "vertical acceleration Az "
                                     "(m/s^2)", "mean class distance"), strict=True):
        ax.axvline(best, color="gray", ls=":")
        ax.axvline(THESIS["best_sampling_angle_rad"].value, color="tab:red", ls="--", lw=0.8)
        ax.set_xlabel("leg angle (rad)")
        ax.set_ylabel(lab, fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[0, 2].set_title(f"Fig 5-4: best angle {best:.2f} rad (thesis 1.25, red)", fontsize=9)
    for ax in axes[0, 3:]:
        ax.axis("off")
    for ax, fc in zip(axes[1], fcs, strict=False):
        sub = table.where(fc_hz=fc)
        for terrain in dict.fromkeys(sub.columns["terrain"]):
            s = sub.where(terrain=terrain)
            ax.scatter(s.col("i0_a"), s.col("az_mps2"), s=5, alpha=0.6,
                       color=TERRAIN_COLOURS.get(terrain), label=terrain)
        sep = table.meta["separation_per_fc"][fc]
        ax.set_title(f"Fig 5-5: fc = {fc} Hz, separation {sep:.2f}", fontsize=9)
        ax.set_xlabel("I0 (A)")
        ax.set_ylabel("Az (m/s^2)")
    for ax in axes[1, len(fcs):]:
        ax.axis("off")
    return _save(fig, path)


def fig_pairwise(table: Table, path: Path) -> Path:
    """Fig 5-6: two-terrain accuracy vs fc, one line per pair."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for pair in dict.fromkeys(table.columns["pair"]):
        sub = table.where(pair=pair)
        ax.plot(sub.col("fc_hz"), 100 * sub.col("accuracy"), "o-", label=pair)
    means = table.meta["mean_accuracy_per_fc"]
    ax.plot(list(means), [100 * v for v in means.values()], "k--", lw=2, label="mean")
    ax.axhline(100 * THESIS["two_class_accuracy_best_fc"].value, color="tab:red", ls=":",
               label="thesis ~90 % at the best fc")
    ax.set_xlabel("cycle frequency fc (Hz)")
    ax.set_ylabel("classification success (%)")
    ax.set_ylim(40, 101)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Fig 5-6: pairwise unsupervised accuracy vs fc", fontsize=9)
    return _save(fig, path)


def fig_four_terrains(table: Table, path: Path) -> Path:
    """Fig 5-7: labelled data, cluster labels, confusion matrix."""
    plt = _plt()
    names = table.meta["terrains"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, col, title in ((axes[0], "terrain", "labelled data"),
                           (axes[1], "predicted", "labels from the clustering")):
        lab = table.col(col)
        for t in names:
            sel = lab == t
            ax.scatter(table.col("f1")[sel], table.col("f2")[sel], s=6, alpha=0.7, label=t,
                       color=TERRAIN_COLOURS.get(t))
        ax.set_xlabel("feature 1 (PCA)")
        ax.set_ylabel("feature 2 (PCA)")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    conf = np.asarray(table.meta["confusion"])
    axes[2].imshow(conf, cmap="Blues", vmin=0, vmax=1)
    for i in range(conf.shape[0]):
        for j in range(conf.shape[1]):
            axes[2].text(j, i, f"{100 * conf[i, j]:.0f}", ha="center", va="center", fontsize=8)
    axes[2].set_xticks(range(len(names)), names, rotation=30, fontsize=7)
    axes[2].set_yticks(range(len(names)), names, fontsize=7)
    axes[2].set_xlabel("predicted")
    axes[2].set_ylabel("true")
    acc = table.meta.get("accuracy_per_seed", [table.meta["accuracy"]])[0]
    axes[2].set_title(f"confusion (%), seed {table.meta['seed']}: accuracy {100 * acc:.1f} % "
                      "(thesis 92.11 %)", fontsize=9)
    return _save(fig, path)


def fig_courses(tables: dict[str, Table], path: Path) -> Path:
    """Time and energy of every fixed gait and method per course (bars)."""
    plt = _plt()
    fig, axes = plt.subplots(len(tables), 2, figsize=(12, 3.6 * len(tables)), squeeze=False)
    for row, (name, t) in enumerate(tables.items()):
        runs = t.columns["run"]
        pos = np.arange(len(runs))
        # "ours energy" is drawn like "ours": the method, whatever utility it optimises.
        colours = [METHOD_STYLE.get(str(r).split()[0], {}).get("color", "lightgray")
                   if not str(r).startswith("fixed") else "lightgray" for r in runs]
        for ax, col, lab in ((axes[row, 0], "time_s", "time (s)"),
                             (axes[row, 1], "energy_j", "energy (J)")):
            vals = np.asarray(t.col(col), dtype=float)
            ax.bar(pos, np.nan_to_num(vals, nan=0.0), color=colours)
            ax.set_xticks(pos, runs, rotation=40, fontsize=7)
            ax.set_ylabel(lab)
            ax.set_title(f"{name}: {lab} to cover the course", fontsize=9)
    return _save(fig, path)
