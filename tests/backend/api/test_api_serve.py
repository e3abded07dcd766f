"""``gaitwise serve`` as a user runs it: prints the URL with the token, stops on Ctrl-C and
leaves a finished recording."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from backend.cli import main

ROOT = Path(__file__).resolve().parents[3]


def test_serve_help_lists_every_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    out = capsys.readouterr().out
    for flag in ("--host", "--port", "--viser-port", "--rerun-port", "--source", "--recording",
                 "--course", "--seed", "--token", "--recordings-dir", "--no-viser",
                 "--no-rerun", "GAITWISE_TOKEN"):
        assert flag in out, flag


def test_serve_replay_without_recording_is_a_clear_error(capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    assert main(["serve", "--source", "replay", "--no-viser", "--no-rerun"]) == 2
    assert "--recording" in capsys.readouterr().err


@pytest.mark.slow
def test_serve_prints_url_with_token_and_ctrl_c_finishes_the_recording(tmp_path: Path) -> None:
    from backend.recording.catalogue import list_recordings

    env = {**os.environ, "GAITWISE_TOKEN": "from-env", "GAITWISE_RECORDINGS_DIR": str(tmp_path),
           "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "serve", "--port", "0", "--no-viser",
         "--no-rerun"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        url = None
        deadline = time.monotonic() + 60
        assert proc.stdout is not None
        while time.monotonic() < deadline and url is None:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            m = re.search(r"(http://127\.0\.0\.1:\d+)/\?token=(\S+)", line)
            if m:
                url, token = m.group(1), m.group(2)
        assert url is not None, proc.stderr.read() if proc.stderr else ""
        assert token == "from-env"
        with urllib.request.urlopen(f"{url}/api/v1/state", timeout=5) as r:
            assert json.loads(r.read())["source"] == "sim:beach"
        # Until the run has frames to record (by count, not by a fixed sleep: a loaded
        # machine may take longer than a second to get going).
        frames = 0
        while frames <= 20 and time.monotonic() < deadline:
            time.sleep(0.05)
            with urllib.request.urlopen(f"{url}/api/v1/state", timeout=5) as r:
                frames = json.loads(r.read())["frames"]
        assert frames > 20
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "recording finished" in out
    (row,) = list_recordings(tmp_path)
    assert row.status == "ok" and row.channels["/robot/sensors"] > 10


def test_flags_override_gaitwise_env_which_override_defaults(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from backend.cli import build_parser
    from backend.commands.serve import console_url, settings_from_args

    monkeypatch.setenv("GAITWISE_PORT", "1234")
    monkeypatch.setenv("GAITWISE_TOKEN", "env-token")
    monkeypatch.setenv("GAITWISE_COURSE", "patchwork")
    s = settings_from_args(build_parser().parse_args(
        ["serve", "--port", "99", "--no-viser", "--seed", "3"]))
    assert (s.port, s.token, s.course, s.seed, s.viser, s.rerun, s.host) == (
        99, "env-token", "patchwork", 3, False, True, "127.0.0.1")
    assert console_url("127.0.0.1", 8000, "t") == "http://127.0.0.1:8000/?token=t"
    with pytest.raises(ValueError, match="port"):
        settings_from_args(build_parser().parse_args(["serve", "--port", "70000"]))
