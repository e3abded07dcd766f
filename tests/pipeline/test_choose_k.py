"""Choosing K by cluster dwell; the measured utility tables (hand-computed cases)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.adapt import GaitSwitcher, MeasuredUtility, measured_gait_map
from pipeline.clustering.choose_k import choose_k, cluster_dwell, score_k
from pipeline.clustering.estimator import TimeDependentClustering
from pipeline.config import PipelineConfig


def test_cluster_dwell_by_hand() -> None:
    # stretches: 0 0 0 | 1 | 0 0 || (new group) 0 | 1 1
    labels = [0, 0, 0, 1, 0, 0, 0, 1, 1]
    groups = [0, 0, 0, 0, 0, 0, 1, 1, 1]
    # cluster 0: stretches 3, 2, 1 -> 2.0; cluster 1: 1, 2 -> 1.5; cluster 2 never: 0
    assert cluster_dwell(labels, groups, 3).tolist() == [2.0, 1.5, 0.0]
    s = score_k(labels, groups, 2)
    assert s.min_dwell == 1.5 and not s.passed


def test_choose_k_finds_three_stretchy_clusters() -> None:
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    seq = np.repeat(rng.permutation(np.tile(np.arange(3), 6)), 12)  # 18 stretches of 12
    X = centres[seq] + rng.normal(scale=0.6, size=(seq.size, 2))

    def fit(k: int) -> np.ndarray:
        return TimeDependentClustering(k, n_restarts=3, random_state=0).fit(X).labels_

    k, scores = choose_k(fit, None, k_max=5)
    assert k == 3
    assert [s.k for s in scores] == [2, 3, 4]  # stops at the first failing K
    assert scores[1].passed and not scores[2].passed
    assert scores[2].min_dwell < 3.0 <= scores[1].min_dwell


def test_k_is_one_when_two_clusters_already_fail() -> None:
    # K = 2 flickers (dwell 1): no two stretches of ground, so one terrain.
    k, scores = choose_k(lambda k: np.arange(40) % k, None, k_max=4)
    assert k == 1 and [s.k for s in scores] == [2] and not scores[0].passed


def test_measured_map_and_value_of_switch_use_the_measured_table() -> None:
    m = MeasuredUtility(speed_mps={"terrain 1": {"B": 0.5, "D": 0.4},
                                   "dry_sand": {"B": 0.2, "D": 0.3}},
                        energy_per_metre_j={"terrain 1": {"B": 60.0, "D": 40.0}})
    assert measured_gait_map(m, kind="speed") == {"terrain 1": "B", "dry_sand": "D"}
    # by energy: D on terrain 1 (40 < 60 J/m); dry_sand has no energy: keeps the base gait
    assert measured_gait_map(m, kind="energy", base={"dry_sand": "C"}) == {
        "terrain 1": "D", "dry_sand": "C"}
    sw = GaitSwitcher(measured_gait_map(m), table=m, min_dwell_cycles=0)
    d = sw.decide("dry_sand", 0.9, strategy="bayes", packets_used=1, current_gait="B",
                  cycles_since_switch=10)
    assert d.switched and d.chosen_gait == "D"
    assert d.explanation.value == pytest.approx(0.3 / 0.2)
    # A gait never walked on the terrain has utility 0: no reason to prefer it.
    assert sw.utility_of("A", "dry_sand") == 0.0
    with pytest.raises(ValueError, match="unknown gait"):
        MeasuredUtility(speed_mps={"t": {"moonwalk": 1.0}})
    with pytest.raises(ValueError, match="positive"):
        MeasuredUtility(speed_mps={"t": {"B": -1.0}})


def test_utility_source_is_validated() -> None:
    assert PipelineConfig(utility_source="measured").utility_source == "measured"
    with pytest.raises(ValueError, match="utility_source"):
        PipelineConfig(utility_source="guess")
