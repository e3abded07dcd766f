"""The gaitwise entry point: help works, bad commands exit 2 without a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from backend.cli import main


def test_help_lists_the_commands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    assert "gaitwise" in capsys.readouterr().out


def test_unknown_command_exits_2() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "backend.cli", "fly"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "invalid choice" in proc.stderr


@pytest.mark.parametrize(("argv", "says"), [
    (["serve", "--port", "-1"], "bad setting port: Input should be greater than or equal to 0"),
    (["serve", "--port", "99999"], "bad setting port"),
    (["simulate", "--course", "nowhere"], "unknown course 'nowhere'"),
    (["replay", "{text}"], "is not an MCAP file"),
    # Checked as the replay source reads it, before the server starts (no uvicorn traceback).
    (["serve", "--source", "replay", "--recording", "{text}", "--no-viser", "--no-rerun"],
     "is not an MCAP file"),
    (["serve", "--source", "replay", "--recording", "{tmp}/gone.mcap"], "not found"),
    (["import-ros2", "{tmp}/none.mcap", "-o", "{tmp}/x.mcap"],
     "ROS 2 bag {tmp}/none.mcap does not exist"),
    (["recover", "{text}", "{tmp}/o.mcap"], "is not an MCAP file"),
    (["report", "-o", "{text}/sub"], "Not a directory"),  # an output folder under a file
])
def test_bad_input_is_one_line_naming_the_problem_and_exit_2(
        argv: list[str], says: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n")
    assert main([a.format(tmp=tmp_path, text=text) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gaitwise: error: ") and says.format(tmp=tmp_path) in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_label_starting_with_a_dash_gets_the_labels_own_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # argparse alone would say "--label: expected one argument" for the spaced form.
    for argv in (["--label", "-5:20=sand"], ["--label=-5:20=sand"]):
        assert main(["train", "--recordings", str(tmp_path / "x.mcap"), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("gaitwise: error: --label '-5:20=sand': expected "), err
        assert err.count("\n") == 1
    # A value that is no label is left to argparse, as is the option given last.
    with pytest.raises(SystemExit):
        main(["train", "--recordings", str(tmp_path / "x.mcap"), "--label", "--terrains"])
    with pytest.raises(SystemExit):
        main(["train", "--recordings", str(tmp_path / "x.mcap"), "--label"])
    assert "expected one argument" in capsys.readouterr().err


def test_only_a_label_is_joined_to_its_option() -> None:
    from backend.cli import _join_dash_values

    assert _join_dash_values(["train", "--label", "-5:20=a", "--terrains", "3"]) == [
        "train", "--label=-5:20=a", "--terrains", "3"]
    # after "--" everything is positional; other commands have no such option
    assert _join_dash_values(["train", "--", "--label", "-a:b"]) == [
        "train", "--", "--label", "-a:b"]
    assert _join_dash_values(["recover", "--label", "-a:b.mcap"]) == [
        "recover", "--label", "-a:b.mcap"]


def test_a_bad_environment_setting_names_the_variable_value(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("GAITWISE_SEED", "x")
    assert main(["recordings"]) == 2
    err = capsys.readouterr().err
    assert "bad setting seed" in err and "(got 'x')" in err and err.count("\n") == 1


def test_serve_checks_a_replayed_recording_before_the_server_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from backend.recording.synthetic import write_run

    run = tmp_path / "run.mcap"
    write_run(run, n=100)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run.read_bytes()[: run.stat().st_size // 2])
    assert main(["serve", "--source", "replay", "--recording", str(cut), "--port", "0",
                 "--no-viser", "--no-rerun", "--no-record"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gaitwise: error: recording ") and "gaitwise recover" in err
    assert err.count("\n") == 1 and "Traceback" not in err
