"""Terrain classification on the simulator (Figs 5-4 .. 5-7) and the robot-data timelines."""

from __future__ import annotations

import numpy as np
import pytest

from backend.experiments import classification as cl
from backend.experiments import robot_data as rd
from backend.experiments.tables import Table


@pytest.fixture(scope="module")
def four() -> Table:
    # The full-size walks on 3 seeds (the headline uses 5): one seed's accuracy varies by
    # several points with the walks drawn, so the target is on the mean.
    return cl.four_terrains(seed=0, quick=False, n_seeds=3)


@pytest.fixture(scope="module")
def pairs() -> Table:
    return cl.pairwise_accuracy(seed=0, quick=True)


def test_four_terrain_table_and_confusion_are_consistent(four: Table) -> None:
    conf = np.asarray(four.meta["confusion"])
    assert conf.shape == (4, 4)
    np.testing.assert_allclose(conf.sum(axis=1), 1.0)
    acc = np.mean(four.col("terrain") == four.col("predicted"))
    assert acc == pytest.approx(four.meta["accuracy_per_seed"][0])
    assert four.meta["accuracy"] == pytest.approx(np.mean(four.meta["accuracy_per_seed"]))
    assert four.meta["accuracy_std"] == pytest.approx(
        np.std(four.meta["accuracy_per_seed"], ddof=1))
    assert set(four.meta["baselines"]) == {"kmeans", "gmm", "hmm", "supervised"}


def test_four_terrain_clustering_not_below_kmeans_or_gmm(four: Table) -> None:
    # Within a point: on the per-foot simulator the four terrains are far apart and every
    # method saturates (measured, seeds 0..2: ours 97.5 %, k-means 97.8 %), so this
    # measures the simulator's separation more than the method (issue 10); the real-data
    # experiments are where the methods are told apart.
    bl = four.meta["baselines"]
    assert four.meta["accuracy"] >= bl["kmeans"] - 0.01, (four.meta["accuracy"], bl)
    assert four.meta["accuracy"] >= bl["gmm"] - 0.01, (four.meta["accuracy"], bl)


def test_four_terrain_accuracy_reaches_the_thesis(four: Table) -> None:
    assert four.meta["accuracy"] >= 0.92


def test_two_class_accuracy_at_the_best_fc(pairs: Table) -> None:
    assert len(pairs) == 5 * 6
    assert pairs.meta["best_mean_accuracy"] >= 0.90
    best = pairs.meta["best_fc_hz"]
    assert pairs.meta["best_mean_accuracy"] == max(pairs.meta["mean_accuracy_per_fc"].values())
    assert best in pairs.meta["mean_accuracy_per_fc"]


def test_best_sampling_angle_and_profiles() -> None:
    t = cl.angle_profiles(seed=0, quick=True)
    assert -np.pi <= t.meta["best_angle_rad"] < np.pi
    assert set(t.meta["separation_per_fc"]) == {1.146, 1.187, 1.332, 1.703, 2.05}
    assert set(t.columns["terrain"]) == {"concrete", "grass", "dry_sand", "wet_sand"}
    assert np.all(np.isfinite(t.col("i0_a")))


def test_stitch_alternates_pools_every_ts() -> None:
    pools = [np.zeros((5, 1)), np.ones((5, 1))]
    truth, X = rd.stitch(pools, 2, 7)
    assert truth.tolist() == [0, 0, 1, 1, 0, 0, 1]
    assert X[:, 0].tolist() == truth.tolist()


def test_robot_data_thesis_rule_fails_below_dps_and_ours_does_not() -> None:
    t = rd.robot_timelines(seed=0, quick=True)
    e = t.meta["gait_choice_error"]
    assert e["thesis_block"][2] > 0.3  # fails when Ts < DPs (Fig 5-18)
    assert e["thesis_block"][22] < 0.15
    assert e["ours"][2] <= 0.5 * e["thesis_block"][2]
    assert t.meta["decision_latency_cycles"]["ours"] <= 1.5
    assert t.meta["decision_latency_cycles"]["thesis"] >= 2
    assert set(t.columns["ts"]) == {22, 3, 2}
