"""The window ablation's variants: which rows of a window packet each one zeroes."""

from __future__ import annotations

import numpy as np
import pytest

from backend.experiments.window_ablation import apply
from pipeline.packets import SENSOR_NAMES

ACCEL = [SENSOR_NAMES.index(s) for s in ("accel_x", "accel_y", "accel_z")]
GYRO = [SENSOR_NAMES.index(s) for s in ("gyro_x", "gyro_y", "gyro_z")]


def test_each_variant_zeroes_its_rows_of_a_copy() -> None:
    X = np.arange(2 * 13 * 3, dtype=np.float64).reshape(2, 13, 3) + 1.0
    accel = apply(X, "accel")
    assert not accel[:, GYRO].any() and (accel[:, ACCEL] == X[:, ACCEL]).all()
    gyro = apply(X, "gyro")
    assert not gyro[:, ACCEL].any() and (gyro[:, GYRO] == X[:, GYRO]).all()
    nomean = apply(X, "nomean")
    assert not nomean[:, ACCEL + GYRO, 0].any() and (nomean[:, :, 1:] == X[:, :, 1:]).all()
    noaccelmean = apply(X, "noaccelmean")
    assert not noaccelmean[:, ACCEL, 0].any() and (noaccelmean[:, GYRO] == X[:, GYRO]).all()
    assert (noaccelmean[:, ACCEL, 1:] == X[:, ACCEL, 1:]).all()
    others = [i for i in range(13) if i not in ACCEL + GYRO]
    for out in (accel, gyro, nomean, noaccelmean):
        assert (out[:, others] == X[:, others]).all()
    assert (apply(X, "base") == X).all() and X.min() == 1.0  # the input is never changed


def test_an_unknown_variant_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="'base', 'nomean', 'accel', 'gyro', 'noaccelmean'"):
        apply(np.zeros((1, 13, 3)), "wheels")
