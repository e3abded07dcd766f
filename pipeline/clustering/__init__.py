"""Time-dependent unsupervised clustering (the estimator, its cost), naming and baselines."""

from __future__ import annotations

from typing import Any

__all__ = ["TimeDependentClustering"]


def __getattr__(name: str) -> Any:
    # Start-up time: the estimator needs scikit-learn and scipy (~2 s of imports), which the
    # on-line path (a stored model; pipeline.bank, pipeline.identify.unknown) never does, yet
    # it imports light modules of this package (choose_k, cost). So the estimator is loaded
    # on first use of the name, not with the package (PEP 562).
    if name == "TimeDependentClustering":
        from pipeline.clustering.estimator import TimeDependentClustering

        return TimeDependentClustering
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
