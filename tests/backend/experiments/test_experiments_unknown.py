"""The unknown-terrain experiment's scoring helpers, by hand, and its missing-data path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.experiments.suite import PARTS, experiments
from backend.experiments.unknown import (
    auroc,
    detection_latency,
    format_lines,
    packet_features,
    real_unknown_or_skip,
    running_mean,
    shift_stretch_flags,
    shift_stretch_scores,
    stretch_mean_scores,
    stretch_scores,
    targets,
    window_means,
)
from pipeline.identify.unknown import ShiftStretch, fit_unknown_test


def test_auroc_by_hand() -> None:
    assert auroc(np.array([3.0, 4.0]), np.array([1.0, 2.0])) == 1.0
    assert auroc(np.array([1.0]), np.array([2.0])) == 0.0
    # One tie counts half: pairs (2>1) (2=2) -> (1 + 0.5) / 2.
    assert auroc(np.array([2.0]), np.array([1.0, 2.0])) == pytest.approx(0.75)
    assert np.isnan(auroc(np.array([]), np.array([1.0])))


def test_stretch_score_is_the_second_largest_of_the_last_three_in_a_run() -> None:
    s = np.array([5.0, 1.0, 4.0, 0.0, 9.0, 8.0])
    g = np.array([0, 0, 0, 0, 1, 1])
    out = stretch_scores(s, g, window=3, min_flagged=2)
    # Packet 0 alone: no second score; 1: (5, 1) -> 1; 2: (5, 1, 4) -> 4; 3: (1, 4, 0) -> 1;
    # a new run starts at 4: alone, then (9, 8) -> 8.
    assert out.tolist() == [-np.inf, 1.0, 4.0, 1.0, -np.inf, 8.0]
    # The engine's default rule, 3 of 3: the smallest of the last three.
    assert stretch_scores(s, g).tolist() == [-np.inf, -np.inf, 1.0, 0.0, -np.inf, -np.inf]


def test_packet_features_keep_the_values_some_packet_fills() -> None:
    # Two runs of window packets (n, 13, 3): sensor row 0 filled, row 1 only its std in one
    # packet of the second run, the rest 0 everywhere (sensors the robot lacks).
    a, b = np.zeros((2, 13, 3)), np.zeros((3, 13, 3))
    a[:, 0] = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    b[:, 0] = 7.0
    b[2, 1, 1] = 0.5
    fa, fb = packet_features([a, b])
    assert fa.tolist() == [[1.0, 2.0, 3.0, 0.0], [4.0, 5.0, 6.0, 0.0]]
    assert fb.tolist() == [[7.0, 7.0, 7.0, 0.0], [7.0, 7.0, 7.0, 0.0], [7.0, 7.0, 7.0, 0.5]]


def testwindow_means_by_hand() -> None:
    """The stretch's supervised reference sees each window's mean with the n - 1 before it."""
    feats = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [5.0, 50.0]])
    np.testing.assert_allclose(window_means(feats, 2), [[1.5, 15.0], [2.5, 25.0], [4.0, 40.0]])
    np.testing.assert_allclose(window_means(feats, 1), feats)
    assert window_means(feats, 4).tolist() == [[2.75, 27.5]]


def test_missing_real_data_is_skipped_with_where_to_put_it(tmp_path: Path) -> None:
    table = real_unknown_or_skip(root=tmp_path / "nowhere")
    assert "skipped" in table.meta and "nowhere" in table.meta["skipped"]
    assert format_lines({"real": {"skipped": table.meta["skipped"]}})[0].startswith(
        "unknown terrain (real): skipped")


def test_real_data_is_looked_for_where_every_real_part_looks(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """GAITWISE_SHARED moves the real data for this part too, not only for --only real."""
    monkeypatch.setenv("GAITWISE_SHARED", str(tmp_path))
    table = real_unknown_or_skip()
    assert str(tmp_path / "data" / "dogsurf") in table.meta["skipped"]
    assert "GAITWISE_SHARED" in table.meta["skipped"]


def test_targets_and_part() -> None:
    summary = {"mean": 0.95, "sd": 0.01, "min": 0.9, "n": 20}
    flagged = {"mean": 0.02, "sd": 0.01, "min": 0.0, "n": 20}
    rows = targets({"simulator": {"auroc_held_out": summary, "known_flagged_stretch": flagged}})
    assert [met for _, _, met in rows] == [True, True]
    assert "unknown" in PARTS
    assert [e.key for e in experiments(("unknown",))] == ["unknown_sim", "unknown_real"]


def test_a_summary_without_a_value_prints_n_a() -> None:
    # No fold detected the unknown: the latency summary has no value (NaN, None in JSON).
    empty = {"mean": None, "sd": float("nan"), "min": None, "n": 0}
    auroc_ = {"mean": 0.6, "sd": 0.1, "min": 0.3, "n": 10}
    real = {"auroc_mean10": auroc_, "known_flagged_mean10": auroc_,
            "latency_mean10_where_detected": empty}
    lines = format_lines({"real": real})
    assert "    latency_mean10_where_detected    n/a +- n/a (min n/a)" in lines
    rows = targets({"real": real})
    assert any("latency n/a windows where detected, 0 folds" in text for _, text, _ in rows)


def test_running_mean_by_hand_restarts_with_each_run() -> None:
    s = np.array([1.0, 3.0, 5.0, 7.0, 2.0, 4.0, 6.0])
    g = np.array([0, 0, 0, 0, 1, 1, 1])
    out = running_mean(s, g, 2)
    assert out.tolist() == [-np.inf, 2.0, 4.0, 6.0, -np.inf, 3.0, 5.0]
    assert running_mean(s, g, 4).tolist() == [-np.inf] * 3 + [4.0] + [-np.inf] * 3


def test_detection_latency_counts_windows_from_the_change() -> None:
    before = np.zeros(10)
    after = np.array([3.0, 3.0, 3.0, 3.0])
    # Per packet: flagged on the first unknown one.
    assert detection_latency(before, after, 1.0) == 1.0
    # Mean of 3 spanning the change: (0 + 0 + 3) / 3 = 1 (not above), then 2 > 1.
    assert detection_latency(before, after, 1.0, n=3) == 2.0
    # 3 of 3: all three must be unknown packets.
    assert detection_latency(before, after, 1.0, window=3, min_flagged=3) == 3.0
    assert np.isnan(detection_latency(before, after, 5.0, n=2))


def test_a_stretch_mean_finds_a_small_shift_inside_a_clusters_spread() -> None:
    rng = np.random.default_rng(0)
    known = rng.normal(0.0, 1.0, (400, 20))
    test = fit_unknown_test(known, np.zeros(400, dtype=np.int64))
    shifted = rng.normal(0.0, 1.0, (200, 20)) + 0.6  # 0.6 sd on every axis
    fresh = rng.normal(0.0, 1.0, (200, 20))
    data = np.concatenate([fresh, shifted])
    groups = np.r_[np.zeros(200, dtype=np.int64), np.ones(200, dtype=np.int64)]
    per_packet = test.scores(data)
    mean10 = stretch_mean_scores(test, data, groups, 10)
    assert np.isinf(mean10[:9]).all() and np.isfinite(mean10[9:200]).all()
    ok = np.isfinite(mean10)
    a_packet = auroc(per_packet[200:], per_packet[:200])
    a_mean = auroc(mean10[ok & (groups == 1)], mean10[ok & (groups == 0)])
    assert a_mean > 0.95 and a_mean > a_packet + 0.1


def test_the_offline_shift_score_is_the_engines_stretch_verdict() -> None:
    rng = np.random.default_rng(1)
    known = rng.normal(0.0, 1.0, (400, 20))
    test = fit_unknown_test(known, np.zeros(400, dtype=np.int64))
    data = np.concatenate([1.5 * rng.normal(0.0, 1.0, (40, 20)),       # noisier known
                           rng.normal(0.0, 1.0, (40, 20)) + 1.5])      # a new mean
    groups = np.r_[np.zeros(40, dtype=np.int64), np.ones(40, dtype=np.int64)]
    sh = shift_stretch_scores(test, data, groups)
    w = test.stretch_window
    assert np.isinf(sh[:w - 1]).all() and np.isinf(sh[40:40 + w - 1]).all()
    online = ShiftStretch()
    for i, x in enumerate(data):
        v = online.step(f"g{groups[i]}", x, test)[1]
        assert (v is None) == bool(np.isinf(sh[i]))
        if v is not None:
            assert v.unknown == bool(sh[i] > 1.0)
    assert np.mean(sh[40 + w - 1:] > 1.0) > 0.9 and np.mean(sh[w - 1:40] > 1.0) < 0.1


def test_the_engine_rule_offline_keeps_unknown_only_while_untested_packets_are_flagged() -> None:
    rng = np.random.default_rng(2)
    known = rng.normal(0.0, 1.0, (400, 20))
    test = fit_unknown_test(known, np.zeros(400, dtype=np.int64))
    data = np.concatenate([rng.normal(0.0, 1.0, (10, 20)) + 3.0,   # new ground
                           rng.normal(0.0, 1.0, (10, 20))])        # known again
    groups = np.zeros(20, dtype=np.int64)
    labels = ["a"] * 20
    sh = shift_stretch_scores(test, data, groups, labels=labels)
    flags = shift_stretch_flags(test, data, groups, labels, sh)
    assert not flags[:4].any() and flags[4:10].all()   # tested from the 5th packet on
    # The names change at packet 12 (not tested for 4 packets): unknown only while flagged.
    labels2 = ["a"] * 12 + ["b"] * 8
    sh2 = shift_stretch_scores(test, data, groups, labels=labels2)
    assert np.isinf(sh2[12:16]).all()
    f2 = shift_stretch_flags(test, data, groups, labels2, sh2)
    alone = test.scores(data) > test.threshold
    for i in range(12, 16):
        assert f2[i] == (f2[i - 1] and alone[i])
    assert f2[16:].tolist() == (sh2[16:] > 1.0).tolist()
