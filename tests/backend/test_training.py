"""Training, saving and loading the classifier bank; ``gaitwise train``.

The training set is shrunk (two gaits, a few patches) so the real simulator, bank and
clustering run in a few seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from backend.cli import main
from backend.core.errors import ModelFileError
from backend.core.settings import Settings
from backend.models import store, training, training_sets
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision, PacketClassified, TerrainEstimate


@pytest.fixture()
def small_training_set(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(training_sets, "WALK_GAITS", ("B", "D"))
    monkeypatch.setattr(training_sets, "PATCHES_PER_WALK", 6)
    monkeypatch.setattr(training_sets, "SWIM_ASHORE_S", 45.0)
    monkeypatch.setattr(training_sets, "WADE_IN_S", 20.0)


@pytest.fixture(scope="module")
def bank():  # type: ignore[no-untyped-def]
    runs = training_sets.simulated_training_runs(seed=3, gaits=("B", "D"), n_patches=6, swim=False)
    return training.train_bank(runs, seed=3)


def test_simulated_runs_are_labelled_walks(small_training_set: None) -> None:
    runs = training_sets.simulated_training_runs(seed=1)
    assert len(runs) == 5  # B and D: patchwork and wading in; the swim ashore
    for block, gaits, terrains in runs:
        assert len(block) == len(gaits) == len(terrains) > 500
    assert [set(r[1]) for r in runs] == [{"B"}, {"B"}, {"D"}, {"D"}, {"swim"}]
    assert set(runs[0][2]) <= set(training_sets.LAND_TERRAINS) and len(set(runs[0][2])) >= 3
    assert {"wet_sand", "surf"} <= set(runs[1][2]) <= {"wet_sand", "surf", "water"}
    assert {"water", "surf", "wet_sand"} <= set(runs[4][2])


def test_bank_has_calibration_and_round_trips(bank, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    assert set(bank.gaits) == {"B", "D"}
    assert set(bank.trust) == {"B", "D"}
    for cal in bank.trust.values():
        assert cal.temperature > 0 and cal.confusion
        for row in cal.confusion.values():
            assert sum(row.values()) == pytest.approx(1.0)
    path = tmp_path / "models" / "m.json"
    digest = store.save_bank(bank, path)
    assert digest == store.model_hash(bank) and len(digest) == 64
    loaded = store.load_bank(path)
    assert loaded.model_hash() == digest
    assert loaded.trust == bank.trust
    assert loaded.training["classifier"] == "linear"
    assert not list(path.parent.glob("*.tmp"))  # the atomic write left nothing behind
    # The loaded bank classifies exactly as the trained one.
    runs = training_sets.simulated_training_runs(seed=9, gaits=("B",), n_patches=3, swim=False)
    block, gaits, _ = runs[0]
    a = GaitAdaptation(bank).step_block(block, gaits)
    b = GaitAdaptation(loaded).step_block(block, gaits)
    assert any(isinstance(e, PacketClassified) and e.usable for e in a)
    # Same decisions; posteriors equal to rounding (the reloaded matrices may be laid out
    # differently in memory, which changes the BLAS summation order in the last bits).
    assert [_summary(e) for e in a] == [_summary(e) for e in b]
    for ea, eb in zip(a, b, strict=True):
        if isinstance(ea, PacketClassified) and ea.usable:
            assert isinstance(eb, PacketClassified)
            assert eb.posteriors == pytest.approx(ea.posteriors, abs=1e-9)


def _summary(e: object) -> tuple:
    if isinstance(e, PacketClassified):
        return ("packet", e.cycle_index, e.label, e.usable)
    if isinstance(e, TerrainEstimate):
        return ("terrain", e.terrain)
    if isinstance(e, GaitDecision):
        return ("gait", e.current_gait, e.chosen_gait, e.switched)
    return (type(e).__name__,)


def test_load_refuses_bad_files(bank, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ModelFileError, match="does not exist"):
        store.load_bank(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "gaitwise.classifier_bank", "gaits": {')
    with pytest.raises(ModelFileError, match="corrupt.*gaitwise train"):
        store.load_bank(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ModelFileError, match="not a gaitwise model"):
        store.load_bank(bad)
    good = tmp_path / "good.json"
    store.save_bank(bank, good)
    doc = json.loads(good.read_text())
    doc["version"] = 0
    bad.write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="version"):
        store.load_bank(bad)
    doc = json.loads(good.read_text())
    gait = next(iter(doc["gaits"]))
    doc["gaits"][gait]["offset"][0] += 1.0  # hand-edited after saving
    bad.write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="hash mismatch"):
        store.load_bank(bad)


def test_default_model_trains_once_into_the_user_cache_then_loads(
        small_training_set: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        caplog: pytest.LogCaptureFixture) -> None:
    # The default folder is the per-user cache, not a folder under the working directory.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    settings = Settings(seed=2)
    assert store.models_dir(settings) == tmp_path / "cache" / "gaitwise" / "models"
    path = store.simulated_model_path(settings)
    assert path.parent == store.models_dir(settings) and not path.exists()
    with caplog.at_level("WARNING", logger="backend.models.store"):
        first = store.default_model(settings, progress=False)
    # Said on stderr (a warning, so even when stderr is not a terminal), once.
    said = [r.getMessage() for r in caplog.records]
    assert len(said) == 1 and "training the default model" in said[0] and "once" in said[0]
    assert path.is_file() and set(first.gaits) == {"B", "D", "swim"}
    mtime = path.stat().st_mtime_ns
    caplog.clear()
    second = store.default_model(settings, progress=False)
    assert second.model_hash() == first.model_hash() and not caplog.records
    assert path.stat().st_mtime_ns == mtime  # loaded, not retrained
    # The operator's chosen model (``gaitwise train``) wins; a damaged one is moved aside
    # and the cached model used, so the console still starts.
    chosen = store.default_model_path(settings)
    store.save_bank(first, chosen)
    assert store.default_model(settings, progress=False).model_hash() == first.model_hash()
    chosen.write_text("garbage")
    third = store.default_model(settings, progress=False)
    assert chosen.with_name("default.json.bad").read_text() == "garbage"
    assert third.model_hash() == first.model_hash()
    assert path.stat().st_mtime_ns == mtime  # the cache was not retrained


def test_engine_runs_the_trained_bank_on_a_course(bank) -> None:  # type: ignore[no-untyped-def]
    """The real path: simulator -> packetizer -> bank -> Bayes filter -> gait switch."""
    from backend.sim.courses import Course
    from backend.sim.simulate import Simulator

    course = Course(name="two", patches=(("grass", 12.0), ("wet_sand", 30.0)))
    sim = Simulator(course, "D", seed=5)
    engine = GaitAdaptation(bank, PipelineConfig(), initial_gait="D")
    events = []
    while sim.t_ns < 50e9:
        frames, truth = sim.advance(10)
        for i in range(len(frames)):
            for e in engine.step(frames.frame(i), str(truth.gait[i])):
                if isinstance(e, GaitDecision) and e.switched:
                    sim.command_gait(e.chosen_gait)
                events.append(e)
    estimates = [e for e in events if isinstance(e, TerrainEstimate)]
    # About 1.7-2 packets per second, less the cycles lost to gait changes: the engine
    # never walks into a gait it has no classifier for (it would go blind).
    assert len(estimates) > 60
    assert "no_classifier" not in engine.dropped
    assert engine.current_gait in bank.gaits
    decisions = [e for e in events if isinstance(e, GaitDecision)]
    assert len(decisions) == len(estimates)
    assert {e.explanation.strategy for e in decisions} == {"bayes"}
    # Every decision names a terrain the bank knows and a reason.
    assert all(e.explanation.terrain in engine.terrains and e.explanation.reason for e in decisions)


def test_cli_train_json(
    small_training_set: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cli.json"
    assert main(["train", "--simulated", "--seed", "4", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["path"] == str(out) and out.is_file()
    assert summary["model_hash"] == store.load_bank(out).model_hash()
    assert set(summary["gaits"]) == {"B", "D", "swim"}
    assert summary["gaits"]["B"]["n_train"] > 20


def test_cli_train_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--recordings", str(tmp_path / "missing.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert main(["train", "--recordings", "x.mcap", "--simulated"]) == 2
    assert "either --recordings or --simulated" in capsys.readouterr().err
    # A folder is not "no such recording"; a CSV log points at import-csv.
    assert main(["train", "--recordings", str(tmp_path), "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert f"--recordings {tmp_path}: a directory; give recording files (.mcap)" in err, err
    tiny = tmp_path / "tiny.csv"
    tiny.write_text("0,1\n1,2\n")
    assert main(["train", "--recordings", str(tiny), "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert "is not an MCAP file" in err and "`gaitwise import-csv`" in err, err
    assert err.count("\n") == 1 and not (tmp_path / "m.json").exists()


def test_train_from_a_recording(bank, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from backend.core.samples import Sample
    from backend.recording.writer import Recorder
    from backend.sim.courses import get_course
    from backend.sim.simulate import simulate

    course = get_course("patchwork", seed=11, transition_cycles=15, n_patches=6)
    run = simulate(course, "B", seed=11, distance_m=course.length_m)
    path = tmp_path / "walk.mcap"
    with Recorder(path, metadata={"course": "patchwork", "seed": 11}) as rec:
        for i in range(len(run.frames)):
            rec.record_sample(
                Sample(run.frames.frame(i), run.truth.truth(i), str(run.truth.gait[i]))
            )
    runs = training_sets.recording_runs([path])
    assert len(runs) == 1 and len(runs[0][0]) == len(run.frames)
    assert runs[0][2] == run.truth.terrain.tolist()
    trained = training.train_from_recordings([path], progress=False)
    assert trained.gaits == ["B"] and trained.training["source"] == "recordings"
    assert np.isfinite(trained.trust["B"].temperature)


def test_a_changed_training_recipe_is_another_cached_model(
    small_training_set: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    from backend.sim import params

    settings = Settings(models_dir=tmp_path / "models", seed=2)
    old_path = store.simulated_model_path(settings)
    first = store.default_model(settings, progress=False)
    assert first.training["fingerprint"] == training.training_fingerprint(seed=2)
    assert store.stale_reason(store.load_bank(old_path)) is None
    # The simulator was recalibrated: its cache key changes, so the old model is never
    # served; a new one is trained beside it (the old file is left alone).
    monkeypatch.setattr(params, "BATTERY_R_OHM", params.BATTERY_R_OHM * 2)
    assert training.training_fingerprint(seed=2) != first.training["fingerprint"]
    new_path = store.simulated_model_path(settings)
    assert new_path != old_path
    mtime = old_path.stat().st_mtime_ns
    second = store.default_model(settings, progress=False)
    assert second.training["fingerprint"] == training.training_fingerprint(seed=2)
    assert store.load_bank(new_path).training["fingerprint"] == second.training["fingerprint"]
    assert old_path.stat().st_mtime_ns == mtime
    # A chosen simulated model with the old recipe is stale: retrained with its own options,
    # with a one-line warning saying what changed.
    chosen = store.default_model_path(settings)
    store.save_bank(first, chosen)
    with caplog.at_level("WARNING", logger="backend.models.store"):
        third = store.default_model(settings, progress=False)
    stale = [r.getMessage() for r in caplog.records if "stale" in r.getMessage()]
    assert len(stale) == 1 and "simulator parameters changed" in stale[0]
    assert "\n" not in stale[0]
    assert third.training["fingerprint"] == training.training_fingerprint(seed=2)
    assert store.load_bank(chosen).training["fingerprint"] == third.training["fingerprint"]
    # The training set changed (longer wades): stale for that reason.
    monkeypatch.setattr(training_sets, "WADE_IN_S", 25.0)
    reason = store.stale_reason(store.load_bank(chosen))
    assert reason is not None and "training set" in reason and "simulator" not in reason


def test_stale_reason_for_old_and_recorded_models(bank) -> None:  # type: ignore[no-untyped-def]
    # ``bank`` comes from train_bank, as a model saved before fingerprints: no fingerprint.
    assert "no training-recipe fingerprint" in (store.stale_reason(bank) or "")
    notes = dict(bank.training)
    try:
        bank.training = {**notes, "source": "recordings"}
        assert store.stale_reason(bank) is None  # no recipe to repeat: never stale
        bank.training = {**notes, "fingerprint": "0" * 64}
        assert "changed since" in (store.stale_reason(bank) or "")
    finally:
        bank.training = notes
