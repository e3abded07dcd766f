"""A replay of NaN/Inf values, unknown gaits or times going backwards says how many frames
could not be used and why: in the CLI's text and --json, the source's notes and info, and a
warning event at start; a frame going back in time is dropped, never re-sorted."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/backend: runtime_doubles

from runtime_doubles import FakeEngine, ListSink  # noqa: E402
from runtime_doubles import wait as wait_for  # noqa: E402

from backend.cli import main  # noqa: E402
from backend.core.samples import Sample  # noqa: E402
from backend.core.schemas import sensors_msg  # noqa: E402
from backend.core.settings import Settings  # noqa: E402
from backend.live.runtime import Runtime  # noqa: E402
from backend.models import store  # noqa: E402
from backend.recording import Recording  # noqa: E402
from backend.recording.synthetic import synthetic_samples  # noqa: E402
from backend.recording.writer import Recorder  # noqa: E402
from backend.sources.replay import ReplaySource  # noqa: E402

N = 100


def write_bad_run(path: Path) -> Path:
    """N frames: every 10th with a NaN (10), frames 50..54 walked with gait 'Z' (5), and
    frames 80..82 stamped 1 s back (3, written in that order)."""
    out = []
    for i, s in enumerate(synthetic_samples(N)):
        f, g = s.frame, s.gait
        if i % 10 == 0:
            f = dataclasses.replace(f, accel_mps2=np.array([np.nan, 0.0, 0.0]))
        if 50 <= i < 55:
            g = "Z"
        if 80 <= i < 83:
            f = dataclasses.replace(f, t_ns=f.t_ns - 1_000_000_000)
        out.append(Sample(f, None, g))
    with Recorder(path, metadata={"course": "beach", "seed": 0}) as rec:
        for k, s in enumerate(out):  # log times in order: only the frames' own stamps go back
            rec.write("/robot/sensors", sensors_msg(s.frame, s.gait),
                      log_time_ns=k * 20_000_000)
    return path


# Frame 80 (a NaN frame) is one of the three dropped, frame 50 both NaN and 'Z': 3 + 9 + 5 - 1.
UNUSABLE = 16


def test_the_track_drops_frames_going_back_in_time_and_counts_the_rest(tmp_path: Path) -> None:
    track = Recording.open(write_bad_run(tmp_path / "bad.mcap")).sensors()
    assert len(track) == N - 3 and np.all(np.diff(track.block.t_ns) > 0)
    assert track.problems == {"time_backwards": 3, "non_finite": 9, "unknown_gait": 5}
    assert track.unusable == UNUSABLE and track.file_frames == N
    note = track.problems_note()
    assert note is not None and note.startswith(f"{UNUSABLE} of {N} recorded frames")
    assert "3 dropped: timestamp not after an earlier frame's" in note
    assert "9 skipped by the pipeline: a NaN or Inf" in note and "'Z'; known: A, B" in note


def test_the_replay_source_notes_it_and_the_runtime_warns_at_start(tmp_path: Path) -> None:
    source = ReplaySource(write_bad_run(tmp_path / "bad.mcap"), speed=None)
    assert source.info()["unusable_frames"] == UNUSABLE
    assert source.info()["frame_problems"]["time_backwards"] == 3
    assert sum(1 for _ in source) == N - 3
    source = ReplaySource(tmp_path / "bad.mcap", speed=None)
    sink = ListSink()
    settings = Settings(viser=False, rerun=False, record=False)
    rt = Runtime(settings, source, engine=FakeEngine(), token="t", source_name="replay",
                 sinks=(sink,))
    with rt:
        wait_for(lambda: any(m.kind == "source_note" for m in sink.of("/operator/event")))
    notes = [m for m in sink.of("/operator/event") if m.kind == "source_note"]
    assert notes[0].severity == "warning" and f"{UNUSABLE} of {N} recorded" in notes[0].message


class _Bank:
    terrains = ("concrete", "grass", "dry_sand", "wet_sand")

    def classify(self, packet: Any) -> tuple[tuple[float, ...], dict[str, float], str]:
        return (0.0,), {t: 0.25 for t in self.terrains}, "concrete"


def test_the_replay_cli_says_how_many_frames_and_why(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(store, "default_model", lambda settings, **_: _Bank())
    path = write_bad_run(tmp_path / "bad.mcap")
    assert main(["replay", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["recorded_frames"] == N and doc["frames"] == N - 3
    assert doc["unusable_frames"] == UNUSABLE
    assert doc["frame_problems"] == {"time_backwards": 3, "non_finite": 9, "unknown_gait": 5}
    assert any(n.startswith(f"{UNUSABLE} of {N} recorded frames") for n in doc["notes"])
    assert main(["replay", str(path)]) == 0
    text = capsys.readouterr().out
    assert f"note: {UNUSABLE} of {N} recorded frames cannot be used" in text


def test_a_clean_run_has_no_such_note(tmp_path: Path) -> None:
    path = tmp_path / "ok.mcap"
    with Recorder(path, metadata={"course": "beach"}) as rec:
        for s in synthetic_samples(50):
            rec.record_sample(s)
    track = Recording.open(path).sensors()
    assert track.problems == {} and track.unusable == 0 and track.problems_note() is None
    assert not any("recorded frames" in n for n in ReplaySource(path).notes)
