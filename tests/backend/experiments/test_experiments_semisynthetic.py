"""Semi-synthetic experiments (Figs 5-8 .. 5-14): data, trends and the issue's targets."""

from __future__ import annotations

import numpy as np
import pytest

from backend.experiments import semisynthetic as ss


def test_transition_labels_switch_every_ts_packets() -> None:
    assert ss.transition_labels(7, 2).tolist() == [0, 0, 1, 1, 0, 0, 1]
    assert ss.transition_labels(5, 3, offset=2).tolist() == [0, 1, 1, 1, 0]
    with pytest.raises(ValueError, match="ts"):
        ss.transition_labels(5, 0)
    with pytest.raises(ValueError, match="offset"):
        ss.transition_labels(5, 3, offset=3)


def test_gaussians_match_fig_5_8_ranges() -> None:
    g = ss.TwoGaussians()
    X = g.sample(np.repeat([0, 1], 2000), np.random.default_rng(0))
    lo, hi = np.percentile(X, [0.5, 99.5], axis=0)
    assert -30 < lo[0] < -18 and 8 < hi[0] < 20  # feature 1 about -25..15
    assert -35 < lo[1] < -20 and 20 < hi[1] < 35  # feature 2 about -30..30
    with pytest.raises(ValueError, match="distance"):
        ss.TwoGaussians(0.0)


@pytest.fixture(scope="module")
def curve() -> dict[str, dict[int, float]]:
    t = ss.gait_choice_error(seed=0, n=300, repeats=2)
    return {"aligned": ss.errors_by_method(t, phase="aligned"),
            "random": ss.errors_by_method(t, phase="random"), "meta": t.meta}  # type: ignore


def test_separator_learnt_without_labels_is_near_optimal(curve: dict) -> None:
    # distance 12 along a std-4 axis: the optimal classifier errs about 6 %
    assert curve["meta"]["classification_error"] < 0.09


def test_thesis_rule_reproduces_the_thesis_trend(curve: dict) -> None:
    e = curve["aligned"]["thesis_block"]
    assert e[100] < e[10] < e[5]  # falls as Ts grows
    assert e[1] > 0.3 and e[2] > 0.3  # fails when Ts < DPs
    assert e[3] < e[5] and e[3] < 0.05  # the dip at Ts = DPs (blocks aligned with changes)


def test_our_filter_halves_the_error_at_ts_2(curve: dict) -> None:
    for phase in ("aligned", "random"):
        e = curve[phase]
        assert e["ours"][2] <= 0.5 * e["thesis_block"][2]
        assert e["ours"][2] <= 0.5 * e["thesis_block_walked"][2]
        assert e["ours"][2] <= 0.5 * e["thesis"][2]


def test_our_filter_decides_faster(curve: dict) -> None:
    lat = curve["meta"]["decision_latency_cycles"]
    assert lat["ours"] <= 1.5
    assert lat["thesis"] >= 2


# The error rates are means over 2 x 300 packets: a rate of ~3 % has a sampling sd of about
# 0.7 points, so "at most" comparisons get one point of slack.
NOISE = 0.01


def test_our_filter_is_never_worse_than_the_thesis_rule_on_line(curve: dict) -> None:
    for phase in ("aligned", "random"):
        e = curve[phase]
        for ts, err in e["ours"].items():
            assert err <= e["thesis"][ts] + NOISE, (phase, ts)


def test_our_filter_is_never_worse_than_the_block_protocol_at_random_phase(curve: dict) -> None:
    e = curve["random"]
    for ts, err in e["ours"].items():
        assert err <= e["thesis_block"][ts] + NOISE, ts


def test_our_filter_is_never_worse_than_the_block_rule_as_walked(curve: dict) -> None:
    # Algorithm 1 walked: a block's majority is known after its last packet and holds for
    # the next block. Both phases: with the changes on the block boundaries (Ts = 3) the
    # walked blocks are wrong for two packets of every block.
    for phase in ("aligned", "random"):
        e = curve[phase]
        for ts, err in e["ours"].items():
            assert err <= e["thesis_block_walked"][ts] + NOISE, (phase, ts)
    assert curve["aligned"]["thesis_block_walked"][3] > 0.5


def test_the_published_block_dip_comes_from_block_boundaries_on_the_changes(curve: dict) -> None:
    # The thesis's figures label each block after it was walked. Its dip at Ts = DPs is
    # there only when the changes fall on the block boundaries: at random phase it is gone,
    # and walked it becomes the worst Ts. Ours is causal and does not depend on the phase.
    a, r = curve["aligned"], curve["random"]
    assert a["thesis_block"][3] < 0.05 < 0.1 < r["thesis_block"][3]
    assert abs(a["ours"][3] - r["ours"][3]) < 0.03


def test_timelines_and_distance_tables_have_every_method() -> None:
    tl = ss.timelines(seed=1, ts_values=(20, 2), n=60)
    assert set(tl.columns["ts"]) == {20, 2}
    assert {"gait_thesis_block", "gait_thesis_block_walked", "gait_thesis", "gait_ours"} <= \
        set(tl.columns)
    d = ss.error_vs_distance(seed=0, distances=(5.0, 25.0), n_test=300, repeats=1)
    err = d.col("classification_error")
    assert err[0] > 0.15 and err[1] < 0.02  # falls as the Gaussians move apart
