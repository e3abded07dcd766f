"""What a loaded replay says it logs (its robot profile): the state's ``sensors`` and the
metadata of a recording started on it follow the replay, and a recording's malformed
profile metadata (untrusted input) neither fails the load nor stops the run."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from api_harness import Harness

from backend.api.routes.recordings import recording_metadata
from backend.recording.synthetic import synthetic_samples
from backend.recording.writer import Recorder
from pipeline.packets import SENSOR_NAMES

IMU = ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]


def _log(path: Path, metadata: dict[str, Any]) -> None:
    with Recorder(path, metadata=metadata) as rec:
        for s in synthetic_samples(300):
            rec.record_sample(s)


def _load(h: Harness, name: str) -> None:
    r = h.client.post("/api/v1/replay/load", json={"name": name}, headers=h.lease())
    assert r.status_code == 200, r.text


def test_a_replay_sets_what_the_state_and_a_new_recording_say_the_source_logs(
        h: Harness, tmp_path: Path) -> None:
    assert h.state()["sensors"] == list(SENSOR_NAMES)  # the start-up source: all 13
    _log(tmp_path / "imu.mcap", {"source": "csv", "sensors": IMU})
    _load(h, "imu.mcap")
    assert h.state()["sensors"] == IMU
    # a recording started now is of the IMU-only log (it said all 13 before)
    assert recording_metadata(h.client.app.state.ctx)["sensors"] == IMU  # type: ignore[attr-defined]


def test_malformed_profile_metadata_neither_fails_the_load_nor_stops_the_run(
        h: Harness, tmp_path: Path) -> None:
    _log(tmp_path / "odd.mcap", {"joint_names": 5, "sensors": "accel_x"})
    _load(h, "odd.mcap")
    state = h.state()
    assert state["source"] == "replay:odd.mcap"
    assert state["sensors"] is None  # "sensors" not a list: not known (and no crash)
    end = time.monotonic() + 20  # bounded: the replay plays in real time
    while h.state()["frames"] < 5 and time.monotonic() < end:
        time.sleep(0.02)
    assert h.state()["frames"] >= 5  # the run goes on
