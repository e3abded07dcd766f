"""The scaling ablation's feature arrays: which window values each one passes."""

from __future__ import annotations

import numpy as np

from backend.experiments.scaling_ablation import FEATURES


def test_the_feature_arrays_are_the_imu_statistics_they_name() -> None:
    rng = np.random.default_rng(0)
    P = rng.normal(size=(50, 13, 3)) * np.arange(1, 40).reshape(13, 3)  # mixed spreads
    P[:, 6:] = 0.0  # leg angle and currents: an IMU-only log reads 0 there
    raw = FEATURES["raw12"](P)
    assert raw.shape == (50, 12)
    # per IMU axis: its std (column 1) then its mean |rate| (column 2), in its own units
    np.testing.assert_array_equal(raw[:, :2], P[:, 0, 1:])
    np.testing.assert_array_equal(raw[:, 10:], P[:, 5, 1:])
    std = FEATURES["std12"](P)
    np.testing.assert_allclose(std.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(std.std(axis=0), 1.0)
    P[:, 0, 1] = 3.0  # a constant column stays finite (0), not NaN
    assert np.isfinite(FEATURES["std12"](P)).all() and not FEATURES["std12"](P)[:, 0].any()
    assert FEATURES["pca4"](P).shape == (50, 4)
