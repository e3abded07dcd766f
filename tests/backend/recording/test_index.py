"""The recording index for the replay timeline (issue 12): the whole run, bounded, tolerant."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from backend.core.samples import Sample, Truth
from backend.core.schemas import OperatorCommandMsg, OperatorEventMsg, TerrainMsg
from backend.recording.errors import MissingChannelError, NotMcapError
from backend.recording.index import IndexCache, Stretch, build_index, thin
from backend.recording.synthetic import decision, synthetic_samples, write_run
from backend.recording.writer import Recorder
from pipeline.frames import FRAME_PERIOD_NS


def _run(path: Path, samples: list[Sample], *, t0_ns: int = 0, extra: bool = True) -> None:
    """Samples, plus one event, a command, a quiet command and a switch at 2.0 s (frame 100)."""
    with Recorder(path, metadata={"course": "beach", "seed": 0}) as rec:
        for i, s in enumerate(samples):
            rec.record_sample(s)
            t = s.frame.t_ns
            if extra and i == 100:
                rec.write("/pipeline/gait", decision(t, "A", "D"))
                rec.write("/pipeline/gait", decision(t + 1, "D", "D"))  # not a switch
                rec.write("/operator/event", OperatorEventMsg(
                    t_ns=t, kind="low_battery", severity="warning", message="battery low"))
                # about the source, not a moment of the run (a console's recording of a replay)
                for kind in ("source_changed", "source_note", "source_ended"):
                    rec.write("/operator/event", OperatorEventMsg(
                        t_ns=t, kind=kind, severity="info", message=f"the source: {kind}"))
                rec.write("/operator/command", OperatorCommandMsg(
                    t_ns=t, command_id="c1", operator="ana", command="gait_override",
                    accepted=True))
                rec.write("/operator/command", OperatorCommandMsg(
                    t_ns=t, command_id="c2", operator="ana", command="replay_seek",
                    accepted=True))
            if extra and i % 50 == 49:
                rec.write("/pipeline/terrain", TerrainMsg(
                    t_ns=t, terrain="grass" if i < 150 else "surf", confidence=0.9,
                    strategy="bayes", packets_used=3))


def test_the_index_holds_the_whole_run_on_the_replays_clock(tmp_path: Path) -> None:
    t0 = 7_000_000_000  # the replay's 0 is the first frame, not t_ns 0
    path = tmp_path / "run.mcap"
    _run(path, synthetic_samples(300, t0_ns=t0))  # 5.98 s; truth concrete then wet_sand at 3 s
    ix = build_index(path)
    assert ix.start_ns == t0 and ix.duration_s == pytest.approx(5.98)
    assert ix.truth == [Stretch(0.0, 3.0, "concrete"), Stretch(3.0, 5.98, "wet_sand")]
    assert [(s.terrain, round(s.start_s, 2)) for s in ix.estimate] == [("grass", 0.98),
                                                                        ("surf", 3.98)]
    assert ix.estimate[-1].end_s == pytest.approx(5.98)
    kinds = sorted((m.kind, m.label, m.severity) for m in ix.markers)
    assert kinds == [("command", "ana: gait override", "info"),
                     ("event", "battery low", "warning"),
                     ("gait", "gait A → D", "info")]  # replay_seek, source_* are not events of
    # the run
    assert all(m.t_s == pytest.approx(2.0) for m in ix.markers)
    assert ix.complete and ix.problem is None and not ix.thinned


def test_many_stretches_are_thinned_to_the_bound_and_it_says_so(tmp_path: Path) -> None:
    samples = synthetic_samples(1000)
    flip = [Sample(s.frame, Truth(s.frame.t_ns, "grass" if (i // 2) % 2 else "surf", 0, 0, 0,
                                  0.5, 0), s.gait) for i, s in enumerate(samples)]
    path = tmp_path / "flip.mcap"
    _run(path, flip, extra=False)
    ix = build_index(path, max_bands=50)
    assert ix.truth_total == 500 and len(ix.truth) <= 50 and ix.thinned
    assert ix.truth[0].start_s == 0 and ix.truth[-1].end_s == pytest.approx(ix.duration_s)
    assert "thinned to at most 50 bands" in ix.notes[0]


def test_thin_keeps_the_terrain_that_covers_most_of_each_bin() -> None:
    s = [Stretch(0, 0.9, "a"), Stretch(0.9, 1.0, "b"), Stretch(1.0, 2.0, "c")]
    assert thin(s, 2.0, 2) == [Stretch(0, 1.0, "a"), Stretch(1.0, 2.0, "c")]
    assert thin(s, 2.0, 5) == s


def test_a_truncated_file_is_indexed_as_far_as_it_reads_and_is_not_changed(
        tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    write_run(path, n=1500, chunk_size=32 * 1024)
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) * 2 // 3])
    before = path.read_bytes()
    ix = build_index(path)
    assert path.read_bytes() == before
    assert not ix.complete and ix.problem
    assert 0 < ix.duration_s < 29.98
    assert ix.truth and ix.truth[-1].end_s == pytest.approx(ix.duration_s)


def test_terrain_names_with_quotes_are_read_exactly(tmp_path: Path) -> None:
    samples = [Sample(s.frame, Truth(s.frame.t_ns, 'we"ird\\', 0, 0, 0, 0.5, 0), s.gait)
               for s in synthetic_samples(20)]
    path = tmp_path / "q.mcap"
    _run(path, samples, extra=False)
    assert [s.terrain for s in build_index(path).truth] == ['we"ird\\']


def test_bad_files_are_clear_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(NotMcapError, match="not an MCAP file"):
        build_index(bad)
    empty = tmp_path / "nosensors.mcap"
    with Recorder(empty, metadata={}) as rec:
        rec.write("/operator/event", OperatorEventMsg(t_ns=1, kind="k", message="m"))
    with pytest.raises(MissingChannelError, match="no /robot/sensors"):
        build_index(empty)


def test_the_cache_builds_once_per_file_version(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_run(path, n=100)
    cache = IndexCache(size=2)
    first = cache.get(path)
    assert cache.get(path) is first and cache.builds == 1
    write_run(path, n=200)
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    assert cache.get(path).duration_s == pytest.approx(199 * FRAME_PERIOD_NS / 1e9)
    assert cache.builds == 2


def test_a_finished_file_read_by_its_own_index_gives_what_the_tolerant_scan_gives(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import backend.recording.index as index

    sample = Path(__file__).resolve().parents[3] / "recordings" / "sample" / \
        "beach-seed0-adaptive.mcap"
    path = tmp_path / "run.mcap"
    _run(path, synthetic_samples(300))
    for f in (sample, path):
        assert index._indexed(f.read_bytes()) is not None  # the fast path is taken
        fast = build_index(f)
        monkeypatch.setattr(index, "_indexed", lambda buf: None)
        slow = build_index(f)
        monkeypatch.undo()
        assert (fast.truth, fast.estimate, fast.markers, fast.duration_s) == (
            slow.truth, slow.estimate, slow.markers, slow.duration_s)
    whole = path.read_bytes()
    assert index._indexed(whole[:-40]) is None  # no footer: the tolerant scan's job
    flipped = bytearray(whole)
    flipped[len(whole) // 2] ^= 0xFF  # a chunk fails its CRC: not read by the fast path
    assert index._indexed(bytes(flipped)) is None


def test_a_recovered_file_is_indexed_with_its_gaps_said(tmp_path: Path) -> None:
    from backend.recording.recover import recover

    src = tmp_path / "broken.mcap"
    write_run(src, n=1500, chunk_size=32 * 1024)
    buf = bytearray(src.read_bytes())
    buf[len(buf) // 3] ^= 0xFF  # one chunk fails its CRC
    src.write_bytes(bytes(buf[: len(buf) * 3 // 4]))  # and the end is cut off
    report = recover(src, tmp_path / "fixed.mcap")
    assert report.gaps
    ix = build_index(tmp_path / "fixed.mcap")
    assert ix.complete and ix.truth and ix.duration_s > 0
    assert ix.notes and "recovered recording: 1 damaged stretch(es)" in ix.notes[0]


def test_an_imported_log_says_why_its_rows_are_empty(tmp_path: Path) -> None:
    from backend.sources.csv_import import import_csv

    csv = tmp_path / "log.csv"
    csv.write_text("".join(f"{20 * i},0,0,9.8\n" for i in range(100)))
    run = tmp_path / "log.mcap"
    import_csv(csv, run, "t=0:ms,accel_x=1,accel_y=2,accel_z=3")
    idx = build_index(run)
    assert idx.estimate == [] and idx.truth == []
    assert any(n.startswith("no terrain estimate in the recording") for n in idx.notes)
    assert any(n.startswith("no ground truth in the recording") for n in idx.notes)
    # a run with both says neither
    full = tmp_path / "sim.mcap"
    write_run(full, n=200)
    assert not any(n.startswith("no ") for n in build_index(full).notes)
