"""Reading gaitwise recordings: metadata, messages per topic, sensors as a ``FrameBlock``.

``Recording.open(path)`` reads the file once (never writes to it) with the tolerant scanner
and bulk-decodes payloads per topic: one ``json.loads`` over a joined array, which reads
several hundred thousand messages per second where mcap's per-message reader with a JSON
decoder manages about 100 k. Sensors become columns (``SensorTrack``) ready for replay and
batch pipeline runs.

An unfinished file (crash, kill -9, disk full) raises ``UnfinishedRecordingError`` that says
how to recover it, and a damaged one (a stretch that fails its checks was skipped)
``DamagedRecordingError``, unless ``allow_unfinished=True`` (then its readable part is read
and ``problem`` says what is missing). A recovered file whose summary lists gaps gets a note;
channels gaitwise does not know are ignored with a note.
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from backend.core.samples import Truth
from backend.core.schemas import CHANNELS
from backend.recording.errors import (
    DamagedRecordingError,
    MissingChannelError,
    NotMcapError,
    RecordingError,
    UnfinishedRecordingError,
)
from backend.recording.frame_check import forward_in_time, frame_problems, problems_note
from backend.recording.scan import MAGIC, ChannelData, Damage, ScanResult, scan
from backend.recording.writer import META_RUN, META_SUMMARY, decode_metadata
from pipeline.frames import FrameBlock
from pipeline.windows import log_rate_hz

SENSORS = "/robot/sensors"
TRUTH = "/robot/truth"


def read_file_bytes(path: Path | str, *, what: str = "recording") -> bytes:
    """The bytes of an MCAP file; NotMcapError (naming the problem) for anything else.

    ``what`` names the file in the messages (``"recording"``, ``"ROS 2 bag"``).
    """
    p = Path(path)
    if not p.exists():
        raise NotMcapError(f"{what} {p} does not exist; give the path of a .mcap file")
    if p.is_dir():
        raise NotMcapError(f"{what} {p} is a directory; give the path of a .mcap file")
    with open(p, "rb") as f:  # read-only: reading never modifies a recording
        buf = f.read()
    if not buf:
        raise NotMcapError(f"{what} {p} is empty (0 bytes); expected an MCAP file")
    if len(buf) < 8 or buf[:8] != MAGIC:
        raise NotMcapError(
            f"{p} is not an MCAP file: it starts with {buf[:8]!r}, an MCAP file starts with "
            f"{MAGIC!r} (record runs with `gaitwise simulate -o run.mcap`, convert ROS 2 bags "
            "with `gaitwise import-ros2`, plain CSV logs with `gaitwise import-csv`)"
        )
    return buf


def damage_text(damaged: Sequence[Damage]) -> str:
    """One line on skipped stretches: how many, and the time between the kept messages."""
    spans = ", ".join(
        _gap_span({"after_ns": d.after_ns, "before_ns": d.before_ns}) for d in damaged[:5])
    more = f" and {len(damaged) - 5} more" if len(damaged) > 5 else ""
    return f"{len(damaged)} damaged stretch(es) skipped, nothing read {spans}{more}"


def _gap_span(gap: dict[str, Any]) -> str:
    a, b = gap.get("after_ns"), gap.get("before_ns")
    left = "the start" if a is None else f"{a / 1e9:.3f} s"
    right = "the end" if b is None else f"{b / 1e9:.3f} s"
    return f"between {left} and {right}"


_FAST_JSON = msgspec.json.Decoder()


def decode_json_payloads(payloads: Sequence[bytes], *, topic: str, first: int = 0
                         ) -> list[dict[str, Any]]:
    """Decode JSON payloads in bulk (one parse of a joined array); names a broken message
    (numbered from ``first``: the payloads may be a slice of the channel's).

    msgspec parses first (2.7x faster than ``json`` on 180 000 /robot/sensors messages, the
    same values: equal floats, ints stay ints); anything it refuses (NaN/Infinity tokens,
    numbers out of float range, lone surrogates, broken JSON) goes to ``json``, which decides
    as before and names the broken message.
    """
    if not payloads:
        return []
    joined = b"[" + b",".join(payloads) + b"]"
    try:
        fast: list[dict[str, Any]] = _FAST_JSON.decode(joined)
        return fast
    except msgspec.MsgspecError:
        pass
    try:
        out: list[dict[str, Any]] = json.loads(joined)
        return out
    except ValueError:
        for i, p in enumerate(payloads):
            try:
                json.loads(p)
            except ValueError as exc:
                raise RecordingError(
                    f"message {first + i} on {topic} is not valid JSON ({exc}); expected one "
                    f"{CHANNELS[topic].__name__ if topic in CHANNELS else 'JSON'} object"
                ) from None
        raise


@dataclass(frozen=True)
class SensorTrack:
    """The /robot/sensors channel in columns.

    Attributes
    ----------
    block : FrameBlock
        n frames in time order.
    gaits : list of str, length n
        The gait each frame was walked with.
    problems : dict[str, int]
        Frames the pipeline cannot use, by reason (``backend.recording.frame_check``);
        ``time_backwards`` ones are not in ``block``.
    unusable : int
        Frames with any of those problems.
    file_frames : int
        Frames in the recording, dropped ones included.
    """

    block: FrameBlock
    gaits: list[str]
    problems: dict[str, int] = field(default_factory=dict)
    unusable: int = 0
    file_frames: int = 0

    def problems_note(self) -> str | None:
        """One line on the frames that cannot be used, or None when every frame can."""
        return problems_note(self.problems, self.unusable, self.file_frames or len(self),
                             gaits=self.gaits)

    def __len__(self) -> int:
        return len(self.block)

    def index_at(self, t_ns: int) -> int:
        """Index of the first frame at or after ``t_ns``."""
        return int(np.searchsorted(self.block.t_ns, t_ns, side="left"))


INT64_MAX = (1 << 63) - 1


def check_times_ns(times: Sequence[Any], *, topic: str, first: int = 0) -> None:
    """RecordingError naming the first ``t_ns`` that is not an integer in 0..2**63-1
    (messages numbered from ``first``).

    Times become int64 columns; a value past int64 (a corrupt or hand-made file) would
    otherwise surface as an OverflowError deep inside numpy.
    """
    for i, t in enumerate(times):
        if type(t) is not int or not 0 <= t <= INT64_MAX:
            raise RecordingError(
                f"{topic} message {first + i} has t_ns {t!r}; expected integer nanoseconds within "
                f"0..{INT64_MAX} (int64)")


# Messages decoded at a time by ``Recording.chunks`` (``sensors`` reads through it): the
# decoded dicts (~1.6 KB a sensor frame) are the reader's largest cost, so only this many
# live at once.
SENSOR_CHUNK = 20_000


def frames_rate_hz(t_ns: NDArray[np.int64]) -> float:
    """Frames' rate (Hz) over the first ``SENSOR_CHUNK`` of them (``log_rate_hz``): what a
    window model is checked against, measured the same on a recording not yet decoded
    (``Recording.frame_rate_hz``) and on a decoded track."""
    return log_rate_hz(np.asarray(t_ns)[:SENSOR_CHUNK])


def sensor_columns(rows: Sequence[dict[str, Any]], *, first: int = 0
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64], list[str]]:
    """(flat (n, 20) values, t_ns, gaits) of decoded /robot/sensors messages (messages
    numbered from ``first`` in errors); RecordingError naming a bad field."""
    n = len(rows)
    try:
        bad = [i for i, r in enumerate(rows)
               if len(r["leg_angle_rad"]) != 6 or len(r["motor_current_a"]) != 6
               or len(r["accel_mps2"]) != 3 or len(r["gyro_radps"]) != 3]
        if bad:
            raise ValueError(f"message {first + bad[0]} has arrays of the wrong length")
        # One (n, 20) array from flat rows is ~2x faster than a column at a time; None (JSON
        # null, which is how NaN travels) becomes NaN with dtype=float.
        flat = np.array([r["leg_angle_rad"] + r["motor_current_a"] + r["accel_mps2"]
                         + r["gyro_radps"] + [r["battery_v"], r["battery_a"]] for r in rows],
                        dtype=np.float64).reshape(n, 20)
        times = [r["t_ns"] for r in rows]
        check_times_ns(times, topic=SENSORS, first=first)
        t_ns = np.array(times, dtype=np.int64)
        gaits = [r["gait"] for r in rows]
    except RecordingError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(
            f"/robot/sensors messages do not match SensorsMsg ({type(exc).__name__}: {exc}); "
            "expected t_ns, leg_angle_rad[6], motor_current_a[6], accel_mps2[3], "
            "gyro_radps[3], battery_v, battery_a, gait"
        ) from None
    return flat, t_ns, gaits


def sensors_from_dicts(rows: Sequence[dict[str, Any]]) -> SensorTrack:
    """Columns from decoded /robot/sensors messages; RecordingError naming a bad field."""
    return sensor_track(*sensor_columns(rows))


def sensor_track(flat: NDArray[np.float64], t_ns: NDArray[np.int64], gaits: list[str]
                 ) -> SensorTrack:
    """The track of ``sensor_columns``' columns: frames back in time dropped, problems
    counted."""
    n = len(t_ns)
    # Frames that go back in time are dropped, never re-sorted (frame_check explains why).
    keep = forward_in_time(t_ns)
    backwards = n - int(np.count_nonzero(keep))
    if backwards:
        t_ns, flat = t_ns[keep], flat[keep]
        gaits = [g for g, k in zip(gaits, keep.tolist(), strict=True) if k]
    problems, unusable = frame_problems(flat[:, :18], gaits, backwards=backwards)
    block = FrameBlock(
        t_ns=t_ns, leg_angle_rad=flat[:, 0:6], motor_current_a=flat[:, 6:12],
        accel_mps2=flat[:, 12:15], gyro_radps=flat[:, 15:18], battery_v=flat[:, 18],
        battery_a=flat[:, 19],
    )
    return SensorTrack(block=block, gaits=gaits, problems=problems, unusable=unusable,
                       file_frames=n)


@dataclass
class Recording:
    """A recording read into memory.

    Attributes
    ----------
    path : Path
    complete : bool
        False for an unfinished file read with ``allow_unfinished``.
    problem : str or None
        What is wrong with an unfinished file.
    metadata : dict
        The ``gaitwise`` run metadata (config decoded from JSON), empty when absent.
    summary : dict
        The ``gaitwise_summary`` metadata, empty for unfinished or foreign files.
    notes : list of str
        Things the reader ignored (unknown channels, non-JSON encodings).
    """

    path: Path
    complete: bool
    problem: str | None
    metadata: dict[str, Any]
    summary: dict[str, Any]
    notes: list[str] = field(default_factory=list)
    _scan: ScanResult | None = field(default=None, repr=False)
    _decoded: dict[str, list[dict[str, Any]]] = field(default_factory=dict, repr=False)

    @classmethod
    def open(cls, path: Path | str, *, topics: Collection[str] | None = None,
             allow_unfinished: bool = False) -> Recording:
        """Read ``path``; only ``topics`` are kept (all known channels when None)."""
        p = Path(path)
        buf = read_file_bytes(p)
        result = scan(buf, topics=topics)
        fix = f"`gaitwise recover {p} {p.with_name(p.stem + '-recovered.mcap')}`"
        if not result.complete and not allow_unfinished:
            raise UnfinishedRecordingError(
                f"recording {p} is unfinished or truncated ({result.problem}); its "
                f"{result.message_count} complete messages can be saved with {fix}"
            )
        if result.damaged and not allow_unfinished:
            first = result.damaged[0]
            raise DamagedRecordingError(
                f"recording {p} is damaged: {len(result.damaged)} stretch(es) fail their "
                f"checks, the first at bytes {first.start_byte}..{first.end_byte} "
                f"({first.reason}); {fix} saves the rest and reports the gaps"
            )
        problem = result.problem
        if result.damaged:
            problem = "; ".join([*([problem] if problem else []), damage_text(result.damaged)])
        rec = cls(path=p, complete=result.complete, problem=problem,
                  metadata=decode_metadata(result.metadata.get(META_RUN, {})),
                  summary=decode_metadata(result.metadata.get(META_SUMMARY, {})),
                  _scan=result)
        gaps = rec.summary.get("gaps")
        if gaps and isinstance(gaps, list):
            rec.notes.append(
                f"recovered recording: {len(gaps)} stretch(es) were damaged and skipped, so "
                "its data has gaps: " + ", ".join(_gap_span(g) for g in gaps[:5]))
        rec._note_unknown()
        return rec

    def _note_unknown(self) -> None:
        assert self._scan is not None
        counts: dict[str, int] = {}
        for cid, ch in self._scan.channels.items():
            if ch.topic not in CHANNELS or ch.message_encoding != "json":
                counts[f"{ch.topic} ({ch.message_encoding})"] = self._scan.counts.get(cid, 0)
        if counts:
            listed = ", ".join(f"{t}: {n} messages" for t, n in sorted(counts.items()))
            self.notes.append(f"ignored channels gaitwise does not read: {listed}")

    # -- contents -------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, int]:
        """Message count per known topic that was read."""
        assert self._scan is not None
        return {t: n for t, n in self._scan.topics().items() if t in CHANNELS}

    def raw(self, topic: str) -> ChannelData:
        """Log times and raw payloads of ``topic``."""
        assert self._scan is not None
        return self._scan.topic_data(topic)

    def messages(self, topic: str) -> list[dict[str, Any]]:
        """Decoded JSON messages of a known ``topic`` in time order (cached)."""
        if topic not in CHANNELS:
            raise ValueError(f"unknown topic {topic!r}; gaitwise channels: {sorted(CHANNELS)}")
        if topic not in self._decoded:
            self._decoded[topic] = decode_json_payloads(self.raw(topic).payload, topic=topic)
        return self._decoded[topic]

    def _ros2_hint(self) -> str:
        """What to do with a file of ROS 2 messages (no gaitwise channels), else ""."""
        assert self._scan is not None
        ros = sorted({ch.topic for ch in self._scan.channels.values()
                      if ch.message_encoding == "cdr" and ch.topic not in CHANNELS})
        if not ros:
            return ""
        shown = ", ".join(ros[:5]) + (", ..." if len(ros) > 5 else "")
        return (f"; it holds ROS 2 messages ({shown}): a ROS 2 bag? `gaitwise import-ros2 "
                f"{self.path} -o RUN.mcap` makes a gaitwise recording of it")

    def chunks(self, topic: str) -> Iterator[tuple[int, list[dict[str, Any]]]]:
        """The decoded messages of ``topic`` ``SENSOR_CHUNK`` at a time, as (index of the
        first, messages), not kept (``messages`` keeps them): for reading a long channel
        into columns without holding all its dicts at once."""
        if topic not in CHANNELS:
            raise ValueError(f"unknown topic {topic!r}; gaitwise channels: {sorted(CHANNELS)}")
        if topic in self._decoded:
            yield 0, self._decoded[topic]
            return
        payloads = self.raw(topic).payload
        for a in range(0, len(payloads), SENSOR_CHUNK):
            yield a, decode_json_payloads(payloads[a:a + SENSOR_CHUNK], topic=topic, first=a)

    def models(self, topic: str) -> list[Any]:
        """Messages of ``topic`` validated into their ``backend.core.schemas`` models (slower)."""
        model = CHANNELS[topic] if topic in CHANNELS else None
        if model is None:
            raise ValueError(f"unknown topic {topic!r}; gaitwise channels: {sorted(CHANNELS)}")
        return [model.model_validate(m) for m in self.messages(topic)]

    def sensors(self) -> SensorTrack:
        """The /robot/sensors channel as columns; MissingChannelError when it has none.

        Decoded ``SENSOR_CHUNK`` messages at a time into columns, and the decoded messages
        not kept (``messages(SENSORS)`` keeps them): an hour of a 500 Hz log would otherwise
        hold ~3 GB of dicts at once to make ~0.3 GB of columns.
        """
        if not (self._decoded.get(SENSORS) or self.raw(SENSORS).payload):
            raise MissingChannelError(
                f"recording {self.path} has no {SENSORS} messages (topics: "
                f"{sorted(self.topics) or 'none'}); replay needs the sensor channel"
                + self._ros2_hint())
        try:  # (decoded before by ``messages``: those, as one chunk)
            parts = [sensor_columns(rows, first=a) for a, rows in self.chunks(SENSORS)]
            return sensor_track(np.concatenate([f for f, _, _ in parts]),
                                np.concatenate([t for _, t, _ in parts]),
                                [g for _, _, gs in parts for g in gs])
        except RecordingError as exc:
            raise RecordingError(f"recording {self.path}: {exc}") from None

    def frame_rate_hz(self) -> float:
        """The sensor frames' rate (Hz) over the first ``SENSOR_CHUNK`` frames (steps over
        200 ms are gaps, not frames: ``log_rate_hz``); NaN with fewer than two frames, or
        when they do not decode (reading them says why). Decodes only those frames, for
        checking a model against a long recording."""
        try:
            for a, rows in self.chunks(SENSORS):
                return frames_rate_hz(sensor_columns(rows, first=a)[1])
        except RecordingError:
            pass
        return math.nan

    def truth(self) -> list[Truth]:
        """Ground truth samples (empty for real or imported runs)."""
        fields = Truth.__dataclass_fields__
        rows = self.messages(TRUTH)
        try:
            check_times_ns([row["t_ns"] for row in rows], topic=TRUTH)
        except RecordingError as exc:
            raise RecordingError(f"recording {self.path}: {exc}") from None
        except (KeyError, TypeError) as exc:
            raise RecordingError(f"recording {self.path}: {TRUTH} messages do not match "
                                 f"TruthMsg: {exc!r}") from None
        try:
            return [Truth(**{k: v for k, v in row.items() if k in fields}) for row in rows]
        except TypeError as exc:
            raise RecordingError(f"{TRUTH} messages do not match TruthMsg: {exc}") from None

    @property
    def start_ns(self) -> int | None:
        times = [t for top in self.topics for t in self.raw(top).log_time_ns[:1]]
        return min(times) if times else None

    @property
    def end_ns(self) -> int | None:
        times = [t for top in self.topics for t in self.raw(top).log_time_ns[-1:]]
        return max(times) if times else None

    @property
    def message_count(self) -> int:
        assert self._scan is not None
        return self._scan.message_count
