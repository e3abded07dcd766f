"""The crash-safe MCAP recorder: every message of a run, at most one second at risk.

``Recorder`` is a sink: the runtime hands it every sample and event. Messages are JSON with
jsonschema schemas generated from ``backend.core.schemas`` (so Foxglove opens the files), grouped in
zstd chunks. Durability comes from two choices:

- the mcap writer never touches the disk itself: it writes into an in-memory buffer that the
  recorder pushes to the file (and optionally ``fsync``s) at least every ``flush_interval_s``
  (checked on every write, and by a small daemon thread when writes stop).
  A ``kill -9`` therefore loses at most the messages of the last interval; the complete chunks
  before it are readable and ``gaitwise recover`` turns the file into a finished one;
- an ``OSError`` (disk full, folder gone, permission) never propagates into the loop: the
  recorder records ``error``, calls ``on_error`` (the runtime turns it into an operator event),
  and stops writing. Bytes already on disk are never rewritten, so they stay recoverable.

Memory stays flat however long the run: the writer's chunk index (one entry per chunk, i.e.
per flush, ~600 B as Python objects: ~38 kB a minute) goes to an anonymous temporary file
beside the recording as the records the summary will hold (``_SpilledChunkIndexes``), and is
read back once, when ``close`` writes the summary.

Metadata record ``"gaitwise"`` (written first) holds version, full config (JSON), model hash,
course, seed and leg type; ``"gaitwise_summary"`` (written on close) holds what the catalogue
lists without reading messages: terrains, gait switches, operator commands, duration.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel

from backend.core.schemas import (
    CHANNELS,
    SCHEMA_VERSION,
    json_schema,
    sensors_msg,
    truth_msg,
)

log = logging.getLogger(__name__)

META_RUN = "gaitwise"
META_SUMMARY = "gaitwise_summary"
PROFILE = "gaitwise"


def gaitwise_version() -> str:
    """The installed gaitwise version (pyproject), or "0+unknown" when not installed."""

    try:
        return version("gaitwise")
    except PackageNotFoundError:
        return "0+unknown"


def recording_path(recordings_dir: Path | str, *, course: str, seed: int,
                   now: datetime | None = None) -> Path:
    """A sortable, unique file name: ``<dir>/<YYYYmmddTHHMMSSZ>-<course>-<seed>-<8 hex>.mcap``.

    Names sort by start time (UTC); the random suffix keeps runs started in the same second
    apart. The folder is not created here (the recorder does that and reports failure).
    """
    stamp = (now or datetime.now(UTC)).astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")
    safe_course = "".join(c if c.isalnum() or c in "_." else "_" for c in str(course)) or "run"
    return Path(recordings_dir) / f"{stamp}-{safe_course}-{int(seed)}-{uuid.uuid4().hex[:8]}.mcap"


def encode_metadata(metadata: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata is str -> str: strings stay, everything else becomes compact JSON."""
    out: dict[str, str] = {}
    for key, value in metadata.items():
        out[str(key)] = value if isinstance(value, str) else json.dumps(
            value, sort_keys=True, separators=(",", ":"), default=str)
    return out


# Frame times between these are wall-clock (Unix) stamps, not times from a log's own zero.
_EPOCH_FROM_NS = int(datetime(2000, 1, 1, tzinfo=UTC).timestamp()) * 1_000_000_000
_EPOCH_TO_NS = int(datetime(2100, 1, 1, tzinfo=UTC).timestamp()) * 1_000_000_000


def imported_metadata(first_t_ns: int) -> dict[str, str]:
    """The start-time metadata of an imported log: ``started_utc`` is when the log began
    (its first frame) when its times are Unix stamps, and ``imported_utc`` when it was
    imported. (The recorder's own ``started_utc`` is its opening time: for an import, the
    import's, which ``gaitwise recordings`` listed as the run's start.)"""
    now = datetime.now(UTC).isoformat(timespec="seconds")
    out = {"imported_utc": now}
    if _EPOCH_FROM_NS <= first_t_ns < _EPOCH_TO_NS:
        out["started_utc"] = datetime.fromtimestamp(first_t_ns / 1e9, UTC).isoformat(
            timespec="seconds")
    return out


def decode_metadata(raw: Mapping[str, str]) -> dict[str, Any]:
    """``encode_metadata`` undone: values back from JSON where they were JSON.

    A value that does not parse as JSON is a string and stays one.
    """
    out: dict[str, Any] = {}
    for k, v in raw.items():
        try:
            out[k] = json.loads(v) if v[:1] in "{[0123456789-tfn" else v
        except ValueError:
            out[k] = v
    return out


class _BufferStream:
    """What the mcap writer writes into: memory only; ``push`` moves bytes to the file.

    ``tell`` counts every byte accepted so the writer's offsets (chunk and summary indexes)
    match the file exactly as long as pushes succeed.
    """

    def __init__(self, raw: IO[bytes]) -> None:
        self.raw = raw
        self.buffer = bytearray()
        self.position = 0
        self.on_disk = 0

    def write(self, data: bytes) -> int:
        self.buffer += data
        self.position += len(data)
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        """Called by ``Writer.flush``; the recorder decides when bytes really go out."""

    def push(self, *, fsync: bool) -> None:
        data = bytes(self.buffer)
        self.buffer.clear()
        done = 0
        try:
            while done < len(data):
                n = self.raw.write(data[done:] if done else data)
                if n is None or n <= 0:
                    raise OSError(errno.EIO, "write made no progress")
                done += n
        finally:
            self.on_disk += done
        if fsync:
            self.raw.flush()
            os.fsync(self.raw.fileno())


class _RawRecord:
    """One record already serialized: what ``Writer.finish`` asks of a chunk index."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, stream: RecordBuilder) -> None:
        stream.write(self.data)


class _SpilledChunkIndexes:
    """The mcap writer's list of chunk indexes, kept in a file instead of memory.

    ``Writer`` appends one ``ChunkIndex`` per chunk it closes and iterates them once, in
    ``finish``, writing each into the summary. This stands in for that list: ``append``
    serializes the record (the very bytes the summary gets, ~150 B) to ``file``; iterating
    reads them back in order. The file is scratch: a crash loses nothing with it (``gaitwise
    recover`` rebuilds indexes from the data section), so it is buffered and never fsynced.
    """

    def __init__(self, file: IO[bytes]) -> None:
        self._file = file
        self.count = 0

    def append(self, index: ChunkIndex) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self._file.write(builder.end())
        self.count += 1

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[_RawRecord]:
        self._file.flush()
        self._file.seek(0)
        while True:
            head = self._file.read(9)  # opcode (1) + record length (8, little-endian)
            if not head:
                return
            length = int.from_bytes(head[1:9], "little")
            body = self._file.read(length)
            if len(head) < 9 or len(body) < length:
                raise OSError(errno.EIO, "chunk index scratch file is truncated")
            yield _RawRecord(head + body)

    def close(self) -> None:
        self._file.close()


class Recorder:
    """Records a run to MCAP; a context manager and a runtime sink.

    Parameters
    ----------
    path : Path or str
        Output file; its folder is created. Overwritten if it exists.
    metadata : dict
        Run metadata (config, model hash, course, seed, leg type, ...); non-string values are
        stored as JSON. Version and schema version are added.
    flush_interval_s : float
        Longest time (s, wall clock) a message stays in memory before reaching the file.
    fsync : bool
        Also ``os.fsync`` on every flush (survives power loss, not only a killed process).
    on_error : callable(str), optional
        Called once with a readable message when writing fails; recording then stops.
    chunk_size : int
        Uncompressed bytes per chunk before it is closed regardless of time.
    opener : callable(Path) -> binary file, optional
        Opens the output (tests inject a file that fails like a full disk).
    clock : callable() -> float
        Monotonic seconds, for the flush interval.
    background_flush : bool
        Also flush from a small daemon thread, so messages reach the file within the interval
        even when writes stop (a stalled source, a paused replay), not only on the next write.

    Attributes
    ----------
    error : str or None
        Why recording stopped, once it has (a sentence for the operator).
    reason : str or None
        The short cause of ``error`` (``"write failed: No space left on device (ENOSPC)"``).
    message_count : int
        Messages accepted.
    messages_kept : int
        Messages in complete chunks on disk: what ``gaitwise recover`` gets back if the file
        is never finished (every accepted message once ``close`` succeeded).
    """

    def __init__(self, path: Path | str, *, metadata: Mapping[str, Any],
                 flush_interval_s: float = 1.0, fsync: bool = False,
                 on_error: Callable[[str], None] | None = None, chunk_size: int = 512 * 1024,
                 opener: Callable[[Path], IO[bytes]] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 background_flush: bool = True) -> None:
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0 s, got {flush_interval_s}")
        self.path = Path(path)
        self.metadata = encode_metadata({
            "version": gaitwise_version(), "schema_version": SCHEMA_VERSION,
            "started_utc": datetime.now(UTC).isoformat(timespec="seconds"), **metadata,
        })
        self.flush_interval_s = float(flush_interval_s)
        self.fsync = fsync
        self.on_error = on_error
        self.chunk_size = int(chunk_size)
        self._opener = opener or (lambda p: open(p, "wb", buffering=0))  # noqa: SIM115
        self._clock = clock
        self._lock = threading.RLock()  # on_error may call back in
        self._raw: IO[bytes] | None = None
        self._stream: _BufferStream | None = None
        self._writer: Writer | None = None
        self._index_file: _SpilledChunkIndexes | None = None
        self._channel_ids: dict[str, int] = {}
        self._last_flush = 0.0
        self._dirty = False
        self._background = background_flush
        self._stop_flusher = threading.Event()
        self._flusher: threading.Thread | None = None
        self.error: str | None = None
        self.reason: str | None = None
        self.message_count = 0
        self.messages_kept = 0
        self._kept_last_ns: int | None = None
        self.closed = False
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        # What the catalogue lists without reading messages.
        self._truth_terrains: list[str] = []
        self._estimated_terrains: list[str] = []
        self._gaits: list[str] = []
        self._gait_switches = 0
        self._operator_commands = 0

    # -- lifecycle ------------------------------------------------------------------------
    def __enter__(self) -> Recorder:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def ok(self) -> bool:
        """True while the recorder is open and writing."""
        return self._writer is not None and self.error is None

    def open(self) -> None:
        """Create the file, write header and run metadata. Failure sets ``error``."""
        if self._writer is not None or self.error is not None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._raw = self._opener(self.path)
            self._stream = _BufferStream(self._raw)
            self._writer = Writer(self._stream,  # type: ignore[arg-type]  # duck-typed IO
                                  chunk_size=self.chunk_size,
                                  compression=CompressionType.ZSTD)
            self._spill_chunk_index(self._writer)
            self._writer.start(profile=PROFILE, library=f"gaitwise {gaitwise_version()}")
            self._writer.add_metadata(META_RUN, self.metadata)
            self._push()
        except OSError as exc:
            self._fail(exc, "cannot create the recording")
            return
        if self._background:
            self._flusher = threading.Thread(target=self._flush_loop, daemon=True,
                                             name=f"gaitwise-recorder-{self.path.name}")
            self._flusher.start()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer). Never raises for I/O problems."""
        self._stop_flusher.set()
        flusher = self._flusher
        if flusher is not None and flusher is not threading.current_thread():
            flusher.join(timeout=5.0)
        with self._lock:
            if self.closed:
                return
            self.closed = True
            writer = self._writer
            if writer is not None:
                try:
                    writer.add_metadata(META_SUMMARY, encode_metadata(self.summary()))
                    writer.finish()
                    self._push()
                except OSError as exc:
                    self._fail(exc, "cannot finish the recording")
            self._writer = None
            self._close_raw()

    def _spill_chunk_index(self, writer: Writer) -> None:
        """Swap the writer's in-memory chunk index list for ``_SpilledChunkIndexes``.

        ``Writer`` keeps it in a private attribute (mcap 1.6: ``__chunk_indices``); if a
        future mcap renames it, the list stays in memory (correct files, growing memory),
        which ``tests/backend/recording/test_recording_memory.py`` would report.
        """
        attr = "_Writer__chunk_indices"
        current = getattr(writer, attr, None)
        if not isinstance(current, list) or current:
            log.warning("mcap Writer has no empty %s list; its chunk index stays in memory", attr)
            return
        scratch = tempfile.TemporaryFile(dir=self.path.parent, prefix=f".{self.path.name}.")
        self._index_file = _SpilledChunkIndexes(scratch)
        setattr(writer, attr, self._index_file)

    # -- writing --------------------------------------------------------------------------
    def write(self, topic: str, model: BaseModel, log_time_ns: int | None = None) -> bool:
        """Record one message; returns False once recording has stopped.

        Parameters
        ----------
        topic : str
            One of ``backend.core.schemas.CHANNELS``.
        model : pydantic model
            An instance of ``CHANNELS[topic]``.
        log_time_ns : int, optional
            MCAP log time; defaults to ``model.t_ns``.
        """
        expected = CHANNELS.get(topic)
        if expected is None:
            raise ValueError(f"unknown recording topic {topic!r}; accepted: {sorted(CHANNELS)}")
        if not isinstance(model, expected):
            raise ValueError(
                f"topic {topic} takes {expected.__name__}, got {type(model).__name__}")
        t_ns = int(log_time_ns if log_time_ns is not None else model.t_ns)  # type: ignore[attr-defined]
        if not 0 <= t_ns < 1 << 64:
            raise ValueError(f"MCAP log time must be within 0..2**64-1 ns, got {t_ns} on {topic}")
        data = model.model_dump_json().encode()
        with self._lock:
            writer = self._writer
            if writer is None:
                return False
            self._note(topic, model, t_ns)
            try:
                cid = self._channel_ids.get(topic)
                if cid is None:
                    cid = self._register(writer, topic, expected)
                writer.add_message(cid, log_time=t_ns, publish_time=t_ns,
                                   sequence=self.message_count, data=data)
                self.message_count += 1
                self._dirty = True
                now = self._clock()
                if now - self._last_flush >= self.flush_interval_s:
                    writer.flush()
                    self._push()
            except OSError as exc:
                self._fail(exc, "write failed")
                return False
        return True

    def write_ros2(self, topic: str, type_name: str, msgdef: str, data: bytes, *,
                   log_time_ns: int, publish_time_ns: int) -> bool:
        """Record one ROS 2 message as received: CDR bytes on a ``cdr`` channel with its
        ``ros2msg`` schema, so the file opens in Foxglove as ROS data and ``import-ros2``
        reads it like a bag. Returns False once recording has stopped.

        Parameters
        ----------
        topic : str
            The ROS topic (``/imu/data``); must not be one of the JSON ``CHANNELS``.
        type_name, msgdef : str
            ``sensor_msgs/msg/Imu`` and its full definition (dependencies included).
        log_time_ns, publish_time_ns : int
            Receipt (this machine's wall clock) and the message's own stamp (robot clock).
        """
        if topic in CHANNELS:
            raise ValueError(f"ROS 2 topic {topic!r} would shadow the gaitwise channel")
        for what, t in (("log", log_time_ns), ("publish", publish_time_ns)):
            if not 0 <= int(t) < 1 << 64:
                raise ValueError(f"MCAP {what} time must be within 0..2**64-1 ns, got {t}")
        with self._lock:
            writer = self._writer
            if writer is None:
                return False
            try:
                cid = self._channel_ids.get(topic)
                if cid is None:
                    sid = writer.register_schema(type_name, encoding="ros2msg",
                                                 data=msgdef.encode())
                    cid = writer.register_channel(topic, message_encoding="cdr",
                                                  schema_id=sid)
                    self._channel_ids[topic] = cid
                writer.add_message(cid, log_time=int(log_time_ns),
                                   publish_time=int(publish_time_ns),
                                   sequence=self.message_count, data=bytes(data))
                self.message_count += 1
                self._dirty = True
                if self._clock() - self._last_flush >= self.flush_interval_s:
                    writer.flush()
                    self._push()
            except OSError as exc:
                self._fail(exc, "write failed")
                return False
        return True

    def record_sample(self, sample: Any) -> None:
        """Record a ``backend.sources.base.Sample``: /robot/sensors and, if known, /robot/truth."""
        self.write("/robot/sensors", sensors_msg(sample.frame, sample.gait))
        if sample.truth is not None:
            self.write("/robot/truth", truth_msg(sample.truth))

    def flush(self) -> None:
        """Push everything accepted so far to the file now (closes the open chunk)."""
        with self._lock:
            if self._writer is None:
                return
            try:
                self._writer.flush()
                self._push()
            except OSError as exc:
                self._fail(exc, "flush failed")

    def summary(self) -> dict[str, Any]:
        """The ``gaitwise_summary`` metadata: what this run contains so far."""
        return {
            "messages": self.message_count,
            "start_ns": self.first_ns, "end_ns": self.last_ns,
            "terrains": self._truth_terrains, "estimated_terrains": self._estimated_terrains,
            "gaits": self._gaits, "gait_switches": self._gait_switches,
            "operator_commands": self._operator_commands,
        }

    def status(self) -> dict[str, Any]:
        """Where this recording stands, for the console state, health and the shutdown line.

        ``status`` is ``recording``, ``finished`` or ``failed`` (``reason`` says why);
        ``messages_kept`` and ``kept_until_s`` (seconds since its first message) are what the
        file holds in complete chunks, i.e. what ``gaitwise recover`` would get from it.
        """
        if self.error is not None:
            status = "failed"
        elif self.closed:
            status = "finished"
        else:
            status = "recording"
        first, last = self.first_ns, self._kept_last_ns
        until = (last - first) / 1e9 if first is not None and last is not None else None
        return {"status": status, "path": str(self.path), "reason": self.reason,
                "messages": self.message_count, "messages_kept": self.messages_kept,
                "kept_until_s": until}

    # -- internals ------------------------------------------------------------------------
    def _register(self, writer: Writer, topic: str, model: type[BaseModel]) -> int:
        schema = json.dumps(json_schema(model), sort_keys=True).encode()
        sid = writer.register_schema(model.__name__, encoding="jsonschema", data=schema)
        cid = writer.register_channel(topic, message_encoding="json", schema_id=sid)
        self._channel_ids[topic] = cid
        return cid

    def _note(self, topic: str, model: Any, t_ns: int) -> None:
        if self.first_ns is None or t_ns < self.first_ns:
            self.first_ns = t_ns
        if self.last_ns is None or t_ns > self.last_ns:
            self.last_ns = t_ns
        if topic == "/robot/sensors":
            if not self._gaits or self._gaits[-1] != model.gait:
                if model.gait not in self._gaits:
                    self._gaits.append(model.gait)
        elif topic == "/robot/truth":
            if model.terrain not in self._truth_terrains:
                self._truth_terrains.append(model.terrain)
        elif topic == "/pipeline/terrain":
            if model.terrain not in self._estimated_terrains:
                self._estimated_terrains.append(model.terrain)
        elif topic == "/pipeline/gait":
            self._gait_switches += bool(model.switched)
        elif topic == "/operator/command":
            self._operator_commands += 1

    def _push(self) -> None:
        assert self._stream is not None
        # Every accepted message is in a closed chunk by now (callers flush or finish the
        # writer first), so once the push succeeds they are all recoverable.
        accepted, last_ns = self.message_count, self.last_ns
        self._stream.push(fsync=self.fsync)
        self.messages_kept, self._kept_last_ns = accepted, last_ns
        self._last_flush = self._clock()
        self._dirty = False

    def _flush_loop(self) -> None:
        tick = min(0.25, self.flush_interval_s / 4)
        while not self._stop_flusher.wait(tick):
            with self._lock:
                writer = self._writer
                if writer is None:
                    return
                if self._dirty and self._clock() - self._last_flush >= self.flush_interval_s:
                    try:
                        writer.flush()
                        self._push()
                    except OSError as exc:
                        self._fail(exc, "flush failed")
                        return

    def _close_raw(self) -> None:
        index, self._index_file = self._index_file, None
        if index is not None:
            try:
                index.close()
            except OSError:
                log.debug("closing the chunk index scratch file failed", exc_info=True)
        raw, self._raw = self._raw, None
        if raw is not None:
            try:
                raw.close()
            except OSError:
                log.debug("closing %s failed", self.path, exc_info=True)

    def _fail(self, exc: OSError, what: str) -> None:
        self._writer = None
        self._close_raw()
        reason = exc.strerror or str(exc)
        code = errno.errorcode.get(exc.errno or 0, "")
        kept = self._stream.on_disk if self._stream else 0
        self.reason = f"{what}: {reason}" + (f" ({code})" if code else "")
        self.error = (
            f"recording to {self.path} stopped: {what}: {reason}"
            f"{f' ({code})' if code else ''}. The live run continues unrecorded; the "
            f"{kept} bytes already written are kept"
            + (f" — make them a valid file with `gaitwise recover {self.path} OUT.mcap`"
               if kept else "")
        )
        log.error(self.error)
        if self.on_error is not None:
            try:
                self.on_error(self.error)
            except Exception:  # a failing callback must not take the loop down either
                log.exception("recorder on_error callback failed")


def describe_outcome(status: Mapping[str, Any]) -> str:
    """One line for the operator on a ``Recorder.status()``: finished, or failed with what
    the file still holds (what ``gaitwise recover`` would get)."""
    path, kept = status["path"], int(status.get("messages_kept") or 0)
    if status["status"] == "failed":
        until = status.get("kept_until_s")
        held = (f"{kept} messages up to {until:.1f} s kept (`gaitwise recover {path} OUT.mcap` "
                "makes them a valid file)" if kept and until is not None else "nothing kept")
        return f"recording {path} failed: {status.get('reason') or 'unknown error'}; {held}"
    if status["status"] == "finished":
        return f"recording finished: {path} ({kept} messages)"
    return f"recording {path}: {int(status.get('messages') or 0)} messages so far"
