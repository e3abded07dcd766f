"""The catalogue lists runs from summaries only; bad files are rows, not crashes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from backend.cli import main
from backend.recording import describe, list_recordings
from backend.recording.synthetic import write_run


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    d = tmp_path / "recordings"
    d.mkdir()
    write_run(d / "20260101T000000Z-beach-0-aaaaaaaa.mcap", n=500)
    good = (d / "20260101T000000Z-beach-0-aaaaaaaa.mcap").read_bytes()
    (d / "20260102T000000Z-beach-1-bbbbbbbb.mcap").write_bytes(good[: len(good) // 2])
    (d / "20260103T000000Z-junk.mcap").write_text("definitely not mcap")
    (d / "20260104T000000Z-empty.mcap").write_bytes(b"")
    (d / "sample").mkdir()
    write_run(d / "sample" / "beach-sample.mcap", n=100, seed=7)
    (d / "notes.txt").write_text("ignored")
    return d


def test_lists_every_file_with_status_and_contents(folder: Path) -> None:
    rows = {r.name: r for r in list_recordings(folder)}
    assert len(rows) == 5
    ok = rows["20260101T000000Z-beach-0-aaaaaaaa.mcap"]
    assert ok.status == "ok" and ok.problem is None
    assert ok.course == "beach" and ok.seed == 0 and ok.leg_type == "rhex"
    assert ok.duration_s == pytest.approx(499 * 0.02)
    assert ok.terrains == ["concrete", "wet_sand"] and ok.gaits == ["A", "D"]
    assert ok.gait_switches == 1 and ok.operator_commands == 1
    assert ok.channels["/robot/sensors"] == 500 and ok.messages == sum(ok.channels.values())
    assert ok.size_bytes == (folder / ok.name).stat().st_size and ok.started_utc
    cut = rows["20260102T000000Z-beach-1-bbbbbbbb.mcap"]
    assert cut.status == "unfinished" and "gaitwise recover" in (cut.problem or "")
    assert "being recorded now" in (cut.problem or "")  # just written: maybe still live
    old = folder / cut.name
    os.utime(old, (old.stat().st_atime, old.stat().st_mtime - 60))
    assert "not finished (crash" in (describe(old).problem or "")
    assert cut.course == "beach"  # run metadata comes first in the file
    assert rows["20260103T000000Z-junk.mcap"].status == "broken"
    assert rows["20260104T000000Z-empty.mcap"].status == "broken"
    assert rows["beach-sample.mcap"].seed == 7


def test_messages_are_not_read(folder: Path, tmp_path: Path) -> None:
    """Zeroing the middle of the data section changes nothing: only the summary is read."""
    src = folder / "20260101T000000Z-beach-0-aaaaaaaa.mcap"
    data = bytearray(src.read_bytes())
    first = describe(src)
    mid = len(data) // 3
    data[mid:mid + 2000] = bytes(2000)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    again = describe(damaged)
    assert again.status == "ok" and again.channels == first.channels
    assert again.gait_switches == first.gait_switches


def test_missing_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        list_recordings(tmp_path / "nope")


def test_cli_table_and_json(folder: Path, capsys: pytest.CaptureFixture[str],
                            monkeypatch: pytest.MonkeyPatch) -> None:
    assert main(["recordings", "--recordings-dir", str(folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in doc].count("ok") == 2 and len(doc) == 5
    monkeypatch.setenv("GAITWISE_RECORDINGS_DIR", str(folder))
    assert main(["recordings"]) == 0
    out = capsys.readouterr().out
    assert "aaaaaaaa" in out and "unfinished" in out and "broken" in out
