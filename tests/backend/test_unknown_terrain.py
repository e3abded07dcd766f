"""Unknown terrain on the simulator, through the product path (issue 10 §3).

A bank trained on three terrains (its unknown-terrain test fitted and calibrated on held-out
training cycles), then the engine walks another seed: on the trained terrains it still names
them, on injected gravel it says "unknown terrain" and holds the gait where, without the
test, it names a trained terrain. The stored model keeps the test; a format-1 model file
loads without it and says so.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from backend.experiments.unknown import GAIT, _walk, auroc, inject_gravel
from backend.models.store import load_bank, save_bank
from backend.sim.courses import Course, get_course
from backend.sim.simulate import simulate
from pipeline.bank import ClassifierBank
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision, PacketClassified, TerrainEstimate

KNOWN = ("concrete", "grass", "wet_sand")


@pytest.fixture(scope="module")
def bank() -> ClassifierBank:
    course = get_course("patchwork", seed=3, transition_cycles=15.0, terrains=KNOWN,
                        n_patches=8)
    packets, labels = _walk(course, seed=3)
    return ClassifierBank().fit(packets, terrain_labels=labels, random_state=3, n_restarts=2)


def _run(bank: ClassifierBank, cfg: PipelineConfig, *, gravel: bool, seed: int) -> list:
    run = simulate(Course.single("concrete" if gravel else "grass", 40.0), GAIT, seed=seed,
                   duration_s=15.0)
    frames = inject_gravel(run.frames, seed=seed) if gravel else run.frames
    engine = GaitAdaptation(bank, cfg, initial_gait=GAIT)
    return engine.step_block(frames, GAIT)


def test_gravel_is_unknown_and_the_gait_is_held(bank: ClassifierBank) -> None:
    events = _run(bank, PipelineConfig(), gravel=True, seed=11)
    estimates = [e for e in events if isinstance(e, TerrainEstimate)]
    assert estimates
    # The default rule tests a stretch of 5 packets (the model's stretch_window): the first
    # 4 packets of the walk cannot say it yet, every estimate after them does.
    w = bank.model(GAIT).unknown.stretch_window  # type: ignore[union-attr]
    used = [e.packets_used for e in estimates]
    first = next(i for i, e in enumerate(estimates) if e.terrain == "unknown")
    assert w == 5 and first <= w - 1 and not any(e.unknown for e in estimates[:first])
    assert np.mean([e.terrain == "unknown" for e in estimates[first:]]) > 0.9, used
    # The count rule: once 3 packets in a row fit no terrain (it outlasts a boundary
    # straddle): the first two estimates of the walk cannot say it yet.
    count = [e for e in _run(bank, PipelineConfig(unknown_rule="count"), gravel=True, seed=11)
             if isinstance(e, TerrainEstimate)]
    assert not any(e.terrain == "unknown" for e in count[:2])
    assert np.mean([e.terrain == "unknown" for e in count[2:]]) > 0.9
    decisions = [e for e in events if isinstance(e, GaitDecision)]
    assert decisions and not any(d.switched for d in decisions)
    assert all("unknown terrain" in d.explanation.reason
               for d in decisions if d.explanation.terrain == "unknown")
    # Without the test the same walk is named a trained terrain, with confidence.
    blind = _run(bank, PipelineConfig(unknown_test=False), gravel=True, seed=11)
    named = [e for e in blind if isinstance(e, TerrainEstimate)]
    assert named and all(e.terrain in KNOWN for e in named)


def test_known_ground_is_rarely_unknown(bank: ClassifierBank) -> None:
    events = _run(bank, PipelineConfig(), gravel=False, seed=12)
    estimates = [e for e in events if isinstance(e, TerrainEstimate)]
    assert estimates
    assert np.mean([e.unknown for e in estimates]) <= 0.1
    packets = [e for e in events if isinstance(e, PacketClassified) and e.usable]
    assert all(p.novelty is not None and p.novelty_threshold is not None for p in packets)


def test_scores_separate_gravel_from_known_ground(bank: ClassifierBank) -> None:
    gravel, _ = _walk(Course.single("concrete", 12.0), seed=21, gravel=True)
    known, _ = _walk(Course.single("wet_sand", 12.0), seed=22)
    test = bank.model(GAIT).unknown
    assert test is not None
    s_g = test.scores(np.stack([p.data for p in gravel]))
    s_k = test.scores(np.stack([p.data for p in known]))
    assert auroc(s_g, s_k) > 0.95


def test_model_file_keeps_the_test_and_old_files_say_they_have_none(
        bank: ClassifierBank, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "model.json"
    save_bank(bank, path)
    again = load_bank(path)
    assert again.has_unknown_test(GAIT) and again.model_hash() == bank.model_hash()
    doc = json.loads(path.read_text())
    doc["version"] = 1
    for entry in doc["gaits"].values():
        entry.pop("unknown")
    doc.pop("model_hash")
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING):
        loaded = load_bank(old)
    assert not loaded.has_unknown_test(GAIT)
    assert "no unknown-terrain test" in caplog.text and "old.json" in caplog.text


class _Apart:
    """The bank without ``classify_features`` / ``live_test``: the engine then computes the
    classifier's features in ``classify`` and the test's product on its own."""

    def __init__(self, bank: ClassifierBank) -> None:
        self._bank = bank

    def __getattr__(self, name: str) -> object:
        if name in ("classify_features", "live_test"):
            raise AttributeError(name)
        return getattr(self._bank, name)


def test_reading_the_packet_once_for_test_and_classifier_changes_nothing(
        bank: ClassifierBank) -> None:
    """The engine takes the classifier's features from the stretch's product (issue 10 §5:
    the packet read once): the same events as computing the two apart, on known ground and
    on gravel (unknown), the features within rounding."""
    cfg = PipelineConfig()
    assert GaitAdaptation(bank, cfg, initial_gait=GAIT)._live is not None
    assert GaitAdaptation(_Apart(bank), cfg, initial_gait=GAIT)._live is None  # type: ignore[arg-type]
    for gravel in (False, True):
        fused = _run(bank, cfg, gravel=gravel, seed=11)
        apart = _run(_Apart(bank), cfg, gravel=gravel, seed=11)  # type: ignore[arg-type]
        assert [type(e) for e in fused] == [type(e) for e in apart]
        unknown = 0
        for a, b in zip(fused, apart, strict=True):
            if isinstance(a, PacketClassified):
                assert (a.label, a.novel, a.usable) == (b.label, b.novel, b.usable)
                assert a.features == pytest.approx(b.features, rel=1e-9, abs=1e-9)
                assert a.posteriors == pytest.approx(b.posteriors, rel=1e-9, abs=1e-12)
                assert a.novelty == pytest.approx(b.novelty, rel=1e-9)
            elif isinstance(a, TerrainEstimate):
                assert (a.terrain, a.unknown) == (b.terrain, b.unknown)
                unknown += a.unknown
            elif isinstance(a, GaitDecision):
                assert (a.chosen_gait, a.switched) == (b.chosen_gait, b.switched)
                assert a.explanation.reason == b.explanation.reason
        assert (unknown > 0) == gravel


def test_a_packet_of_the_wrong_size_is_dropped_without_a_test_warning(
        bank: ClassifierBank) -> None:
    """The classifier names a packet of the wrong size and drops it; the unknown-terrain
    test, whose product would fail on it first, does not also warn."""
    from dataclasses import replace

    from pipeline.events import PipelineWarning
    from pipeline.packets import Packet

    engine = GaitAdaptation(bank, PipelineConfig(), initial_gait=GAIT)
    good = Packet(t_start_ns=0, t_end_ns=10**9, cycle_index=0, gait=GAIT,
                  data=np.zeros((13, bank.model(GAIT).matrix.shape[0] // 13)), usable=True,
                  reason=None, n_frames=30)
    events: list = []
    engine._on_packet(replace(good, data=good.data[:, :-1]), events)
    warnings = [e for e in events if isinstance(e, PipelineWarning)]
    assert [w.code for w in warnings] == ["classifier_error"]
    assert "values" in warnings[0].message
    events = []
    engine._on_packet(good, events)
    assert [type(e) for e in events][:1] == [PacketClassified]
    assert not any(isinstance(e, PipelineWarning) for e in events)


def test_a_snapshot_of_the_fused_engine_replays_identically(bank: ClassifierBank) -> None:
    """An engine snapshot taken inside a stretch (the rings copied, the classifier's
    projection shared) replays the same events: a ring rebuilt on restore would restart the
    window and miss the next verdicts."""
    run = simulate(Course.single("concrete", 40.0), GAIT, seed=13, duration_s=15.0)
    frames = inject_gravel(run.frames, seed=13)
    engine = GaitAdaptation(bank, PipelineConfig(), initial_gait=GAIT)
    half = len(frames) // 2
    engine.step_block(frames.slice(0, half), GAIT)
    snap = engine.snapshot()
    first = engine.step_block(frames.slice(half, len(frames)), GAIT)
    engine.restore(snap)
    again = engine.step_block(frames.slice(half, len(frames)), GAIT)
    assert first == again
    assert sum(isinstance(e, PacketClassified) and e.novelty is not None for e in first) > 5
