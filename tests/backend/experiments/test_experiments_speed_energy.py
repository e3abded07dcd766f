"""Chapters 3-4 on the simulator: Table 3-1, legs, sit-to-stand, Buehler vs wheel mode."""

from __future__ import annotations

from backend.experiments import speed_energy as si
from backend.experiments.thesis_values import THESIS


def test_table_3_1_matches_the_thesis() -> None:
    t = si.speed_energy(seed=0, quick=True)
    assert len(t) == 4 * 5
    assert t.meta["table_3_1"] == THESIS["table_3_1"].value
    # speeds in the range of Fig 3-4 (about 0.2 .. 0.9 m/s)
    assert 0.15 < t.col("speed_mps").min() and t.col("speed_mps").max() < 1.0


def test_ninja_legs_faster_at_high_fc_and_costlier() -> None:
    t = si.legs_on_tile(seed=0, quick=True)
    assert t.meta["ninja_faster_at_top_fc"]
    assert t.meta["ninja_costlier_per_m"]


def test_sit_to_stand_peaks_near_the_thesis() -> None:
    pk = si.sit_to_stand_currents(seed=0).meta["peak_current_a"]
    assert abs(pk["rhex"] - 1.96) < 0.3
    assert abs(pk["ninja"] - 0.65) < 0.15


def test_wheel_mode_has_much_smaller_current_spikes() -> None:
    m = si.buehler_vs_wheel(seed=0).meta
    spike = m["spike_amplitude_a"]
    assert spike["wheel_tripod"] < 0.5 * spike["buehler_tripod"]
    assert m["peak_abs_current_a"]["wheel_tripod"] < m["peak_abs_current_a"]["buehler_tripod"]


def test_energy_per_metre_in_the_range_of_fig_3_5() -> None:
    t = si.speed_energy(seed=0, quick=True)
    e = t.col("energy_j_per_m")
    # Fig 3-5 spans about 35 .. 65 J/m (facts.json calibration); allow 20 % either side
    assert 0.8 * 35 < e.min() and e.max() < 1.2 * 65, (e.min(), e.max())
