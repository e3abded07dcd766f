"""One BLAS / OpenMP thread while fitting (threadpoolctl), without loading any fitting code.

Its own module so that the on-line path (pipeline.identify.unknown, a stored model) can use it
without importing scipy through pipeline.clustering.cost (start-up time, issue 9 §5).
"""

from __future__ import annotations

import contextlib

from threadpoolctl import threadpool_limits


def single_thread() -> contextlib.AbstractContextManager[object]:
    """Limit BLAS / OpenMP to one thread while fitting.

    The problems here are small (thousands of samples, a few features); L-BFGS-B's vector
    operations and k-means gain nothing from threads, and on a loaded machine thread
    hand-offs made a fit ten times slower. threadpoolctl is scikit-learn's own dependency
    and its public way to do this.
    """
    limit: contextlib.AbstractContextManager[object] = threadpool_limits(limits=1)
    return limit
