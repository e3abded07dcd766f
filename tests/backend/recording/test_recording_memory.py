"""The recorder's memory stays flat over a long run, and the file it writes is still whole.

The mcap writer keeps one chunk index per chunk (the recorder closes a chunk every flush,
i.e. every second) for the summary it writes at the end; held as Python objects that grew
~38 kB a minute of an idle console (issue 9's soak). The recorder keeps them in a scratch
file instead; these tests pin that memory does not grow with the chunk count and that the
finished file has every chunk indexed (time-range reads seek by that index).
"""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import mcap
from mcap.reader import make_reader

from backend.core.schemas import PowerMsg
from backend.recording import Recorder, Recording

MCAP_DIR = str(Path(mcap.__file__).parent)


def _power(i: int) -> PowerMsg:
    return PowerMsg(t_ns=i * 20_000_000, battery_v=12.0, battery_a=1.0 + i % 7,
                    power_w=12.0, energy_j=float(i), distance_m=0.0)


def _write_chunks(rec: Recorder, now: list[float], start: int, n: int) -> None:
    """``n`` messages, each in a chunk of its own (the flush clock moves 1 s per message)."""
    for i in range(start, start + n):
        now[0] += 1.0
        rec.write("/power", _power(i))


def _mcap_bytes(snapshot: tracemalloc.Snapshot) -> int:
    """Bytes held by allocations made in the mcap package (its writer's lists and records)."""
    return sum(s.size for s in snapshot.filter_traces(
        [tracemalloc.Filter(True, MCAP_DIR + "/*")]).statistics("filename"))


def test_chunk_index_does_not_grow_in_memory(tmp_path: Path) -> None:
    now = [0.0]
    path = tmp_path / "long.mcap"
    rec = Recorder(path, metadata={"course": "beach", "seed": 0}, clock=lambda: now[0],
                   background_flush=False)
    rec.open()
    tracemalloc.start()
    try:
        _write_chunks(rec, now, 0, 200)
        before = _mcap_bytes(tracemalloc.take_snapshot())
        _write_chunks(rec, now, 200, 1000)  # 17 minutes of one-second chunks
        after = _mcap_bytes(tracemalloc.take_snapshot())
    finally:
        tracemalloc.stop()
    # In memory, 1000 chunk indexes held ~0.4 MB; now nothing per chunk stays.
    assert after - before < 20_000, f"mcap allocations grew {after - before} B over 1000 chunks"
    rec.close()
    assert rec.status()["status"] == "finished"

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert len(summary.chunk_indexes) == 1200  # every chunk indexed in the summary
        assert summary.statistics is not None and summary.statistics.message_count == 1200
        # A time-range read goes through the chunk index.
        window = list(reader.iter_messages(starting_at=1000 * 20_000_000,
                                           ending_before=1010 * 20_000_000))
        assert [m.log_time for _, _, m in window] == [i * 20_000_000 for i in range(1000, 1010)]
    run = Recording.open(path)
    assert run.message_count == 1200
    assert [m["energy_j"] for m in run.messages("/power")] == [float(i) for i in range(1200)]


def test_scratch_index_leaves_no_file_behind(tmp_path: Path) -> None:
    now = [0.0]
    with Recorder(tmp_path / "a.mcap", metadata={}, clock=lambda: now[0],
                  background_flush=False) as rec:
        _write_chunks(rec, now, 0, 5)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]


def test_unfinished_file_with_spilled_index_still_recovers(tmp_path: Path) -> None:
    """A recorder that never closes (a crash) leaves complete chunks; recover still works."""
    from backend.recording import recover

    now = [0.0]
    path = tmp_path / "crashed.mcap"
    rec = Recorder(path, metadata={"course": "beach", "seed": 0}, clock=lambda: now[0],
                   background_flush=False)
    rec.open()
    _write_chunks(rec, now, 0, 50)
    out = tmp_path / "fixed.mcap"
    recover(path, out)
    assert Recording.open(out).message_count == 50
    rec.close()
