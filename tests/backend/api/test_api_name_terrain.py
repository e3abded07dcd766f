"""POST /api/v1/training/name: the operator names a cluster of the running model."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from api_harness import AUTH, Harness, make_settings
from fastapi.testclient import TestClient
from runtime_doubles import FakeSource, unlabelled_bank

from backend.api.app import create_app
from backend.models import store
from pipeline.bank import ClassifierBank
from pipeline.engine import GaitAdaptation
from pipeline.identify.trust import GaitTrust


def _bank() -> ClassifierBank:
    """Two unlabelled clusters per gait (B, D), hand-made: no training needed."""
    bank = unlabelled_bank()
    bank.trust = {g: GaitTrust(1.0, {"terrain 1": 0.5, "terrain 2": 0.5},  # type: ignore[attr-defined]
                               {"terrain 1": {"terrain 1": 0.9, "terrain 2": 0.1},
                                "terrain 2": {"terrain 1": 0.1, "terrain 2": 0.9}})
                  for g in ("B", "D")}
    bank.training = {"source": "recordings"}  # type: ignore[attr-defined]
    return bank


@pytest.fixture
def hb(harness_factory: Callable[..., Harness]) -> Harness:
    return harness_factory(engine=GaitAdaptation(_bank(), initial_gait="B"))


def test_naming_needs_token_and_lease_and_is_audited(hb: Harness) -> None:
    body = {"terrain": "terrain 2", "name": "dry_sand", "reason": "the dunes"}
    assert hb.client.post("/api/v1/training/name", json=body).status_code == 401
    assert hb.client.post("/api/v1/training/name", json=body, headers=AUTH).status_code == 409
    before = hb.runtime.engine
    r = hb.client.post("/api/v1/training/name", json=body, headers=hb.lease())
    assert r.status_code == 200, r.text
    assert r.json()["result"]["gaits"] == ["B", "D"]
    engine = hb.runtime.engine
    assert engine is not before  # the running engine now has the renamed model
    assert engine.bank.model("B").class_names == ["terrain 1", "dry_sand"]
    assert "dry_sand" in engine.trust["D"].class_prior
    assert "dry_sand" in engine.terrains and "terrain 2" not in engine.terrains
    assert before.bank.model("B").class_names == ["terrain 1", "terrain 2"]  # not mutated
    assert engine.bank.training["labels"][-1]["name"] == "dry_sand"
    audit = [a for a in hb.audit() if a.command == "name_terrain"]
    assert [a.accepted for a in audit] == [False, True]
    assert audit[-1].args["name"] == "dry_sand" and audit[-1].reason == "the dunes"


@pytest.mark.parametrize("body, status, text", [
    ({"terrain": "terrain 9", "name": "sand"}, 422, "no cluster is named"),
    ({"terrain": "terrain 1", "name": "sand", "gait": "A"}, 422, "no classifier for gait"),
    ({"terrain": "terrain 1", "name": "9lives"}, 422, "must start with a letter"),
    ({"terrain": "terrain 1", "name": "terrain 2", "gait": "B"}, 422, "already names"),
    ({"terrain": "terrain 1"}, 422, ""),
])
def test_bad_names_are_refused_and_change_nothing(hb: Harness, body: dict, status: int,
                                                  text: str) -> None:
    headers = hb.lease()
    before = hb.runtime.engine
    r = hb.client.post("/api/v1/training/name", json=body, headers=headers)
    assert r.status_code == status, r.text
    assert text in str(r.json()["detail"])
    assert hb.runtime.engine is before


# -- names persist: the route saves the model file the console loaded ------------------------


def _saved(tmp_path: Path) -> Path:
    path = tmp_path / "models" / "default.json"
    store.save_bank(_bank(), path)
    return path


def _console(tmp_path: Path, **settings: Any) -> TestClient:
    """The real app and its real model loading (no engine_factory), on a fake source."""
    app = create_app(make_settings(tmp_path, models_dir=tmp_path / "models", **settings),
                     source_factory=lambda s: (FakeSource(), "fake"))
    return TestClient(app)


def _lease(client: TestClient) -> dict[str, str]:
    r = client.post("/api/v1/control/lease", json={"operator": "alice"}, headers=AUTH)
    return {**AUTH, "X-Lease-Id": r.json()["result"]["lease_id"]}


@pytest.mark.parametrize("use_flag", [False, True])
def test_names_given_in_the_console_are_saved_to_the_loaded_model(
        tmp_path: Path, use_flag: bool) -> None:
    path = _saved(tmp_path)
    if use_flag:  # --model FILE instead of the per-user default model
        path = path.rename(tmp_path / "mine.json")
    with _console(tmp_path, **({"model": path} if use_flag else {})) as client:
        assert client.app.state.ctx.services["model_path"] == path  # type: ignore[attr-defined]
        r = client.post("/api/v1/training/name", json={"terrain": "terrain 2",
                        "name": "dry_sand"}, headers=_lease(client))
        assert r.status_code == 200, r.text
        assert r.json()["result"]["saved_to"] == str(path)
        running = client.app.state.ctx.runtime.engine  # type: ignore[attr-defined]
    reloaded = store.load_bank(path)
    assert reloaded.model("D").class_names == ["terrain 1", "dry_sand"]
    assert reloaded.model_hash() == running.bank.model_hash()
    assert reloaded.training["labels"][-1]["name"] == "dry_sand"
    assert [p.name for p in path.parent.iterdir() if p.suffix == ".tmp"] == []


def test_a_bad_name_or_a_changed_file_leaves_the_model_file_alone(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    before = path.read_bytes()
    with _console(tmp_path) as client:
        headers = _lease(client)
        for body in ({"terrain": "terrain 1", "name": "9lives"},
                     {"terrain": "terrain 1", "name": "terrain 2", "gait": "B"},
                     {"terrain": "terrain 1", "name": "x" * 41}):
            r = client.post("/api/v1/training/name", json=body, headers=headers)
            assert r.status_code == 422, r.text
        assert path.read_bytes() == before
        # Trained again behind the console's back: that newer model is not overwritten.
        other = _bank()
        other.models["B"].rename(0, "gravel")
        store.save_bank(other, path)
        newer = path.read_bytes()
        engine = client.app.state.ctx.runtime.engine  # type: ignore[attr-defined]
        r = client.post("/api/v1/training/name", json={"terrain": "terrain 2",
                        "name": "dry_sand"}, headers=headers)
        assert r.status_code == 409 and "trained again" in r.text
        assert path.read_bytes() == newer
        assert client.app.state.ctx.runtime.engine is engine  # type: ignore[attr-defined]


def test_a_failed_write_changes_neither_file_nor_running_model(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _saved(tmp_path)
    before = path.read_bytes()

    def full_disk(*a: Any, **k: Any) -> None:
        raise OSError(28, "No space left on device")

    with _console(tmp_path) as client:
        headers = _lease(client)
        engine = client.app.state.ctx.runtime.engine  # type: ignore[attr-defined]
        monkeypatch.setattr(json, "dump", full_disk)
        r = client.post("/api/v1/training/name", json={"terrain": "terrain 2",
                        "name": "dry_sand"}, headers=headers)
        assert r.status_code == 409 and "No space left" in r.text
        assert client.app.state.ctx.runtime.engine is engine  # type: ignore[attr-defined]
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == ["default.json"]


def test_after_a_console_retrain_names_go_to_the_new_models_file(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from backend.api.routes.training import _put_to_use

    runtime = SimpleNamespace(replace_engine=lambda e: None,
                              notify=lambda *a, **k: None)
    ctx = SimpleNamespace(runtime=runtime, services={"model_path": tmp_path / "old.json"})
    new = _bank()
    new.model_path = tmp_path / "simulated.json"  # type: ignore[attr-defined]
    _put_to_use(ctx)(new)
    assert ctx.services["model_path"] == tmp_path / "simulated.json"
    _put_to_use(ctx)(_bank())  # a model that was not saved anywhere: names are not saved
    assert ctx.services["model_path"] is None
