"""ROS 2 import of robots that are not the simulated hexapod: an IMU-only (wheeled) robot, a
fast IMU, a quadruped's four legs whose joints swing rather than turn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer

from backend.cli import main
from backend.models.training_sets import robot_profile
from backend.recording import MissingTopicError, Recording
from backend.sources.ros2 import IMU_TYPE, JOINT_TYPE, MSGDEFS, import_ros2

T0_NS = 1_700_000_000_000_000_000
CHATTER_HZ = 70.0
QUAD = ["FL_hip", "FR_hip", "RL_hip", "RR_hip"]


def _stamp(t_ns: int) -> dict[str, object]:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
            "frame_id": "imu_link"}


def write_bag(path: Path, *, imu_hz: float = 200.0, seconds: float = 4.0,
              joints: list[str] | None = None, nan_at: int | None = None,
              efforts: bool = True) -> Path:
    """An IMU at ``imu_hz`` with a CHATTER_HZ vibration on z; with ``joints``, a 12-joint
    JointState at 100 Hz whose ``joints`` swing +-0.4 rad at 2 Hz (a trot), the rest still."""
    all_joints = (joints or []) + [f"other_{i}" for i in range(12 - len(joints or []))]
    with open(path, "wb") as f:
        w = Writer(f)
        imu = w.register_msgdef(IMU_TYPE, MSGDEFS[IMU_TYPE])
        js = w.register_msgdef(JOINT_TYPE, MSGDEFS[JOINT_TYPE])
        for k in range(int(seconds * imu_hz)):
            t = T0_NS + int(round(k * 1e9 / imu_hz))
            ts = (t - T0_NS) / 1e9
            z = 9.81 + 2.0 * np.sin(2 * np.pi * CHATTER_HZ * ts)
            w.write_message("/base/imu", imu, {
                "header": _stamp(t), "orientation": {"w": 1.0},
                "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.1},
                "linear_acceleration": {"x": float("nan") if k == nan_at else 0.0, "y": 0.0,
                                        "z": float(z)}}, log_time=t)
        if joints:
            for k in range(int(seconds * 100)):
                t = T0_NS + 3_000_000 + k * 10_000_000
                ts = (t - T0_NS) / 1e9
                swing = 0.4 * np.sin(2 * np.pi * 2.0 * ts)
                w.write_message("/joint_states", js, {
                    "header": _stamp(t), "name": all_joints,
                    "position": [float(swing) if n in joints else 0.2 for n in all_joints],
                    "velocity": [], "effort": [1.5 if n in joints else 0.0
                                               for n in all_joints] if efforts else []},
                    log_time=t)
        w.finish()
    return path


def _peak_hz(x: np.ndarray, rate_hz: float) -> float:
    spec = np.abs(np.fft.rfft(x - x.mean()))
    return float(np.fft.rfftfreq(len(x), 1.0 / rate_hz)[np.argmax(spec)])


def test_an_imu_only_robot_imports_with_joint_topic_none(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "wheel.mcap")
    with pytest.raises(MissingTopicError, match="give --joint-topic none to import the IMU"):
        import_ros2(bag, tmp_path / "x.mcap")
    report = import_ros2(bag, tmp_path / "run.mcap", joint_topic=None)
    rec = Recording.open(tmp_path / "run.mcap")
    b = rec.sensors().block
    assert not b.leg_angle_rad.any() and not b.motor_current_a.any()
    assert report.gaits == ["A"] and any("no joints" in n for n in report.notes)
    assert any(n.startswith("no joint topic (an IMU-only import)") for n in report.notes)
    # its profile: the IMU only, so a model trained on it is refused on legs and currents
    assert robot_profile(rec.metadata)["sensors"] == [
        "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]


def test_a_fast_imu_keeps_its_vibration_on_a_grid_at_its_rate(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "fast.mcap", imu_hz=200.0)
    report = import_ros2(bag, tmp_path / "run.mcap", joint_topic=None)
    b = Recording.open(tmp_path / "run.mcap").sensors().block
    assert report.rate_hz == 200.0 and np.all(np.diff(b.t_ns) == 5_000_000)
    assert _peak_hz(b.accel_mps2[:, 2], 200.0) == pytest.approx(CHATTER_HZ, abs=0.5)
    # on a 50 Hz grid the 70 Hz chatter folds to 20 Hz: said, not hidden
    slow = import_ros2(bag, tmp_path / "slow.mcap", joint_topic=None, rate_hz=50.0)
    s = Recording.open(tmp_path / "slow.mcap").sensors().block
    assert _peak_hz(s.accel_mps2[:, 2], 50.0) == pytest.approx(20.0, abs=0.5)
    assert any("faster than the grid" in n and "above 25 Hz folds" in n for n in slow.notes)


def test_a_quadrupeds_four_legs_fill_the_first_legs_and_their_swing_is_said(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "quad.mcap", imu_hz=100.0, joints=QUAD, nan_at=50)
    out = tmp_path / "run.mcap"
    assert main(["import-ros2", str(bag), "-o", str(out), "--joint-names", ",".join(QUAD)]) == 0
    text = capsys.readouterr().out
    assert "frames (100 Hz," in text
    assert "4 leg joints: legs 4-5 read 0" in text
    assert "the legs oscillate rather than turn in 100 % of the run" in text  # not an RHex
    # one NaN sample spoils the two grid frames either side of it (3 ms off the IMU's)
    assert "2 of 399 frames have a NaN or infinite IMU value" in text
    rec = Recording.open(out)
    b = rec.sensors().block
    assert np.abs(b.leg_angle_rad[:, :4]).max() > 0.3 and not b.leg_angle_rad[:, 4:].any()
    np.testing.assert_allclose(b.motor_current_a[:, :4], 1.5)
    assert not b.motor_current_a[:, 4:].any()
    assert robot_profile(rec.metadata) == {
        "joint_names": QUAD, "sensors": ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y",
                                         "gyro_z", "leg_angle", "current_0", "current_1",
                                         "current_2", "current_3"]}


def test_joint_states_without_efforts_import_with_no_currents(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "quad.mcap", imu_hz=100.0, joints=QUAD, efforts=False)
    report = import_ros2(bag, tmp_path / "run.mcap", joint_names=QUAD, gait="A")
    rec = Recording.open(tmp_path / "run.mcap")
    b = rec.sensors().block
    assert not b.motor_current_a.any() and np.abs(b.leg_angle_rad[:, :4]).max() > 0.3
    assert any(n.startswith("JointState carries no efforts") for n in report.notes)
    assert robot_profile(rec.metadata)["sensors"] == [
        "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z", "leg_angle"]


def test_repeated_stamps_and_a_slow_imu_are_said_as_they_are(tmp_path: Path) -> None:
    # 200 Hz messages stamped every 20 ms: 50 Hz of samples, the repeats not used, said
    bag = tmp_path / "dup.mcap"
    with open(bag, "wb") as f:
        w = Writer(f)
        imu = w.register_msgdef(IMU_TYPE, MSGDEFS[IMU_TYPE])
        for k in range(800):
            t = T0_NS + (k // 4) * 20_000_000
            w.write_message("/imu", imu, {
                "header": _stamp(t), "orientation": {"w": 1.0},
                "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
                "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.8}},
                log_time=T0_NS + k * 5_000_000)
        w.finish()
    report = import_ros2(bag, tmp_path / "dup_run.mcap", joint_topic=None)
    assert report.rate_hz == 50.0
    assert "streams: imu 50 Hz; frames on a 50 Hz grid (the IMU's rate)" in report.notes
    assert any(n.endswith("imu 600 duplicate") for n in report.notes), report.notes
    slow = import_ros2(write_bag(tmp_path / "slow.mcap", imu_hz=20.0), tmp_path / "s.mcap",
                       joint_topic=None)
    assert any("frames on a 50 Hz grid (the IMU's 20 Hz, kept within 50-500 Hz)" in n
               for n in slow.notes), slow.notes
    with pytest.raises(ValueError, match="in 10-500 .slower, no window"):
        import_ros2(bag, tmp_path / "x.mcap", joint_topic=None, rate_hz=5.0)
