"""What a scan of an MCAP file found: messages per channel, metadata, and the damage skipped.

Plain data, filled by ``backend.recording.scan`` and read by the reader, recover and the
catalogue.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mcap.records import Channel, Schema, Statistics


@dataclass
class ChannelData:
    """Messages of one channel, in file order.

    ``log_time_ns[i]``, ``publish_time_ns[i]``, ``sequence[i]`` and ``payload[i]`` belong to
    message i; payloads are the raw (JSON or CDR) bytes.
    """

    log_time_ns: list[int] = field(default_factory=list)
    publish_time_ns: list[int] = field(default_factory=list)
    sequence: list[int] = field(default_factory=list)
    payload: list[bytes] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.payload)


@dataclass
class Damage:
    """A stretch of the file that was skipped because it failed its checks.

    Attributes
    ----------
    start_byte, end_byte : int
        The skipped records span ``[start_byte, end_byte)`` of the file.
    reason : str
        Why the first of them was skipped.
    records : int
        Damaged records merged into this stretch (no kept message between them).
    after_ns, before_ns : int or None
        Log times of the last kept message before and the first after (None when none was
        kept on that side): messages from ``after_ns`` to ``before_ns`` may be missing, both
        ends included, since a chunk can split one instant's messages between channels.
    """

    start_byte: int
    end_byte: int
    reason: str
    records: int = 1
    after_ns: int | None = None
    before_ns: int | None = None


@dataclass
class ScanResult:
    """What a scan found.

    Attributes
    ----------
    schemas, channels : dict
        By id, as mcap ``Schema`` / ``Channel`` records.
    metadata : dict[str, dict[str, str]]
        Metadata records by name (a later record of the same name wins).
    data : dict[int, ChannelData]
        Messages of the channels asked for, by channel id.
    complete : bool
        True when the file ends with a footer and the closing magic (it was finished).
    problem : str or None
        Why the scan stopped before a clean end (None when complete).
    valid_bytes : int
        Offset just past the last record read in full.
    statistics : Statistics or None
        The summary's statistics record, when the file has one.
    message_count : int
        Messages read on all channels (also those not kept).
    counts : dict[int, int]
        Messages read per channel id (also those not kept).
    damaged : list of Damage
        Stretches skipped as damaged, in file order (the file may still be ``complete``).
    """

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    data: dict[int, ChannelData] = field(default_factory=dict)
    complete: bool = False
    problem: str | None = None
    valid_bytes: int = 0
    statistics: Statistics | None = None
    message_count: int = 0
    counts: dict[int, int] = field(default_factory=dict)
    damaged: list[Damage] = field(default_factory=list)

    @property
    def intact(self) -> bool:
        """Finished and nothing skipped: every record of the file was read."""
        return self.complete and not self.damaged

    def topic_data(self, topic: str) -> ChannelData:
        """All messages on ``topic`` (empty when absent), merged over channels in time order."""
        ids = [cid for cid, ch in self.channels.items() if ch.topic == topic]
        parts = [self.data[cid] for cid in ids if cid in self.data]
        if not parts:
            return ChannelData()
        if len(parts) == 1:
            return parts[0]
        merged = sorted(
            (t, p, s, d) for part in parts for t, p, s, d in zip(
                part.log_time_ns, part.publish_time_ns, part.sequence, part.payload,
                strict=True)
        )
        out = ChannelData()
        for t, p, s, d in merged:
            out.log_time_ns.append(t)
            out.publish_time_ns.append(p)
            out.sequence.append(s)
            out.payload.append(d)
        return out

    def topics(self) -> dict[str, int]:
        """Message count per topic of the channels kept."""
        counts: dict[str, int] = {}
        for cid, ch in self.channels.items():
            counts[ch.topic] = counts.get(ch.topic, 0) + len(self.data.get(cid, ()))
        return counts
