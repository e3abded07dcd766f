"""The real protocol on folders that are not DogSurf: short, empty or single runs, too few
surfaces, other surface names. Tiny synthetic CSVs in the DogSurf column layout (no
../shared needed): each run a minute or less at 50 Hz."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from backend.cli import main
from backend.experiments import real
from backend.experiments.suite import format_real, headline_from

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/: cli_errors
from cli_errors import assert_refused  # noqa: E402

FMT = ["%.1f"] * 9 + ["%d"]


def write_run(path: Path, seconds: float, *, amp: float, seed: int, nan: bool = False,
              step_ms: float = 20.0) -> None:
    """One log in the DogSurf layout: accel x y z, gyro x y z (int16 counts), 3 unused,
    Unix time in ms; 50 Hz (``step_ms``), vibration of spread ``amp`` g (NaN accelerometer if
    ``nan``)."""
    rng = np.random.default_rng(seed)
    t_ms = np.arange(0.0, seconds * 1000.0, step_ms)
    n = len(t_ms)
    acc = 2048.0 * (np.array([0.0, 0.0, 1.0]) + amp * rng.standard_normal((n, 3)))
    if nan:
        acc[:] = np.nan
    gyro = 3000.0 * amp * rng.standard_normal((n, 3))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.column_stack([acc, gyro, np.zeros((n, 3)), 1.645e12 + t_ms]),
               delimiter=",", fmt=FMT)


def make_folder(root: Path, runs: dict[str, list[float]], *, nan: frozenset[str] = frozenset()
                ) -> Path:
    """root/<surface>/run_<i>.csv, one per duration in seconds; ``nan``: "surface/i" runs
    whose accelerometer is all NaN. Surface i vibrates with spread 0.05 * (i + 1) g."""
    for i, (name, secs) in enumerate(runs.items()):
        for j, s in enumerate(secs):
            write_run(root / name / f"run_{j}.csv", s, amp=0.05 * (i + 1), seed=10 * i + j,
                      nan=f"{name}/{j}" in nan)
    return root


def test_a_short_run_is_left_out_with_its_reason_and_a_third_run_replaces_it(
        tmp_path: Path) -> None:
    folder = make_folder(tmp_path, {"a": [60, 60, 60], "b": [60, 5, 60], "c": [60, 5]})
    w = real.load_windows(folder)
    assert sorted(w) == ["a", "b"]  # c: one usable run left
    assert [len(r) for r in w["b"]] == [59, 59]  # b: run_0 and run_2, the short run_1 skipped
    text = "\n".join(w.skipped)
    assert "b/run_1.csv: left out, 4 usable 1 s windows" in text
    assert "fewer than the 40" in text
    assert "c/run_1.csv: left out" in text
    assert "c: left out, 1 usable run(s) of 2 run file(s); 2 are needed" in text
    assert "a: 1 more run(s) not used (run_2.csv)" in text  # a's third run: said, not used
    assert w.found == ("a", "b", "c")


def test_a_run_without_usable_windows_is_left_out(tmp_path: Path) -> None:
    folder = make_folder(tmp_path, {"a": [50, 50], "b": [50, 50], "c": [50, 50]},
                         nan=frozenset({"c/0"}))
    w = real.load_windows(folder)
    assert sorted(w) == ["a", "b"]
    assert w.skipped[0].startswith("c/run_0.csv: left out, 0 usable 1 s windows"), w.skipped
    assert "in 50.0 s of log, 2500 of 2500 frames with a non-finite IMU value" in w.skipped[0]


def test_a_single_run_surface_is_dropped_and_said_in_the_table(tmp_path: Path) -> None:
    folder = make_folder(tmp_path, {"a": [50, 50], "b": [50, 50], "c": [50]})
    table = real.real_switching(seeds=(0,), folder=folder, methods=("kmeans",))
    assert table.meta["surfaces"] == ["a", "b"]
    assert table.meta["skipped"] == ["c: left out, 1 usable run(s) of 1 run file(s); 2 are "
                                     "needed (train on the first, test on the second)"]
    lines = format_real(headline_from({"real_switching": table}, seed=0, quick=False)["real"])
    assert "    note: c: left out, 1 usable run(s) of 1 run file(s)" in "\n".join(lines)


def test_fewer_than_two_surfaces_left_is_one_clear_error_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    make_folder(tmp_path / "data" / "dogsurf", {"a": [50, 50], "b": [50, 5], "c": [50]})
    monkeypatch.setenv("GAITWISE_SHARED", str(tmp_path))
    err = assert_refused(["experiments", "--only", "real"], capsys,
                         "1 surface(s) with two usable runs (a)",
                         "3 surface folder(s) found (a, b, c)", "needs at least 2",
                         "b/run_1.csv: left out, 4 usable")
    assert "c: left out" in err


def test_other_surface_names_have_no_gait_error_and_no_dogsurf_title(tmp_path: Path) -> None:
    folder = make_folder(tmp_path, {"carpet": [50, 50], "ice": [50, 50]})
    table = real.real_switching(seeds=(0, 1), folder=folder, methods=("kmeans", "supervised"))
    m = table.meta
    assert set(table.columns["gait_error"]) == {None}
    assert all(m["summary"][k]["gait_error"] is None for k in ("kmeans", "supervised"))
    assert m["summary"]["supervised"]["accuracy"]["mean"] > 0.9  # the rest is scored
    assert "DogSurf" not in m["data"].split("(")[0] and str(folder) in m["data"]
    assert "real" in m["data"]
    lines = format_real(headline_from({"real_switching": table}, seed=0, quick=False)["real"])
    assert lines[0].startswith(f"real data: IMU logs in {folder}")
    assert lines[2].rstrip().endswith("n/a")  # the gait-error column
    assert any("gait error n/a" in ln and "carpet" in ln for ln in lines)
    assert not any("gait error uses an assumed map" in ln for ln in lines)


def test_dogsurf_surface_names_keep_the_dogsurf_title_and_gait_error(tmp_path: Path) -> None:
    folder = make_folder(tmp_path, dict.fromkeys(sorted(real.ASSUMED_GAIT_MAP), [45, 45]))
    table = real.real_switching(seeds=(0,), folder=folder, methods=("kmeans",),
                                max_windows=120)
    assert table.meta["data"].startswith("DogSurf (")
    assert table.meta["gait_error_note"] is None
    assert 0.0 <= table.columns["gait_error"][0] <= 1.0


def test_a_run_used_up_early_is_reported_or_refused_never_empty() -> None:
    runs = {"a": np.zeros((200, 13, 3)), "b": np.ones((200, 13, 3)),
            "c": np.full((5, 13, 3), 2.0)}  # c can never give a stretch of 10-40
    missing_c, refused = 0, 0
    for seed in range(30):
        try:
            X, y = real.switching_sequence(runs, np.random.default_rng(seed))
        except ValueError as exc:
            msg = str(exc)
            assert "\n" not in msg and "needs at least two surfaces" in msg
            assert "the run of c had 5 windows left" in msg
            refused += 1
            continue
        assert len(X) == len(y) > 0 and set(y.tolist()) == {0, 1}
        missing_c += 1
    assert missing_c and refused  # both happen: a sequence without c, and one too short


def test_a_surface_missing_from_a_seeds_sequence_is_in_meta_and_printed(
        monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(1)
    windows = {s: [rng.normal(size=(150, 13, 3)) + i for _ in range(2)]
               for i, s in enumerate(("a", "b", "c"))}
    windows["c"][1] = windows["c"][1][:12]  # c's test run: one short stretch at most

    def seed_kind(seed: int) -> str:
        try:
            _, _, _, yt = real.seed_sequences(seed, windows)
        except ValueError as exc:
            assert str(exc).startswith(f"seed {seed}, test sequence (second runs): ")
            return "refused"
        return "ok" if 2 in yt else "missing"

    kinds = {s: seed_kind(s) for s in range(20)}
    seed = next(s for s, k in kinds.items() if k == "missing")
    monkeypatch.setattr(real, "load_windows", lambda *a, **k: windows)
    table = real.real_switching(seeds=(seed,), methods=("kmeans",))
    counts = table.meta["sequence_windows"][0]
    assert counts["seed"] == seed and counts["test"]["c"] == 0 and counts["train"]["c"] > 0
    n_test = sum(counts["test"].values())
    assert table.meta["missing"] == [f"seed {seed}: the test sequence ({n_test} windows) has "
                                     "no windows of c (it ended first: another surface's run "
                                     "was used up)"]
    lines = format_real(headline_from({"real_switching": table}, seed=0, quick=False)["real"])
    assert lines[-1] == f"    note: {table.meta['missing'][0]}"
    assert "refused" in kinds.values()  # and a seed whose test sequence cannot be scored


def test_the_grid_is_the_slowest_logs_rate_at_least_50_hz(tmp_path: Path) -> None:
    """As a model trained on the logs picks it: DogSurf's mix of 100 and 50 Hz logs keeps
    the 50 Hz grid; a robot whose logs are all 200 Hz gets a 200 Hz grid."""
    for name, steps, rate in (("mixed", (10.0, 20.0), 50.0), ("fast", (5.0, 5.0), 200.0)):
        root = tmp_path / name
        for i, surface in enumerate(("a", "b")):
            for j in range(2):
                write_run(root / surface / f"run_{j}.csv", 45, amp=0.05 * (i + 1),
                          seed=10 * i + j, step_ms=steps[i])
        w = real.load_windows(root)
        assert w.rate_hz == rate and sorted(w) == ["a", "b"]
        assert all(len(r) == 44 for runs in w.values() for r in runs)


def test_runs_with_a_header_row_load_as_without_one(tmp_path: Path) -> None:
    # Another robot's logs as pandas writes them (a header row first): the same windows.
    plain = make_folder(tmp_path / "plain", {"a": [50, 50], "b": [50, 50]})
    named = tmp_path / "named"
    for f in plain.rglob("*.csv"):
        out = named / f.relative_to(plain)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("ax,ay,az,gx,gy,gz,u1,u2,u3,time_ms\n" + f.read_text())
    a, b = real.load_windows(plain), real.load_windows(named)
    assert sorted(b) == sorted(a) == ["a", "b"] and not b.skipped
    for s in a:
        for ra, rb in zip(a[s], b[s], strict=True):
            np.testing.assert_array_equal(ra, rb)
    # ... and said: each used run's header row is a note of the table, never silent
    assert not a.notes and len(b.notes) == 4
    assert b.notes[0].startswith("a/run_0.csv: row 1 has no number (ax, ay")
    table = real.real_switching(seeds=(0,), folder=named, methods=("kmeans",))
    lines = format_real(headline_from({"real_switching": table}, seed=0, quick=False)["real"])
    assert "    note: b/run_1.csv: row 1 has no number" in "\n".join(lines)


def test_experiments_runs_the_real_protocol_on_your_own_folder_and_column_map(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Another robot's layout: a header naming the columns, semicolons, time in s first,
    # accelerometer already in m/s^2; read by its own TOML map (no ../shared needed).
    src = make_folder(tmp_path / "src", {"grass": [50, 50], "gravel": [50, 50]})
    own = tmp_path / "own"
    for f in src.rglob("*.csv"):
        v = np.loadtxt(f, delimiter=",")
        out = own / f.relative_to(src)
        out.parent.mkdir(parents=True, exist_ok=True)
        cols = np.column_stack([v[:, 9] / 1000.0, v[:, :3] * 9.80665 / 2048.0, v[:, 3:6]])
        np.savetxt(out, cols, delimiter=";", fmt="%.6f", header="t;ax;ay;az;gx;gy;gz",
                   comments="")
    cmap = tmp_path / "robot.toml"
    cmap.write_text('[csv]\nheader = true\ndelimiter = ";"\n[time]\ncolumn = "t"\n'
                    '[columns]\n' + "".join(f'{a}_{x} = "{a[0]}{x}"\n' for a in ("accel", "gyro")
                                            for x in "xyz"))
    assert main(["experiments", "--only", "real", "--quick", "--json", "--data", str(own),
                 "--columns", str(cmap)]) == 0
    h = json.loads(capsys.readouterr().out)
    r = h["real"]
    assert r["surfaces"] == ["grass", "gravel"] and r["columns"] == str(cmap)
    assert h["provenance"]["real"] == {"kind": "independent", "data": r["data"]}
    assert str(own) in r["data"]  # not DogSurf's folder
    assert f"column map {cmap}" in r["data"] and not r["skipped"]
    assert r["summary"]["supervised"]["accuracy"]["mean"] > 0.9  # the two grounds differ
    # the same runs by the wrong map: every run unreadable, said in one line
    assert_refused(["experiments", "--only", "real", "--data", str(own)], capsys,
                   "0 surface(s) with two usable runs", "grass/run_0.csv: left out, unreadable")
    assert_refused(["experiments", "--only", "real", "--data", str(tmp_path / "none")], capsys,
                   "--data", "no such folder", "FOLDER/<surface>/*.csv")
    assert_refused(["experiments", "--only", "real", "--data", str(own), "--columns",
                    "t=0:s,current_0=1"], capsys, "gives no IMU field", "accel_x")
    assert_refused(["experiments", "--only", "courses", "--data", str(own)], capsys,
                   "read by the real parts only")


def test_the_windows_are_those_of_the_map_they_were_read_by(tmp_path: Path) -> None:
    folder = make_folder(tmp_path, {"a": [50, 50], "b": [50, 50]})
    accel = real.load_windows(folder, columns="t=9:ms,accel_x=0,accel_y=1,accel_z=2")
    gyro = real.load_windows(folder, columns="t=9:ms,gyro_x=3,gyro_y=4,gyro_z=5")
    assert accel is not gyro  # both maps are "inline": the cache keys on the map itself
    assert accel["a"][0][:, 0:3].any() and not accel["a"][0][:, 3:6].any()
    assert gyro["a"][0][:, 3:6].any() and not gyro["a"][0][:, 0:3].any()
    # the title names a map only when it is not the default, as it was given
    assert "read with its column map" in real.describe_data(real.load_windows(folder))
    assert "column map t=9:ms,gyro_x=3" in real.describe_data(gyro)
    dogsurf = real.SurfaceWindows({}, folder=folder, found=sorted(real.DOGSURF_SURFACES),
                                  skipped=[], columns="my.toml")
    assert real.describe_data(dogsurf).startswith("DogSurf (") and "column map my.toml" in \
        real.describe_data(dogsurf)


def test_the_unknown_part_on_two_surfaces_is_one_clear_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from backend.experiments import unknown

    folder = make_folder(tmp_path, {"ice": [50, 50], "wood": [50, 50]})
    with pytest.raises(real.RealDataMissing, match="needs at least 3"):
        unknown.real_unknown(root=folder)
    assert "needs at least 3" in unknown.real_unknown_or_skip(root=folder).meta["skipped"]
    # the CLI says so before any part runs (--only real on the same folder is fine)
    assert_refused(["experiments", "--only", "unknown", "--data", str(folder)], capsys,
                   "2 surfaces with two usable runs (ice, wood)", "needs at least 3")
    assert_refused(["experiments", "--data", str(folder)], capsys, "needs at least 3")
    assert_refused(["experiments", "--only", "real", "--data", str(tmp_path / "ice")], capsys,
                   "0 surface(s) with two usable runs")


def test_gaitwise_recordings_are_runs_as_their_csv_logs_are(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from backend.sources.csv_import import import_csv

    src = make_folder(tmp_path / "csv", {"a": [50, 50], "b": [50, 50]})
    rec = tmp_path / "rec"
    for f in src.rglob("*.csv"):  # each log as import-csv (or import-ros2) would leave it
        out = rec / f.relative_to(src).with_suffix(".mcap")
        out.parent.mkdir(parents=True, exist_ok=True)
        import_csv(f, out, "dogsurf")
    a, b = real.load_windows(src), real.load_windows(rec)
    assert sorted(b) == ["a", "b"] and not b.skipped and b.rate_hz == a.rate_hz
    for s in a:
        for ra, rb in zip(a[s], b[s], strict=True):
            np.testing.assert_allclose(rb, ra, rtol=1e-12, atol=1e-12)
    # a bag that is not a gaitwise recording: left out, saying what would read it
    bag = rec / "a" / "run_2.mcap"
    with open(bag, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.add_message(w.register_channel("/imu", "cdr", 0), 0, b"\0\1", 0)
        w.finish()
    c = real.load_windows(rec)
    assert "a: 1 more run(s) not used (run_2.mcap)" in "\n".join(c.skipped)
    (rec / "b" / "bag_3").mkdir()  # a rosbag2 folder as `ros2 bag record` leaves it
    (rec / "b" / "bag_3" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert any(x.startswith("b/bag_3: a ROS 2 bag folder, not read: `gaitwise import-ros2")
               for x in real.load_windows(rec).skipped)
    (rec / "a" / "run_0.mcap").unlink()  # read afresh: the folder's runs changed
    with pytest.raises(real.RealDataMissing, match=r"a/run_2.mcap: left out, unreadable: "
                       r"recording .* has no /robot/sensors messages .*import-ros2"):
        real.load_windows(rec)
