"""ClassifierBank: per-gait training, naming, fast classify, serialisation, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.bank import ClassifierBank
from pipeline.packets import ANGLE_ROW, AZ_ROW, CURRENT_ROW0, Packet

TERRAINS = ("concrete", "grass", "dry_sand", "wet_sand")
PHASE = np.arange(30) / 30


def synthetic_walk(gait: str, n: int, *, seed: int, terrains: tuple[str, ...] = TERRAINS,
                   run: int = 25, noise: float = 0.35, t0_ns: int = 0, index0: int = 0
                   ) -> tuple[list[Packet], list[str]]:
    """Packets of one gait over terrains visited in runs; each terrain its own signature.

    The terrain changes the current and vertical-acceleration curves over the cycle; the
    gait shifts them (so a classifier of one gait is wrong for another).
    """
    rng = np.random.default_rng(seed)
    shift = {"A": 0.0, "B": 0.8}.get(gait, 0.4)
    packets: list[Packet] = []
    labels: list[str] = []
    order = rng.permutation(len(terrains))
    k = 0
    period_ns = 700_000_000
    while len(packets) < n:
        terrain_i = int(order[k % len(order)])
        k += 1
        for _ in range(int(rng.integers(run // 2, 2 * run))):
            if len(packets) == n:
                break
            data = rng.normal(scale=noise, size=(13, 30))
            data[ANGLE_ROW] = np.pi + 2 * np.pi * PHASE
            level = terrain_i - 1.5
            data[CURRENT_ROW0:CURRENT_ROW0 + 6] += (
                1.0 + 0.5 * level) * np.sin(2 * np.pi * PHASE + shift)
            data[AZ_ROW] += 9.81 + 0.6 * level * np.cos(2 * np.pi * PHASE) + shift
            i = len(packets)
            packets.append(Packet(t_start_ns=t0_ns + i * period_ns,
                                  t_end_ns=t0_ns + (i + 1) * period_ns,
                                  cycle_index=index0 + i, gait=gait, data=data))
            labels.append(terrains[terrain_i])
    return packets, labels


@pytest.fixture(scope="module")
def two_gaits() -> tuple[list[Packet], list[str]]:
    pa, la = synthetic_walk("A", 400, seed=1)
    pb, lb = synthetic_walk("B", 300, seed=2, t0_ns=10**12, index0=1000)
    return pa + pb, la + lb


@pytest.fixture(scope="module")
def linear_bank(two_gaits: tuple[list[Packet], list[str]]) -> ClassifierBank:
    packets, labels = two_gaits
    return ClassifierBank().fit(packets, terrain_labels=labels, random_state=0, n_restarts=3)


def _accuracy(bank: ClassifierBank, packets: list[Packet], labels: list[str]) -> float:
    return float(np.mean([bank.classify(p)[2] == t for p, t in zip(packets, labels,
                                                                    strict=True)]))


def test_one_named_classifier_per_gait(linear_bank: ClassifierBank,
                                       two_gaits: tuple[list[Packet], list[str]]) -> None:
    assert linear_bank.gaits == ["A", "B"]
    for g in ("A", "B"):
        assert sorted(linear_bank.model(g).terrains) == sorted(TERRAINS)
        assert linear_bank.model(g).info["train_accuracy"] > 0.95
    # Fresh packets from the same walk model, never seen in training.
    test_a, lab_a = synthetic_walk("A", 200, seed=11)
    assert _accuracy(linear_bank, test_a, lab_a) > 0.95


def test_classify_returns_features_posteriors_and_label(linear_bank: ClassifierBank) -> None:
    pk, _ = synthetic_walk("A", 3, seed=5)
    features, posteriors, label = linear_bank.classify(pk[0])
    assert isinstance(features, tuple) and len(features) == 2
    assert set(posteriors) == set(TERRAINS)
    assert sum(posteriors.values()) == pytest.approx(1.0)
    assert label == max(posteriors, key=posteriors.__getitem__)


def test_batch_path_equals_per_packet_path(linear_bank: ClassifierBank) -> None:
    pk, _ = synthetic_walk("B", 50, seed=6)
    F, Q, labels = linear_bank.classify_batch("B", np.stack([p.data for p in pk]))
    terrains = linear_bank.model("B").terrains
    for i, p in enumerate(pk):
        f, post, lab = linear_bank.classify(p)
        np.testing.assert_allclose(F[i], f, atol=1e-9)
        np.testing.assert_allclose(Q[i], [post[t] for t in terrains], atol=1e-9)
        assert labels[i] == lab


def test_classify_features_and_live_test_are_classify(linear_bank: ClassifierBank) -> None:
    """``classify_features`` (features computed elsewhere: the engine's unknown-terrain test
    product) gives ``classify``'s result, and refuses non-finite features as it does;
    ``live_test`` is the gait's test with its classifier's projection."""
    pk, _ = synthetic_walk("B", 10, seed=7)
    m = linear_bank.model("B")
    for p in pk:
        f = p.data.reshape(-1) @ m.matrix - m.offset
        assert linear_bank.classify_features("B", f) == linear_bank.classify(p)
        assert linear_bank.classify_features("B", f, f.tolist()) == linear_bank.classify(p)
    bad = f.copy()
    bad[0] = np.nan
    for values in (None, bad.tolist()):
        with pytest.raises(ValueError, match="NaN or Inf"):
            linear_bank.classify_features("B", bad, values)
    live = linear_bank.live_test("B")
    assert live is not None and live[0] is m.unknown
    assert live[1][0] is m.matrix and live[1][1] is m.offset
    assert linear_bank.live_test("B") is not None and linear_bank.live_test("swim") is None


def test_gait_specific_classifiers_matter(linear_bank: ClassifierBank) -> None:
    """Packets of gait B classified with gait A's model do much worse (thesis Fig 5-2)."""
    pb, lb = synthetic_walk("B", 200, seed=12)
    own = _accuracy(linear_bank, pb, lb)
    wrong = [Packet(p.t_start_ns, p.t_end_ns, p.cycle_index, "A", p.data) for p in pb]
    assert own > 0.95
    assert _accuracy(linear_bank, wrong, lb) < own - 0.2


def test_unknown_gait_raises_key_error(linear_bank: ClassifierBank) -> None:
    pk, _ = synthetic_walk("swim", 1, seed=3)
    assert not linear_bank.has_gait("swim")
    with pytest.raises(KeyError, match="swim"):
        linear_bank.classify(pk[0])
    bad = Packet(0, 1, 0, "A", np.full((13, 30), np.nan))
    with pytest.raises(ValueError, match="NaN"):
        linear_bank.classify(bad)


def test_round_trip_through_json(linear_bank: ClassifierBank,
                                 two_gaits: tuple[list[Packet], list[str]]) -> None:
    text = json.dumps(linear_bank.to_dict())
    again = ClassifierBank.from_dict(json.loads(text))
    assert again.model_hash() == linear_bank.model_hash()
    packets, _ = two_gaits
    for p in packets[::37]:
        assert again.classify(p) == linear_bank.classify(p)


def test_hash_changes_with_the_model(two_gaits: tuple[list[Packet], list[str]],
                                     linear_bank: ClassifierBank) -> None:
    packets, labels = two_gaits
    other = ClassifierBank().fit(packets[:400], terrain_labels=labels[:400], random_state=0,
                                 n_restarts=3)
    assert other.model_hash() != linear_bank.model_hash()
    assert len(linear_bank.model_hash()) == 64


def test_knn_bank_and_round_trip() -> None:
    packets, labels = synthetic_walk("A", 300, seed=4, terrains=("grass", "dry_sand"))
    bank = ClassifierBank().fit(packets, terrain_labels=labels, classifier="knn",
                                random_state=0, n_restarts=2)
    test, lab = synthetic_walk("A", 100, seed=14, terrains=("grass", "dry_sand"))
    assert _accuracy(bank, test, lab) > 0.95
    again = ClassifierBank.from_dict(json.loads(json.dumps(bank.to_dict())))
    F, Q, names = again.classify_batch("A", np.stack([p.data for p in test]))
    for i, p in enumerate(test[:20]):
        f, post, name = bank.classify(p)
        assert name == names[i]
        # kNN posteriors are neighbour fractions: multiples of 1/k.
        assert all(abs(v * 3 - round(v * 3)) < 1e-9 for v in post.values())


def test_progress_and_skipped_gaits() -> None:
    pa, la = synthetic_walk("A", 200, seed=1)
    pb, lb = synthetic_walk("B", 10, seed=2, t0_ns=10**12)
    pc, lc = synthetic_walk("C", 60, seed=3, terrains=("grass",), t0_ns=2 * 10**12)
    calls: list[tuple[int, int, str]] = []
    bank = ClassifierBank().fit(pa + pb + pc, terrain_labels=la + lb + lc, random_state=0,
                                n_restarts=2, progress=lambda *a: calls.append(a))
    assert bank.gaits == ["A"]
    assert "10 usable cycles, needs at least 20" in bank.skipped["B"]
    assert "one terrain" in bank.skipped["C"]
    assert calls == [(1, 3, "A"), (2, 3, "B"), (3, 3, "C")]


def test_unusable_packets_are_not_trained_on() -> None:
    pa, la = synthetic_walk("A", 200, seed=1)
    broken = [Packet(p.t_start_ns, p.t_end_ns, p.cycle_index, p.gait,
                     np.full((13, 30), np.nan), usable=False, reason="gap") if i % 10 == 0
              else p for i, p in enumerate(pa)]
    bank = ClassifierBank().fit(broken, terrain_labels=la, random_state=0, n_restarts=2)
    assert bank.model("A").info["n_train"] == 180


def test_without_labels_chooses_k_and_numbers_terrains() -> None:
    pa, _ = synthetic_walk("A", 200, seed=1, terrains=("grass", "dry_sand"))
    bank = ClassifierBank().fit(pa, n_classes=2, random_state=0, n_restarts=2)
    assert bank.model("A").terrains == ["terrain 1", "terrain 2"]
    assert "k_scan" not in bank.model("A").info
    auto = ClassifierBank().fit(pa, random_state=0, n_restarts=2)
    scan = auto.model("A").info["k_scan"]
    assert scan[0]["k"] == 2 and scan[0]["passed"]
    assert auto.model("A").terrains[0] == "terrain 1"


@pytest.mark.parametrize("kwargs, match", [
    ({"classifier": "svm"}, "classifier"),
    ({"terrain_labels": ["grass"]}, "terrain_labels has 1"),
    ({"terrain_labels": ["grass"] * 200}, "no gait could be trained"),
    ({"n_classes": 0}, "n_classes must be >= 1"),
])
def test_bad_fit_arguments(kwargs: dict, match: str) -> None:
    pa, _ = synthetic_walk("A", 200, seed=1)
    with pytest.raises(ValueError, match=match):
        ClassifierBank().fit(pa, **kwargs)
    with pytest.raises(ValueError, match="no packets"):
        ClassifierBank().fit([], n_classes=2)


def test_from_dict_rejects_foreign_data() -> None:
    with pytest.raises(ValueError, match="format"):
        ClassifierBank.from_dict({"gaits": {}})
    with pytest.raises(ValueError, match="version"):
        ClassifierBank.from_dict({"format": "gaitwise.classifier_bank", "version": 99})
    with pytest.raises(ValueError, match="malformed"):
        ClassifierBank.from_dict({"format": "gaitwise.classifier_bank", "version": 1,
                                  "gaits": {"A": {"kind": "linear"}}})


@pytest.mark.parametrize("classifier", ["linear", "knn"])
def test_a_one_terrain_gait_is_one_cluster_named_with_posterior_one(classifier: str) -> None:
    """K = 1 (``choose_k`` when K = 2 fails, or n_classes=1): no split of one ground in two."""
    pa, _ = synthetic_walk("A", 120, seed=2, terrains=("grass",))
    bank = ClassifierBank().fit(pa, classifier=classifier, n_classes=1, random_state=0)
    m = bank.model("A")
    assert m.class_names == ["terrain 1"] and m.terrains == ["terrain 1"]
    assert m.info["n_classes"] == 1 and m.info["cost"] is None
    for p in pa[:5]:
        _, post, label = bank.classify(p)
        assert label == "terrain 1" and post == {"terrain 1": 1.0}
    # the unknown-terrain test has the one cluster, and the bank round-trips through JSON
    assert m.unknown is not None and m.unknown.centers.shape[0] == 1
    again = ClassifierBank.from_dict(json.loads(json.dumps(bank.to_dict())))
    assert again.classify(pa[7])[1:] == bank.classify(pa[7])[1:]
    _, Q, names = again.classify_batch("A", np.stack([p.data for p in pa[:4]]))
    assert Q.tolist() == [[1.0]] * 4 and names == ["terrain 1"] * 4
    # asked for with labels, the one cluster takes the most walked terrain's name
    pb, labels = synthetic_walk("A", 120, seed=3)
    named = ClassifierBank().fit(pb, terrain_labels=labels, n_classes=1,
                                 classifier=classifier).model("A")
    assert named.class_names == [max(set(labels), key=labels.count)]
