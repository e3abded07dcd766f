"""Start-up (issue 9 §5): the console's app loads no library that only training or a renderer
needs; those are imported when used (scikit-learn, scipy, rich: training; viser, rerun: their
sinks, started alongside the loop)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
HEAVY = ("sklearn", "scipy", "rich", "viser", "rerun")


def test_the_app_and_a_stored_model_load_without_training_or_renderer_libraries(
        tmp_path: Path) -> None:
    # A (linear, the default) bank as the store keeps it: from_dict is what a warm start
    # runs. (A kNN model imports scipy.spatial for its KD-tree, when it is built.)
    code = f"""
import json, sys
import numpy as np
import backend.api.app, backend.commands.serve, uvicorn
from pipeline.bank import ClassifierBank, GaitModel
bank = ClassifierBank()
bank.models["A"] = GaitModel(
    gait="A", kind="linear", matrix=np.eye(390, 2), offset=np.zeros(2),
    class_names=["grass", "sand"], terrains=["grass", "sand"], coef=np.ones((2, 2)),
    intercept=np.zeros(2))
ClassifierBank.from_dict(json.loads(json.dumps(bank.to_dict())))
print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))))
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []
