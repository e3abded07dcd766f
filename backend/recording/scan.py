"""A linear MCAP scanner that reads what it can: fast, and tolerant of truncated files.

mcap's own readers either need a finished file (``make_reader``) or raise part-way through a
truncated one; they also build one Python object per message, which caps reading at about
100 k messages/s. This scanner walks the records of an in-memory file once, decompresses each
chunk, and keeps the raw message payloads per channel, so callers can bulk-decode them
(``json.loads`` of one joined array per topic). It stops cleanly at the first incomplete or
corrupt record and reports where and why, which is exactly what ``recover`` needs.

Record layout: MCAP spec (https://mcap.dev/spec): every record is ``opcode u8, length u64,
body``; a chunk body is ``start u64, end u64, uncompressed_size u64, crc u32, compression
str, records (u64-prefixed)``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection
from dataclasses import dataclass, field
from io import BytesIO

import lz4.frame  # mcap depends on lz4; imported lazily, zstd is our default
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Metadata, Schema, Statistics

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_DATA_END = 0x0F

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_U64 = struct.Struct("<Q")
_MSG_HEADER_BYTES = _MSG.size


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


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


class _Scanner:
    def __init__(self, topics: Collection[str] | None, result: ScanResult) -> None:
        self.topics = None if topics is None else set(topics)
        self.result = result
        self.keep: dict[int, ChannelData] = {}  # channel id -> where its messages go
        self.skip: set[int] = set()

    def add_channel(self, channel: Channel) -> None:
        r = self.result
        if channel.id in r.channels:
            return  # repeated in the summary section
        r.channels[channel.id] = channel
        if self.topics is None or channel.topic in self.topics:
            self.keep[channel.id] = r.data.setdefault(channel.id, ChannelData())
        else:
            self.skip.add(channel.id)

    def records(self, buf: bytes, start: int, stop: int, *, in_chunk: bool) -> None:
        """Read the records in ``buf[start:stop]``; raise ValueError at a broken one."""
        pos = start
        r = self.result
        keep = self.keep
        unpack_rec = _REC.unpack_from
        unpack_msg = _MSG.unpack_from
        counts = r.counts
        while pos < stop:
            if stop - pos < 9:
                raise ValueError(f"incomplete record header at byte {pos}")
            op, length = unpack_rec(buf, pos)
            body = pos + 9
            end = body + length
            if end > stop:
                raise ValueError(
                    f"record (opcode 0x{op:02x}) at byte {pos} needs {length} bytes, "
                    f"only {stop - body} left"
                )
            if op == OP_MESSAGE:
                cid, seq, log_t, pub_t = unpack_msg(buf, body)
                r.message_count += 1
                counts[cid] = counts.get(cid, 0) + 1
                dest = keep.get(cid)
                if dest is not None:
                    dest.log_time_ns.append(log_t)
                    dest.publish_time_ns.append(pub_t)
                    dest.sequence.append(seq)
                    dest.payload.append(buf[body + _MSG_HEADER_BYTES:end])
                elif cid not in self.skip and cid not in r.channels:
                    raise ValueError(f"message at byte {pos} on unknown channel id {cid}")
            elif op == OP_CHUNK and not in_chunk:
                self.chunk(buf, body, end)
            elif op == OP_SCHEMA:
                schema = Schema.read(_stream(buf[body:end]))
                r.schemas.setdefault(schema.id, schema)
            elif op == OP_CHANNEL:
                self.add_channel(Channel.read(_stream(buf[body:end])))
            elif op == OP_METADATA and not in_chunk:
                meta = Metadata.read(_stream(buf[body:end]))
                r.metadata[meta.name] = dict(meta.metadata)
            elif op == OP_STATISTICS and not in_chunk:
                r.statistics = Statistics.read(_stream(buf[body:end]))
            elif op == OP_FOOTER and not in_chunk:
                if buf[end:end + 8] != MAGIC:
                    raise ValueError(f"footer at byte {pos} is not followed by the MCAP magic")
                r.complete = True
                r.valid_bytes = end + 8
                return
            pos = end
            if not in_chunk:
                r.valid_bytes = pos

    def chunk(self, buf: bytes, body: int, end: int) -> None:
        _start, _end, size, crc, clen = _CHUNK_HEAD.unpack_from(buf, body)
        p = body + _CHUNK_HEAD.size
        compression = bytes(buf[p:p + clen]).decode()
        p += clen
        (rlen,) = _U64.unpack_from(buf, p)
        p += 8
        if p + rlen > end:
            raise ValueError(f"chunk at byte {body - 9} is cut short")
        raw = buf[p:p + rlen]
        if compression == "zstd":
            try:
                data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=size)
            except zstandard.ZstdError as exc:
                raise ValueError(f"chunk at byte {body - 9} does not decompress: {exc}") from exc
        elif compression == "lz4":

            data = lz4.frame.decompress(raw)
        elif compression == "":
            data = bytes(raw)
        else:
            raise ValueError(
                f"chunk at byte {body - 9} uses compression {compression!r}; "
                "accepted: zstd, lz4 or none"
            )
        if len(data) != size or (crc and zlib.crc32(data) != crc):
            raise ValueError(f"chunk at byte {body - 9} fails its size/CRC check")
        # Parse into a scratch result first so a bad record inside leaves no half chunk behind.
        before = {cid: len(d) for cid, d in self.keep.items()}
        count_before = self.result.message_count
        counts_before = dict(self.result.counts)
        try:
            self.records(data, 0, len(data), in_chunk=True)
        except Exception as exc:  # damaged input of any kind: roll the chunk back
            for cid, d in self.keep.items():
                n = before.get(cid, 0)
                for lst in (d.log_time_ns, d.publish_time_ns, d.sequence, d.payload):
                    del lst[n:]
            self.result.message_count = count_before
            self.result.counts = counts_before
            raise ValueError(f"chunk at byte {body - 9} holds a broken record: {exc}") from exc


def scan(buf: bytes, *, topics: Collection[str] | None = None) -> ScanResult:
    """Scan an MCAP file held in memory.

    Parameters
    ----------
    buf : bytes
        The whole file.
    topics : collection of str, optional
        Keep messages of these topics only (all when None); others are counted, not kept.

    Returns
    -------
    ScanResult
        Never raises for a damaged file: ``complete`` is False and ``problem`` says why.
        Raises ValueError only when ``buf`` does not start with the MCAP magic.
    """
    if buf[:8] != MAGIC:
        raise ValueError("does not start with the MCAP magic bytes 89 4D 43 41 50 30 0D 0A")
    result = ScanResult(valid_bytes=8)
    scanner = _Scanner(topics, result)
    try:
        scanner.records(buf, 8, len(buf), in_chunk=False)
        if not result.complete:
            result.problem = "file ends without a footer (not finished: crash or kill)"
    except Exception as exc:  # untrusted bytes: any parse failure ends the readable part
        result.problem = f"{type(exc).__name__} at byte {result.valid_bytes}: {exc}".rstrip(": ")
    return result
