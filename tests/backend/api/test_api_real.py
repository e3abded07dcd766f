"""The real code path: the paced simulator on the beach and the trained pipeline behind the
API (no doubles). Slow-ish: the pipeline needs a few leg cycles before it estimates."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from api_harness import AUTH, make_settings
from fastapi.testclient import TestClient
from runtime_doubles import wait

from backend.api.app import create_app


@pytest.mark.slow
def test_simulator_and_pipeline_behind_the_api(tmp_path: Path, default_model_dir: Path) -> None:
    settings = make_settings(tmp_path, record=True, state_rate_hz=20.0,
                             models_dir=default_model_dir)
    with TestClient(create_app(settings)) as client:
        health = client.get("/api/v1/health").json()
        assert health["pipeline"] is True and health["source"] == "sim:beach"
        # The pipeline estimates the terrain after a few leg cycles on concrete.
        wait(lambda: client.get("/api/v1/state").json()["terrain"] is not None, 30)
        state = client.get("/api/v1/state").json()
        assert state["truth_terrain"] == "concrete" and state["speed_mps"] > 0.1
        r = client.post("/api/v1/control/lease", json={"operator": "t"}, headers=AUTH)
        headers = {**AUTH, "X-Lease-Id": r.json()["result"]["lease_id"]}
        assert client.post("/api/v1/control/override", json={"gait": "C"},
                           headers=headers).status_code == 200
        with client.websocket_connect("/ws?types=sensors") as ws:
            gaits = [json.loads(ws.receive_text())["data"]["gait"] for _ in range(60)]
        assert gaits[-1] == "C"  # the simulated robot walks the commanded gait
        assert client.post("/api/v1/control/halt", headers=AUTH).status_code == 200
        with client.websocket_connect("/ws?types=sensors") as ws:
            gaits = [json.loads(ws.receive_text())["data"]["gait"] for _ in range(60)]
        assert gaits[-1] == "halt"
    from backend.recording.catalogue import list_recordings

    (row,) = list_recordings(tmp_path)
    assert row.status == "ok" and row.channels.get("/pipeline/packet", 0) > 0
    assert row.channels["/operator/command"] == 3
