"""import-csv: a column map turns plain CSV logs into recordings; bad input is one line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from backend.cli import main
from backend.core.shared_data import dogsurf_dir, missing_text
from backend.models.training_sets import robot_profile
from backend.recording import Recording
from backend.sources.csv_import import (
    CsvImportError,
    import_csv,
    load_map,
    logged_sensors,
    read_csv,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/: cli_errors
from cli_errors import assert_refused  # noqa: E402

COUNTS_PER_G = 2048.0


def dogsurf_like(path: Path, n: int = 20, *, t0_ms: int = 1645154383638) -> Path:
    """n rows in the DogSurf layout: 6 raw int16 values, 3 unused, Unix ms."""
    rows = []
    for i in range(n):
        ax = COUNTS_PER_G * (1 if i % 2 else -1)  # +-1 g
        rows.append(f"{ax:.4f},0.0000,2048.0000,131.0000,0.0000,-131.0000,"
                    f"0.0000,0.0000,0.0000,{t0_ms + 20 * i}")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_shipped_dogsurf_map_imports_with_units(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    assert main([*map(str, ["import-csv", dogsurf_like(tmp_path / "a.csv"), "--columns",
                            "dogsurf", "-o", out])]) == 0
    assert_refused([*map(str, ["import-csv", tmp_path / "a.csv", "--columns", "dogsurf", "-o",
                               out])], capsys, "already exists", "or import-csv --force")
    track = Recording.open(out).sensors()
    b = track.block
    assert len(b) == 20 and set(track.gaits) == {"A"}
    assert b.t_ns[0] == 1645154383638 * 1_000_000 and np.all(np.diff(b.t_ns) == 20_000_000)
    np.testing.assert_allclose(b.accel_mps2[:2, 0], [-9.80665, 9.80665])
    np.testing.assert_allclose(b.accel_mps2[0, 2], 9.80665)
    np.testing.assert_allclose(b.gyro_radps[0], [np.pi / 180, 0.0, -np.pi / 180])
    assert not b.leg_angle_rad.any() and not b.motor_current_a.any()  # IMU only: zeros
    # ... and its robot profile says so: a model trained on it refuses legs and currents.
    assert robot_profile(Recording.open(out, topics=set()).metadata)["sensors"] == [
        "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]


def test_header_toml_map_with_names_offset_and_gait_column(tmp_path: Path) -> None:
    csv = tmp_path / "log.csv"
    csv.write_text("stamp;ax;mode\n0.5;1.0;B\n0.52;2.0;B\n0.54;3.0;C\n")
    cmap = tmp_path / "map.toml"
    cmap.write_text('[csv]\nheader = true\ndelimiter = ";"\n[time]\ncolumn = "stamp"\n'
                    'unit = "s"\n[columns]\naccel_z = { column = "ax", scale = 2.0, '
                    'offset = 1.0 }\n[gait]\ncolumn = "mode"\n')
    frames = read_csv(csv, load_map(cmap))
    assert frames.block.t_ns.tolist() == [500_000_000, 520_000_000, 540_000_000]
    assert frames.block.accel_mps2[:, 2].tolist() == [3.0, 5.0, 7.0]
    assert frames.gaits == ["B", "B", "C"]
    assert logged_sensors(load_map("t=0:s,leg_angle_0=1,current_3=2,leg_angle_2=3")) == [
        "leg_angle", "current_3"]  # the packets' leg angle is the reference leg's (0)


def test_inline_map(tmp_path: Path) -> None:
    csv = tmp_path / "log.csv"
    csv.write_text("10,0.5\n20,0.25\n")
    frames = read_csv(csv, load_map("t=0:ms,gyro_y=1*2"))
    assert frames.block.t_ns.tolist() == [10_000_000, 20_000_000]
    assert frames.block.gyro_radps[:, 1].tolist() == [1.0, 0.5]


@pytest.mark.parametrize(("text", "says"), [
    ("1,2\n2,3\n", ["row 1", "no column 9 for time"]),
    ("0,0,0,0,0,0,0,0,0,100\n0,0,zero,0,0,0,0,0,0,120\n",
     ["row 2 column 2 (accel_z)", "'zero' is not a number"]),
    ("0,0,0,0,0,0,0,0,0,100\n0,0,0,0,0,0,0,0,0,120\n0,0,0,0,0,0,0,0,0,90\n",
     ["row 3", "time goes backwards"]),
])
def test_bad_csv_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    text: str, says: list[str]) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(text)
    out = tmp_path / "out.mcap"
    assert_refused(["import-csv", str(csv), "--columns", "dogsurf", "-o", str(out)], capsys,
                   *says)
    assert not out.exists()


def test_a_missing_file_a_directory_or_a_binary_file_is_named(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "out.mcap")
    gone = tmp_path / "gone.csv"
    assert_refused(["import-csv", str(gone), "--columns", "dogsurf", "-o", out], capsys,
                   f"CSV log {gone} does not exist")
    assert_refused(["import-csv", str(tmp_path), "--columns", "dogsurf", "-o", out], capsys,
                   f"{tmp_path} is a directory", "one CSV log file")
    binary = tmp_path / "run.mcap.csv"
    binary.write_bytes(b"\x89MCAP0\r\n\xf0\x28\x8c\x28" * 10)
    err = assert_refused(["import-csv", str(binary), "--columns", "dogsurf", "-o", out],
                         capsys, f"{binary} is not UTF-8 text", "byte 0x")
    assert "codec" not in err and "Errno" not in err
    assert not Path(out).exists()


def test_nan_values_are_kept_with_a_note(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    csv = dogsurf_like(tmp_path / "a.csv")
    rows = csv.read_text().splitlines()
    rows[4] = "nan," + rows[4].split(",", 1)[1]
    rows[7] = ",".join(["NaN", "nan", *rows[7].split(",")[2:]])
    csv.write_text("\n".join(rows) + "\n")
    says = "3 value(s) are NaN or empty, the first in row 5: kept as sensor dropouts " \
        "(accel_x 2, accel_y 1); a packet (leg cycle or window) holding one in a sensor it " \
        "reads is unusable and dropped"
    assert main(["import-csv", str(csv), "--columns", "dogsurf", "-o",
                 str(tmp_path / "a.mcap")]) == 0
    assert f"note: {says}" in capsys.readouterr().out
    assert main(["import-csv", str(csv), "--columns", "dogsurf", "-o",
                 str(tmp_path / "b.mcap"), "--json"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert any(n == says for n in notes), notes
    assert np.isnan(Recording.open(tmp_path / "b.mcap").sensors().block.accel_mps2).sum() == 3


def test_bad_maps_name_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = dogsurf_like(tmp_path / "a.csv")
    out = str(tmp_path / "o.mcap")
    assert_refused(["import-csv", str(csv), "--columns", "t=9:ms,accel_q=0", "-o", out],
                   capsys, "unknown field", "accel_x")
    assert_refused(["import-csv", str(csv), "--columns", "t=9:fortnights,accel_x=0", "-o",
                    out], capsys, "time unit")
    assert_refused(["import-csv", str(csv), "--columns", "accel_x=0", "-o", out], capsys,
                   "no time column")
    assert_refused(["import-csv", str(csv), "--columns", str(tmp_path / "none.toml"),
                    "-o", out], capsys, "not found", "dogsurf")
    # The input is never the output.
    assert_refused(["import-csv", str(csv), "--columns", "dogsurf", "-o", str(csv)], capsys,
                   "is the input")
    with pytest.raises(CsvImportError, match="gait"):
        import_csv(csv, out, "dogsurf", gait="moonwalk")


def test_an_empty_cell_is_a_dropout_like_nan(tmp_path: Path) -> None:
    csv = tmp_path / "log.csv"
    csv.write_text("0.00,1.0,2.0\n0.02,,2.5\n0.04,3.0,\n")  # as pandas writes NaN
    frames = read_csv(csv, load_map("t=0:s,accel_x=1,accel_y=2"))
    assert np.isnan(frames.block.accel_mps2[:, :2]).sum() == 2
    assert frames.block.accel_mps2[0, :2].tolist() == [1.0, 2.0]
    assert any("2 value(s) are NaN or empty, the first in row 2" in n for n in frames.notes)
    csv.write_text("0.00,1.0\n,2.0\n")  # time is never missing
    with pytest.raises(CsvImportError, match=r"row 2 column 0 \(time\): '' is not a number"):
        read_csv(csv, load_map("t=0:s,accel_x=1"))


def test_a_wrong_time_unit_is_named_with_the_unit_that_reads_as_a_date(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = dogsurf_like(tmp_path / "a.csv")  # Unix ms
    out = tmp_path / "o.mcap"
    # read as seconds (the inline default): ~1.6e21 ns, beyond an int64 time stamp; this
    # was an OverflowError traceback
    assert_refused(["import-csv", str(csv), "--columns", "t=9,accel_x=0", "-o", str(out)],
                   capsys, "row 1 column 9 (time): 1645154383638 s is more than 292 years",
                   'As "ms" it reads 2022-02-18 03:19 UTC', 'unit = "s"')
    us = tmp_path / "us.csv"
    us.write_text("1700000000000000,1.0\n1700000000005000,1.0\n")
    with pytest.raises(CsvImportError, match='As "us" it reads 2023-11-14'):
        read_csv(us, load_map("t=0:ms,accel_x=1"))
    assert not out.exists()


def test_a_map_with_a_misspelt_key_or_a_quoted_boolean_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = dogsurf_like(tmp_path / "a.csv")
    out = str(tmp_path / "o.mcap")
    cases = [('[time]\ncolumn = 9\nunits = "ms"\n[columns]\naccel_x = 0\n',
              ["[time] has unknown key(s) ['units']", "valid: column, unit"]),
             ('[csv]\nheader = "false"\n[time]\ncolumn = 9\nunit = "ms"\n[columns]\n'
              'accel_x = 0\n', ["[csv] header must be true or false", "'false'"]),
             ('[csv]\ndelimeter = ";"\n[time]\ncolumn = 9\nunit = "ms"\n[columns]\n'
              'accel_x = 0\n', ["[csv] has unknown key(s) ['delimeter']"]),
             ('gait = 3\n[time]\ncolumn = 9\nunit = "ms"\n[columns]\naccel_x = 0\n',
              ["[gait] must be a table of column"])]
    for i, (text, says) in enumerate(cases):
        cmap = tmp_path / f"m{i}.toml"
        cmap.write_text(text)
        assert_refused(["import-csv", str(csv), "--columns", str(cmap), "-o", out], capsys,
                       *says)


def test_a_last_row_cut_short_is_left_out_with_a_note(tmp_path: Path) -> None:
    full = dogsurf_like(tmp_path / "a.csv").read_text()
    for cut in (20, len(full.splitlines()[-1]) - 5):  # inside a cell / inside the time
        csv = tmp_path / f"cut{cut}.csv"
        csv.write_text(full[:len(full) - 1 - len(full.splitlines()[-1]) + cut])
        frames = read_csv(csv, load_map("dogsurf"))
        assert len(frames.block) == 19  # the 19 whole rows
        assert any(n.startswith("the last row (20) is cut short") for n in frames.notes)
    # cut right after a delimiter: the empty cell is no dropout
    csv.write_text(full[:full.rindex(",") + 1])
    frames = read_csv(csv, load_map("dogsurf"))
    assert len(frames.block) == 19 and not np.isnan(frames.block.accel_mps2).any()
    assert any("ends in an empty cell" in n for n in frames.notes)
    sensor_last = tmp_path / "sensor_last.csv"  # the cut cell a sensor's, not the time
    sensor_last.write_text("0.00,1.0\n0.02,2.0\n0.04,")
    frames = read_csv(sensor_last, load_map("t=0:s,accel_x=1"))
    assert frames.block.accel_mps2[:, 0].tolist() == [1.0, 2.0]  # not kept as a dropout
    # a complete last row without a newline after it is a row like any other
    csv.write_text(full.rstrip("\n"))
    frames = read_csv(csv, load_map("dogsurf"))
    assert len(frames.block) == 20 and not any("cut short" in n for n in frames.notes)
    # the same short row with a newline after it is a row of the log, refused as before
    csv.write_text(full[:len(full) - 1 - len(full.splitlines()[-1]) + 20] + "\n")
    with pytest.raises(CsvImportError, match="row 20: has 3 columns"):
        read_csv(csv, load_map("dogsurf"))



def test_a_header_row_under_a_map_without_one_is_skipped_with_a_note(tmp_path: Path) -> None:
    plain = dogsurf_like(tmp_path / "plain.csv")
    named = tmp_path / "named.csv"  # the same log as pandas writes it: a header row first
    named.write_text("ax,ay,az,gx,gy,gz,u1,u2,u3,t_ms\n" + plain.read_text())
    a, b = read_csv(plain, load_map("dogsurf")), read_csv(named, load_map("dogsurf"))
    assert b.block.t_ns.tolist() == a.block.t_ns.tolist()
    np.testing.assert_array_equal(b.block.accel_mps2, a.block.accel_mps2)
    assert any(n.startswith("row 1 has no number (ax, ay") and "header row" in n
               for n in b.notes)
    assert not any("header row" in n for n in a.notes)
    # rows keep their numbers in the file: a bad third data row is row 4
    rows = named.read_text().splitlines()
    cells = rows[3].split(",")
    rows[3] = ",".join([*cells[:2], "zero", *cells[3:]])
    named.write_text("\n".join(rows) + "\n")
    with pytest.raises(CsvImportError, match="row 4 column 2 .accel_z.: 'zero'"):
        read_csv(named, load_map("dogsurf"))
    # a first row with a number in it is data, refused as before (not a header)
    named.write_text("ax,ay,az,gx,gy,gz,u1,u2,u3,1645154383638\n" + plain.read_text())
    with pytest.raises(CsvImportError, match="row 1 column 0 .accel_x.: 'ax' is not a number"):
        read_csv(named, load_map("dogsurf"))
    named.write_text("ax,ay,az,gx,gy,gz,u1,u2,u3,t_ms\n")  # a header and no data
    with pytest.raises(CsvImportError, match="has 0 data rows"):
        read_csv(named, load_map("dogsurf"))
    # after blank lines; with columns named nan and inf; a quoted name over two lines
    named.write_text('\n\nax,ay,nan,inf,gy,gz,u1,u2,"u\n3",t_ms\n' + plain.read_text())
    frames = read_csv(named, load_map("dogsurf"))
    assert frames.block.t_ns.tolist() == a.block.t_ns.tolist()
    note = next(n for n in frames.notes if "header row" in n)
    assert note.startswith("row 3 has no number (ax, ay, nan, inf, gy, gz, u1, u2, u 3, t_ms)")
    assert "\n" not in note
    # pandas' default column names (a frame read without a header, written back)
    named.write_text(",".join(map(str, range(10))) + "\n" + plain.read_text())
    frames = read_csv(named, load_map("dogsurf"))
    assert frames.block.t_ns.tolist() == a.block.t_ns.tolist()
    assert any(n.startswith("row 1 is 0, 1, 2, ... (pandas' default column names) (0, 1,")
               for n in frames.notes)
    assert not any("time jumps" in n for n in frames.notes)
    # a stray first row of data from 1970: a frame decades before the next, said
    named.write_text("0,0,0,0,0,0,0,0,0,5\n" + plain.read_text())
    frames = read_csv(named, load_map("dogsurf"))
    assert len(frames.block) == 21
    assert any(n.startswith("the time jumps by 52.1 years after data row 1 of 21")
               for n in frames.notes), frames.notes
    # a wrong delimiter is no header: refused at row 1 with the column count
    named.write_text("ax;ay;az;gx;gy;gz;u1;u2;u3;t_ms\n" + plain.read_text().replace(",", ";"))
    with pytest.raises(CsvImportError, match="row 1: has 1 columns, no column 9 for time"):
        read_csv(named, load_map("dogsurf"))


DOGSURF = dogsurf_dir()


@pytest.mark.skipif(not DOGSURF.is_dir(), reason=missing_text(DOGSURF))
def test_a_real_dogsurf_log_imports(tmp_path: Path) -> None:
    src = sorted((DOGSURF / "wood").glob("*.csv"))[0]
    head = tmp_path / "wood-head.csv"
    head.write_text("".join(src.read_text().splitlines(keepends=True)[:1500]))  # 30 s
    report = import_csv(head, tmp_path / "wood.mcap", "dogsurf")
    assert report.frames == 1500 and 29 < (report.end_ns - report.start_ns) / 1e9 < 31
    b = Recording.open(tmp_path / "wood.mcap").sensors().block
    # Gravity shows in the accelerometer's mean: about 1 g, as the map's +-16 g range says.
    g = float(np.linalg.norm(b.accel_mps2.mean(axis=0)))
    assert 0.7 * 9.81 < g < 1.3 * 9.81


def test_an_import_starts_when_its_log_did_and_lists_with_its_subfolder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recs = tmp_path / "recordings"
    for sub in ("a", "b"):  # two runs of one name, in two subfolders
        (recs / sub).mkdir(parents=True)
        import_csv(dogsurf_like(tmp_path / f"{sub}.csv"), recs / sub / "run.mcap", "dogsurf")
    meta = Recording.open(recs / "a" / "run.mcap", topics=set()).metadata
    assert meta["started_utc"] == "2022-02-18T03:19:43+00:00"  # the log's first row (Unix ms)
    assert meta["imported_utc"][:4] >= "2026"  # and when it was imported
    relative = tmp_path / "rel.mcap"  # a log timed from its own zero has no date of its own
    (tmp_path / "rel.csv").write_text("0,1\n20,2\n40,3\n")
    import_csv(tmp_path / "rel.csv", relative, "t=0:ms,accel_x=1")
    rel = Recording.open(relative, topics=set()).metadata
    assert rel["started_utc"][:4] >= "2026" and "imported_utc" in rel
    assert main(["recordings", "--recordings-dir", str(recs)]) == 0
    out = capsys.readouterr().out
    assert "a/run.mcap" in out and "b/run.mcap" in out and "2022-02-18T03:19:43" in out
