"""Plain CSV logs -> a gaitwise recording, by a column map (no code to write).

A column map says which CSV column holds which gaitwise sensor, in what unit. It is a TOML
file (``backend/sources/maps/*.toml`` ship with gaitwise; ``dogsurf`` is the DogSurf Go1
IMU log of ../shared/data/dogsurf), or the same inline on the command line::

    # my_robot.toml
    [csv]
    header = true            # the first row names the columns (default false)
    delimiter = ","          # default ","
    [time]
    column = "stamp"         # 0-based index, or a header name
    unit = "ms"              # "s", "ms", "us" or "ns" (default "s")
    [columns]                # gaitwise field = column, or {column, scale, offset}
    accel_x = { column = "ax", scale = 9.80665 }      # g -> m/s^2: value * scale + offset
    gyro_z = 5
    [gait]
    column = "mode"          # optional: a column of catalogue gait names

    inline:  t=9:ms,accel_x=0*0.000598,accel_y=1*0.000598,...   (no header; index*scale)

Fields (``FIELDS``): accel_x/y/z (m/s^2), gyro_x/y/z (rad/s), leg_angle_0..5 (rad),
current_0..5 (A), battery_v (V), battery_a (A). A field the map does not name is 0 in every
frame: an IMU-only log has no legs, and 0 (a constant) carries no information downstream,
so time-window packets (``PipelineConfig(packets="window")``) work on it unchanged. Frames
keep the log's own times (no resampling): the window packetizer resamples each window.

Bad input raises ``CsvImportError`` (exit 2, one line) naming the file, the row and what is
wrong: a column the file does not have, a value that is not a number (or is infinite), time
that does not increase or lies beyond a time stamp (a wrong unit: the message says which unit
would read as a date), an unknown table, key, field or unit in the map. A first row with no
number in it (or pandas' default names 0, 1, 2, ...), under a map without a header, is a
header row: skipped, with a note. A last row cut short (the file ends inside it, no newline:
a logger stopped mid-write) is left out with a note when it no longer parses (too few
columns, an empty last cell, a time out of order); a cut inside a number that still parses
cannot be told from data. A sensor value of NaN, or an empty cell, is kept (a sensor
dropout) with a note of how many, in which fields and the first row: a packet holding one in
a sensor it reads (the IMU, the currents, the reference leg's angle) is unusable and
dropped; a NaN battery reading leaves power unmeasured there. The CSV is only read; OUT is a
new file (``backend.recording.output``), written whole or not at all.
"""

from __future__ import annotations

import csv
import datetime as _dt
import itertools
import math
import tomllib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np

from backend.core.errors import SourceError
from backend.core.schemas import sensors_msg
from backend.recording.output import check_new_output, new_file
from backend.recording.writer import Recorder, imported_metadata
from pipeline.frames import FrameBlock
from pipeline.gaits import CATALOGUE
from pipeline.packets import SENSOR_NAMES

MAPS_DIR = Path(__file__).with_name("maps")
# The keys of a column map's tables besides [columns] (whose keys are FIELDS).
_CSV_KEYS = ("header", "delimiter")
_TIME_KEYS = ("column", "unit")
_GAIT_KEYS = ("column",)
# A step between frames longer than this is noted (a paused logger, or a first row of
# column numbers read as data): no packet spans it, and a console timeline would.
GAP_NOTE_NS = 60 * 1_000_000_000
# What an int64 of ns holds: +-292 years around 1970.
_MAX_NS = 2**63 - 1
UNITS_NS: dict[str, int] = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
FIELDS: tuple[str, ...] = (
    "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z",
    *(f"leg_angle_{i}" for i in range(6)), *(f"current_{i}" for i in range(6)),
    "battery_v", "battery_a",
)


class CsvImportError(SourceError):
    """A CSV log or its column map cannot be imported (the message says where and why)."""


@dataclass(frozen=True)
class Column:
    """One mapped column: ``value * scale + offset``."""

    column: int | str
    scale: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class ColumnMap:
    """Which CSV column is which gaitwise field (see the module docstring)."""

    time: Column
    time_unit: str
    fields: dict[str, Column]
    header: bool = False
    delimiter: str = ","
    gait_column: int | str | None = None
    source: str = "inline"


@dataclass
class CsvFrames:
    """Frames read from a CSV, the gait of each, and notes for the user."""

    block: FrameBlock
    gaits: list[str]
    notes: list[str] = field(default_factory=list)


def _column_ref(where: str, value: Any) -> int | str:
    if isinstance(value, bool) or not isinstance(value, (int, str)) or value == "":
        raise CsvImportError(f"{where}: column must be a 0-based index or a header name, "
                             f"got {value!r}")
    if isinstance(value, int) and value < 0:
        raise CsvImportError(f"{where}: column index must be >= 0, got {value}")
    return value


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise CsvImportError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _column(where: str, spec: Any) -> Column:
    if isinstance(spec, dict):
        unknown = sorted(set(spec) - {"column", "scale", "offset"})
        if unknown or "column" not in spec:
            raise CsvImportError(f"{where}: takes column, scale and offset; got {sorted(spec)}")
        return Column(_column_ref(where, spec["column"]),
                      _number(f"{where}.scale", spec.get("scale", 1.0)),
                      _number(f"{where}.offset", spec.get("offset", 0.0)))
    return Column(_column_ref(where, spec))


def _unit(unit: Any) -> str:
    if unit not in UNITS_NS:
        raise CsvImportError(f"time unit must be one of {list(UNITS_NS)}, got {unit!r}")
    return str(unit)


def map_from_dict(data: dict[str, Any], *, source: str = "inline") -> ColumnMap:
    """A ``ColumnMap`` from a parsed TOML table; CsvImportError names a bad entry."""
    unknown = sorted(set(data) - {"csv", "time", "columns", "gait"})
    if unknown:
        raise CsvImportError(f"column map {source}: unknown table(s) {unknown}; "
                             "valid: csv, time, columns, gait")
    opts = data.get("csv", {})
    time = data.get("time")
    if not isinstance(time, dict) or "column" not in time:
        raise CsvImportError(f"column map {source}: needs [time] with column (and unit)")
    gait = data.get("gait", {})
    # A misspelt key would be ignored and its default used ("units" -> the time read in s):
    # every table takes only its own keys.
    for table, value, keys in (("csv", opts, _CSV_KEYS), ("time", time, _TIME_KEYS),
                               ("gait", gait, _GAIT_KEYS)):
        if not isinstance(value, dict):
            raise CsvImportError(f"column map {source}: [{table}] must be a table of "
                                 f"{', '.join(keys)}, got {value!r}")
        unknown_keys = sorted(set(value) - set(keys))
        if unknown_keys:
            raise CsvImportError(f"column map {source}: [{table}] has unknown key(s) "
                                 f"{unknown_keys}; valid: {', '.join(keys)}")
    header = opts.get("header", False)
    if not isinstance(header, bool):
        raise CsvImportError(f"column map {source}: [csv] header must be true or false "
                             f"(no quotes), got {header!r}")
    cols = data.get("columns", {})
    if not isinstance(cols, dict) or not cols:
        raise CsvImportError(f"column map {source}: [columns] names no sensor field; valid "
                             f"fields: {', '.join(FIELDS)}")
    bad = sorted(set(cols) - set(FIELDS))
    if bad:
        raise CsvImportError(f"column map {source}: unknown field(s) {bad}; valid fields: "
                             f"{', '.join(FIELDS)}")
    delimiter = opts.get("delimiter", ",")
    if not isinstance(delimiter, str) or len(delimiter) != 1:
        raise CsvImportError(f"column map {source}: delimiter must be one character, "
                             f"got {delimiter!r}")
    return ColumnMap(
        time=Column(_column_ref("[time]", time["column"])), time_unit=_unit(time.get("unit", "s")),
        fields={k: _column(f"[columns] {k}", v) for k, v in cols.items()},
        header=header, delimiter=delimiter,
        gait_column=_column_ref("[gait]", gait["column"]) if "column" in gait else None,
        source=source)


def parse_inline(text: str) -> ColumnMap:
    """``t=9:ms,accel_x=0*0.0006,gyro_z=5`` (no header; ``field=index[*scale]``)."""
    data: dict[str, Any] = {"time": None, "columns": {}}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        name, sep, spec = item.partition("=")
        name = name.strip()
        if not sep:
            raise CsvImportError(f"--columns item {item!r} is not field=column")
        try:
            if name in ("t", "time"):
                col, _, unit = spec.partition(":")
                data["time"] = {"column": int(col), "unit": unit or "s"}
            else:
                col, _, scale = spec.partition("*")
                data["columns"][name] = {"column": int(col),
                                         "scale": float(scale) if scale else 1.0}
        except ValueError:
            raise CsvImportError(f"--columns item {item!r}: the column must be an integer "
                                 "index (and a scale a number)") from None
    if data["time"] is None:
        raise CsvImportError("--columns names no time column: add t=INDEX:UNIT, e.g. t=9:ms")
    return map_from_dict(data)


def load_map(spec: str | Path) -> ColumnMap:
    """A column map: a shipped name (``dogsurf``), a TOML file, or the inline form."""
    text = str(spec)
    shipped = MAPS_DIR / f"{text}.toml"
    path = shipped if "/" not in text and shipped.is_file() else Path(text)
    if path.suffix == ".toml" or path.is_file():
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            names = sorted(p.stem for p in MAPS_DIR.glob("*.toml"))
            raise CsvImportError(f"column map {path} not found (shipped maps: {names})") \
                from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise CsvImportError(f"column map {path} is not valid TOML: {exc}") from None
        return map_from_dict(data, source=str(path))
    return parse_inline(text)


def _resolve(ref: int | str, header: list[str] | None, path: Path, what: str) -> int:
    if isinstance(ref, int):
        return ref
    if header is None:
        raise CsvImportError(f"{path}: {what} names column {ref!r}, but the map says the file "
                             "has no header row (use an index, or [csv] header = true)")
    if ref not in header:
        raise CsvImportError(f"{path}: {what} column {ref!r} is not in the header "
                             f"(columns: {', '.join(header)})")
    return header.index(ref)


def read_csv(path: Path | str, cmap: ColumnMap, *, gait: str = "A",
             max_rows: int | None = None) -> CsvFrames:
    """The frames of a CSV log by a column map; CsvImportError names the row and problem.

    ``gait`` is the gait of every frame unless the map has a [gait] column; ``max_rows``
    reads only the first data rows (tests, previews).
    """
    path = Path(path)
    if gait not in CATALOGUE:
        raise CsvImportError(f"gait must be one of {sorted(CATALOGUE)}, got {gait!r}")
    if path.is_dir():
        raise CsvImportError(f"{path} is a directory; import-csv takes one CSV log file "
                             "(e.g. one of its *.csv)")
    try:
        return _read_csv(path, cmap, gait, max_rows)
    except FileNotFoundError:
        raise CsvImportError(f"CSV log {path} does not exist") from None
    except UnicodeDecodeError as exc:
        raise CsvImportError(f"{path} is not UTF-8 text (a binary file?): {exc.reason} "
                             f"(byte 0x{exc.object[exc.start]:02x}); a CSV log is text") \
            from None
    except (OSError, csv.Error) as exc:
        raise CsvImportError(f"{path} cannot be read as a CSV log: "
                             f"{getattr(exc, 'strerror', None) or exc}") from None


def _read_csv(path: Path, cmap: ColumnMap, gait: str, max_rows: int | None) -> CsvFrames:
    cut_short = _ends_without_newline(path)
    notes: list[str] = []
    with path.open(newline="", encoding="utf-8-sig") as f:
        rows: Iterator[list[str]] = csv.reader(f, delimiter=cmap.delimiter)
        header = None
        start = 1
        if cmap.header:
            header = [h.strip() for h in next(rows, [])]
            start = 2
        t_col = _resolve(cmap.time.column, header, path, "[time]")
        cols = {k: (_resolve(c.column, header, path, k), c) for k, c in cmap.fields.items()}
        g_col = (None if cmap.gait_column is None
                 else _resolve(cmap.gait_column, header, path, "[gait]"))
        need = max([t_col, *(i for i, _ in cols.values()), -1 if g_col is None else g_col])
        if not cmap.header:
            # A map without a header on a log that has one (pandas and most loggers write
            # one): a first row with every column the map reads and no finite number in it
            # cannot be data (its time must read as one), so it is skipped, never silently.
            # (Fewer columns than the map reads is a wrong delimiter or map: refused there.)
            blank = 0
            first = next(rows, None)
            while first is not None and not any(c.strip() for c in first):
                blank, first = blank + 1, next(rows, None)
            start += blank
            what = None if first is None or len(first) <= need else _header_kind(first)
            if first is not None and what is not None:
                names = [" ".join(c.split()) for c in first]
                shown = ", ".join(names[:10]) + (", ..." if len(names) > 10 else "")
                notes.append(f"row {start} {what} ({shown}): read as a header row and "
                             "skipped (the map reads columns by index; [csv] header = true "
                             "would name them)")
                start += 1
            elif first is not None:
                rows = itertools.chain([first], rows)
        times: list[int] = []
        values: dict[str, list[float]] = {k: [] for k in cols}
        gaits: list[str] = []
        unit_ns = UNITS_NS[cmap.time_unit]
        n_nan, first_nan = 0, 0
        nan_in: dict[str, int] = {}
        for r, row, last in _with_last(enumerate(rows, start=start)):
            if max_rows is not None and len(times) >= max_rows:
                break
            if not row or all(not c.strip() for c in row):
                continue
            try:
                # the whole row first, then kept: a row refused adds nothing
                if last and cut_short and len(row) > 1 and not row[-1].strip():
                    # cut right after a delimiter: the empty cell is no dropout
                    raise CsvImportError(f"{path} row {r}: ends in an empty cell")
                if len(row) <= need:
                    wanted = [("time", t_col), *((k, i) for k, (i, _) in cols.items()),
                              *([] if g_col is None else [("gait", g_col)])]
                    name, idx = next((k, i) for k, i in wanted if i >= len(row))
                    raise CsvImportError(f"{path} row {r}: has {len(row)} columns, no column "
                                         f"{idx} for {name}: check the column map")
                t_ns = _time_ns(row, t_col, path, r, unit_ns)
                if times and t_ns <= times[-1]:
                    raise CsvImportError(
                        f"{path} row {r}: time goes backwards or repeats ({t_ns} ns after "
                        f"{times[-1]} ns); a log must be in increasing time order")
                cells = {k: _cell(row, i, path, r, k, allow_nan=True) for k, (i, _) in
                         cols.items()}
                g = None if g_col is None else row[g_col].strip()
                if g is not None and g not in CATALOGUE:
                    raise CsvImportError(f"{path} row {r}: gait {g!r} is not a catalogue gait "
                                         f"({', '.join(sorted(CATALOGUE))})")
            except CsvImportError as exc:
                if not (last and cut_short):
                    raise
                # The file stops inside its last row (no newline after it): a logger stopped
                # mid-write. That row is not data; the rows before it are.
                notes.append(f"the last row ({r}) is cut short (the file ends inside it, "
                             f"with no newline): left out ({exc})")
                break
            times.append(t_ns)
            for k, (_, c) in cols.items():
                v = cells[k]
                if math.isnan(v):
                    n_nan, first_nan = n_nan + 1, first_nan or r
                    nan_in[k] = nan_in.get(k, 0) + 1
                values[k].append(v * c.scale + c.offset)
            if g is not None:
                gaits.append(g)
    if len(times) < 2:
        raise CsvImportError(f"{path} has {len(times)} data rows; at least 2 are needed")
    n = len(times)
    t_arr = np.asarray(times, dtype=np.int64)
    steps = np.diff(t_arr)
    at = int(np.argmax(steps))
    if steps[at] > GAP_NOTE_NS:  # kept (a paused logger is a fact of the log), but said
        notes.append(f"the time jumps by {_duration(int(steps[at]))} after data row {at + 1} "
                     f"of {n}: a pause in the log, or a row that is not data (a packet "
                     "across the jump is not made)")

    def stack(names: list[str]) -> np.ndarray:
        return np.stack([np.asarray(values[k]) if k in values else np.zeros(n)
                         for k in names], axis=1)

    block = FrameBlock(
        t_ns=t_arr,
        leg_angle_rad=stack([f"leg_angle_{i}" for i in range(6)]),
        motor_current_a=stack([f"current_{i}" for i in range(6)]),
        accel_mps2=stack(["accel_x", "accel_y", "accel_z"]),
        gyro_radps=stack(["gyro_x", "gyro_y", "gyro_z"]),
        battery_v=stack(["battery_v"])[:, 0], battery_a=stack(["battery_a"])[:, 0])
    absent = [k for k in FIELDS if k not in values]
    if absent:
        notes.insert(0, f"not in the log (0 in every frame): {', '.join(absent)}")
    if n_nan:  # kept (a sensor dropout is a fact of the log), but never silently
        notes.append(f"{n_nan} value(s) are NaN or empty, the first in row {first_nan}: kept "
                     f"as sensor dropouts ({', '.join(f'{k} {c}' for k, c in nan_in.items())}); "
                     + _nan_effects(nan_in))
    return CsvFrames(block, gaits or [gait] * n, notes)


def _header_kind(row: list[str]) -> str | None:
    """How a first row reads as a header, or None for data: it has no finite number (a
    column named "nan" or "inf" is text), or it is 0, 1, ..., n - 1, the column names
    pandas writes for a frame read without a header (as data it would be a frame at
    t = 9 ms, decades before the next)."""
    cells = [c.strip() for c in row]
    if cells == [str(i) for i in range(len(cells))]:
        return "is 0, 1, 2, ... (pandas' default column names)"
    for c in cells:
        try:
            if c and math.isfinite(float(c)):
                return None
        except ValueError:
            continue
    return "has no number" if any(cells) else None


def _duration(ns: int) -> str:
    """A time step in words, in the unit that reads best."""
    sec = ns / 1e9
    for unit, size in (("years", 365.25 * 86400.0), ("days", 86400.0), ("h", 3600.0),
                       ("min", 60.0)):
        if sec >= size:
            return f"{sec / size:.1f} {unit}"
    return f"{sec:.1f} s"


def _ends_without_newline(path: Path) -> bool:
    """Whether the file's last byte is no line end (a log cut off inside its last row)."""
    with path.open("rb") as f:
        f.seek(0, 2)
        if f.tell() == 0:
            return False
        f.seek(-1, 2)
        return f.read(1) not in (b"\n", b"\r")


def _with_last(rows: Iterable[tuple[int, list[str]]]
               ) -> Iterator[tuple[int, list[str], bool]]:
    """(row number, row, whether it is the file's last row) for each numbered row."""
    it = iter(rows)
    cur = next(it, None)
    while cur is not None:
        nxt = next(it, None)
        yield cur[0], cur[1], nxt is None
        cur = nxt


# The fields a packet reads (``pipeline.packets``: the IMU, the motor currents and the
# reference leg's angle); the battery only prices power, the other legs' angles are not read.
_PACKET_FIELDS = frozenset({"accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z",
                            "leg_angle_0", *(f"current_{i}" for i in range(6))})


def _nan_effects(nan_in: dict[str, int]) -> str:
    """What NaN values in these fields do downstream, in words."""
    read = [k for k in nan_in if k in _PACKET_FIELDS]
    power = [k for k in nan_in if k in ("battery_v", "battery_a")]
    other = [k for k in nan_in if k not in _PACKET_FIELDS and k not in power]
    said = []
    if read:
        said.append("a packet (leg cycle or window) holding one in a sensor it reads is "
                    "unusable and dropped")
    if power:
        said.append("a NaN battery reading leaves power unmeasured there")
    if other:
        said.append(f"{', '.join(other)} {'is' if len(other) == 1 else 'are'} not read by "
                    "the packets")
    return "; ".join(said)


def _time_ns(row: list[str], i: int, path: Path, r: int, unit_ns: int) -> int:
    """Exact integer ns: a float would round Unix times in ns (~1.6e18) to 256 ns steps."""
    _cell(row, i, path, r, "time")  # the same message for a bad value
    value = Decimal(row[i].strip())
    t_ns = int((value * unit_ns).to_integral_value())
    if abs(t_ns) > _MAX_NS:
        unit = next(u for u, n in UNITS_NS.items() if n == unit_ns)
        raise CsvImportError(
            f"{path} row {r} column {i} (time): {row[i].strip()} {unit} is more than 292 "
            f"years from 1970, beyond a time stamp: is the time unit right?"
            f"{_unit_hint(value, unit_ns)} (the map's [time] unit = \"{unit}\"; valid: "
            f"{', '.join(UNITS_NS)})")
    return t_ns


def _unit_hint(value: Decimal, unit_ns: int) -> str:
    """' As "us" it reads 2023-...' for the unit that puts a time stamp in 1990-2100 (Unix
    time), or '' if none does."""
    for unit, n in UNITS_NS.items():
        if n == unit_ns:
            continue
        seconds = float(value) * n / 1e9
        if 631_152_000 <= seconds <= 4_102_444_800:  # 1990-01-01 .. 2100-01-01 UTC
            when = _dt.datetime.fromtimestamp(seconds, _dt.UTC).strftime("%Y-%m-%d %H:%M")
            return f" As \"{unit}\" it reads {when} UTC."
    return ""


def _cell(row: list[str], i: int, path: Path, r: int, what: str, *,
          allow_nan: bool = False) -> float:
    text = row[i].strip()
    if allow_nan and not text:
        return math.nan  # an empty cell is a missing value (pandas writes NaN so)
    try:
        v = float(text)
    except ValueError:
        raise CsvImportError(f"{path} row {r} column {i} ({what}): {text!r} is not a number") \
            from None
    if not math.isfinite(v) and not (allow_nan and math.isnan(v)):
        raise CsvImportError(f"{path} row {r} column {i} ({what}): {text!r} is not a finite "
                             "number")
    return v


def logged_sensors(cmap: ColumnMap) -> list[str]:
    """The packet rows (``pipeline.packets.SENSOR_NAMES``) the map gives: the recording's
    robot profile, so a model trained on it is refused on a robot with other sensors (an
    IMU-only model on legs and currents that it never saw). The packets' leg angle is the
    reference leg's (leg 0)."""
    rows = {"leg_angle_0": "leg_angle"}
    return [s for s in SENSOR_NAMES if s in {rows.get(k, k) for k in cmap.fields}]


@dataclass
class CsvImportReport:
    """What ``import_csv`` wrote."""

    frames: int
    start_ns: int
    end_ns: int
    gaits: list[str]
    notes: list[str]


def import_csv(path: Path | str, out: Path | str, columns: str | Path | ColumnMap, *,
               gait: str = "A", force: bool = False) -> CsvImportReport:
    """Write a CSV log as a recording (/robot/sensors at the log's own times).

    Parameters
    ----------
    path : the CSV, read only.
    out : the recording to write; never ``path``; an existing file only with ``force``.
    columns : a ``ColumnMap``, or what ``load_map`` takes (shipped name, TOML file, inline).
    gait : catalogue gait of every frame when the map has no [gait] column.
    """
    path = Path(path)
    cmap = columns if isinstance(columns, ColumnMap) else load_map(columns)
    check_new_output(out, path, command="import-csv", replace=force)
    frames = read_csv(path, cmap, gait=gait)
    block, gaits = frames.block, frames.gaits
    metadata = {"source": "csv", "course": "imported", "seed": 0, "csv": str(path),
                "column_map": cmap.source, "gait": gait, "sensors": logged_sensors(cmap),
                **imported_metadata(int(block.t_ns[0]))}
    with new_file(out, command="import-csv", replace=force) as tmp:
        with Recorder(tmp, metadata=metadata, flush_interval_s=5.0) as rec:
            for i in range(len(block)):
                rec.write("/robot/sensors", sensors_msg(block.frame(i), gaits[i]))
        if rec.error:
            raise CsvImportError(rec.error)
    return CsvImportReport(frames=len(block), start_ns=int(block.t_ns[0]),
                           end_ns=int(block.t_ns[-1]), gaits=list(dict.fromkeys(gaits)),
                           notes=frames.notes)


__all__ = ["FIELDS", "ColumnMap", "CsvFrames", "CsvImportError", "CsvImportReport",
           "import_csv", "load_map", "read_csv"]
