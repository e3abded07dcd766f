"""GaitFeatures (scaler + PCA), single-angle features, best sampling angle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.decomposition import PCA
from sklearn.exceptions import NotFittedError
from sklearn.preprocessing import StandardScaler

from pipeline.features import (
    GaitFeatures,
    best_sampling_angle,
    sampling_angle_profile,
    single_angle_features,
)
from pipeline.packets import ANGLE_ROW, AZ_ROW, CURRENT_ROW0, Packet

ANGLES = np.linspace(math.pi, 3 * math.pi, 30, endpoint=False)


def packets_array(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    data = rng.normal(scale=0.1, size=(n, 13, 30))
    data[:, ANGLE_ROW] = ANGLES + rng.normal(scale=1e-3, size=(n, 30))
    level = rng.choice([-1.0, 1.0], size=n)
    data[:, AZ_ROW] += 9.81 + level[:, None] * np.sin(ANGLES)
    data[:, CURRENT_ROW0] += 2.0 * level[:, None]
    return data


def _same_up_to_sign(ours: np.ndarray, theirs: np.ndarray) -> None:
    for j in range(ours.shape[1]):
        s = np.sign(ours[:, j] @ theirs[:, j])
        np.testing.assert_allclose(ours[:, j], s * theirs[:, j], atol=1e-8)


def test_default_is_standard_scaler_then_pca() -> None:
    X = packets_array(200)
    f = GaitFeatures(3).fit(X)
    A = X.reshape(200, -1)
    Z = StandardScaler().fit_transform(A)
    ref = PCA(3).fit(Z)
    _same_up_to_sign(f.transform(X), ref.transform(Z))
    np.testing.assert_allclose(f.explained_variance_ratio_, ref.explained_variance_ratio_,
                               rtol=1e-8)


def test_sensor_scaling_is_one_scale_per_sensor_row() -> None:
    X = packets_array(200)
    f = GaitFeatures(3, scaling="sensor").fit(X)
    A = X.reshape(200, -1)
    per_sensor = np.sqrt(((X - X.mean(axis=(0, 2), keepdims=True)) ** 2).mean(axis=(0, 2)))
    Z = (A - A.mean(axis=0)) / np.repeat(per_sensor, 30)
    _same_up_to_sign(f.transform(X), PCA(3).fit(Z).transform(Z))
    # The near-constant angle row keeps its tiny spread instead of unit variance.
    assert f.scale_.reshape(13, 30)[ANGLE_ROW].min() > 1.0


def test_constant_values_stay_zero() -> None:
    X = packets_array(50)
    X[:, 4, :] = 3.0
    f = GaitFeatures(2).fit(X)
    assert np.all(f.scale_.reshape(13, 30)[4] == 1.0)
    assert np.all(np.isfinite(f.transform(X)))


def test_flat_and_3d_input_agree_and_matrix_path() -> None:
    X = packets_array(50)
    a = GaitFeatures().fit(X)
    b = GaitFeatures().fit(X.reshape(50, -1))
    np.testing.assert_allclose(a.transform(X), b.transform(X.reshape(50, -1)))
    z = (X.reshape(50, -1) - a.mean_) / a.scale_ @ a.components_.T
    np.testing.assert_allclose(a.transform(X), z, atol=1e-9)


def test_first_component_separates_the_two_levels() -> None:
    X = packets_array(100)
    F = GaitFeatures().fit_transform(X)
    level = np.sign(X[:, CURRENT_ROW0].mean(axis=1))
    assert abs(np.corrcoef(F[:, 0], level)[0, 1]) > 0.99


def test_deterministic_signs() -> None:
    X = packets_array(80)
    a = GaitFeatures().fit(X).components_
    b = GaitFeatures().fit(X[::-1].copy()).components_
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_feature_scaling_for_generic_data() -> None:
    X = np.random.default_rng(1).normal(size=(40, 5)) * [1, 10, 100, 1, 1]
    F = GaitFeatures(2).fit_transform(X)
    assert F.shape == (40, 2)
    with pytest.raises(ValueError, match="13 x m"):
        GaitFeatures(2, scaling="sensor").fit(X)
    with pytest.raises(ValueError, match="scaling"):
        GaitFeatures(2, scaling="unit").fit(X)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((2, 13, 30)), "minimum of 3"),
    (np.zeros((10, 12, 30)), "shape"),
    (np.zeros((10, 2, 3, 4, 5)), "shape"),
    (np.zeros(10), "shape"),
    (np.full((10, 13, 30), np.nan), "NaN"),
])
def test_bad_input(bad: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GaitFeatures().fit(bad)


def test_too_many_components_and_not_fitted() -> None:
    with pytest.raises(ValueError, match="n_components"):
        GaitFeatures(5).fit(packets_array(4))
    with pytest.raises(NotFittedError):
        GaitFeatures().transform(packets_array(4))
    g = GaitFeatures(3, scaling="feature")
    assert clone(g).get_params() == {"n_components": 3, "scaling": "feature",
                                     "select": "variance"}
    f = GaitFeatures().fit(packets_array(10))
    with pytest.raises(ValueError, match="expecting 390 features"):
        f.transform(np.zeros((3, 13, 29)))


def test_single_angle_features_sample_the_curve() -> None:
    data = np.zeros((1, 13, 30))
    data[0, ANGLE_ROW] = ANGLES
    data[0, CURRENT_ROW0] = np.sin(ANGLES)
    data[0, AZ_ROW] = 9.81 + np.cos(ANGLES)
    f = single_angle_features(data, 1.25)
    # Linear interpolation between samples 2*pi/30 apart: error below h^2/8.
    assert f[0, 0] == pytest.approx(math.sin(1.25), abs=0.03)
    assert f[0, 1] == pytest.approx(9.81 + math.cos(1.25), abs=0.03)
    # The same angle one turn later is the same point.
    np.testing.assert_allclose(single_angle_features(data, 1.25 + 2 * math.pi), f)
    pk = Packet(0, 1, 0, "A", data[0])
    np.testing.assert_allclose(single_angle_features([pk], 1.25), f)


def test_single_angle_features_nan_when_angle_not_reached() -> None:
    data = np.zeros((1, 13, 30))
    data[0, ANGLE_ROW] = 0.6 * np.cos(np.linspace(0, 2 * math.pi, 30, endpoint=False) - 1.6)
    assert np.isnan(single_angle_features(data, 1.25)).all()
    with pytest.raises(ValueError):
        single_angle_features(np.zeros((3, 30)))


def test_best_sampling_angle_finds_the_separating_angle() -> None:
    rng = np.random.default_rng(3)
    n = 60
    data = rng.normal(scale=0.2, size=(n, 13, 30))
    data[:, ANGLE_ROW] = ANGLES
    y = np.repeat([0, 1], n // 2)
    # The classes differ only near 2.0 rad (one turn up: 2.0 + 2*pi) in current and Az.
    bump = np.exp(-(((ANGLES - (2.0 + 2 * math.pi)) / 0.3) ** 2))
    data[y == 1, CURRENT_ROW0] += 2.0 * bump
    data[y == 1, AZ_ROW] -= 1.0 * bump
    best = best_sampling_angle(data, y)
    assert best == pytest.approx(2.0, abs=0.2)
    angles, score = sampling_angle_profile(data, y)
    assert angles.shape == score.shape == (121,)
    assert score[np.argmin(np.abs(angles - 2.0))] > 3 * np.nanmedian(score)
    with pytest.raises(ValueError, match="two classes"):
        best_sampling_angle(data, np.zeros(n))
    with pytest.raises(ValueError, match="one entry per packet"):
        best_sampling_angle(data, y[:-1])


@pytest.mark.filterwarnings("ignore:Skipping check check_array_api_input")  # numpy only
def test_scikit_learn_estimator_checks() -> None:
    from sklearn.utils.estimator_checks import check_estimator

    results = check_estimator(GaitFeatures(1), on_fail=None)
    assert [r["check_name"] for r in results if r["status"] == "failed"] == []


# -- select="persistence": keep the principal axes that persist in time ---------------------

# Two orthogonal signals over 8 packets: ALT flips every packet (no persistence), STEP holds
# for four packets then flips once. ALT is in two columns, so by variance it is the first axis
# (eigenvalue 2 of the standardised data against STEP's 1).
ALT = np.array([1.0, -1, 1, -1, 1, -1, 1, -1])
STEP = np.array([1.0, 1, 1, 1, -1, -1, -1, -1])


def _alt_step() -> np.ndarray:
    return np.column_stack([ALT, ALT, STEP])


def test_persistence_by_hand() -> None:
    from pipeline.clustering.cost import pair_mask
    from pipeline.features import persistence

    F = np.column_stack([ALT, STEP])
    # 7 pairs; ALT: every product -1 -> -7 / 7; STEP: six products +1, one -1 -> 5 / 7.
    np.testing.assert_allclose(persistence(F, pair_mask(8, None)), [-1.0, 5 / 7])
    # Runs 0-3 and 4-7: the flip of STEP falls between runs, so all 6 pairs agree -> 1.
    np.testing.assert_allclose(persistence(F, pair_mask(8, [0] * 4 + [1] * 4)), [-1.0, 1.0])
    # A constant column or no pair at all: NaN, not a division by zero.
    out = persistence(np.column_stack([np.ones(8), STEP]), np.zeros(7, dtype=bool))
    assert np.isnan(out).all()


def test_persistence_keeps_the_slow_axis_that_variance_drops() -> None:
    X = _alt_step()
    by_var = GaitFeatures(1).fit(X)
    by_pers = GaitFeatures(1, select="persistence").fit(X)
    # Variance keeps ALT's axis (eigenvalue 2 of 3), persistence STEP's (r = 5/7 vs -1).
    np.testing.assert_allclose(np.abs(by_var.components_[0]), [2**-0.5, 2**-0.5, 0], atol=1e-12)
    np.testing.assert_allclose(np.abs(by_pers.components_[0]), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(by_pers.explained_variance_ratio_, [1 / 3])
    np.testing.assert_allclose(by_pers.persistence_, [5 / 7])
    np.testing.assert_allclose(np.abs(by_pers.transform(X)[:, 0]), np.ones(8), atol=1e-12)
    # With groups the flip is between runs: persistence 1.
    g = GaitFeatures(1, select="persistence").fit(X, groups=[0] * 4 + [1] * 4)
    np.testing.assert_allclose(g.persistence_, [1.0])
    # Two axes: the most persistent first, then the next.
    both = GaitFeatures(2, select="persistence").fit(X)
    np.testing.assert_allclose(both.persistence_, [5 / 7, -1.0])


def test_persistence_keeps_each_axis_once_and_refuses_bad_select() -> None:
    X = packets_array(60)
    a = GaitFeatures(50, select="persistence").fit(X.reshape(60, -1)[:, :50])
    assert a.components_.shape == (50, 50)  # n_components = all axes: every one kept once
    assert len({tuple(np.round(np.abs(c), 9)) for c in a.components_}) == 50
    with pytest.raises(ValueError, match="select must be one of"):
        GaitFeatures(2, select="slowest").fit(X)
    with pytest.raises(ValueError, match=r"groups must have shape \(60,\)"):
        GaitFeatures(2, select="persistence").fit(X, groups=[0, 1])


def test_fraction_of_variance_picks_the_fewest_axes_by_hand() -> None:
    # Standardised ALT, ALT, STEP: eigenvalues 2, 1, 0 -> ratios 2/3, 1/3, 0.
    X = _alt_step()
    assert GaitFeatures(0.5).fit(X).n_components_ == 1   # 2/3 > 0.5
    assert GaitFeatures(0.7).fit(X).n_components_ == 2   # 2/3 < 0.7 < 1
    g = GaitFeatures(0.5, select="persistence").fit(X)   # one axis, the persistent one
    np.testing.assert_allclose(g.persistence_, [5 / 7])
    ours = GaitFeatures(0.9).fit(packets_array(80)).n_components_
    assert ours == PCA(0.9, svd_solver="full").fit(
        StandardScaler().fit_transform(packets_array(80).reshape(80, -1))).n_components_
    for bad in (0.0, 1.0, 1.5, True, -2):
        with pytest.raises(ValueError, match="fraction of variance"):
            GaitFeatures(bad).fit(X)
