"""Catalogue, OpenAPI, health, recordings (start, stop, list, download), replay transport and
training over REST."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

from api_harness import AUTH, Harness
from runtime_doubles import wait

from backend.api.routes.training import TrainingJob
from pipeline.gaits import CATALOGUE


def test_catalogue_lists_gaits_terrains_and_courses(h: Harness) -> None:
    gaits = h.client.get("/api/v1/gaits").json()
    assert {g["name"] for g in gaits} == set(CATALOGUE)
    assert next(g for g in gaits if g["name"] == "swim")["mode"] == "swim"
    terrains = {t["name"]: t for t in h.client.get("/api/v1/terrains").json()}
    assert terrains["grass"]["gait"] == "B" and terrains["surf"]["wet"] is True
    assert terrains["tile"]["gait"] == "A" and terrains["water"]["gait"] == "swim"
    courses = {c["name"]: c for c in h.client.get("/api/v1/courses").json()}
    assert "beach" in courses
    assert [p["terrain"] for p in courses["beach"]["patches"]][:6] == [
        "concrete", "grass", "dry_sand", "wet_sand", "surf", "water"]


def test_openapi_documents_every_resource(h: Harness) -> None:
    spec = h.client.get("/api/v1/openapi.json").json()
    paths = set(spec["paths"])
    for p in ("/api/v1/state", "/api/v1/gaits", "/api/v1/terrains", "/api/v1/courses",
              "/api/v1/control/lease", "/api/v1/control/override", "/api/v1/control/auto",
              "/api/v1/control/mode", "/api/v1/control/halt", "/api/v1/control/resume",
              "/api/v1/control/arm-wave-switch", "/api/v1/recordings",
              "/api/v1/recordings/start", "/api/v1/recordings/stop",
              "/api/v1/recordings/download/{name}", "/api/v1/replay/load",
              "/api/v1/replay/play", "/api/v1/replay/pause", "/api/v1/replay/seek",
              "/api/v1/replay/speed", "/api/v1/training/start", "/api/v1/training/progress",
              "/api/v1/training/result", "/api/v1/health", "/api/v1/log"):
        assert p in paths, p
    override = spec["paths"]["/api/v1/control/override"]["post"]
    assert {"401", "409", "422"} <= set(override["responses"])
    assert h.client.get("/api/docs").status_code == 200


def test_health_reports_frames_and_the_hub(h: Harness) -> None:
    wait(lambda: h.client.get("/api/v1/health").json()["frames"] > 0)
    body = h.client.get("/api/v1/health").json()
    assert body["status"] == "ok" and body["source"] == "fake"
    assert {"hub"} <= {s["name"] for s in body["sinks"]}
    assert body["ws"]["queue_size"] == h.settings.ws_queue_size


class Picky:
    """A sink that raises on the messages ``fails(n)`` picks."""

    def __init__(self, name: str, fails: Any) -> None:
        self.name, self.fails, self.calls = name, fails, 0

    def handle(self, topic: str, msg: Any, t_ns: int) -> None:
        self.calls += 1
        if self.fails(self.calls):
            raise ValueError(f"cannot write message {self.calls}")

    def close(self) -> None:
        pass


def test_health_counts_what_a_sink_skipped_and_lists_a_dropped_one(h: Harness) -> None:
    h.runtime.add_sink(Picky("once", lambda n: n == 2))
    h.runtime.add_sink(Picky("never", lambda n: True))
    sinks = lambda: {s["name"]: s for s in h.client.get("/api/v1/health").json()["sinks"]}  # noqa: E731
    wait(lambda: "never" not in sinks())  # dropped after failing for BROKEN_AFTER_S
    body = h.client.get("/api/v1/health").json()
    once = {s["name"]: s for s in body["sinks"]}["once"]
    assert once["failed"] == 1 and once["last_error"] == "ValueError: cannot write message 2"
    assert once["messages"] > 20
    (dropped,) = body["dropped_sinks"]
    assert dropped["name"] == "never" and dropped["failed"] >= 20
    assert {s["name"]: s for s in body["sinks"]}["hub"]["failed"] == 0


def record_a_run(h: Harness, frames: int = 60) -> tuple[str, dict[str, str]]:
    headers = h.lease()
    r = h.client.post("/api/v1/recordings/start", headers=headers)
    assert r.status_code == 200, r.text
    name = r.json()["result"]["name"]
    assert h.state()["recording"] == name
    assert h.client.post("/api/v1/recordings/start", headers=headers).status_code == 409
    n0 = h.runtime.frames
    wait(lambda: h.runtime.frames > n0 + frames)
    assert h.client.post("/api/v1/recordings/stop", headers=headers).status_code == 200
    assert h.state()["recording"] is None
    return name, headers


def test_recordings_start_stop_list_and_download(h: Harness, tmp_path: Path) -> None:
    name, _ = record_a_run(h)
    rows = {r["name"]: r for r in h.client.get("/api/v1/recordings").json()["items"]}
    row = rows[name]
    assert row["status"] == "ok" and row["channels"]["/robot/sensors"] > 60
    assert row["channels"]["/operator/command"] >= 2  # lease + start (+ stop)
    r = h.client.get(f"/api/v1/recordings/download/{name}")
    assert r.status_code == 200 and r.content[:8] == b"\x89MCAP0\r\n"
    assert r.content == (tmp_path / name).read_bytes()
    for bad in ("..%2Fetc%2Fpasswd", "nope.mcap", "x.txt"):
        assert h.client.get(f"/api/v1/recordings/download/{bad}").status_code == 404
    assert h.client.post("/api/v1/recordings/stop",
                         headers={**AUTH, "X-Lease-Id": "x"}).status_code == 409


def test_replay_load_pause_seek_speed_play(h: Harness) -> None:
    name, headers = record_a_run(h, frames=150)
    r = h.client.post("/api/v1/replay/pause", headers=headers)
    assert r.status_code == 409 and "no replay" in r.json()["detail"]
    r = h.client.post("/api/v1/replay/load", json={"name": "missing.mcap"}, headers=headers)
    assert r.status_code == 422
    r = h.client.post("/api/v1/replay/load", json={"name": name, "speed": 2.0},
                      headers=headers)
    assert r.status_code == 200, r.text
    assert h.source.exited  # the fake simulator was stopped
    wait(lambda: h.state()["source"] == f"replay:{name}" and h.state()["frames"] > 5)
    assert h.client.post("/api/v1/replay/pause", headers=headers).status_code == 200
    assert h.state()["replay"]["paused"] is True
    r = h.client.post("/api/v1/replay/seek", json={"t_s": 1.0}, headers=headers)
    assert r.status_code == 200, r.text
    assert abs(r.json()["result"]["position_ns"] - 1_000_000_000) <= 20_000_000
    assert h.engine.resets >= 1  # the pipeline was rebuilt at the seek
    assert h.client.post("/api/v1/replay/seek", json={"t_s": 999}, headers=headers
                         ).status_code == 422
    assert h.client.post("/api/v1/replay/speed", json={"x": 100}, headers=headers
                         ).status_code == 422
    assert h.client.post("/api/v1/replay/speed", json={"x": 4}, headers=headers
                         ).json()["result"]["speed"] == 4
    assert h.client.post("/api/v1/replay/play", headers=headers).status_code == 200
    wait(lambda: h.state()["replay"]["position_ns"] > 1_100_000_000)
    wait(lambda: h.state()["running"] is False)  # the replay ends; the console stays up
    assert h.client.get("/api/v1/health").json()["status"] == "idle"


def test_training_start_progress_result(h: Harness) -> None:
    release = threading.Event()

    def work(progress: Any) -> dict[str, Any]:
        progress(0.5, "half way")
        release.wait(5)
        return {"accuracy": 0.93}

    h.client.app.state.ctx.services["training"] = TrainingJob(work)  # type: ignore[attr-defined]
    assert h.client.get("/api/v1/training/progress").json()["state"] == "idle"
    headers = h.lease()
    assert h.client.post("/api/v1/training/start").status_code == 401
    assert h.client.post("/api/v1/training/start", headers=headers).status_code == 200
    wait(lambda: h.client.get("/api/v1/training/progress").json()["progress"] == 0.5)
    assert h.client.post("/api/v1/training/start", headers=headers).status_code == 409
    assert h.client.get("/api/v1/training/result").json()["result"] is None
    release.set()
    wait(lambda: h.client.get("/api/v1/training/progress").json()["state"] == "done")
    assert h.client.get("/api/v1/training/result").json()["result"] == {"accuracy": 0.93}


def test_serving_a_replay_from_the_settings(h: Harness, tmp_path: Path) -> None:
    from fastapi.testclient import TestClient
    from runtime_doubles import FakeEngine

    from backend.api.app import create_app

    name, _ = record_a_run(h, frames=100)
    settings = h.settings.model_copy(update={"source": "replay", "recording": Path(name)})
    with TestClient(create_app(settings, engine_factory=lambda s: FakeEngine())) as client:
        wait(lambda: client.get("/api/v1/state").json()["frames"] > 10)
        state = client.get("/api/v1/state").json()
        assert state["source"] == f"replay:{name}" and state["replay"]["name"] == name
        assert state["truth_terrain"] == "concrete"  # recorded truth comes back
        r = client.post("/api/v1/control/lease", json={"operator": "r"}, headers=AUTH)
        headers = {**AUTH, "X-Lease-Id": r.json()["result"]["lease_id"]}
        assert client.post("/api/v1/replay/pause", headers=headers).status_code == 200
        frames = client.get("/api/v1/state").json()["frames"]
        time.sleep(2 * settings.stall_timeout_s)  # no frames for longer than a stall takes
        # A paused replay is not a sensor stall.
        assert client.get("/api/v1/state").json()["stalled"] is False
        assert client.get("/api/v1/state").json()["frames"] <= frames + 1


def test_sensor_stall_is_visible_on_the_api_and_ws_and_clears(h: Harness) -> None:
    wait(lambda: h.state()["frames"] > 5)
    with h.client.websocket_connect("/ws?types=event") as ws:
        h.source.stall()
        wait(lambda: h.state()["stalled"])
        alert = json.loads(ws.receive_text())
        assert alert["type"] == "event" and alert["data"]["kind"] == "stall"
        assert alert["data"]["severity"] == "error"
        assert h.client.get("/api/v1/health").json()["status"] == "stalled"
        assert h.source.halts == 1
        h.source.unstall()
        cleared = json.loads(ws.receive_text())
        assert cleared["data"]["kind"] == "stall_cleared"
    wait(lambda: not h.state()["stalled"])
    assert h.source.resumes == 1
