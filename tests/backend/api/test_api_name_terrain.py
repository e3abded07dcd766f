"""POST /api/v1/training/name: the operator names a cluster of the running model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from api_harness import AUTH, Harness

from pipeline.bank import ClassifierBank, GaitModel
from pipeline.engine import GaitAdaptation
from pipeline.identify.trust import GaitTrust


def _bank() -> ClassifierBank:
    """Two unlabelled clusters per gait (B, D), hand-made: no training needed."""
    bank = ClassifierBank()
    rng = np.random.default_rng(0)
    for g in ("B", "D"):
        bank.models[g] = GaitModel(
            gait=g, kind="linear", matrix=rng.normal(size=(390, 2)), offset=np.zeros(2),
            class_names=["terrain 1", "terrain 2"], terrains=["terrain 1", "terrain 2"],
            coef=np.eye(2), intercept=np.zeros(2))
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
