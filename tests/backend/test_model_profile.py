"""serve / replay load the model with the source's robot profile and refuse a mismatch.

The live link's profile is its robot profile (joint names); a replay's is the recording's
metadata. A mismatched model is one line and exit 2, before any server starts. So is a
window model cut on a faster grid than the source's frames come at.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from runtime_doubles import unlabelled_bank

from backend.api.app import source_frame_rate, source_profile
from backend.cli import main
from backend.core.errors import ModelFileError
from backend.core.settings import Settings
from backend.models import store
from backend.models.training_sets import robot_profile
from backend.recording.synthetic import write_run
from pipeline.bank import ClassifierBank

OTHER_JOINTS = ["fl", "ml", "rl", "fr", "mr", "rr"]


IMU = ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]


def _bank(joints: list[str] | None = None, sensors: list[str] | None = None
          ) -> ClassifierBank:
    bank = unlabelled_bank()
    bank.trust = {}  # type: ignore[attr-defined]
    meta: dict[str, Any] = {"joint_names": joints} if joints else {}
    if sensors:
        meta["sensors"] = sensors
    bank.training = {"source": "recordings", "profile": robot_profile(meta)}  # type: ignore[attr-defined]
    return bank


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    out = {"run": tmp_path / "run.mcap", "other": tmp_path / "other.json",
           "ours": tmp_path / "ours.json", "profile": tmp_path / "robot.toml",
           "imu": tmp_path / "imu.json"}
    write_run(out["run"], n=100)
    store.save_bank(_bank(sensors=IMU), out["imu"])
    store.save_bank(_bank(OTHER_JOINTS), out["other"])
    store.save_bank(_bank(), out["ours"])
    out["profile"].write_text(f"[joints]\nnames = {OTHER_JOINTS!r}\n")
    return out


def _one_line(capsys: pytest.CaptureFixture[str], *says: str) -> None:
    err = capsys.readouterr().err
    assert err.startswith("gaitwise: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for s in says:
        assert s in err, err


def test_replay_refuses_a_model_of_another_robot_profile(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(files["run"]), "--model", str(files["other"]), "--json"]) == 2
    _one_line(capsys, "another robot profile", "joint names", "fl")


def test_serve_refuses_a_mismatched_model_before_the_server_starts(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    common = ["--port", "0", "--no-viser", "--no-rerun", "--no-record"]
    assert main(["serve", "--source", "replay", "--recording", str(files["run"]),
                 "--model", str(files["other"]), *common]) == 2
    _one_line(capsys, "another robot profile")
    # The live link: the robot profile names other joints than the model was trained on.
    assert main(["serve", "--source", "robot", "--robot-profile", str(files["profile"]),
                 "--model", str(files["ours"]), *common]) == 2
    _one_line(capsys, "another robot profile", "this robot's are ['fl'")
    assert main(["serve", "--model", str(files["run"].with_name("gone.json")), *common]) == 2
    _one_line(capsys, "does not exist")


def test_the_source_profile_picks_the_matching_model(files: dict[str, Path]) -> None:
    robot = Settings(source="robot", robot_profile=files["profile"], model=files["other"])
    profile = source_profile(robot)
    assert profile is not None and profile["joint_names"] == OTHER_JOINTS
    bank, path = store.console_model(robot, profile=profile)
    assert path == files["other"] and bank.gaits == ["B", "D"]
    replay = Settings(source="replay", recording=files["run"], model=files["ours"])
    assert store.console_model(replay, profile=source_profile(replay))[1] == files["ours"]
    with pytest.raises(ModelFileError, match="another robot profile"):
        store.console_model(replay.model_copy(update={"model": files["other"]}),
                            profile=source_profile(replay))


def test_a_live_recording_names_the_robots_joints() -> None:
    from types import SimpleNamespace

    from backend.api.routes.recordings import recording_metadata

    ctx = SimpleNamespace(settings=Settings(source="robot"),
                          runtime=SimpleNamespace(engine=None, source_name="robot:x",
                                                  profile=robot_profile(
                                                      {"joint_names": OTHER_JOINTS})),
                          services={})
    meta = recording_metadata(ctx)
    assert meta["joint_names"] == OTHER_JOINTS
    # ... so a model trained on that log fits the robot it came from.
    assert robot_profile(meta) == robot_profile({"joint_names": OTHER_JOINTS})


def test_a_recorded_replay_of_an_old_import_keeps_its_sensors_unknown() -> None:
    """The console's recording of a replay of a CSV import that did not name its sensors
    says so (not all 13, and no crash writing it)."""
    from types import SimpleNamespace

    from backend.api.routes.recordings import recording_metadata

    ctx = SimpleNamespace(settings=Settings(source="replay"),
                          runtime=SimpleNamespace(engine=None, source_name="replay:old.mcap",
                                                  profile=robot_profile({"source": "csv"})),
                          services={})
    meta = recording_metadata(ctx)
    assert meta["sensors"] is None and "sensors" not in robot_profile(meta)


def test_the_simulator_refuses_a_model_of_an_imu_only_robot(
        files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    # The simulator logs legs and currents, which a model of an IMU-only log never saw.
    assert source_profile(Settings(source="sim")) == robot_profile()
    common = ["--port", "0", "--no-viser", "--no-rerun", "--no-record"]
    assert main(["serve", "--model", str(files["imu"]), *common]) == 2
    # the advice is the simulator's: another robot's logs would not help
    _one_line(capsys, "another robot profile: its sensors are ['accel_x'", "'current_0'",
              "the simulator is the hexapod: give --model a model trained on it")
    models = tmp_path / "models"
    models.mkdir()
    (models / store.MODEL_FILE).write_bytes(files["imu"].read_bytes())
    monkeypatch.setenv("GAITWISE_MODELS_DIR", str(models))
    assert main(["simulate", "--adaptive", "--duration", "2", "-o",
                 str(tmp_path / "s.mcap")]) == 2
    _one_line(capsys, "--adaptive needs a model for the simulator: model file",
              "another robot profile: its sensors are ['accel_x'", "give --model a model")
    # The default model on a fixed-gait run: the run goes on, without the pipeline, and
    # says why.
    assert main(["simulate", "--gait", "B", "--duration", "2", "-o", str(tmp_path / "s1.mcap"),
                 "--json"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert any(n.startswith("no pipeline events recorded: model file") and
               "another robot profile" in n for n in notes), notes
    # simulate --model: that file, refused whether adaptive or not (it was asked for), and
    # never silently dropped by --no-pipeline
    for extra in (["--adaptive"], ["--gait", "B"]):
        assert main(["simulate", *extra, "--duration", "2", "--model", str(files["imu"]),
                     "-o", str(tmp_path / "s2.mcap")]) == 2
        _one_line(capsys, f"model file {files['imu']} was trained on another robot profile")
    assert main(["simulate", "--no-pipeline", "--duration", "2", "--model", str(files["imu"]),
                 "-o", str(tmp_path / "s3.mcap")]) == 2
    _one_line(capsys, "a model (--model or GAITWISE_MODEL) needs the pipeline")


def test_a_csv_import_that_does_not_name_its_sensors_is_checked_on_joints_only() -> None:
    """An import made before imports named their sensors: not known, so neither refused nor
    taken for all 13; recordings that name them must still agree among themselves."""
    from backend.models.training_sets import common_profile, profiles_agree

    old = robot_profile({"source": "csv"})
    assert "sensors" not in old and old["joint_names"] == robot_profile()["joint_names"]
    assert robot_profile({"source": "replay:x.mcap", "sensors": None}) == old
    # a list is what the log has, even none of the 13 (a map of the battery only)
    assert robot_profile({"source": "csv", "sensors": []})["sensors"] == []
    assert robot_profile({"source": "sim", "sensors": ["nonsense"]})["sensors"] == []
    imu, full = robot_profile({"source": "csv", "sensors": IMU}), robot_profile()
    assert profiles_agree(imu, old) is None and profiles_agree(old, full) is None
    assert profiles_agree(imu, full) == "sensors"
    assert profiles_agree(robot_profile({"joint_names": OTHER_JOINTS}), old) == "joint names"
    assert common_profile([old, imu]) == imu and common_profile([imu, old]) == imu
    store.check_profile(_bank(sensors=IMU), old)  # no refusal
    with pytest.raises(ModelFileError, match="its sensors are"):
        store.check_profile(_bank(sensors=IMU), full)


def test_replay_without_a_model_refuses_another_robot_before_training_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    # No chosen model and no cached one: the default would be the simulated training set's,
    # trained first (~10 s) only to be refused. An IMU-only recording is refused at once.
    from backend.sources.csv_import import import_csv

    csv = tmp_path / "imu.csv"
    csv.write_text("".join(f"{20 * i},0,0,9.8,0,0,0.1\n" for i in range(200)))
    run = tmp_path / "imu.mcap"
    import_csv(csv, run, "t=0:ms,accel_x=1,accel_y=2,accel_z=3,gyro_x=4,gyro_y=5,gyro_z=6")
    models = tmp_path / "models"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("GAITWISE_MODEL", raising=False)
    trained: list[int] = []
    monkeypatch.setattr(store, "default_model", lambda *a, **k: trained.append(1))
    assert main(["replay", str(run), "--models-dir", str(models), "--json"]) == 2
    _one_line(capsys, "(the simulated training set's) was trained on another robot profile",
              f"this robot's are {IMU}")
    assert not trained


def _window_bank(rate_hz: float | None, logs_hz: float | None = None) -> ClassifierBank:
    """A window model on a ``rate_hz`` grid (None: saved before the grid was stored),
    trained on logs whose slowest ran at ``logs_hz`` (None: saved before that was)."""
    bank = _bank()
    bank.training.update({"packets": "window", "window_s": 1.0})  # type: ignore[attr-defined]
    if rate_hz is not None:
        bank.training["window_rate_hz"] = rate_hz  # type: ignore[attr-defined]
    if logs_hz is not None:
        bank.training["log_rate_hz"] = logs_hz  # type: ignore[attr-defined]
    return bank


def test_a_window_model_cut_on_a_faster_grid_than_the_sources_frames_is_refused(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A model of a 200 Hz IMU's windows on 50 Hz frames (the live link, the simulator, a
    50 Hz recording) would read every window smoother than any it learnt: refused before
    the server starts, with the rate it would need."""
    fast = tmp_path / "fast.json"
    store.save_bank(_window_bank(200.0), fast)
    common = ["--port", "0", "--no-viser", "--no-rerun", "--no-record"]
    assert main(["serve", "--source", "replay", "--recording", str(files["run"]),
                 "--model", str(fast), *common]) == 2
    _one_line(capsys, "learnt its windows from frames at 200 Hz (on a 200 Hz grid)",
              "the recording run.mcap gives frames at 50 Hz", "--window-rate 50`")
    assert main(["serve", "--source", "robot", "--model", str(fast), *common]) == 2
    _one_line(capsys, "the live link (its frames are on a 50 Hz grid: the robot profile's "
              "link.grid_hz", "gives frames at 50 Hz")
    # The robot's profile puts the link on the model's grid: the model loads there.
    profile = tmp_path / "fast-imu.toml"
    profile.write_text("[link]\ngrid_hz = 200.0\n", encoding="utf-8")
    robot = Settings(source="robot", robot_profile=profile, model=fast)
    assert source_frame_rate(robot)[0] == 200.0
    assert store.console_model(robot, frames=source_frame_rate(robot))[1] == fast
    assert main(["replay", str(files["run"]), "--model", str(fast), "--json"]) == 2
    _one_line(capsys, "200 Hz grid", "--window-rate 50")
    sim = Settings(model=fast)
    with pytest.raises(ModelFileError, match=r"the simulator \(its frames"):
        store.console_model(sim, frames=store.SIMULATOR_FRAMES)


def test_a_window_model_on_its_own_grid_or_a_slower_one_and_cycle_models_load(
        files: dict[str, Path], tmp_path: Path) -> None:
    replay = Settings(source="replay", recording=files["run"])
    rate, name = source_frame_rate(replay)
    assert rate == pytest.approx(50.0) and name == "the recording run.mcap"
    for bank, frames in ((_window_bank(50.0), 50.0), (_window_bank(None), 50.0),  # old: 50
                         (_window_bank(200.0), 200.0), (_window_bank(200.0), 181.0),
                         (_window_bank(200.0), float("nan")),  # too short to tell
                         (_window_bank(200.0), None), (_bank(), 10.0),  # legs: any rate
                         # a 30 Hz log trained on the 50 Hz grid replays on it alike
                         (_window_bank(50.0, 30.0), 30.0),
                         (_window_bank(50.0), 10.0), (_window_bank(None), 10.0),  # not known
                         (_window_bank(50.0, 200.0), 50.0)):  # --window-rate 50 on 200 Hz
        path = tmp_path / "m.json"
        store.save_bank(bank, path)
        store.console_model(Settings(model=path), frames=(frames, "this source"))
    store.save_bank(_window_bank(200.0), path)
    with pytest.raises(ModelFileError, match="gives frames at 179 Hz"):
        store.console_model(Settings(model=path), frames=(179.0, "this source"))
    store.save_bank(_window_bank(50.0, 30.0), path)  # its 30 Hz logs, on 20 Hz frames
    with pytest.raises(ModelFileError, match=r"from frames at 30 Hz \(on a 50 Hz grid\)"):
        store.console_model(Settings(model=path), frames=(20.0, "this source"))


def test_a_recordings_frame_rate_is_read_from_its_first_frames(tmp_path: Path) -> None:
    from backend.recording.reader import Recording

    path = tmp_path / "short.mcap"
    write_run(path, n=1)
    assert Recording.open(path).frame_rate_hz() != Recording.open(path).frame_rate_hz()  # NaN
    write_run(path, n=30)
    assert Recording.open(path).frame_rate_hz() == pytest.approx(50.0)


def test_a_stretch_of_a_slower_recording_is_not_taught_to_a_window_model(
        files: dict[str, Path]) -> None:
    """Naming a stretch ("this was gravel") of a 50 Hz recording under a model of 200 Hz
    logs would teach it the smoothness: refused, as a replay of it is."""
    from backend.models.stretch import read_stretch

    with pytest.raises(ModelFileError, match="the recording run.mcap gives frames at 50 Hz"):
        read_stretch(_window_bank(200.0, 200.0), files["run"], 0.0, 1.0, "gravel")
    with pytest.raises(ModelFileError, match="saved before gaitwise stored its logs' rate"):
        read_stretch(_window_bank(200.0), files["run"], 0.0, 1.0, "gravel")
