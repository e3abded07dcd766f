"""POST /api/v1/training/name-stretch: the operator names the stretch the pipeline called
unknown as a new terrain; the model retrains in the background, is saved with it and runs."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from api_harness import AUTH, make_settings
from fastapi.testclient import TestClient
from runtime_doubles import FakeSource, wait

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from learn_helpers import record_walk  # noqa: E402

from backend.api.app import create_app  # noqa: E402
from backend.models import store  # noqa: E402
from backend.models.training import train_from_recordings  # noqa: E402
from backend.recording.reader import Recording  # noqa: E402
from pipeline.learning import packetize_unlabelled  # noqa: E402


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A model of gait B trained on concrete and dry sand (two clusters, named), and a walk
    on grass it never saw, in the console's recordings folder."""
    d = tmp_path_factory.mktemp("stretch")
    train = record_walk(d / "train.mcap", "B", seed=1, n_patches=6, truth=False)[0]
    (d / "recordings").mkdir()
    grass = record_walk(d / "recordings" / "grass.mcap", "B", seed=5, n_patches=2,
                        terrains=("grass",), truth=False)[0]
    bank = train_from_recordings([train], n_terrains=2, progress=False)
    model = d / "models" / "default.json"
    store.save_bank(bank, model)
    return {"model": model, "grass": grass, "recordings": d / "recordings"}


@pytest.fixture
def client(world: dict[str, Path], tmp_path: Path) -> Iterator[TestClient]:
    model = tmp_path / "models" / "default.json"
    model.parent.mkdir()
    model.write_bytes(world["model"].read_bytes())
    settings = make_settings(world["recordings"], models_dir=model.parent)
    app = create_app(settings, source_factory=lambda s: (FakeSource(), "fake"))
    with TestClient(app) as c:
        yield c


def _lease(client: TestClient) -> dict[str, str]:
    r = client.post("/api/v1/control/lease", json={"operator": "alice"}, headers=AUTH)
    return {**AUTH, "X-Lease-Id": r.json()["result"]["lease_id"]}


def _ctx(client: TestClient) -> Any:
    return client.app.state.ctx  # type: ignore[attr-defined]


def test_naming_the_unknown_stretch_retrains_in_the_background_and_persists(
        client: TestClient, world: dict[str, Path]) -> None:
    headers = _lease(client)
    before = _ctx(client).runtime.engine
    assert before.bank.model("B").class_names == ["terrain 1", "terrain 2"]
    body = {"name": "grass", "recording": "grass.mcap", "start_s": 0.0, "end_s": 8.0,
            "reason": "the lawn by the car park"}
    r = client.post("/api/v1/training/name-stretch", json=body, headers=headers)
    assert r.status_code == 200, r.text
    result = r.json()["result"]
    assert result["packets"]["B"] >= 5 and result["recording"] == "grass.mcap"
    # The running model's unknown-terrain test flags most of that stretch.
    assert result["flagged_unknown"] > 0.5
    wait(lambda: client.get("/api/v1/training/status").json()["state"] in ("done", "failed"),
         timeout_s=120)
    status = client.get("/api/v1/training/status").json()
    assert status["state"] == "done" and status["job"] == "name_stretch", status
    assert status["progress"] == 1.0
    engine = _ctx(client).runtime.engine
    assert engine is not before
    assert engine.bank.model("B").class_names == ["terrain 1", "terrain 2", "grass"]
    assert "grass" in engine.terrains
    # the console can read the running model's clusters, and the job's result has them
    model = client.get("/api/v1/training/model").json()
    assert model["classes"] == {"B": ["terrain 1", "terrain 2", "grass"]}
    assert model["model_hash"] == engine.bank.model_hash() and model["packets"] == "cycle"
    done = client.get("/api/v1/training/result").json()["result"]
    assert done["terrains"] == ["grass", "terrain 1", "terrain 2"]  # was always []
    # The stretch is now named grass by the new model, and the unknown test knows it.
    rec = Recording.open(world["grass"])
    track = rec.sensors()
    packets = packetize_unlabelled([(track.block, list(track.gaits))])
    _, _, named = engine.bank.classify_batch("B", np.stack([p.data for p in packets]))
    assert np.mean([n == "grass" for n in named]) > 0.8
    flagged = [engine.bank.novelty(p) for p in packets]
    assert np.mean([s > t for s, t in flagged]) < 0.3  # type: ignore[misc]
    # Saved to the model file the console loaded, with the stretch in its notes.
    path = Path(_ctx(client).services["model_path"])
    saved = store.load_bank(path)
    assert saved.model_hash() == engine.bank.model_hash()
    stretches = saved.training["stretches"]
    assert [s["name"] for s in stretches] == ["grass"]
    assert saved.training["labels"][-1]["kind"] == "stretch"
    audit = [a for a in _ctx(client).runtime.control.audit_log if a.command == "name_stretch"]
    assert [a.accepted for a in audit] == [True] and audit[0].reason == body["reason"]


@pytest.mark.parametrize("body, status, says", [
    ({"name": "grass", "recording": "grass.mcap", "start_s": 5.0, "end_s": 2.0}, 422,
     "end after it starts"),
    ({"name": "grass", "recording": "grass.mcap", "start_s": 0.0, "end_s": 0.3}, 422,
     "too few usable leg cycles"),
    ({"name": "grass", "recording": "grass.mcap", "start_s": 0.0, "end_s": 9999.0}, 422,
     "outside grass.mcap"),
    ({"name": "9lives", "recording": "grass.mcap", "start_s": 0.0, "end_s": 5.0}, 422,
     "must start with a letter"),
    ({"name": "grass", "recording": "nope.mcap", "start_s": 0.0, "end_s": 5.0}, 422,
     "no recording 'nope.mcap'"),
    ({"name": "grass", "start_s": 0.0, "end_s": 5.0}, 409, "no recording holds the stretch"),
    ({"name": "grass", "recording": "grass.mcap", "start_s": "0", "end_s": 5.0}, 422, ""),
])
def test_a_bad_stretch_is_refused_at_once_and_starts_nothing(
        client: TestClient, body: dict[str, Any], status: int, says: str) -> None:
    headers = _lease(client)
    engine = _ctx(client).runtime.engine
    r = client.post("/api/v1/training/name-stretch", json=body, headers=headers)
    assert r.status_code == status, r.text
    assert says in str(r.json()["detail"])
    assert client.get("/api/v1/training/status").json()["state"] == "idle"
    assert _ctx(client).runtime.engine is engine


def test_naming_needs_the_lease_and_one_job_at_a_time(client: TestClient) -> None:
    body = {"name": "grass", "recording": "grass.mcap", "start_s": 0.0, "end_s": 8.0}
    assert client.post("/api/v1/training/name-stretch", json=body).status_code == 401
    assert client.post("/api/v1/training/name-stretch", json=body,
                       headers=AUTH).status_code == 409
    headers = _lease(client)
    assert client.post("/api/v1/training/name-stretch", json=body,
                       headers=headers).status_code == 200
    r = client.post("/api/v1/training/name-stretch", json=body, headers=headers)
    assert r.status_code == 409 and "already running" in r.text
    wait(lambda: client.get("/api/v1/training/status").json()["state"] != "running",
         timeout_s=120)


def _known_ground(world: dict[str, Path]) -> Path:
    """The model's own training walk, in the console's recordings as known.mcap."""
    known = world["recordings"] / "known.mcap"
    if not known.exists():
        known.write_bytes((world["model"].parents[1] / "train.mcap").read_bytes())
    return known


def test_naming_a_stretch_of_known_ground_names_its_cluster_without_retraining(
        client: TestClient, world: dict[str, Path], tmp_path: Path) -> None:
    # "This was concrete" over ground the model holds as one cluster: that cluster is named.
    # (Retraining with it as a new terrain made a second cluster for the same ground, which
    # never won: its packets stayed with the old one.)
    _known_ground(world)
    headers = _lease(client)
    before = _ctx(client).runtime.engine
    body = {"name": "firm", "recording": "known.mcap", "start_s": 0.0, "end_s": 6.0}
    r = client.post("/api/v1/training/name-stretch", json=body, headers=headers)
    assert r.status_code == 200, r.text
    result = r.json()["result"]
    assert result["retrained"] is False and result["flagged_unknown"] < 0.5, result
    old = result["named_cluster"]["B"]["cluster"]
    assert old in ("terrain 1", "terrain 2") and result["named_cluster"]["B"]["share"] >= 0.6
    assert "the stretch is known ground" in result["note"] and "no retraining" in result["note"]
    engine = _ctx(client).runtime.engine
    names = engine.bank.model("B").class_names
    assert len(names) == 2 and "firm" in names and old not in names  # named, not added
    assert engine is not before and client.get("/api/v1/training/status").json()["state"] \
        != "running"
    saved = store.load_bank(Path(_ctx(client).services["model_path"]))
    assert saved.model("B").class_names == names
    assert saved.training["labels"][-1]["named_by"] == "stretch"
    # the same again: already named, nothing changes
    again = client.post("/api/v1/training/name-stretch", json=body, headers=headers)
    assert "already named 'firm', nothing changed" in again.json()["result"]["note"]
    assert _ctx(client).runtime.engine.bank.model("B").class_names == names


@pytest.mark.parametrize("first", ["named otherwise", "name taken"])
def test_naming_known_ground_retrains_when_renaming_would_lose_or_clash_with_a_name(
        client: TestClient, world: dict[str, Path], first: str) -> None:
    # Renaming is for a cluster still unnamed: one the operator named "dry_sand" is not
    # renamed "gravel" (that name would be lost; the model lumps two grounds together), and
    # a name another cluster holds cannot be given twice: both retrain, as new ground does.
    _known_ground(world)
    headers = _lease(client)
    probe = {"name": "firm", "recording": "known.mcap", "start_s": 0.0, "end_s": 6.0}
    bank = _ctx(client).runtime.engine.bank
    from backend.models.stretch import known_clusters, read_stretch

    path = Path(_ctx(client).services["model_path"])
    stretch = read_stretch(bank, _known_ground(world), 0.0, 6.0, "firm")
    cluster = known_clusters(bank, stretch)["B"][0]  # type: ignore[index]
    other = next(n for n in bank.model("B").class_names if n != cluster)
    if first == "named otherwise":
        r = client.post("/api/v1/training/name", json={"terrain": cluster, "name": "dry_sand"},
                        headers=headers)
        assert r.status_code == 200, r.text
        body = {**probe, "name": "gravel"}
    else:
        body = {**probe, "name": other}  # the other cluster's name, for this one's ground
    got = client.post("/api/v1/training/name-stretch", json=body, headers=headers)
    assert got.status_code == 200, got.text
    assert got.json()["result"]["retrained"] is True
    wait(lambda: client.get("/api/v1/training/status").json()["state"] in ("done", "failed"),
         timeout_s=120)
    names = _ctx(client).runtime.engine.bank.model("B").class_names
    if first == "named otherwise":
        assert "dry_sand" in names and "gravel" in names  # kept, and the new one added
    assert store.load_bank(path).model("B").class_names == names
