"""A linear MCAP scanner that reads what it can: fast, and tolerant of damaged files.

mcap's own readers either need a finished file (``make_reader``) or raise part-way through a
truncated one; they also build one Python object per message, which caps reading at about
100 k messages/s. This scanner walks the records of an in-memory file once, decompresses each
chunk, and keeps the raw message payloads per channel, so callers can bulk-decode them
(``json.loads`` of one joined array per topic).

Damage: a top-level record that fails its checks (a chunk whose CRC, size or inner records are
wrong, an opcode outside the spec's, private ones included, a record whose fields do not fill
its length) is skipped when its length still frames it, that is when the next record starts
where it says; the skip is listed in ``ScanResult.damaged`` with the log times of the kept
messages on either side, so a gap is never silent. When the framing itself is lost (a length
that runs past the end or lands on no record) the scan stops there and ``problem`` says where
and why: everything after an unframed record is unreachable without guessing, and guessing
could invent messages. A finished file's summary section is read first for its schemas and
channels, so a damaged chunk that held a channel's record costs only that chunk's messages.

Record layout: MCAP spec (https://mcap.dev/spec): every record is ``opcode u8, length u64,
body``; a chunk body is ``start u64, end u64, uncompressed_size u64, crc u32, compression
str, records (u64-prefixed)``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection
from io import BytesIO
from typing import Any

import lz4.frame  # a dependency of mcap; read for files other writers compressed with lz4
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from backend.recording.scanned import ChannelData, Damage, ScanResult

__all__ = ["MAGIC", "ChannelData", "Damage", "ScanResult", "scan"]

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_DATA_END = 0x0F
_FOOTER_LENGTH = 20
# Records the scanner does not use, parsed only to check that their fields fill them (a
# chunk whose opcode byte was hit could otherwise pass for one and vanish unreported).
_CHECKED: dict[int, type[McapRecord]] = {
    0x01: Header, 0x08: ChunkIndex, 0x09: Attachment, 0x0A: AttachmentIndex,
    0x0D: MetadataIndex, 0x0E: SummaryOffset, OP_DATA_END: DataEnd,
}

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")
_MSG_HEADER_BYTES = _MSG.size


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def _read(cls: type[McapRecord], buf: bytes, body: int, end: int) -> Any:
    """``cls`` parsed from ``buf[body:end]``; ValueError unless its fields fill it exactly."""
    stream = _stream(buf[body:end])
    record = cls.read(stream)  # type: ignore[attr-defined]
    if stream.count != end - body:
        raise ValueError(f"{cls.__name__} record at byte {body - 9} has "
                         f"{end - body - stream.count} bytes its fields do not account for")
    return record


def _starts_record(buf: bytes, pos: int) -> bool:
    """True if a spec record fits at ``pos`` (or the file ends there): framing holds."""
    if pos == len(buf):
        return True
    if len(buf) - pos < 9:
        return False
    op, length = _REC.unpack_from(buf, pos)
    return 0x01 <= op <= OP_DATA_END and pos + 9 + length <= len(buf)


class _Scanner:
    def __init__(self, topics: Collection[str] | None, result: ScanResult) -> None:
        self.topics = None if topics is None else set(topics)
        self.result = result
        self.keep: dict[int, ChannelData] = {}  # channel id -> where its messages go
        self.skip: set[int] = set()
        self.chunked = False
        # The summary section's schemas and channels, used only for ids the data section's
        # own records (read first, they win) never declared.
        self.spare_schemas: dict[int, Schema] = {}
        self.spare_channels: dict[int, Channel] = {}
        self.last_ns: int | None = None  # latest log time kept so far
        self.open_damage: Damage | None = None  # waiting for the next kept message

    def add_channel(self, channel: Channel) -> None:
        r = self.result
        if channel.id in r.channels:
            return  # repeated in the summary section
        r.channels[channel.id] = channel
        if self.topics is None or channel.topic in self.topics:
            self.keep[channel.id] = r.data.setdefault(channel.id, ChannelData())
        else:
            self.skip.add(channel.id)

    def adopt(self, cid: int, pos: int) -> ChannelData | None:
        """A channel the data section never declared, from the summary; ValueError if none."""
        channel = self.spare_channels.get(cid)
        if channel is None:
            raise ValueError(f"message at byte {pos} on unknown channel id {cid}")
        spare = self.spare_schemas.get(channel.schema_id)
        if spare is not None:
            self.result.schemas.setdefault(spare.id, spare)
        self.add_channel(channel)
        return self.keep.get(cid)

    def prime(self, buf: bytes) -> None:
        """Read the summary section's schemas and channels of a finished file, if any."""
        foot = len(buf) - len(MAGIC) - 9 - _FOOTER_LENGTH
        if foot < len(MAGIC) or buf[-len(MAGIC):] != MAGIC or buf[foot] != OP_FOOTER:
            return
        (start,) = _U64.unpack_from(buf, foot + 9)
        pos = start
        try:
            while len(MAGIC) <= pos and pos + 9 <= foot:
                op, length = _REC.unpack_from(buf, pos)
                end = pos + 9 + length
                if end > foot:
                    return
                if op == OP_SCHEMA:
                    schema = _read(Schema, buf, pos + 9, end)
                    self.spare_schemas.setdefault(schema.id, schema)
                elif op == OP_CHANNEL:
                    channel = _read(Channel, buf, pos + 9, end)
                    self.spare_channels.setdefault(channel.id, channel)
                pos = end
        except Exception:  # a damaged summary: the data section's records still count
            return

    def walk(self, buf: bytes) -> None:
        """Read the top-level records after the magic; raise ValueError where framing ends."""
        r = self.result
        pos, stop = len(MAGIC), len(buf)
        while pos < stop:
            if stop - pos < 9:
                raise ValueError(f"incomplete record header at byte {pos}")
            op, length = _REC.unpack_from(buf, pos)
            body = pos + 9
            end = body + length
            if end > stop:
                raise ValueError(
                    f"record (opcode 0x{op:02x}) at byte {pos} needs {length} bytes, "
                    f"only {stop - body} left"
                )
            try:
                if self.record(buf, op, pos, body, end):
                    return  # the footer
            except Exception as exc:  # untrusted bytes: any failure is damage
                if not _starts_record(buf, end):
                    raise
                self.damaged(pos, end, exc)
            pos = end
            r.valid_bytes = pos

    def record(self, buf: bytes, op: int, pos: int, body: int, end: int) -> bool:
        """Take one top-level record; True for the footer (the end)."""
        r = self.result
        if op == OP_CHUNK:
            self.chunked = True
            self.chunk(buf, body, end)
        elif op == OP_MESSAGE:
            if self.chunked:  # a chunked writer puts every message in a chunk
                raise ValueError(f"message record at byte {pos} outside any chunk")
            before = {cid: len(d) for cid, d in self.keep.items()}
            self.records(buf, pos, end)
            self.kept(*self.new_times(before))
        elif op == OP_MESSAGE_INDEX:
            n = _U32.unpack_from(buf, body + 2)[0] if end - body >= 6 else -1
            if n % 16 or end - body != 6 + n:
                raise ValueError(f"message index at byte {pos} does not fill its length")
        elif op == OP_SCHEMA:
            schema = _read(Schema, buf, body, end)
            r.schemas.setdefault(schema.id, schema)
        elif op == OP_CHANNEL:
            self.add_channel(_read(Channel, buf, body, end))
        elif op == OP_METADATA:
            meta = _read(Metadata, buf, body, end)
            r.metadata[meta.name] = dict(meta.metadata)
        elif op == OP_STATISTICS:
            r.statistics = _read(Statistics, buf, body, end)
        elif op == OP_FOOTER:
            if end - body != _FOOTER_LENGTH or buf[end:end + 8] != MAGIC:
                raise ValueError(f"footer at byte {pos} is not followed by the MCAP magic")
            r.complete = True
            r.valid_bytes = end + 8
            return True
        elif op in _CHECKED:
            _read(_CHECKED[op], buf, body, end)
        else:
            # Private records (0x80..0xFF) included: gaitwise writes none, and a chunk whose
            # opcode byte was hit looks exactly like one, so it is reported, never dropped.
            raise ValueError(f"record with unknown opcode 0x{op:02x} at byte {pos}")
        return False

    def damaged(self, start: int, end: int, exc: Exception) -> None:
        d = self.open_damage
        if d is not None:  # nothing kept since the last damage: one gap
            d.end_byte, d.records = end, d.records + 1
            return
        reason = f"{type(exc).__name__}: {exc}" if not isinstance(exc, ValueError) else str(exc)
        d = Damage(start_byte=start, end_byte=end, reason=reason, after_ns=self.last_ns)
        self.result.damaged.append(d)
        self.open_damage = d

    def kept(self, lo: int | None, hi: int | None) -> None:
        """Messages with log times lo..hi were kept: close an open gap, advance the end."""
        if lo is None or hi is None:
            return
        if self.open_damage is not None:
            self.open_damage.before_ns = lo
            self.open_damage = None
        self.last_ns = hi if self.last_ns is None else max(self.last_ns, hi)

    def new_times(self, before: dict[int, int]) -> tuple[int | None, int | None]:
        """Earliest and latest log time kept since the list lengths ``before``."""
        lo = hi = None
        for cid, d in self.keep.items():
            new = d.log_time_ns[before.get(cid, 0):]
            if new:
                a, b = min(new), max(new)
                lo = a if lo is None else min(lo, a)
                hi = b if hi is None else max(hi, b)
        return lo, hi

    def records(self, buf: bytes, start: int, stop: int) -> None:
        """Read the records of a chunk (or one message) in ``buf[start:stop]``.

        Raises ValueError at a broken one.
        """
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
                if dest is None and cid not in self.skip and cid not in r.channels:
                    dest = self.adopt(cid, pos)
                if dest is not None:
                    dest.log_time_ns.append(log_t)
                    dest.publish_time_ns.append(pub_t)
                    dest.sequence.append(seq)
                    dest.payload.append(buf[body + _MSG_HEADER_BYTES:end])
            elif op == OP_SCHEMA:
                schema = Schema.read(_stream(buf[body:end]))
                r.schemas.setdefault(schema.id, schema)
            elif op == OP_CHANNEL:
                self.add_channel(Channel.read(_stream(buf[body:end])))
            pos = end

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
            self.records(data, 0, len(data))
        except Exception as exc:  # damaged input of any kind: roll the chunk back
            for cid, d in self.keep.items():
                n = before.get(cid, 0)
                for lst in (d.log_time_ns, d.publish_time_ns, d.sequence, d.payload):
                    del lst[n:]
            self.result.message_count = count_before
            self.result.counts = counts_before
            raise ValueError(f"chunk at byte {body - 9} holds a broken record: {exc}") from exc
        self.kept(*self.new_times(before))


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
        Never raises for a damaged file: skipped stretches are in ``damaged``; where the
        scan had to stop, ``complete`` is False and ``problem`` says why. Raises ValueError
        only when ``buf`` does not start with the MCAP magic.
    """
    if buf[:8] != MAGIC:
        raise ValueError("does not start with the MCAP magic bytes 89 4D 43 41 50 30 0D 0A")
    result = ScanResult(valid_bytes=8)
    scanner = _Scanner(topics, result)
    scanner.prime(buf)
    try:
        scanner.walk(buf)
        if not result.complete:
            result.problem = "file ends without a footer (not finished: crash or kill)"
    except Exception as exc:  # untrusted bytes: any parse failure ends the readable part
        result.problem = f"{type(exc).__name__} at byte {result.valid_bytes}: {exc}".rstrip(": ")
    return result
