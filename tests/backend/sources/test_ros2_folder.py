"""ROS 2 import of a real rosbag2 folder (written by rosbags), topics found by type, and an
OUT that can never be the bag."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from backend.cli import main
from backend.recording import MissingTopicError, NotMcapError, OutputExistsError, Recording
from backend.sources.ros2 import import_ros2
from pipeline.gaits import LEG_NAMES, get_gait, wrap_angle

T0_NS = 1_700_000_000_000_000_000
FC_HZ = get_gait("B").fc_hz


def write_bag_folder(folder: Path, *, seconds: float = 3.0,
                     imu_topics: tuple[str, ...] = ("/imu",),
                     battery_topic: str | None = "/battery/state") -> None:
    """A rosbag2 folder (metadata.yaml + MCAP) as `ros2 bag record -s mcap` writes it."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    imu_t, joint_t, bat_t = ("sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState",
                             "sensor_msgs/msg/BatteryState")

    def header(t_ns: int) -> object:
        stamp = t["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id="base")

    def vec(x: float, y: float, z: float) -> object:
        return t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    cov = np.zeros(9)
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        imus = [w.add_connection(topic, imu_t, typestore=ts) for topic in imu_topics]
        joints = w.add_connection("/joint_states", joint_t, typestore=ts)
        bat = w.add_connection(battery_topic, bat_t, typestore=ts) if battery_topic else None
        for k in range(int(seconds * 100)):
            tn = T0_NS + k * 10_000_000
            s = (tn - T0_NS) / 1e9
            msg = t[imu_t](header=header(tn),
                           orientation=t["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                           orientation_covariance=cov, angular_velocity=vec(0.1 * s, 0, 0),
                           angular_velocity_covariance=cov,
                           linear_acceleration=vec(1.0 + s, 0, 9.81),
                           linear_acceleration_covariance=cov)
            for c in imus:
                w.write(c, tn, ts.serialize_cdr(msg, imu_t))
        for k in range(int(seconds * 50)):
            tn = T0_NS + k * 20_000_000
            s = (tn - T0_NS) / 1e9
            pos = [float(wrap_angle(2 * np.pi * FC_HZ * s + leg)) for leg in range(6)]
            msg = t[joint_t](header=header(tn), name=list(LEG_NAMES),
                             position=np.array(pos), velocity=np.zeros(0),
                             effort=np.arange(6, dtype=np.float64) + s)
            w.write(joints, tn, ts.serialize_cdr(msg, joint_t))
        if bat is not None:
            for k in range(int(seconds) + 1):
                tn = T0_NS + k * 10**9
                msg = t[bat_t](header=header(tn), voltage=12.0, temperature=20.0,
                               current=-2.0, charge=0.0, capacity=0.0, design_capacity=0.0,
                               percentage=1.0, power_supply_status=2,
                               power_supply_health=1, power_supply_technology=3,
                               present=True, cell_voltage=np.zeros(0, dtype=np.float32),
                               cell_temperature=np.zeros(0, dtype=np.float32),
                               location="", serial_number="")
                w.write(bat, tn, ts.serialize_cdr(msg, bat_t))


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    folder = tmp_path / "rosbag2_run"
    write_bag_folder(folder)
    return folder


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.iterdir()):
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def test_a_bag_folder_imports_with_each_topic_found_by_its_type(bag: Path, tmp_path: Path
                                                                 ) -> None:
    assert (bag / "metadata.yaml").exists()
    before = _digest(bag)
    report = import_ros2(bag, tmp_path / "run.mcap")
    assert _digest(bag) == before
    assert report.roles == {"imu": "/imu", "joint": "/joint_states",
                            "battery": "/battery/state"}
    b = Recording.open(tmp_path / "run.mcap").sensors().block
    assert report.frames == len(b.t_ns) > 100
    ts = (b.t_ns - T0_NS) / 1e9
    np.testing.assert_allclose(b.accel_mps2[:, 0], 1.0 + ts, atol=1e-9)
    np.testing.assert_allclose(b.motor_current_a[:, 5], 5.0 + ts, atol=1e-9)
    np.testing.assert_allclose(b.battery_a, 2.0)
    assert report.gaits == ["B"]


def test_several_topics_of_one_type_are_named_with_the_flag_that_chooses(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "two_imus"
    write_bag_folder(folder, imu_topics=("/imu/front", "/imu/rear"), battery_topic=None)
    out = tmp_path / "run.mcap"
    assert main(["import-ros2", str(folder), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "2 sensor_msgs/msg/Imu topics: /imu/front, /imu/rear; choose one with --imu-topic" \
        in err and err.count("\n") == 1 and not out.exists()
    assert main(["import-ros2", str(folder), "-o", str(out), "--imu-topic", "/imu/rear",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["roles"]["imu"] == "/imu/rear" and "battery" not in doc["roles"]
    assert any("no battery topic" in n for n in doc["notes"])


def test_a_named_topic_that_is_missing_lists_the_bag_topics(bag: Path, tmp_path: Path) -> None:
    with pytest.raises(MissingTopicError, match=r"'/imu/data'.*/imu \(sensor_msgs/msg/Imu\)"):
        import_ros2(bag, tmp_path / "x.mcap", imu_topic="/imu/data")


def test_a_folder_without_mcap_says_what_it_holds(tmp_path: Path) -> None:
    folder = tmp_path / "sqlite_bag"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (folder / "sqlite_bag_0.db3").write_bytes(b"SQLite format 3\x00")
    with pytest.raises(NotMcapError, match=r"sqlite3 \(\.db3\).*ros2 bag convert"):
        import_ros2(folder, tmp_path / "x.mcap")
    (folder / "sqlite_bag_0.db3").unlink()
    with pytest.raises(NotMcapError, match="folder without its .mcap file"):
        import_ros2(folder, tmp_path / "x.mcap")


def test_out_is_never_the_bag_by_any_path(bag: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    mcap = next(bag.glob("*.mcap"))
    link = tmp_path / "link.mcap"
    link.symlink_to(mcap)
    before = _digest(bag)
    cases = [
        ([str(mcap), "-o", str(mcap)], "is the input"),
        ([str(mcap), "-o", str(link), "--force"], "is the input"),  # through a symlink
        ([str(link), "-o", str(mcap), "--force"], "is the input"),
        ([str(bag), "-o", str(mcap), "--force"], "is the input"),  # the folder's own file
        ([str(bag), "-o", str(bag / "new.mcap")], "inside the bag folder"),
        ([str(bag), "-o", str(bag), "--force"], "is the input"),
    ]
    for argv, says in cases:
        assert main(["import-ros2", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1, (argv, err)
    assert _digest(bag) == before and sorted(os.listdir(bag)) == sorted(
        ["metadata.yaml", mcap.name])


def test_an_existing_out_is_replaced_only_with_force(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"somebody's notes")
    with pytest.raises(OutputExistsError, match="already exists"):
        import_ros2(bag, out)
    assert out.read_bytes() == b"somebody's notes"
    report = import_ros2(bag, out, force=True)
    assert len(Recording.open(out).sensors()) == report.frames
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".part")] == []


def test_a_stray_mcap_in_the_bag_folder_is_not_read_into_the_bag(bag: Path,
                                                                  tmp_path: Path) -> None:
    alone = import_ros2(bag, tmp_path / "alone.mcap")
    other = tmp_path / "other"
    write_bag_folder(other, seconds=2.0)
    (bag / "old_backup.mcap").write_bytes(next(other.glob("*.mcap")).read_bytes())
    report = import_ros2(bag, tmp_path / "run.mcap")
    assert report.topics == alone.topics  # the listed file's messages only, not twice
    assert any(n.startswith("not read: old_backup.mcap in the bag folder") for n in report.notes)
    a = Recording.open(tmp_path / "alone.mcap").sensors().block
    b = Recording.open(tmp_path / "run.mcap").sensors().block
    np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
    # a listed file that is gone is named
    listed = next(p for p in bag.glob("*.mcap") if p.name != "old_backup.mcap")
    listed.rename(bag / "renamed.mcap")
    with pytest.raises(NotMcapError, match=f"metadata.yaml lists {listed.name}, which the "
                                           "folder does not hold"):
        import_ros2(bag, tmp_path / "x.mcap")


def test_out_inside_the_bag_folder_is_refused_when_a_bag_file_is_given(
        bag: Path, tmp_path: Path) -> None:
    file = next(bag.glob("*.mcap"))
    with pytest.raises(OutputExistsError, match="is inside the bag folder"):
        import_ros2(file, bag / "x.mcap")
    assert not (bag / "x.mcap").exists()


def test_a_metadata_yaml_listing_no_files_reads_every_mcap(bag: Path, tmp_path: Path) -> None:
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    start = text.index("relative_file_paths:")
    end = text.index("\n", text.index("- ", start))
    meta.write_text(text[:start] + "relative_file_paths: []" + text[end:])
    from ruamel.yaml import YAML

    info = YAML(typ="safe").load(meta.read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [] and info["files"]  # it reads, and lists none
    (bag / "old_backup.mcap").write_bytes(b"")  # not skipped as unlisted: nothing is listed
    with pytest.raises(NotMcapError, match="old_backup.mcap"):
        import_ros2(bag, tmp_path / "x.mcap")
    (bag / "old_backup.mcap").unlink()
    report = import_ros2(bag, tmp_path / "run.mcap")
    assert report.frames > 0 and not any(n.startswith("not read:") for n in report.notes)
