"""Where the real data for development and tests lives (DESIGN.md: ../shared/data/).

``GAITWISE_SHARED`` names the shared folder; else it is ``shared`` beside the checkout
(``<checkout>/../shared``). Nothing is ever fetched: a missing folder is said, with where to
put it (``missing_text``).
"""

from __future__ import annotations

import os
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[2]


def shared_dir() -> Path:
    """The shared folder: $GAITWISE_SHARED, else ``<checkout>/../shared``."""
    env = os.environ.get("GAITWISE_SHARED", "").strip()
    return Path(env) if env else CHECKOUT.parent / "shared"


def dogsurf_dir() -> Path:
    """The DogSurf Go1 IMU logs: ``<shared>/data/dogsurf/<surface>/*.csv``."""
    return shared_dir() / "data" / "dogsurf"


def missing_text(path: Path) -> str:
    """One sentence: the data are not at ``path``, and how to provide them."""
    return (f"real data not found at {path}: put the shared folder (with data/dogsurf/) "
            f"beside the checkout as {CHECKOUT.parent / 'shared'}, or set GAITWISE_SHARED "
            "to its path; nothing is downloaded")
