"""``recover``: rewrite the readable part of a truncated or damaged recording into a valid one.

The input is only read. Every record that passes its checks is kept (schemas, channels,
metadata, the messages of every intact chunk); the output is a finished MCAP file with
summary, indexes and a ``gaitwise_summary``.

Damage in the middle (a chunk that fails its CRC, a hit opcode byte) does not end the
recovery: a field run is often the only copy, and the minutes after one bad chunk are worth
more than a clean prefix. The skipped stretch is never silent, though: it is in
``RecoverReport.gaps`` (with the log times of the kept messages on either side), printed by
the CLI, and written to the output's summary as ``gaps``, so whoever replays the file later
is told (``Recording.notes``). Recovery stops only where the file's framing is lost (a
length that runs past the end or lands on no record): what follows cannot be found without
guessing, and a guess could invent messages. So the saved messages are always a subsequence
of the input's, in order, with every hole listed.

OUT is a new file (``backend.recording.output``): recover refuses an OUT that exists or is
IN by any path, writes to a temporary file beside it and links it into place only when
complete, and writes nothing when not one message could be saved.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from backend.recording.errors import RecordingError
from backend.recording.output import check_new_output, new_file
from backend.recording.reader import decode_json_payloads, read_file_bytes
from backend.recording.scan import Damage, ScanResult, scan
from backend.recording.writer import META_SUMMARY, PROFILE, encode_metadata, gaitwise_version


@dataclass(frozen=True)
class RecoverReport:
    """What ``recover`` saved.

    Attributes
    ----------
    messages : int
        Messages written to the output.
    start_ns, end_ns : int or None
        Log-time span of the saved messages (None when nothing was saved).
    channels : dict[str, int]
        Messages per topic.
    was_complete : bool
        True when the input was a finished, undamaged file (it is then simply copied).
    problem : str or None
        Where and why the input stopped being readable (None when read to its end).
    bytes_kept, bytes_total : int
        Bytes walked before the scan stopped, and the input's total size.
    gaps : list of Damage
        Damaged stretches skipped (bytes, why, and the kept log times on either side):
        nothing was saved between ``after_ns`` and ``before_ns`` of each.
    """

    messages: int
    start_ns: int | None
    end_ns: int | None
    channels: dict[str, int] = field(default_factory=dict)
    was_complete: bool = False
    problem: str | None = None
    bytes_kept: int = 0
    bytes_total: int = 0
    gaps: list[Damage] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def summarize(result: ScanResult) -> dict[str, Any]:
    """The ``gaitwise_summary`` of scanned messages (decodes the few event channels)."""
    def rows(topic: str) -> list[dict[str, Any]]:
        try:
            return decode_json_payloads(result.topic_data(topic).payload, topic=topic)
        except RecordingError:
            return []

    def ordered_unique(values: list[str]) -> list[str]:
        return list(dict.fromkeys(values))

    times = [t for d in result.data.values() for t in d.log_time_ns]
    return {
        "messages": sum(len(d) for d in result.data.values()),
        "start_ns": min(times) if times else None, "end_ns": max(times) if times else None,
        "terrains": ordered_unique([r.get("terrain", "") for r in rows("/robot/truth")]),
        "estimated_terrains": ordered_unique(
            [r.get("terrain", "") for r in rows("/pipeline/terrain")]),
        "gaits": ordered_unique([r.get("gait", "") for r in rows("/robot/sensors")]),
        "gait_switches": sum(bool(r.get("switched")) for r in rows("/pipeline/gait")),
        "operator_commands": len(result.topic_data("/operator/command")),
        "recovered": True,
        "gaps": [{"after_ns": d.after_ns, "before_ns": d.before_ns, "reason": d.reason,
                  "bytes": [d.start_byte, d.end_byte]} for d in result.damaged],
    }


def recover(src: Path | str, dst: Path | str) -> RecoverReport:
    """Write the readable part of ``src`` as a finished MCAP file ``dst``.

    Raises
    ------
    NotMcapError
        ``src`` is not an MCAP file.
    OutputExistsError
        ``dst`` exists already or is ``src`` (by any path): nothing is replaced.
    RecordingError
        Not one complete message could be read (``dst`` is not written).
    """
    src = Path(src)
    dst = check_new_output(dst, src, command="recover")
    buf = read_file_bytes(src)
    result = scan(buf)
    messages = sorted(
        (t, cid, pub, seq, payload)
        for cid, d in result.data.items()
        for t, pub, seq, payload in zip(d.log_time_ns, d.publish_time_ns, d.sequence,
                                        d.payload, strict=True)
    )
    if not messages:
        raise RecordingError(
            f"nothing to recover from {src}: no complete message in it "
            f"({result.problem or 'the file holds no messages'}); {dst} was not written")
    with new_file(dst, command="recover") as tmp, open(tmp, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile=PROFILE, library=f"gaitwise {gaitwise_version()} recover")
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                      for sid, s in sorted(result.schemas.items())}
        channel_ids = {
            cid: writer.register_channel(ch.topic, ch.message_encoding,
                                         schema_ids.get(ch.schema_id, 0), dict(ch.metadata))
            for cid, ch in sorted(result.channels.items())
        }
        for name, meta in result.metadata.items():
            if name != META_SUMMARY:
                writer.add_metadata(name, meta)
        # The recorder's own summary is right only when every message was read.
        summary = (result.metadata.get(META_SUMMARY) if result.intact else None
                   ) or encode_metadata(summarize(result))
        writer.add_metadata(META_SUMMARY, summary)
        for t, cid, pub, seq, payload in messages:
            writer.add_message(channel_ids[cid], log_time=t, publish_time=pub,
                               sequence=seq, data=payload)
        writer.finish()
    counts: dict[str, int] = {}
    for _, cid, *_rest in messages:
        topic = result.channels[cid].topic
        counts[topic] = counts.get(topic, 0) + 1
    return RecoverReport(
        messages=len(messages),
        start_ns=messages[0][0] if messages else None,
        end_ns=messages[-1][0] if messages else None,
        channels=counts, was_complete=result.intact, problem=result.problem,
        bytes_kept=result.valid_bytes, bytes_total=len(buf), gaps=list(result.damaged),
    )
