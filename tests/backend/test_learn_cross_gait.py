"""Unnamed clusters of different gaits linked across recorded gait switches.

One simulated walk on concrete / dry sand patches switches between gaits B and D every 7 s
(so most switches happen on one patch); trained without ground truth, each of B's clusters
must be linked to the D cluster on the same ground, share its name, and take a label given in
a B stretch with it. Truth is read only to check.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from learn_helpers import record_walk  # noqa: E402

from backend.models import store  # noqa: E402
from backend.models.learn import clusters_of  # noqa: E402
from backend.models.training import train_from_recordings  # noqa: E402
from backend.models.training_sets import logged_runs  # noqa: E402
from pipeline.learning import packet_terrain, packetize_unlabelled  # noqa: E402

SWITCH_S = 7.0


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("xg")
    schedule = [(SWITCH_S * k, "D" if k % 2 else "B") for k in range(40)]
    path, _ = record_walk(d / "switching.mcap", schedule, seed=3, n_patches=8)
    (run,) = logged_runs([path])
    assert run.terrain is not None
    first = run.terrain[0]
    # A label inside the first B stretch only (0..7 s), on its first patch.
    t = (np.asarray(run.block.t_ns) - run.t0_ns) / 1e9
    end = min(SWITCH_S - 0.5, float(t[[x != first for x in run.terrain].index(True)]) - 0.5)
    from backend.models.learn import Label

    bank = train_from_recordings([path], progress=False, n_terrains=2,
                                 labels=[Label(0.0, end, first)])
    out = d / "model.json"
    store.save_bank(bank, out)
    return {"bank": bank, "run": run, "path": out, "first": first}


def _true_ground(bank: Any, run: Any) -> dict[tuple[str, int], str]:
    """The true terrain under most of each cluster's cycles (for checking only)."""
    packets = packetize_unlabelled([(run.block, run.gaits)])
    t = np.asarray(run.block.t_ns)
    votes: dict[tuple[str, int], list[str]] = {}
    for p, c in zip(packets, clusters_of(bank, packets), strict=True):
        name = packet_terrain(p, t, run.terrain)
        if name is not None and c >= 0:
            votes.setdefault((p.gait, c), []).append(name)
    return {k: max(set(v), key=v.count) for k, v in votes.items()}


def test_clusters_are_linked_to_the_same_ground_in_the_other_gait(
        trained: dict[str, Any]) -> None:
    bank, notes = trained["bank"], trained["bank"].training["cross_gait"]
    assert notes["switches"] >= 4
    truth = _true_ground(bank, trained["run"])
    assert len(notes["links"]) == 2
    for link in notes["links"]:
        a = (link["a"]["gait"], link["a"]["cluster"])
        b = (link["b"]["gait"], link["b"]["cluster"])
        assert {a[0], b[0]} == {"B", "D"}
        assert truth[a] == truth[b]  # the same ground, found without truth
        assert 0.5 <= link["confidence"] <= 1.0 and link["switches"] >= 2
    # Linked clusters share one name, so the measured tables compare gaits per ground.
    for link in notes["links"]:
        na = bank.model(link["a"]["gait"]).class_names[link["a"]["cluster"]]
        nb = bank.model(link["b"]["gait"]).class_names[link["b"]["cluster"]]
        assert na == nb
        assert set(bank.measured.speed_mps[na]) == {"B", "D"}
    # The truth check is stored with the score (truth never trained anything).
    assert bank.training["score"]["cross_gait_links"] == {
        "links": 2, "same_true_terrain": 2, "against": "/robot/truth", "used_to_train": False}


def test_a_label_in_one_gait_names_its_partner_in_the_other(trained: dict[str, Any]) -> None:
    bank, first = trained["bank"], trained["first"]
    (lab,) = bank.training["labels"]
    assert set(lab["named"]) == {"B"}  # the stretch was walked in B only
    assert first in bank.model("B").class_names and first in bank.model("D").class_names
    assert bank.training["cross_gait"]["names_propagated"] == [
        {"gait": "D", "cluster": bank.model("D").class_names.index(first), "name": first}]


def test_the_matching_is_stored_with_the_model(trained: dict[str, Any]) -> None:
    loaded = store.load_bank(trained["path"])
    assert loaded.training["cross_gait"] == trained["bank"].training["cross_gait"]
    assert "bipartite matching" in loaded.training["cross_gait"]["criterion"]
