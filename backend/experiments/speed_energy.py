"""Chapters 3-4 on the simulator: speed and energy vs fc, legs, Buehler vs wheel mode.

- ``speed_energy``: the thesis's flag-post trials (20 m, 5 trials per terrain and speed
  setting, sec. 3.3): ground speed (Fig 3-4) and energy per metre (Fig 3-5) vs fc, and
  Table 3-1 (fc of the highest speed and of the lowest J/m per terrain).
- ``legs_on_tile``: RHex vs Ninja legs on tile, fc 1..2.5 Hz (Figs 4-7, 4-8).
- ``sit_to_stand_currents``: leg current while standing up (Fig 4-10; 1.96 A vs 0.65 A).
- ``buehler_vs_wheel``: leg current of the Buehler-clock and the wheel-mode tripod
  (Fig 4-12: touchdown spikes of about +-8 A vs much smaller).
"""

from __future__ import annotations

import numpy as np

from backend.experiments.tables import Table
from backend.experiments.thesis_values import FC_HZ, TERRAINS
from backend.sim.calibrate import spike_amplitude_a
from backend.sim.courses import Course
from backend.sim.legs import get_leg_type, idle_current_a, sit_to_stand
from backend.sim.simulate import simulate
from pipeline.gaits import Gait

TRIAL_M = 20.0
SPEED_GAITS: tuple[str, ...] = ("speed_0.1", "speed_0.2", "speed_0.4", "speed_0.6", "speed_0.8")


def _trial(terrain: str, gait: Gait | str, *, seed: int, leg_type: str = "rhex"
           ) -> tuple[float, float]:
    """One flag-post trial: (speed m/s, energy J/m) over ``TRIAL_M`` metres."""

    run = simulate(Course.single(terrain, TRIAL_M + 5.0), gait, seed=seed,
                   distance_m=TRIAL_M, leg_type=leg_type)
    return run.distance_m / run.duration_s, run.energy_j / run.distance_m


def speed_energy(*, seed: int = 0, quick: bool = False) -> Table:
    """Figs 3-4 / 3-5 and Table 3-1: speed and J/m per terrain x fc, mean and sd of trials.

    Returns
    -------
    Table ``fig_3_4_5``: columns terrain, fc_hz, speed_mps, speed_sd, energy_j_per_m,
    energy_sd. meta: table_3_1 (terrain -> max_ground_speed_fc, acceptable_power_fc),
    trials.
    """
    trials = 2 if quick else 5
    cols: dict[str, list[object]] = {k: [] for k in (
        "terrain", "fc_hz", "speed_mps", "speed_sd", "energy_j_per_m", "energy_sd")}
    for ti, terrain in enumerate(TERRAINS):
        for fi, (fc, gait) in enumerate(zip(FC_HZ, SPEED_GAITS, strict=True)):
            runs = np.array([_trial(terrain, gait, seed=seed + 1000 * ti + 100 * fi + k)
                             for k in range(trials)])
            cols["terrain"].append(terrain)
            cols["fc_hz"].append(fc)
            cols["speed_mps"].append(float(runs[:, 0].mean()))
            cols["speed_sd"].append(float(runs[:, 0].std()))
            cols["energy_j_per_m"].append(float(runs[:, 1].mean()))
            cols["energy_sd"].append(float(runs[:, 1].std()))
    t = Table("fig_3_4_5", cols, {"seed": seed, "trials": trials, "trial_m": TRIAL_M})
    table: dict[str, dict[str, float]] = {}
    for terrain in TERRAINS:
        sub = t.where(terrain=terrain)
        fcs = sub.col("fc_hz")
        table[terrain] = {
            "max_ground_speed_fc": float(fcs[int(np.argmax(sub.col("speed_mps")))]),
            "acceptable_power_fc": float(fcs[int(np.argmin(sub.col("energy_j_per_m")))]),
        }
    t.meta["table_3_1"] = table
    return t


def legs_on_tile(*, seed: int = 0, quick: bool = False) -> Table:
    """Figs 4-7 / 4-8: speed and J/m of RHex and Ninja legs on tile, fc 1 .. 2.5 Hz.

    Returns
    -------
    Table ``fig_4_7_8``: columns leg_type, fc_hz, speed_mps, energy_j_per_m (mean of trials).
    """
    fcs = (1.0, 1.5, 2.0, 2.5) if quick else (1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5)
    trials = 1 if quick else 3
    cols: dict[str, list[object]] = {"leg_type": [], "fc_hz": [], "speed_mps": [],
                                     "energy_j_per_m": []}
    for li, leg in enumerate(("rhex", "ninja")):
        for fi, fc in enumerate(fcs):
            gait = Gait(name=f"tripod_{fc:g}", mode="walk", pattern="buehler_tripod", fc_hz=fc)
            runs = np.array([_trial("tile", gait, seed=seed + 1000 * li + 10 * fi + k,
                                    leg_type=leg) for k in range(trials)])
            cols["leg_type"].append(leg)
            cols["fc_hz"].append(fc)
            cols["speed_mps"].append(float(runs[:, 0].mean()))
            cols["energy_j_per_m"].append(float(runs[:, 1].mean()))
    t = Table("fig_4_7_8", cols, {"seed": seed, "trials": trials})
    r, n = t.where(leg_type="rhex"), t.where(leg_type="ninja")
    t.meta["ninja_faster_at_top_fc"] = bool(n.col("speed_mps")[-1] > r.col("speed_mps")[-1])
    t.meta["ninja_costlier_per_m"] = bool(np.mean(n.col("energy_j_per_m"))
                                          > np.mean(r.col("energy_j_per_m")))
    return t


def sit_to_stand_currents(*, seed: int = 0, quick: bool = False) -> Table:
    """Fig 4-10: one leg's current while standing up, RHex vs Ninja legs.

    Returns
    -------
    Table ``fig_4_10``: columns leg_type, t_s, current_a. meta: peak_current_a and
    idle_current_a per leg type.
    """

    cols: dict[str, list[object]] = {"leg_type": [], "t_s": [], "current_a": []}
    peaks: dict[str, float] = {}
    idle: dict[str, float] = {}
    for leg in ("rhex", "ninja"):
        lt = get_leg_type(leg)
        t_s, cur = sit_to_stand(lt, seed=seed)
        cols["leg_type"] += [leg] * t_s.shape[0]
        cols["t_s"] += t_s.tolist()
        cols["current_a"] += cur.tolist()
        peaks[leg] = float(cur.max())
        idle[leg] = float(idle_current_a(lt))
    return Table("fig_4_10", cols, {"peak_current_a": peaks, "idle_current_a": idle})


def buehler_vs_wheel(*, seed: int = 0, quick: bool = False, terrain: str = "concrete",
                     fc_setting: str = "0.4") -> Table:
    """Fig 4-12: leg-0 motor current over a few cycles, Buehler tripod vs wheel tripod.

    Returns
    -------
    Table ``fig_4_12``: columns pattern, t_s, current_a (4 s of each). meta: peak |current|,
    its 99th percentile and the touchdown spike amplitude
    (``backend.sim.calibrate.spike_amplitude_a``) per pattern.
    """

    cols: dict[str, list[object]] = {"pattern": [], "t_s": [], "current_a": []}
    peak: dict[str, float] = {}
    p99: dict[str, float] = {}
    spike: dict[str, float] = {}
    for pattern, gait in (("buehler_tripod", f"speed_{fc_setting}"),
                          ("wheel_tripod", f"wheel_{fc_setting}")):
        run = simulate(Course.single(terrain, 1000.0), gait, seed=seed, duration_s=20.0)
        cur = run.frames.motor_current_a[:, 0]
        t_s = (run.frames.t_ns - run.frames.t_ns[0]) / 1e9
        keep = (t_s >= 8.0) & (t_s < 12.0)  # 4 s after the start-up transient
        cols["pattern"] += [pattern] * int(keep.sum())
        cols["t_s"] += (t_s[keep] - 8.0).tolist()
        cols["current_a"] += cur[keep].tolist()
        peak[pattern] = float(np.max(np.abs(cur[t_s >= 2.0])))
        p99[pattern] = float(np.percentile(np.abs(cur[t_s >= 2.0]), 99))
        # Touchdown spike as the simulator's calibration measures it: what a 100 ms running
        # median of the current does not follow (typical per cycle, all legs).
        spike[pattern] = spike_amplitude_a(run)
    return Table("fig_4_12", cols, {"terrain": terrain, "peak_abs_current_a": peak,
                                    "p99_abs_current_a": p99, "spike_amplitude_a": spike})
