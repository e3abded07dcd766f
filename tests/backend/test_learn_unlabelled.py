"""`gaitwise train --recordings` without ground truth: unsupervised clusters, K, labels,
measured terrain properties, scoring against truth that never trains, and bad input.

Two short simulated walks (gaits B and D on concrete / dry sand patches) are recorded twice,
with and without /robot/truth; the second pair is what a real robot's log looks like.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from learn_helpers import record_walk  # noqa: E402

from backend.cli import main  # noqa: E402
from backend.core.errors import ModelFileError  # noqa: E402
from backend.models import store  # noqa: E402
from backend.models.training_sets import robot_profile  # noqa: E402
from pipeline.config import PipelineConfig  # noqa: E402
from pipeline.engine import GaitAdaptation  # noqa: E402


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    out: dict[str, Path] = {}
    for gait, seed in (("B", 1), ("D", 2)):
        out[gait] = record_walk(d / f"{gait}.mcap", gait, seed=seed, n_patches=6)[0]
        out[gait + "-raw"] = record_walk(d / f"{gait}-raw.mcap", gait, seed=seed, n_patches=6,
                                         truth=False)[0]
    return out


def _train(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict, str]:
    code = main(["train", *args, "--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 else {}), err


def _first_terrain(path: Path) -> tuple[str, float]:
    """The true terrain at the start of a recorded walk, and how long it lasts (s)."""
    from backend.recording.reader import TRUTH, Recording

    truth = Recording.open(path, topics={TRUTH}).messages(TRUTH)
    first = truth[0]["terrain"]
    end = next(m["t_ns"] for m in truth if m["terrain"] != first)
    return first, (end - truth[0]["t_ns"]) / 1e9


def test_trains_without_ground_truth_and_truth_only_scores(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = tmp_path / "raw.json"
    code, summary, err = _train(["--recordings", str(logs["B-raw"]), str(logs["D-raw"]),
                                 "--terrains", "2", "-o", str(raw)], capsys)
    assert code == 0, err
    assert summary["gaits"]["B"]["terrains"] == ["terrain 1", "terrain 2"]
    assert summary["score"] is None  # nothing to score against
    bank = store.load_bank(raw)
    assert set(bank.trust) == {"B", "D"}
    # The same walks with /robot/truth: the very same model (truth never trains) ...
    scored = tmp_path / "scored.json"
    assert main(["train", "--recordings", str(logs["B"]), str(logs["D"]), "--terrains", "2",
                 "-o", str(scored)]) == 0
    text = capsys.readouterr().out
    assert store.load_bank(scored).model_hash() == bank.model_hash()
    # ... and a score that says where it comes from.
    assert "scored against /robot/truth, not used to train" in " ".join(text.split())
    notes = store.load_bank(scored).training
    assert notes["score"]["used_to_train"] is False
    assert notes["score"]["accuracy"] > 0.8
    assert notes["score"]["kmeans_accuracy"] is not None


def test_k_is_chosen_from_the_data_and_printed(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, summary, err = _train(["--recordings", str(logs["B-raw"]), "--single-gait",
                                 "-o", str(tmp_path / "m.json")], capsys)
    assert code == 0, err
    scan = summary["k_scan"]["B"]
    assert [s["k"] for s in scan][:1] == [2] and scan[0]["passed"]
    assert not scan[-1]["passed"]  # the scan stops at the first K that fails
    assert len(summary["gaits"]["B"]["terrains"]) == 2  # two terrains walked
    assert "dwell" in summary["k_criterion"]


def test_a_walk_on_one_ground_is_one_terrain_not_two(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """K = 2 splits grass alone into clusters that flicker (dwell 2.0 cycles): K = 1, and the
    model runs: a replay on grass estimates its terrain and never switches gait."""
    grass, _ = record_walk(tmp_path / "grass.mcap", "B", seed=0, n_patches=4,
                           terrains=("grass",), truth=False)
    model = tmp_path / "one.json"
    assert main(["train", "--recordings", str(grass), "--single-gait", "-o",
                 str(model)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "B: chose K = 1 [K=2: dwell" in out and "(fails)]; one terrain" in out, out
    code, summary, err = _train(["--recordings", str(grass), "--single-gait"], capsys)
    assert code == 0, err
    assert summary["gaits"]["B"]["terrains"] == ["terrain 1"]
    assert not summary["k_scan"]["B"][0]["passed"]
    assert main(["replay", str(grass), "--model", str(model), "--json"]) == 0
    replayed = json.loads(capsys.readouterr().out)
    assert replayed["terrain_estimates"] > 0 and replayed["gait_switches"] == 0, replayed
    assert not replayed["pipeline_warnings"], replayed
    # --terrains 1 asks for it; 0 is refused in one line
    code, summary, err = _train(["--recordings", str(grass), "--single-gait", "--terrains",
                                 "1"], capsys)
    assert code == 0 and summary["gaits"]["B"]["terrains"] == ["terrain 1"], err
    code, _, err = _train(["--recordings", str(grass), "--terrains", "0"], capsys)
    assert code == 2 and "--terrains must be >= 1, got 0" in err
    # with ground truth it is scored, k-means beside it with its one cluster too
    scored, _ = record_walk(tmp_path / "grass-truth.mcap", "B", seed=0, n_patches=4,
                            terrains=("grass",))
    code, summary, err = _train(["--recordings", str(scored), "--single-gait"], capsys)
    assert code == 0, err
    assert summary["score"]["gaits"]["B"]["accuracy"] == 1.0
    assert summary["score"]["gaits"]["B"]["kmeans_accuracy"] == 1.0


def test_the_readme_states_both_conditions_of_the_k_rule() -> None:
    from pipeline.clustering.choose_k import MIN_DWELL_PACKETS, MIN_SHARE

    readme = " ".join((Path(__file__).resolve().parents[2] / "README.md").read_text().split())
    rule = readme.split("K chosen per gait:", 1)[1].split("`--terrains K`", 1)[0]
    assert f"under {MIN_DWELL_PACKETS:g} cycles" in rule, rule
    assert f"a cluster under {MIN_SHARE:.0%}".replace("%", " %") in rule, rule


def test_labels_name_clusters_and_are_stored(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    terrain, dur = _first_terrain(logs["B"])
    out = tmp_path / "named.json"
    code, summary, err = _train([
        "--recordings", str(logs["B-raw"]), str(logs["D-raw"]), "--terrains", "2",
        "--label", f"0:{dur - 0.5:.2f}={terrain}", "-o", str(out)], capsys)
    assert code == 0, err
    assert terrain in summary["gaits"]["B"]["terrains"]
    # D's stretch was not labelled, and with no gait switch in the logs nothing links D's
    # clusters to B's: they keep their own placeholder names.
    assert summary["gaits"]["D"]["terrains"] == ["terrain 3", "terrain 4"]
    bank = store.load_bank(out)
    (lab,) = bank.training["labels"]
    assert lab["name"] == terrain and lab["named"]["B"]["share"] > 0.8
    assert terrain in bank.trust["B"].class_prior
    # The loaded model names that stretch with the label.
    from backend.recording.reader import Recording

    track = Recording.open(logs["B-raw"]).sensors()
    n = track.index_at(int(track.block.t_ns[0] + (dur - 0.5) * 1e9))
    events = GaitAdaptation(bank).step_block(track.block.slice(0, n), track.gaits[:n])
    labels = [e.label for e in events if getattr(e, "usable", False)]
    assert labels and labels.count(terrain) / len(labels) > 0.8


@pytest.mark.parametrize("labels, message", [
    (["0:10=sand", "5:20=grass"], "overlap"),
    (["0:9999=sand"], "outside recording 1"),
    (["3/0:5=sand"], "names recording 3"),
    (["10:5=sand"], "END must be after START"),
    (["0:5=3sand"], "must start with a letter"),
    (["five=sand"], "expected [N/]START:END=NAME"),
    # The pipeline's own reject option, and the what-if's placeholder.
    (["10:100=unknown"], "terrain name 'unknown' is reserved (gaitwise shows 'unknown' and "
                         "'none yet' itself)"),
    (["0:5=None  Yet"], "terrain name 'None  Yet' is reserved"),
])
def test_bad_labels_exit_2_with_one_line(logs: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str],
                                         labels: list[str], message: str) -> None:
    args = ["train", "--recordings", str(logs["B-raw"]), str(logs["D-raw"]), "--terrains", "2",
            "-o", str(tmp_path / "x.json")]
    for lab in labels:
        args += ["--label", lab]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()


def test_measured_properties_drive_the_measured_utility(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.json"
    code, summary, err = _train(["--recordings", str(logs["B"]), str(logs["D"]),
                                 "--terrains", "2", "-o", str(out)], capsys)
    assert code == 0, err
    props = summary["properties"]
    for gait in ("B", "D"):
        for row in props[gait]:
            assert row["cycles"] > 10
            assert row["speed_mps"] > 0 and row["speed_mps_std"] >= 0
            assert row["energy_per_metre_j"] > 0 and row["energy_per_metre_j_std"] >= 0
    bank = store.load_bank(out)
    measured = bank.measured
    # No gait switch links B's clusters to D's: four separate grounds, one gait each.
    assert measured is not None and set(measured.terrains) == {
        "terrain 1", "terrain 2", "terrain 3", "terrain 4"}
    engine = GaitAdaptation(bank, PipelineConfig(utility_source="measured"))
    for terrain in measured.terrains:
        speeds = measured.speed_mps[terrain]
        assert engine._switcher.gait_map[terrain] == max(speeds, key=speeds.__getitem__)
    # The table config still runs on Table 5-1 (these names are not in it: no switch).
    assert "terrain 1" not in GaitAdaptation(bank)._switcher.gait_map


def test_a_log_without_a_battery_measures_no_power(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A log whose battery reads 0 (an import without voltage and current) prices no ground
    at 0 W and 0 J/m: power is not measured there, speed still is."""
    flat = {g: record_walk(tmp_path / f"{g}-flat.mcap", g, seed=seed, n_patches=6,
                           battery=False)[0] for g, seed in (("B", 1), ("D", 2))}
    code, summary, err = _train(["--recordings", str(flat["B"]), str(flat["D"]),
                                 "--terrains", "2", "-o", str(tmp_path / "m.json")], capsys)
    assert code == 0, err
    assert summary["power_source"] is None and summary["speed_source"] is not None
    for gait in ("B", "D"):
        for row in summary["properties"][gait]:
            assert row["cycles"] > 10 and row["speed_mps"] > 0
            assert row["power_w"] is None and row["energy_per_metre_j"] is None
    assert main(["train", "--recordings", str(flat["B"]), str(flat["D"]), "--terrains", "2",
                 "-o", str(tmp_path / "t.json")]) == 0
    out = " ".join(capsys.readouterr().out.split())  # (rich wraps at the terminal's width)
    assert "not measured per terrain (cycles counted all the same): power (the battery's " \
        "voltage and current read 0 in every recording)" in out
    # One log with a battery and one without: power is measured on the one that has it.
    code, summary, err = _train(["--recordings", str(logs["B"]), str(flat["D"]),
                                 "--terrains", "2", "-o", str(tmp_path / "mixed.json")], capsys)
    assert code == 0, err
    assert summary["power_source"] == "battery V x A"
    assert summary["recordings_without_power"] == [flat["D"].name]
    assert all(row["power_w"] > 0 for row in summary["properties"]["B"])
    assert all(row["power_w"] is None for row in summary["properties"]["D"])


def test_too_few_cycles_and_one_gait_are_refused(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    short = record_walk(tmp_path / "short.mcap", "B", seed=5, n_patches=1, truth=False)[0]
    assert main(["train", "--recordings", str(short), "-o", str(tmp_path / "a.json")]) == 2
    err = capsys.readouterr().err
    assert "gait B" in err and "usable cycles, needs at least 20" in err
    assert main(["train", "--recordings", str(logs["B-raw"]), "--terrains", "2",
                 "-o", str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err
    assert "only gait B could be trained" in err and "--single-gait" in err
    assert main(["train", "--recordings", str(logs["B-raw"]), str(short), "--terrains", "2",
                 "-o", str(tmp_path / "c.json")]) == 2  # short has B cycles only, too


def test_one_gait_walked_is_refused_before_clustering_and_a_recording_given_twice(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--recordings", str(logs["B-raw"]), "--terrains", "2",
                 "-o", str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err
    # refused once the recordings are cut, before any gait is clustered
    assert "only gait B could be trained (" in err and "cycles; the recordings walk no " \
        "other gait)" in err and "clustered the" not in err and "clustering the" not in err
    other_spelling = f"{logs['B'].parent}/./{logs['B'].name}"  # (pathlib would drop the .)
    for twice, says in (([str(logs["B"]), str(logs["B"])], f"{logs['B']} is given twice"),
                        ([str(logs["B"]), str(logs["D"]), other_spelling],
                         f"{other_spelling} is given twice (as {logs['B']})")):
        assert main(["train", "--recordings", *twice, "-o", str(tmp_path / "t.json")]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1, err
    assert not (tmp_path / "t.json").exists()


def test_constant_signals_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    from backend.core.samples import Sample
    from backend.recording.writer import Recorder
    from pipeline.frames import FRAME_PERIOD_NS, SensorFrame
    from pipeline.gaits import wrap_angle

    path = tmp_path / "flat.mcap"
    with Recorder(path, metadata={}) as rec:
        for i in range(3000):  # legs turn at 1 Hz, every other signal is constant
            angle = wrap_angle(np.full(6, 2 * np.pi * i / 50.0))
            frame = SensorFrame(i * FRAME_PERIOD_NS, angle, np.ones(6), np.array([0, 0, 9.8]),
                                np.zeros(3), 12.0, 1.0)
            rec.record_sample(Sample(frame, None, "B"))
    assert main(["train", "--recordings", str(path), "--single-gait",
                 "-o", str(tmp_path / "f.json")]) == 2
    err = capsys.readouterr().err
    assert "gait B" in err and "constant signals" in err


def test_a_model_of_another_robot_profile_refuses_to_load(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.json"
    assert main(["train", "--recordings", str(logs["B-raw"]), str(logs["D-raw"]),
                 "--terrains", "2", "-o", str(out)]) == 0
    capsys.readouterr()
    assert store.load_bank(out, profile=robot_profile()).gaits == ["B", "D"]
    other = robot_profile({"joint_names": ["fl", "fr", "ml", "mr", "rl", "rr"]})
    with pytest.raises(ModelFileError, match="another robot profile: its joint names"):
        store.load_bank(out, profile=other)
    # A newer model file is refused clearly; an old one (no version key) still loads.
    doc = json.loads(out.read_text())
    doc["model_file_version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="model file version 99"):
        store.load_bank(tmp_path / "new.json")
    del doc["model_file_version"]
    (tmp_path / "old.json").write_text(json.dumps(doc))
    assert store.load_bank(tmp_path / "old.json").gaits == ["B", "D"]


def test_progress_is_a_line_every_10_percent_on_stderr_when_not_a_terminal(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # K chosen from the data: the K scan moves the bar within each gait.
    code, summary, err = _train(["--recordings", str(logs["B-raw"]), str(logs["D-raw"]),
                                 "-o", str(tmp_path / "p.json")], capsys)
    assert code == 0 and summary["gaits"]  # stdout is the JSON summary only
    lines = [ln for ln in err.splitlines() if ln.startswith("gaitwise: training")]
    percents = [int(ln.split()[2]) for ln in lines]
    assert percents == sorted(percents) and percents[-1] == 100, lines
    assert max(b - a for a, b in zip([0, *percents], percents, strict=False)) <= 20, lines
    assert any("clustering the B cycles" in ln for ln in lines)


def test_on_a_terminal_progress_is_a_rich_bar_on_stderr(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from backend.models import training

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    with training._progress(True) as report:
        assert not isinstance(report, training._LineProgress)
        report(0.5, "clustering the B cycles")
    out, err = capsys.readouterr()
    assert out == "" and "clustering the B cycles" in err and "gaitwise: training" not in err


def test_a_knn_model_replays_a_log_that_states_no_config_with_itself(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A robot's log states no pipeline config, so the default config's classifier
    ("linear") used to swap a kNN model for the simulated default-linear bank, with a note."""
    model = tmp_path / "knn.json"
    assert main(["train", "--recordings", str(logs["B-raw"]), "--single-gait", "--classifier",
                 "knn", "-o", str(model)]) == 0
    capsys.readouterr()
    assert main(["replay", str(logs["B-raw"]), "--model", str(model), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["classifier"] == "knn", out["config"]
    assert not any("used a bank trained with it" in n for n in out["notes"]), out["notes"]
    assert out["terrain_estimates"] > 0


def test_a_run_the_model_cannot_classify_says_why(
        logs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from backend.core.samples import Sample
    from backend.recording.synthetic import synthetic_samples
    from backend.recording.writer import Recorder
    from pipeline.frames import SensorFrame

    models = tmp_path / "models"
    model = models / store.MODEL_FILE
    assert main(["train", "--recordings", str(logs["B-raw"]), "--single-gait", "-o",
                 str(model)]) == 0
    capsys.readouterr()
    # Gait D walked, only B trained: its packets are dropped as no_classifier.
    assert main(["replay", str(logs["D-raw"]), "--model", str(model), "--json"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert any(n.startswith("the model has no classifier for gait D (it has B):") for n in
               notes), notes
    monkeypatch.setenv("GAITWISE_MODELS_DIR", str(models))
    assert main(["simulate", "--gait", "D", "--duration", "4", "-o", str(tmp_path / "s.mcap"),
                 "--json"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert any(n.startswith("the model has no classifier for gait D") for n in notes), notes
    # Legs that never turn (an IMU-only log) give a leg-cycle model no packet and no warning.
    still = tmp_path / "still.mcap"
    with Recorder(still, metadata={"course": "imported", "seed": 0}) as rec:
        for s in synthetic_samples(300):
            f = s.frame
            rec.record_sample(Sample(SensorFrame(f.t_ns, np.zeros(6), f.motor_current_a,
                                                 f.accel_mps2, f.gyro_radps, f.battery_v,
                                                 f.battery_a), None, "B"))
    assert main(["replay", str(still), "--model", str(model)]) == 0
    assert "note: no leg cycle was found: the reference leg's angle never changed" in \
        capsys.readouterr().out
    # A run shorter than one leg cycle is not blamed on the log (the legs did turn).
    assert main(["simulate", "--gait", "B", "--duration", "0.4", "-o",
                 str(tmp_path / "short.mcap"), "--json"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert any(n.startswith("no leg cycle was completed (the run is shorter than one leg "
                            "cycle") for n in notes), notes
    assert not any("never changed" in n for n in notes)
    assert main(["replay", str(tmp_path / "short.mcap"), "--model", str(model)]) == 0
    out = capsys.readouterr().out
    assert "note: no leg cycle was completed" in out and "never changed" not in out


def test_one_gait_too_short_for_its_terrains_gets_the_count_not_the_one_gait_refusal(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The early one-gait refusal uses the bank's own rule for enough packets: a gait with
    too few for --terrains K is told so, not that it 'could be trained'."""
    from pipeline.bank import packets_needed

    assert packets_needed(None) == 20 and packets_needed(8) == 24
    assert packets_needed(2, classifier="knn", k=30) == 32
    short = record_walk(tmp_path / "short.mcap", "B", seed=5, n_patches=2, truth=False)[0]
    assert main(["train", "--recordings", str(short), "--terrains", "40",
                 "-o", str(tmp_path / "a.json")]) == 2
    err = capsys.readouterr().err
    assert "usable cycles, needs at least 120 (for 40 terrains)" in err, err
    assert "only gait B could be trained" not in err


def test_a_label_to_the_end_of_a_log_names_its_last_frame_step() -> None:
    """0:180 names the whole of a 180 s log at 200 Hz, whose last frame is at 179.995 s
    (it was refused as outside "0:180.00 s"); a label past that says the log's end."""
    from types import SimpleNamespace

    from backend.models.learn import check_labels, parse_label

    t = np.arange(36_000) * 5_000_000
    run = SimpleNamespace(block=SimpleNamespace(t_ns=t), duration_s=float(t[-1]) / 1e9,
                          path=Path("fast.mcap"))
    check_labels([parse_label("0:180=all")], [run])  # type: ignore[list-item]
    with pytest.raises(ValueError, match=r"0:180.01 s is outside recording 1 \(fast.mcap, "
                       r"0:180 s\)"):
        check_labels([parse_label("0:180.01=all")], [run])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="names recording 2, but only 1 was given"):
        check_labels([parse_label("2/0:5=all")], [run])  # type: ignore[list-item]
