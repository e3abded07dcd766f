"""pipeline.extend.refit_gaits: a named stretch becomes a class of its own."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.bank import ClassifierBank
from pipeline.extend import refit_gaits
from pipeline.packets import Packet


def _packets(level: float, n: int, start: int, rng: np.random.Generator) -> list[Packet]:
    out = []
    for i in range(n):
        data = rng.normal(size=(13, 30)) * 0.3
        data[0] += level  # one sensor's level tells the three grounds apart
        data[1] += np.sin(np.linspace(0, 2 * np.pi, 30)) * level
        k = start + i
        out.append(Packet(data=data, gait="B", t_start_ns=k * 10**9, t_end_ns=(k + 1) * 10**9,
                          cycle_index=k, usable=True))
    return out


@pytest.mark.parametrize("classifier", ["linear", "knn"])
def test_a_named_stretch_becomes_its_own_class(classifier: str) -> None:
    rng = np.random.default_rng(0)
    a, b, new = _packets(0.0, 40, 0, rng), _packets(3.0, 40, 40, rng), _packets(-3.0, 12, 90, rng)
    bank = ClassifierBank().fit(a + b, terrain_labels=["concrete"] * 40 + ["sand"] * 40,
                                classifier=classifier, random_state=0)
    assert bank.model("B").class_names in (["concrete", "sand"], ["sand", "concrete"])
    old_names = list(bank.model("B").class_names)
    labels = ["concrete"] * 40 + ["sand"] * 40 + ["gravel"] * 12
    new_bank = refit_gaits(bank, a + b + new, labels)
    m = new_bank.model("B")
    assert m.class_names == [*old_names, "gravel"] and m.kind == classifier
    assert m.matrix.shape == bank.model("B").matrix.shape  # same number of PCA axes
    for pk, name in ((a, "concrete"), (b, "sand"), (new, "gravel")):
        _, _, named = new_bank.classify_batch("B", np.stack([p.data for p in pk]))
        assert all(n == name for n in named), (name, named)
        assert new_bank.classify(pk[0])[2] == name
    assert bank.model("B").class_names == old_names  # the old bank is untouched
    # The old bank's unknown test flags gravel; the new one knows it.
    assert np.mean([bank.novelty(p)[0] > bank.novelty(p)[1] for p in new]) > 0.9  # type: ignore[index]
    assert np.mean([new_bank.novelty(p)[0] > new_bank.novelty(p)[1] for p in new]) < 0.3  # type: ignore[index]
    # A saved and reloaded refitted bank classifies the same.
    again = ClassifierBank.from_dict(new_bank.to_dict())
    assert again.model_hash() == new_bank.model_hash()


def test_refit_refuses_mismatched_labels_and_makes_one_terrain_one_cluster() -> None:
    rng = np.random.default_rng(1)
    a, b = _packets(0.0, 30, 0, rng), _packets(3.0, 30, 30, rng)
    bank = ClassifierBank().fit(a + b, terrain_labels=["x"] * 30 + ["y"] * 30)
    with pytest.raises(ValueError, match="labels for"):
        refit_gaits(bank, a, ["x"])
    # a stretch named as a one-terrain model's terrain: still one cluster, posterior 1
    for kind in ("linear", "knn"):
        one = ClassifierBank().fit(a, n_classes=1, classifier=kind)
        again = refit_gaits(one, a + b, ["terrain 1"] * 60)
        assert again.model(a[0].gait).class_names == ["terrain 1"]
        assert again.classify(b[3])[1:] == ({"terrain 1": 1.0}, "terrain 1")
        assert again.model(a[0].gait).unknown is not None
