"""Settings for the whole suite: one BLAS thread per process, and Hypothesis profiles.

One BLAS thread: OpenBLAS starts a thread per core and spins them while it waits. On a
2-core machine that is busy with other work (CI) the spinning threads fight the test and
the rest of the machine: the pairwise LDA sweep of tests/backend/sim/test_sim_calibration.py
took 191 s with two threads and 22 s with one at load ~8. The variables are read when
numpy loads its BLAS, which has not happened yet when pytest imports this file; the
subprocesses that tests start (``gaitwise ...``) inherit them. A value set by the caller
wins.

Hypothesis profiles (``GAITWISE_HYPOTHESIS_PROFILE`` or ``--hypothesis-profile``):

``ci`` (the default, so ``make test`` and a plain ``pytest`` agree)
    derandomized: every run tries the same cases, so a test that passed on a developer's
    machine passes on a fresh loaded CI machine, and a failure reproduces. First it replays
    the committed examples in ``tests/.hypothesis-examples`` (read-only: a run never writes
    into the repo). No deadline (a loaded machine is slow, and tests do not assert on time);
    a failure prints the ``@reproduce_failure`` blob.
``explore``
    random search for new failures; what it finds goes to the git-ignored ``.hypothesis/``,
    the committed examples are replayed too.
``record``
    like ``explore``, but a failure it finds is saved into ``tests/.hypothesis-examples`` to
    be committed. Run it on the one failing test (``-k``) while it still fails: a writable
    database also deletes the stored examples that pass now.

A stored example is keyed by a digest of its test's source, so editing the test orphans it:
keep an example that matters as an ``@example(...)`` on the test as well.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
if "numpy" in sys.modules:  # a plugin imported it first: limit the pools it already made
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=int(os.environ["OPENBLAS_NUM_THREADS"]))

import pytest  # noqa: E402 - after the BLAS variables
from hypothesis import HealthCheck, settings  # noqa: E402
from hypothesis.database import (  # noqa: E402
    DirectoryBasedExampleDatabase,
    MultiplexedDatabase,
    ReadOnlyDatabase,
)

REPO = Path(__file__).resolve().parents[1]
EXAMPLES_DIR = REPO / "tests" / ".hypothesis-examples"
LOCAL_DIR = REPO / ".hypothesis" / "examples"  # git-ignored

_committed = DirectoryBasedExampleDatabase(EXAMPLES_DIR)
_common = {"deadline": None, "print_blob": True,
           "suppress_health_check": [HealthCheck.too_slow]}

# Hypothesis refuses ``derandomize=True`` together with a database in one call (a
# derandomized run finds nothing new to save); a child profile may add a read-only one,
# and the engine replays it before generating.
settings.register_profile("ci", settings(settings(derandomize=True, **_common),
                                         database=ReadOnlyDatabase(_committed)))
settings.register_profile("explore", derandomize=False, **_common, database=MultiplexedDatabase(
    DirectoryBasedExampleDatabase(LOCAL_DIR), ReadOnlyDatabase(_committed)))
settings.register_profile("record", derandomize=False, **_common, database=_committed)
settings.load_profile(os.environ.get("GAITWISE_HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def default_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A models folder holding the console's default model, trained at most once a machine.

    The model is the simulated training set's, keyed by its recipe, from the per-user cache
    that ``gaitwise serve`` uses (trained into it when it is missing or its recipe changed,
    ~20 s, more on a loaded machine); the tests get a copy in a folder of their own, so no
    test changes the cache or the checkout, and every test that starts the real app
    shares it.
    """
    import shutil

    from backend.core.settings import Settings
    from backend.models.store import default_model, save_bank, simulated_model_path
    from backend.models.training import train_simulated

    cached = simulated_model_path(Settings(seed=0))  # models_dir None: the per-user cache
    if not cached.is_file():
        save_bank(train_simulated(seed=0, progress=False), cached)
    folder = tmp_path_factory.mktemp("models")
    cfg = Settings(models_dir=folder, seed=0)
    shutil.copy2(cached, simulated_model_path(cfg))
    default_model(cfg, progress=False)  # loads the copy (trains here if it is unusable)
    return folder


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared folder (thesis facts, real data): ``GAITWISE_SHARED``, else ``shared/``
    beside the checkout (``/work/shared`` for ``/work/main``). A test that needs it is
    skipped, with the place it looked, when it is not there; CI has it."""
    given = os.environ.get("GAITWISE_SHARED")
    folder = Path(given).expanduser() if given else REPO.parent / "shared"
    if not folder.is_dir():
        how = "GAITWISE_SHARED" if given else "no GAITWISE_SHARED; default"
        pytest.skip(f"shared folder not found at {folder} ({how}): "
                    "set GAITWISE_SHARED to the folder holding thesis/ and data/")
    return folder
