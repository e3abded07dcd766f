"""Replay index build (issue 12): the timeline's whole-recording index, against mcap's reader.

For each file: ``backend.recording.index.build_index`` (the tolerant scanner's raw payloads,
the truth terrains found by one regex, the small channels bulk-decoded), median of 3 runs,
wall clock and process CPU; baseline the same index (truth and estimate stretches, gait
switches, commands, events) built from mcap's own ``make_reader(...).iter_decoded_messages``
with a JSON decoder, once. Target: well under 1 s for a 1 h run.

    python -m bench replay_index                       # the committed 90 s sample
    python -m bench replay_index --file RUN.mcap ...   # and other runs, e.g. 1 h made with
        gaitwise simulate --course beach --adaptive --duration 3600 -o RUN.mcap
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from backend.recording.index import COMMAND, EVENT, GAIT, SENSORS, TERRAIN, TRUTH, build_index

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample" / \
    "beach-seed0-adaptive.mcap"


def mcap_reader_index(path: Path) -> tuple[int, int, int]:
    """The same index from mcap's reader: (truth stretches, estimate stretches, markers)."""
    from mcap.decoder import DecoderFactory  # bench only: the baseline's library
    from mcap.reader import make_reader

    class Json(DecoderFactory):
        def decoder_for(self, message_encoding: str, schema: Any) -> Any:
            return json.loads if message_encoding == "json" else None

    last: dict[str, Any] = {}
    runs = {TRUTH: 0, TERRAIN: 0}
    markers = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Json()])
        for _schema, channel, _msg, d in reader.iter_decoded_messages(
                topics=[SENSORS, TRUTH, TERRAIN, GAIT, COMMAND, EVENT]):
            topic = channel.topic
            if topic in runs:
                if d.get("terrain") != last.get(topic):
                    runs[topic] += 1
                    last[topic] = d.get("terrain")
            elif topic == GAIT:
                markers += bool(d.get("switched"))
            elif topic in (COMMAND, EVENT):
                markers += 1
    return runs[TRUTH], runs[TERRAIN], markers


def decompress_floor(path: Path) -> None:
    """Only decompress and CRC-check every chunk: the part of the build no index can skip."""
    from io import BytesIO

    import zstandard
    from mcap.reader import SeekingReader

    from backend.recording.index import _chunk_records

    buf = path.read_bytes()
    summary = SeekingReader(BytesIO(buf), validate_crcs=False).get_summary()
    assert summary is not None
    dctx = zstandard.ZstdDecompressor()
    for ci in summary.chunk_indexes:
        _chunk_records(buf, ci.chunk_start_offset, dctx)


def _timed(fn: Any) -> tuple[Any, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def bench_file(path: Path) -> list[tuple[str, float, str, float | None]]:
    wall, cpu = [], []
    for _ in range(3):
        ix, w, c = _timed(lambda: build_index(path))
        wall.append(w)
        cpu.append(c)
    floor = [_timed(lambda: decompress_floor(path))[2] for _ in range(3)]
    (bt, be, bm), bw, bc = _timed(lambda: mcap_reader_index(path))
    w, c = statistics.median(wall), statistics.median(cpu)
    name = f"{path.name} ({ix.duration_s:.0f} s, {path.stat().st_size / 1e6:.1f} MB)"
    return [
        (f"{name}: index build, wall", w, "s", bw / w),
        ("  index build, process CPU", c, "s", bc / c),
        ("  mcap reader baseline, wall", bw, "s", None),
        ("  floor: read + decompress + CRC only, CPU", statistics.median(floor), "s", None),
        ("  stretches truth/estimate, markers (ours)", float(ix.truth_total), "truth", None),
        ("", float(ix.estimate_total), "estimate", None),
        ("", float(ix.markers_total), "markers", None),
        ("  the same counted by the baseline", float(bt), "truth", None),
        ("", float(be), "estimate", None),
        ("", float(bm), "markers", None),
    ]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench replay_index")
    ap.add_argument("--file", action="append", type=Path, default=[],
                    help="another recording to index (repeatable)")
    args = ap.parse_args(argv or [])
    rows: list[tuple[str, float, str, float | None]] = []
    for path in [SAMPLE, *args.file]:
        rows += bench_file(path)
    print(f"{'measure':<58} {'value':>10}  {'unit':<9} {'baseline/ours':>13}")
    for name, value, unit, ratio in rows:
        r = f"{ratio:.2f}x" if ratio is not None else ""
        print(f"{name:<58} {value:>10.3f}  {unit:<9} {r:>13}")


if __name__ == "__main__":
    main()
