"""``gaitwise train --packets window``: a robot without a leg phase trains on time windows,
the model says so, and whatever runs it (engine, replay) cuts packets the same way or refuses.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from learn_helpers import record_walk  # noqa: E402

from backend.cli import main  # noqa: E402
from backend.core.errors import ModelFileError  # noqa: E402
from backend.models import store  # noqa: E402
from backend.models.engines import engine_factory, engine_for  # noqa: E402
from backend.recording.reader import Recording  # noqa: E402
from pipeline.config import PipelineConfig  # noqa: E402
from pipeline.packets import SENSOR_NAMES  # noqa: E402
from pipeline.windows import WINDOW_STATS  # noqa: E402

IMU = ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("wlogs")
    out: dict[str, Path] = {}
    for gait, seed in (("B", 1), ("D", 2)):
        out[gait] = record_walk(d / f"{gait}.mcap", gait, seed=seed, n_patches=6,
                                truth=False)[0]
    # An IMU-only log, as `gaitwise import-csv --columns dogsurf` writes one: its metadata
    # names the sensors it has (the legs and currents of the walk are then never read).
    out["imu"] = record_walk(d / "imu.mcap", "B", seed=4, n_patches=6, truth=False,
                             metadata={"sensors": IMU})[0]
    # A recording that states the pipeline it was made with (leg cycles), like serve's.
    out["cycle-run"] = record_walk(d / "cycle-run.mcap", "B", seed=3, n_patches=2, truth=False,
                                   metadata={"config": PipelineConfig().to_dict()})[0]
    return out


@pytest.fixture(scope="module")
def window_model(logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wmodel") / "w.json"
    assert main(["train", "--recordings", str(logs["B"]), str(logs["D"]), "--packets",
                 "window", "--window-s", "0.5", "--terrains", "2", "-o", str(out),
                 "--json"]) == 0
    return out


def test_train_on_windows_stores_the_packet_kind_and_the_engine_cuts_windows(
        window_model: Path, logs: dict[str, Path]) -> None:
    bank = store.load_bank(window_model)
    assert store.model_packets(bank) == ("window", 0.5)
    assert bank.gaits == ["B", "D"]
    # Window packets: 13 sensors x 3 statistics, not 13 x 30 samples over phase.
    assert bank.model("B").matrix.shape[0] == 13 * len(WINDOW_STATS)
    engine = engine_for(bank)
    assert (engine.config.packets, engine.config.window_s) == ("window", 0.5)
    # the simulator logs at 50 Hz: the grid its windows were cut on, stored and used
    assert bank.training["window_rate_hz"] == 50.0 and engine.config.window_rate_hz == 50.0
    track = Recording.open(logs["B"]).sensors()
    events = engine.step_block(track.block, track.gaits)
    classified = [e for e in events if type(e).__name__ == "PacketClassified"]
    assert len(classified) > 10  # one per 0.5 s, none refused for its size


def test_windows_keep_four_largest_axes_unless_told(
        window_model: Path, logs: dict[str, Path], tmp_path: Path) -> None:
    # The defaults the real switching sequences are measured with (experiments.real).
    bank = store.load_bank(window_model)
    assert bank.training["n_components"] == 4 and bank.training["axes"] == "variance"
    assert bank.model("B").matrix.shape[1] == 4
    out = tmp_path / "v.json"
    assert main(["train", "--recordings", str(logs["B"]), str(logs["D"]), "--packets",
                 "window", "--window-s", "0.5", "--terrains", "2", "--axes", "persistence",
                 "--components", "3", "-o", str(out), "--json"]) == 0
    told = store.load_bank(out)
    assert told.training["axes"] == "persistence" and told.model("D").matrix.shape[1] == 3


def test_window_options_are_checked_with_the_flags_names(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = ["--recordings", str(logs["B"]), str(logs["D"]), "-o", str(tmp_path / "x.json")]
    for extra, says in ((["--window-s", "0.5"], "--window-s needs --packets window"),
                        (["--packets", "window", "--window-s", "0"], "(0, 60]"),
                        (["--packets", "window", "--window-s", "nan"], "(0, 60]"),
                        (["--packets", "window", "--window-s", "61"], "got 61"),
                        (["--window-rate", "100"], "--window-rate needs --packets window"),
                        (["--packets", "window", "--window-rate", "0"], "(0, 1000] Hz"),
                        (["--packets", "window", "--window-rate", "nan"], "(0, 1000] Hz"),
                        # 50 Hz frames: 3 samples need 0.06 s, refused before any cutting
                        (["--packets", "window", "--window-s", "0.03"],
                         "--window-s 0.03 s holds fewer than 3 samples of B.mcap (one every "
                         "0.02 s): give --window-s of at least 0.06 s")):
        assert main(["train", *rec, *extra]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1 and "Traceback" not in err, err
    # Only the flags given are named.
    assert main(["train", "--packets", "window", "-o", str(tmp_path / "y.json")]) == 2
    assert "error: --packets needs --recordings" in capsys.readouterr().err
    assert main(["train", "--axes", "persistence", "--terrains", "3",
                 "-o", str(tmp_path / "y.json")]) == 2
    assert "error: --terrains and --axes need --recordings" in capsys.readouterr().err
    # --components beyond one packet's values is refused before any reading.
    for extra, says in ((["--packets", "window", "--components", "40"],
                         "--components must be at most 39, the values of one window packet, "
                         "got 40"),
                        (["--components", "391"],
                         "--components must be at most 390, the values of one leg-cycle "
                         "packet, got 391")):
        assert main(["train", "--recordings", "nowhere.mcap", *extra]) == 2
        assert says in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_help_names_the_window_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--packets {cycle,window}" in text and "--window-s S" in text
    assert "--axes {variance,persistence}" in text


def test_replay_refuses_a_model_of_another_packet_kind(
        window_model: Path, logs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    bank = store.load_bank(window_model)
    meta = Recording.open(logs["cycle-run"], topics=set()).metadata
    with pytest.raises(ModelFileError, match="trained on 0.5 s window packets, but the "
                       "recording was made with leg-cycle packets"):
        store.check_recording(bank, meta)
    assert main(["replay", str(logs["cycle-run"]), "--model", str(window_model),
                 "--json"]) == 2
    err = capsys.readouterr().err
    assert "0.5 s window packets" in err and "leg-cycle packets" in err, err
    # A what-if configuration asking the model for packets it cannot read is refused too.
    with pytest.raises(ModelFileError, match="the configuration asks for leg-cycle"):
        engine_factory(bank)(PipelineConfig(), "B")


def test_replay_of_a_log_that_states_no_pipeline_uses_the_models_packets(
        window_model: Path, logs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(logs["B"]), "--model", str(window_model), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["packets"] == "window" and out["config"]["window_s"] == 0.5
    assert out["terrain_estimates"] > 10 and not out["pipeline_warnings"], out


def test_a_model_of_an_imu_only_log_refuses_a_recording_with_legs_and_currents(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "imu.json"
    assert main(["train", "--recordings", str(logs["imu"]), "--packets", "window",
                 "--window-s", "0.5", "--terrains", "2", "--single-gait", "-o", str(out),
                 "--json"]) == 0
    capsys.readouterr()
    bank = store.load_bank(out)
    assert bank.training["profile"]["sensors"] == IMU  # what the log had, not all 13
    assert main(["replay", str(logs["B"]), "--model", str(out), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"another robot profile: its sensors are {IMU}" in err and "'current_0'" in err
    # ... and its own kind of log replays.
    assert main(["replay", str(logs["imu"]), "--model", str(out), "--json"]) == 0
    capsys.readouterr()
    # A model file saved before the sensors were recorded (version 2 listed all 13 for any
    # log) is checked on joint names only, and still loads for an IMU-only log.
    doc = json.loads(out.read_text())
    doc["model_file_version"] = 2
    doc["training"]["profile"]["sensors"] = list(SENSOR_NAMES)
    (tmp_path / "v2.json").write_text(json.dumps(doc))
    imu_meta = Recording.open(logs["imu"], topics=set()).metadata
    old = store.load_bank(tmp_path / "v2.json")
    store.check_recording(old, imu_meta)
    assert "sensors" not in old.training["profile"]
    # The simulated model (no profile: the simulator's 13) refuses the IMU-only log.
    bank.training.pop("profile")
    with pytest.raises(ModelFileError, match="its sensors are .*'current_5'.*this robot's "
                       "are \\['accel_x'"):
        store.check_recording(bank, imu_meta)


def test_window_packets_are_called_windows_in_the_reasons(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A gait with too few packets says how many *windows* it had, not cycles."""
    assert main(["train", "--recordings", str(logs["cycle-run"]), "--packets", "window",
                 "--window-s", "5", "--single-gait", "-o", str(tmp_path / "w.json")]) == 2
    err = capsys.readouterr().err
    assert "gait B:" in err and "usable windows, needs at least 20" in err, err
    assert "cycles" not in err.splitlines()[-1]


def test_an_old_import_trains_beside_one_that_names_its_sensors(
        logs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A CSV import that does not say its sensors (made before imports did) trains with one
    that does, and the model keeps the sensors that are known; but it does not bridge two
    recordings whose sensors differ."""
    old = record_walk(tmp_path / "old.mcap", "D", seed=6, n_patches=6, truth=False,
                      metadata={"source": "csv"})[0]
    out = tmp_path / "m.json"
    assert main(["train", "--recordings", str(old), str(logs["imu"]), "--packets", "window",
                 "--terrains", "2", "-o", str(out)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert store.load_bank(out).training["profile"]["sensors"] == IMU  # type: ignore[attr-defined]
    assert main(["train", "--recordings", str(logs["imu"]), str(old), str(logs["B"]),
                 "--packets", "window", "-o", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "different robot profiles (sensors differ)" in err and "not recorded" in err, err


def test_the_shortest_window_said_is_itself_accepted() -> None:
    """The message rounds the shortest --window-s up, never down (3 x 3 ms: 0.009 s)."""
    import re
    from types import SimpleNamespace

    import numpy as np

    from backend.models.training import _check_window_holds_samples

    for dt_ns in (3_000_000, 4_111_000, 20_000_000, 33_333_333):
        run = SimpleNamespace(block=SimpleNamespace(t_ns=np.arange(100) * dt_ns),
                              path=Path("x.mcap"))
        with pytest.raises(ValueError, match="holds fewer than 3 samples") as info:
            _check_window_holds_samples(2.5 * dt_ns / 1e9, [run])  # type: ignore[list-item]
        least = float(re.search(r"at least ([0-9.e-]+) s", str(info.value)).group(1))  # type: ignore[union-attr]
        _check_window_holds_samples(least, [run])  # type: ignore[list-item]
        assert least <= 1.01 * 3 * dt_ns / 1e9


def test_a_log_slower_than_the_gap_limit_is_refused_with_the_rate_it_needs() -> None:
    """Every 0.25 s step of a 4 Hz log is a data gap (over 0.2 s): no window could be used
    whatever its length, so it is refused before the cut, naming the rate needed (it said
    "give --window-s of at least ..." and then found no usable windows at that length)."""
    from types import SimpleNamespace

    import numpy as np

    from backend.models.training import _check_window_holds_samples

    run = SimpleNamespace(block=SimpleNamespace(t_ns=np.arange(100) * 250_000_000),
                          path=Path("slow4.mcap"))
    for window_s in (1.0, 15.0):
        with pytest.raises(ValueError, match=r"slow4.mcap has a frame every 0.25 s, further "
                           r"apart than the 0.2 s .* need a log of at least 5 Hz"):
            _check_window_holds_samples(window_s, [run])  # type: ignore[list-item]


def test_a_fast_log_picks_its_own_grid_and_a_config_on_another_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 200 Hz IMU log trains on a 200 Hz grid (the model stores it, its engine uses it);
    --window-rate says otherwise; a replay configuration on another grid (a recording's,
    made before the rate was stored, says 50 Hz) runs on the model's."""
    import numpy as np

    rng = np.random.default_rng(0)
    t = np.arange(0, 60, 0.005)
    chatter = np.where((t // 10) % 2 == 1, 0.6, 0.0)  # 10 s stretches, two kinds of ground
    az = 9.81 + np.sin(2 * np.pi * 1.8 * t) + chatter * np.sin(2 * np.pi * 65 * t)
    rows = np.column_stack([t, 0.05 * rng.standard_normal(t.size), az,
                            0.1 * rng.standard_normal(t.size)])
    csv = tmp_path / "fast.csv"
    np.savetxt(csv, rows, delimiter=",", fmt="%.6f")
    rec = tmp_path / "fast.mcap"
    assert main(["import-csv", str(csv), "--columns", "t=0:s,accel_x=1,accel_z=2,gyro_z=3",
                 "-o", str(rec)]) == 0
    capsys.readouterr()
    out = tmp_path / "fast.json"
    assert main(["train", "--recordings", str(rec), "--packets", "window", "--single-gait",
                 "--terrains", "2", "-o", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["window_rate_hz"] == 200.0
    bank = store.load_bank(out)
    assert bank.training["window_rate_hz"] == 200.0
    assert bank.training["log_rate_hz"] == pytest.approx(200.0)  # what sources are checked by
    assert engine_for(bank).config.window_rate_hz == 200.0
    what_if = engine_factory(bank)(PipelineConfig(packets="window", window_s=1.0), "A")
    assert what_if.config.window_rate_hz == 200.0
    track = Recording.open(rec).sensors()
    ours = [e.features for e in what_if.step_block(track.block, track.gaits)
            if type(e).__name__ == "PacketClassified"]
    theirs = [e.features for e in engine_for(bank).step_block(track.block, track.gaits)
              if type(e).__name__ == "PacketClassified"]
    assert ours and ours == theirs  # the same windows, the same features
    # the same log at 50 Hz reads smoother than the 200 Hz grid the model learnt: said once
    import dataclasses

    b = track.block
    slow = dataclasses.replace(b, **{f.name: getattr(b, f.name)[::4]
                                     for f in dataclasses.fields(b)})
    warned = [e for e in engine_for(bank).step_block(slow, track.gaits[::4])
              if type(e).__name__ == "PipelineWarning"]
    assert [w.code for w in warned] == ["log_slower_than_grid"]  # type: ignore[attr-defined]
    assert "holds 50 frames, fewer than the model's 200 Hz grid has points (200;" in \
        warned[0].message  # type: ignore[attr-defined]
    assert not [e for e in engine_for(bank).step_block(track.block, track.gaits)
                if type(e).__name__ == "PipelineWarning"]
    # a console stretch to the log's end (its last frame at 59.995 s) is inside it
    from backend.models.stretch import read_stretch

    assert read_stretch(bank, rec, 40.0, 60.0, "chatter").packets
    with pytest.raises(ValueError, match=r"40..60.01 s is outside fast.mcap \(0..60 s"):
        read_stretch(bank, rec, 40.0, 60.01, "chatter")
    told = tmp_path / "told.json"
    assert main(["train", "--recordings", str(rec), "--packets", "window", "--single-gait",
                 "--terrains", "2", "--window-rate", "50", "-o", str(told), "--json"]) == 0
    assert store.load_bank(told).training["window_rate_hz"] == 50.0


def test_an_old_import_replays_and_compares_with_a_note(
        window_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A CSV import that does not name its sensors replays with --compare (it crashed on
    the pricing note), and the note says its sensors are not recorded."""
    old = record_walk(tmp_path / "old.mcap", "B", seed=7, n_patches=2, truth=False,
                      metadata={"source": "csv"})[0]
    assert main(["replay", str(old), "--model", str(window_model), "--compare",
                 "--json"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert any("priced with the hexapod simulator's calibration" in n
               and "its sensors are not recorded" in n for n in notes), notes
