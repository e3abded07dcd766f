"""recover: any cut or damage of a recording becomes a valid file holding every intact chunk.

The decision (``backend/recording/recover.py``): a damaged chunk in the middle is skipped and
the later good chunks are kept, and every skipped stretch is reported (RecoverReport.gaps, the
CLI, the output's summary); recovery stops only where the file's framing is lost.
"""

from __future__ import annotations

import functools
import json
import os
import random
import struct
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/: cli_errors

from cli_errors import assert_refused  # noqa: E402

from backend.cli import main  # noqa: E402
from backend.recording import (  # noqa: E402
    DamagedRecordingError,
    NotMcapError,
    OutputExistsError,
    Recording,
    RecordingError,
    UnfinishedRecordingError,
    recover,
)
from backend.recording.scan import MAGIC, OP_CHUNK, OP_FOOTER  # noqa: E402
from backend.recording.synthetic import write_run  # noqa: E402


def _sensor_times(path: Path) -> list[int]:
    return Recording.open(path).sensors().block.t_ns.tolist()


@pytest.fixture
def chunky(tmp_path: Path) -> Path:
    """A run with many small chunks, so cuts land inside, between and after chunks."""
    path = tmp_path / "chunky.mcap"
    # Chunks close by size only, so where a test's damage lands never depends on the load.
    write_run(path, n=1500, chunk_size=16 * 1024, clock=lambda: 0.0, background_flush=False)
    return path


def test_every_cut_recovers_a_prefix_of_the_messages(chunky: Path, tmp_path: Path,
                                                     hash_of) -> None:  # type: ignore[no-untyped-def]
    full = _sensor_times(chunky)
    data = chunky.read_bytes()
    previous = -1
    for k, frac in enumerate((0.02, 0.1, 0.25, 0.33, 0.5, 0.61, 0.75, 0.9, 0.97, 0.999)):
        cut = tmp_path / f"cut{k}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        before = hash_of(cut)
        with pytest.raises(UnfinishedRecordingError, match="gaitwise recover"):
            Recording.open(cut)
        out = tmp_path / f"fixed{k}.mcap"
        report = recover(cut, out)
        assert hash_of(cut) == before  # IN is never modified
        assert not report.was_complete and report.problem
        with open(out, "rb") as f:  # a finished file mcap's seeking reader accepts
            summary = make_reader(f).get_summary()
            assert summary is not None and summary.statistics is not None
            assert summary.statistics.message_count == report.messages
        if report.messages:
            times = _sensor_times(out)
            assert times == full[: len(times)]
            assert len(times) >= previous  # a longer prefix never saves less
            previous = len(times)
    assert previous > 1000  # the 99.9 % cut keeps nearly everything


def test_recovered_file_keeps_metadata_and_gets_a_summary(chunky: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunky.read_bytes()[: chunky.stat().st_size * 2 // 3])
    recover(cut, tmp_path / "out.mcap")
    rec = Recording.open(tmp_path / "out.mcap")
    assert rec.metadata["course"] == "beach" and rec.metadata["config"]["dps"] == 3
    assert rec.summary["recovered"] is True
    assert rec.summary["terrains"][0] == "concrete"


def _chunk_records(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte offsets of every top-level chunk record of an MCAP file."""
    pos, chunks = len(MAGIC), []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == OP_CHUNK:
            chunks.append((pos, pos + 9 + length))
        if op == OP_FOOTER:
            break
        pos += 9 + length
    return chunks


def _damaged_copy(src: Path, dst: Path, edit: Callable[[bytearray, list[tuple[int, int]]],
                                                      None]) -> Path:
    data = bytearray(src.read_bytes())
    edit(data, _chunk_records(bytes(data)))
    dst.write_bytes(bytes(data))
    return dst


def _assert_holes_are_reported(times: list[int], full: list[int], gaps: list[Any]) -> int:
    """``times`` is an in-order subsequence of ``full``; each hole lies inside a gap."""
    index = {t: i for i, t in enumerate(full)}
    idx = [index[t] for t in times]  # KeyError: a time recover made up
    assert idx == sorted(set(idx)), "out of order or repeated"
    holes = 0
    for a, b in zip(idx, idx[1:], strict=False):
        if b != a + 1:
            holes += 1
            lost = full[a + 1], full[b - 1]
            assert any((g.after_ns is None or g.after_ns <= lost[0])
                       and (g.before_ns is None or lost[1] <= g.before_ns) for g in gaps), (
                f"{lost[0]}..{lost[1]} missing and not reported in {gaps}")
    return holes


def test_a_corrupted_chunk_is_skipped_reported_and_the_later_chunks_kept(
        chunky: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def zeros_in_the_middle_chunk(data: bytearray, chunks: list[tuple[int, int]]) -> None:
        start, end = chunks[len(chunks) // 2]
        mid = (start + end) // 2
        data[mid:mid + 64] = bytes(64)

    bad = _damaged_copy(chunky, tmp_path / "bad.mcap", zeros_in_the_middle_chunk)
    with pytest.raises(DamagedRecordingError, match="gaitwise recover"):
        Recording.open(bad)  # not replayed as if whole
    report = recover(bad, tmp_path / "out.mcap")
    full = _sensor_times(chunky)
    times = _sensor_times(tmp_path / "out.mcap")
    assert not report.was_complete and report.problem is None  # read to its footer
    assert len(report.gaps) == 1 and report.gaps[0].reason.startswith("chunk at byte")
    assert _assert_holes_are_reported(times, full, report.gaps) == 1
    assert times[-1] == full[-1] and 0 < len(full) - len(times) < 200  # one chunk lost
    out = Recording.open(tmp_path / "out.mcap")
    assert out.summary["gaps"][0]["after_ns"] == report.gaps[0].after_ns
    assert out.summary["messages"] == report.messages
    assert any("gaps" in n and "damaged" in n for n in out.notes)  # told on every replay
    assert main(["recover", str(bad), str(tmp_path / "cli.mcap")]) == 0
    text = capsys.readouterr().out
    gap = report.gaps[0]
    assert "skipped 1 damaged stretch" in text
    assert f"nothing saved between {gap.after_ns / 1e9:.3f} s and {gap.before_ns / 1e9:.3f} s" \
        in text
    assert main(["recover", str(bad), str(tmp_path / "json.mcap"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["gaps"][0]["before_ns"] == gap.before_ns and doc["was_complete"] is False


@pytest.mark.parametrize("opcode", [0x00, 0x07, 0x42, 0xFF])
def test_a_hit_chunk_opcode_is_reported_not_silently_dropped(
        chunky: Path, tmp_path: Path, opcode: int) -> None:
    """How the hypothesis example below lost 480..680 ms without a word: a chunk whose
    opcode byte became another (unknown, private or index) record was passed over."""
    def hit_opcode(data: bytearray, chunks: list[tuple[int, int]]) -> None:
        data[chunks[3][0]] = opcode

    bad = _damaged_copy(chunky, tmp_path / "bad.mcap", hit_opcode)
    report = recover(bad, tmp_path / "out.mcap")
    assert len(report.gaps) == 1, report
    times = _sensor_times(tmp_path / "out.mcap")
    assert _assert_holes_are_reported(times, _sensor_times(chunky), report.gaps) == 1


def test_lost_framing_stops_the_recovery_at_a_prefix(chunky: Path, tmp_path: Path) -> None:
    def huge_length(data: bytearray, chunks: list[tuple[int, int]]) -> None:
        start, _ = chunks[len(chunks) // 2]
        data[start + 1:start + 9] = struct.pack("<Q", 1 << 40)

    bad = _damaged_copy(chunky, tmp_path / "bad.mcap", huge_length)
    report = recover(bad, tmp_path / "out.mcap")
    times = _sensor_times(tmp_path / "out.mcap")
    full = _sensor_times(chunky)
    assert report.gaps == [] and "needs 1099511627776 bytes" in (report.problem or "")
    assert 0 < len(times) < len(full) and times == full[: len(times)]


def test_a_damaged_first_chunk_does_not_lose_the_channels_of_a_finished_file(
        chunky: Path, tmp_path: Path) -> None:
    """The first chunk declares the channels; the summary section declares them again."""
    def break_first(data: bytearray, chunks: list[tuple[int, int]]) -> None:
        start, end = chunks[0]
        data[(start + end) // 2] ^= 0xFF

    bad = _damaged_copy(chunky, tmp_path / "bad.mcap", break_first)
    report = recover(bad, tmp_path / "out.mcap")
    times = _sensor_times(tmp_path / "out.mcap")
    full = _sensor_times(chunky)
    assert report.gaps[0].after_ns is None  # nothing before it
    assert times[-1] == full[-1] and len(times) > len(full) - 200


def test_a_complete_file_is_copied_whole(run_file: Path, tmp_path: Path) -> None:
    report = recover(run_file, tmp_path / "copy.mcap")
    assert report.was_complete and report.problem is None
    assert _sensor_times(tmp_path / "copy.mcap") == _sensor_times(run_file)


def test_bad_inputs_are_refused_clearly(run_file: Path, tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello, not an mcap file")
    with pytest.raises(NotMcapError, match="not an MCAP file"):
        recover(text, tmp_path / "out.mcap")
    with pytest.raises(OutputExistsError, match="never modifies its input"):
        recover(run_file, run_file)
    with pytest.raises(NotMcapError, match="does not exist"):
        recover(tmp_path / "missing.mcap", tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def _garbage_after_magic(path: Path) -> Path:
    path.write_bytes(MAGIC + random.Random(0).randbytes(4096))
    return path


def test_an_existing_out_is_never_replaced(run_file: Path, tmp_path: Path, hash_of,  # type: ignore[no-untyped-def]
                                           capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.mcap"
    write_run(good, n=50)
    before = hash_of(good)
    garbage = _garbage_after_magic(tmp_path / "garbage.mcap")
    # Neither a file with nothing to save nor a perfectly good input replaces OUT.
    assert_refused(["recover", str(garbage), str(good)], capsys, f"OUT {good} already exists",
                   "give a new name")
    assert_refused(["recover", str(run_file), str(good)], capsys, "never replaces a file")
    assert hash_of(good) == before
    dangling = tmp_path / "dangling.mcap"
    dangling.symlink_to(tmp_path / "nowhere.mcap")
    with pytest.raises(OutputExistsError):
        recover(run_file, dangling)
    assert not (tmp_path / "nowhere.mcap").exists()
    assert not list(tmp_path.glob("*.part")) and not list(tmp_path.glob(".*.part"))


def test_nothing_to_save_writes_nothing(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    garbage = _garbage_after_magic(tmp_path / "garbage.mcap")
    out = tmp_path / "out.mcap"
    assert_refused(["recover", str(garbage), str(out)], capsys, "nothing to recover from",
                   f"{out} was not written")
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["garbage.mcap"]


def test_out_that_is_in_by_another_path_is_refused(run_file: Path, tmp_path: Path, hash_of,  # type: ignore[no-untyped-def]
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    before = hash_of(run_file)
    link = tmp_path / "link.mcap"
    link.symlink_to(run_file)
    hard = tmp_path / "hard.mcap"
    os.link(run_file, hard)
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    for out in (str(run_file), "../run.mcap", str(link), str(hard)):
        assert_refused(["recover", str(run_file), out], capsys, "is the input",
                       "never modifies its input")
    assert_refused(["recover", "../link.mcap", str(run_file)], capsys, "is the input")
    assert hash_of(run_file) == before


def test_a_failed_write_leaves_no_out_and_no_temporary_file(
        chunky: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*_a: object, **_k: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("mcap.writer.Writer.finish", boom)
    out = tmp_path / "out" / "fixed.mcap"
    with pytest.raises(OSError, match="No space"):
        recover(chunky, out)
    assert list(out.parent.iterdir()) == []


def test_cli_prints_messages_saved_and_time_span(chunky: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunky.read_bytes()[: chunky.stat().st_size // 2])
    assert main(["recover", str(cut), str(tmp_path / "a.mcap")]) == 0
    out = capsys.readouterr().out
    assert "saved" in out and "messages" in out and " s .. " in out
    assert main(["recover", str(cut), str(tmp_path / "b.mcap"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["messages"] > 0 and doc["end_ns"] > doc["start_ns"] == 0
    text = tmp_path / "t.mcap"
    text.write_text("x" * 20)
    assert main(["recover", str(text), str(tmp_path / "c.mcap")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err


def test_an_unfinished_file_can_be_read_as_is_when_asked(chunky: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunky.read_bytes()[: chunky.stat().st_size // 2])
    rec = Recording.open(cut, allow_unfinished=True)
    assert not rec.complete and rec.problem and rec.summary == {}
    times = rec.sensors().block.t_ns.tolist()
    assert times == _sensor_times(chunky)[: len(times)] and len(times) > 100
    assert rec.metadata["course"] == "beach"


@functools.lru_cache(maxsize=1)
def _reference() -> tuple[bytes, tuple[int, ...]]:
    """A chunky run's bytes and its sensor times (built once for the property test).

    Chunks close by size only (a frozen clock, no background flush): with the recorder's
    one-second flush a slow machine closed chunks elsewhere, so the bytes, and what a given
    cut or flip hits, depended on the load.
    """
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "ref.mcap"
        write_run(path, n=600, chunk_size=8 * 1024, clock=lambda: 0.0, background_flush=False)
        return path.read_bytes(), tuple(_sensor_times(path))


# Found on a loaded 2-core machine: the sensor times skipped from 480 ms to 680 ms with no
# word (a chunk's opcode byte was hit). On today's load-independent bytes that flip lands in
# a message index (no damage), so it stays as a witness, and the next two hit what it hit then.
@example(cut=0.2263996951630683, flip=0.2017368423598112, value=0)
@example(cut=1.0, flip=0.1981565898912348, value=0x42)  # a chunk's opcode byte: a reported gap
@example(cut=1.0, flip=0.2017368423598112, value=0x42)  # inside a chunk (CRC): a reported gap
@settings(max_examples=40, deadline=None, derandomize=True)
@given(cut=st.floats(0.0, 1.0), flip=st.one_of(st.none(), st.floats(0.0, 1.0)),
       value=st.integers(0, 255))
def test_recover_never_fails_on_damage_and_reports_every_gap(cut: float, flip: float | None,
                                                             value: int) -> None:
    """Any cut and any one byte changed: recover saves an in-order subsequence of the
    messages, every hole in it inside a reported gap; with no flip, a prefix."""
    data, full = _reference()
    damaged = bytearray(data[: 8 + int(cut * (len(data) - 8))])
    if flip is not None and len(damaged) > 8:
        damaged[8 + int(flip * (len(damaged) - 9))] = value
    with tempfile.TemporaryDirectory() as d:
        src, dst = Path(d) / "in.mcap", Path(d) / "out.mcap"
        src.write_bytes(bytes(damaged))
        try:
            report = recover(src, dst)
        except RecordingError as exc:  # nothing complete to save: nothing written
            assert "nothing to recover" in str(exc) and not dst.exists()
            return
        assert Recording.open(dst).complete
        if report.channels.get("/robot/sensors"):
            times = _sensor_times(dst)
            _assert_holes_are_reported(times, list(full), report.gaps)
            if flip is None:
                assert report.gaps == [] and times == list(full[: len(times)])
