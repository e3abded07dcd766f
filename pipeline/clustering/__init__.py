"""Time-dependent unsupervised clustering (the estimator, its cost), naming and baselines."""

from pipeline.clustering.estimator import TimeDependentClustering

__all__ = ["TimeDependentClustering"]
