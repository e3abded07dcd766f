"""POST /api/v1/replay/load checks the running model against the recording, as
``gaitwise replay`` does: another robot profile or packet kind is a 409 naming both, and the
source keeps running."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from api_harness import Harness
from runtime_doubles import unlabelled_bank

from backend.models.training_sets import robot_profile
from backend.recording.synthetic import synthetic_samples
from backend.recording.writer import Recorder
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation

OTHER_JOINTS = ["fl", "ml", "rl", "fr", "mr", "rr"]


def _write(path: Path, metadata: dict[str, Any]) -> str:
    with Recorder(path, metadata={"course": "imported", "seed": 0, **metadata}) as rec:
        for s in synthetic_samples(120):
            rec.record_sample(s)
    return path.name


@pytest.fixture
def hb(harness_factory: Callable[..., Harness]) -> Harness:
    bank = unlabelled_bank()
    bank.trust = {}  # type: ignore[attr-defined]
    bank.training = {"source": "recordings", "profile": robot_profile(),  # type: ignore[attr-defined]
                     "packets": "cycle"}
    return harness_factory(engine=GaitAdaptation(bank, initial_gait="B"))


@pytest.mark.parametrize("metadata, says", [
    ({"joint_names": OTHER_JOINTS}, ["another robot profile", "this robot's are ['fl'",
                                     "its joint names are ['left_front'"]),
    ({"config": PipelineConfig(packets="window", window_s=2.0).to_dict()},
     ["trained on leg-cycle packets", "the recording was made with 2 s window packets"]),
])
def test_a_recording_the_running_model_cannot_read_is_refused(
        hb: Harness, tmp_path: Path, metadata: dict[str, Any], says: list[str]) -> None:
    name = _write(tmp_path / "other.mcap", metadata)
    headers = hb.lease()
    r = hb.client.post("/api/v1/replay/load", json={"name": name}, headers=headers)
    assert r.status_code == 409, r.text
    detail = str(r.json()["detail"])
    for s in [f"cannot replay {name} with the running model", *says]:
        assert s in detail, detail
    assert not hb.source.exited  # the simulator goes on
    assert hb.state()["source"] == "fake"
    audit = [a for a in hb.audit() if a.command == "replay_load"]
    assert [a.accepted for a in audit] == [False]
    # A recording of this robot with leg-cycle packets loads.
    ok = _write(tmp_path / "ours.mcap", {"config": PipelineConfig().to_dict()})
    r = hb.client.post("/api/v1/replay/load", json={"name": ok}, headers=headers)
    assert r.status_code == 200, r.text


def test_a_recording_slower_than_a_window_model_learnt_from_is_refused(
        harness_factory: Callable[..., Harness], tmp_path: Path) -> None:
    """Loading a 50 Hz recording under a window model of a 200 Hz IMU (every window would
    read smoother than any it learnt) is a 409 with the rate it would need, and the source
    keeps running; a recording as fast as its logs loads."""
    bank = unlabelled_bank()
    bank.trust = {}  # type: ignore[attr-defined]
    bank.training = {"source": "recordings", "profile": robot_profile(),  # type: ignore[attr-defined]
                     "packets": "window", "window_s": 1.0, "window_rate_hz": 200.0,
                     "log_rate_hz": 200.0}
    h = harness_factory(engine=GaitAdaptation(bank, initial_gait="B"))
    name = _write(tmp_path / "slow.mcap", {})  # synthetic_samples: 50 Hz
    headers = h.lease()
    r = h.client.post("/api/v1/replay/load", json={"name": name}, headers=headers)
    assert r.status_code == 409, r.text
    detail = str(r.json()["detail"])
    for s in (f"cannot replay {name} with the running model", "from frames at 200 Hz",
              f"the recording {name} gives frames at 50 Hz", "--window-rate 50"):
        assert s in detail, detail
    assert not h.source.exited and h.state()["source"] == "fake"
    bank.training["log_rate_hz"] = 50.0  # type: ignore[attr-defined]  # --window-rate 50's
    bank.training["window_rate_hz"] = 50.0  # type: ignore[attr-defined]
    r = h.client.post("/api/v1/replay/load", json={"name": name}, headers=headers)
    assert r.status_code == 200, r.text
