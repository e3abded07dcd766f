"""The unknown-terrain experiment's scoring helpers, by hand, and its missing-data path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.experiments.suite import PARTS, experiments
from backend.experiments.unknown import (
    auroc,
    format_lines,
    real_unknown_or_skip,
    stretch_scores,
    targets,
    window_features,
)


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


def test_window_features_shape() -> None:
    run = np.random.default_rng(0).normal(size=(260, 6))
    assert window_features(run).shape == (5, 36)


def test_missing_real_data_is_skipped_with_where_to_put_it(tmp_path: Path) -> None:
    table = real_unknown_or_skip(root=tmp_path / "nowhere")
    assert "skipped" in table.meta and "nowhere" in table.meta["skipped"]
    assert format_lines({"real": {"skipped": table.meta["skipped"]}})[0].startswith(
        "unknown terrain (real): skipped")


def test_targets_and_part() -> None:
    summary = {"mean": 0.95, "sd": 0.01, "min": 0.9, "n": 20}
    flagged = {"mean": 0.02, "sd": 0.01, "min": 0.0, "n": 20}
    rows = targets({"simulator": {"auroc_held_out": summary, "known_flagged_stretch": flagged}})
    assert [met for _, _, met in rows] == [True, True]
    assert "unknown" in PARTS
    assert [e.key for e in experiments(("unknown",))] == ["unknown_sim", "unknown_real"]
