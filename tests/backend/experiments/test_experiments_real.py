"""The switching-sequence protocol on real DogSurf data (subsampled: a few seconds)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from backend.core.shared_data import dogsurf_dir, missing_text
from backend.experiments import real

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/: cli_errors
from cli_errors import assert_refused  # noqa: E402

DOGSURF = dogsurf_dir()
needs_data = pytest.mark.skipif(not DOGSURF.is_dir(), reason=missing_text(DOGSURF))


def test_switching_sequence_takes_runs_in_order_without_repeats() -> None:
    runs = {"a": np.arange(100.0)[:, None, None], "b": 1000 + np.arange(100.0)[:, None, None]}
    X, y = real.switching_sequence(runs, np.random.default_rng(0), seg_range=(5, 9))
    assert len(X) == len(y) and len(X) > 50
    changes = np.flatnonzero(np.diff(y)) + 1
    lengths = np.diff(np.concatenate([[0], changes, [len(y)]]))
    assert lengths.min() >= 5 and lengths.max() <= 9  # never the same surface twice running
    for k, base in ((0, 0.0), (1, 1000.0)):  # each run consumed in order, nothing doubled
        vals = X[y == k, 0, 0]
        assert np.array_equal(vals, base + np.arange(len(vals)))


@needs_data
def test_every_method_scored_on_held_out_runs_with_a_reject_hook() -> None:
    def distance_to_train(F: np.ndarray, Ft: np.ndarray) -> np.ndarray:
        return np.min(np.linalg.norm(Ft[:, None] - F[None], axis=2), axis=1)

    # 4200 rows: concrete, logged at 100 Hz, gives 41 windows; 4000 gave 39, fewer than one
    # 40-window stretch, so load_windows would leave concrete out.
    table = real.real_switching(seeds=(0, 1), max_rows=4200, max_windows=150,
                                methods=("tdc_linear", "kmeans", "gmm", "supervised"),
                                reject=distance_to_train)
    assert len(table.meta["surfaces"]) == 5 and table.meta["skipped"] == []
    s = table.meta["summary"]
    assert set(table.columns["method"]) == {"tdc_linear", "kmeans", "gmm", "supervised"}
    for m, scores in s.items():
        for key in ("fit_accuracy", "accuracy", "gait_error", "unknown_auroc"):
            assert 0.0 <= scores[key]["min"] <= scores[key]["max"] <= 1.0, (m, key)
        assert scores["latency"]["min"] >= 1.0
    # Five surfaces: chance is 20 %; supervised on real windows does far better.
    assert s["supervised"]["fit_accuracy"]["mean"] > 0.5
    assert set(table.meta["wins"]["tdc_linear"]) == {"fit_accuracy", "accuracy"}


def test_cli_says_where_to_put_missing_data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("GAITWISE_SHARED", str(tmp_path / "nowhere"))
    assert_refused(["experiments", "--only", "real"], capsys, "nowhere", "GAITWISE_SHARED",
                   "nothing is downloaded")


def _wins_from_rows(table: object, method: str, key: str) -> int:
    cols = table.columns  # type: ignore[attr-defined]
    by = {(m, s): v for m, s, v in zip(cols["method"], cols["seed"], cols[key], strict=True)}
    seeds = sorted(set(cols["seed"]))
    return sum(all(by[(method, s)] > by[(b, s)] for b in ("kmeans", "gmm")) for s in seeds)


def test_wins_are_counted_from_the_per_seed_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """Seeded synthetic windows (no ../shared needed): three surfaces that differ in one
    sensor's spread, two runs each; the wins in meta are the per-seed comparisons."""
    rng = np.random.default_rng(7)
    windows = {}
    for i, name in enumerate(("a", "b", "c")):
        runs = []
        for _ in range(2):
            X = rng.normal(size=(120, 13, 3))
            X[:, 2, 1] += 3.0 * i
            runs.append(X)
        windows[name] = runs
    monkeypatch.setattr(real, "load_windows", lambda *a, **k: windows)
    table = real.real_switching(seeds=(0, 1, 2), methods=("tdc_linear", "kmeans", "gmm"),
                                max_windows=200)
    assert table.meta["select"] == real.SELECT == "variance"
    wins = table.meta["wins"]["tdc_linear"]
    for key in ("fit_accuracy", "accuracy"):
        assert wins[key] == _wins_from_rows(table, "tdc_linear", key)
        assert 0 <= wins[key] <= 3
    assert "tdc_knn" not in table.meta["wins"]  # not run: no count made up for it


@needs_data
def test_real_wins_match_the_rows_on_dogsurf() -> None:
    table = real.real_switching(seeds=(0, 1), max_rows=6000, max_windows=200,
                                methods=("tdc_linear", "kmeans", "gmm"))
    for key in ("fit_accuracy", "accuracy"):
        assert table.meta["wins"]["tdc_linear"][key] == _wins_from_rows(table, "tdc_linear", key)
