"""ROS 2 bag import: bags built with mcap-ros2-support's writer, aligned onto frames at the
IMU's rate."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer

from backend.cli import main
from backend.recording import MissingTopicError, NotMcapError, Recording, RecordingError
from backend.sources.ros2 import BATTERY_TYPE, IMU_TYPE, JOINT_TYPE, MSGDEFS, import_ros2
from pipeline.gaits import LEG_NAMES, get_gait, wrap_angle

T0_NS = 1_700_000_000_000_000_000  # an epoch stamp, as real bags have
FC_HZ = get_gait("C").fc_hz  # legs turning at gait C's cycle frequency


def _stamp(t_ns: int) -> dict[str, object]:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
            "frame_id": "base"}


def _angle(t_s: np.ndarray, leg: int) -> np.ndarray:
    """Unwrapped leg angle: constant turning at FC_HZ, tripod B half a turn behind."""
    return 2 * np.pi * FC_HZ * t_s - np.pi * (leg in (1, 3, 5)) + 0.3


def make_bag(path: Path, *, seconds: float = 6.0, joint_names: list[str] | None = None,
             imu_topic: str = "/imu/data", joint_topic: str = "/joint_states",
             battery_topic: str | None = "/battery", shuffle_names: bool = True) -> None:
    names = joint_names or list(LEG_NAMES)
    with open(path, "wb") as f:
        w = Writer(f)
        imu = w.register_msgdef(IMU_TYPE, MSGDEFS[IMU_TYPE])
        joint = w.register_msgdef(JOINT_TYPE, MSGDEFS[JOINT_TYPE])
        battery = w.register_msgdef(BATTERY_TYPE, MSGDEFS[BATTERY_TYPE])
        other = w.register_msgdef("std_msgs/msg/String", "string data")
        for k in range(int(seconds * 100)):  # IMU at 100 Hz
            t = T0_NS + k * 10_000_000
            ts = (t - T0_NS) / 1e9
            w.write_message(imu_topic, imu, {
                "header": _stamp(t), "orientation": {"w": 1.0},
                "angular_velocity": {"x": 0.1 * ts, "y": -0.2, "z": 0.05},
                "linear_acceleration": {"x": 1.0 + ts, "y": 2.0 * ts, "z": 9.81},
            }, log_time=t)
        for k in range(int(seconds * 50)):  # joints at 50 Hz, 7 ms off the 50 Hz grid
            t = T0_NS + 7_000_000 + k * 20_000_000
            ts = (t - T0_NS) / 1e9
            order = list(range(6))[::-1] if shuffle_names else list(range(6))
            w.write_message(joint_topic, joint, {
                "header": _stamp(t), "name": [names[i] for i in order],
                "position": [float(wrap_angle(_angle(np.array(ts), i))) for i in order],
                "velocity": [], "effort": [float(i) + ts for i in order],
            }, log_time=t)
        if battery_topic:
            for k in range(int(seconds) + 1):  # battery at 1 Hz
                t = T0_NS + k * 1_000_000_000
                w.write_message(battery_topic, battery, {
                    "header": _stamp(t), "voltage": 12.0 - 0.1 * k, "current": -2.0,
                    "present": True}, log_time=t)
        w.write_message("/chatter", other, {"data": "hi"}, log_time=T0_NS)
        w.finish()


def test_import_aligns_every_stream_onto_frames_at_the_imus_rate(tmp_path: Path) -> None:
    bag = tmp_path / "bag.mcap"
    make_bag(bag)
    before = hashlib.sha256(bag.read_bytes()).hexdigest()
    report = import_ros2(bag, tmp_path / "run.mcap")
    assert hashlib.sha256(bag.read_bytes()).hexdigest() == before
    rec = Recording.open(tmp_path / "run.mcap")
    track = rec.sensors()
    b = track.block
    assert report.frames == len(track)
    # the IMU is logged at 100 Hz, so are the frames (until issue 10: 50 Hz, which folded an
    # IMU's vibration above 25 Hz onto lower frequencies)
    assert np.all(np.diff(b.t_ns) == 10_000_000) and report.rate_hz == 100.0
    assert rec.metadata["frame_rate_hz"] == 100.0
    assert "streams: imu 100 Hz, joint 50 Hz, battery 1 Hz; frames on a 100 Hz grid (the " \
        "IMU's rate)" in report.notes
    # Common span: joints start 7 ms in; IMU ends at 5.99 s.
    assert b.t_ns[0] == T0_NS + 7_000_000 and b.t_ns[-1] <= T0_NS + 5_990_000_000
    ts = (b.t_ns - T0_NS) / 1e9
    np.testing.assert_allclose(b.accel_mps2[:, 0], 1.0 + ts, atol=1e-9)
    np.testing.assert_allclose(b.accel_mps2[:, 1], 2.0 * ts, atol=1e-9)
    np.testing.assert_allclose(b.gyro_radps[:, 0], 0.1 * ts, atol=1e-9)
    # Names were in reverse order in the messages: mapping by name restores leg order.
    for leg in range(6):
        np.testing.assert_allclose(b.motor_current_a[:, leg], leg + ts, atol=1e-9)
        err = wrap_angle(b.leg_angle_rad[:, leg] - _angle(ts, leg))
        assert np.max(np.abs(err)) < 1e-6  # wrapped properly, never through zero
    np.testing.assert_allclose(b.battery_v, 12.0 - 0.1 * ts, atol=1e-5)
    np.testing.assert_allclose(b.battery_a, 2.0)  # ROS discharge sign flipped
    assert set(track.gaits) == {"C"} and report.gaits == ["C"]
    assert rec.metadata["source"] == "ros2"
    assert any("/chatter" in n for n in report.notes)


def test_topic_and_joint_names_can_be_mapped(tmp_path: Path) -> None:
    bag = tmp_path / "bag.mcap"
    joints = [f"leg{i}_joint" for i in range(6)]
    make_bag(bag, joint_names=joints, imu_topic="/body/imu", joint_topic="/legs",
             battery_topic=None, seconds=3.0)
    with pytest.raises(MissingTopicError, match=r"/imu/data.*/body/imu \(sensor_msgs/msg/Imu\)"):
        import_ros2(bag, tmp_path / "x.mcap", imu_topic="/imu/data")
    with pytest.raises(Exception, match="leg0_joint"):
        import_ros2(bag, tmp_path / "x.mcap", imu_topic="/body/imu", joint_topic="/legs",
                    battery_topic=None)
    report = import_ros2(bag, tmp_path / "run.mcap", imu_topic="/body/imu",
                         joint_topic="/legs", battery_topic=None, joint_names=joints,
                         gait="A")
    track = Recording.open(tmp_path / "run.mcap").sensors()
    assert report.frames == len(track) > 100 and set(track.gaits) == {"A"}
    assert np.all(track.block.battery_v == 0.0)


def test_bad_inputs_are_explained(tmp_path: Path) -> None:
    text = tmp_path / "bag.mcap"
    text.write_text("not a bag")
    with pytest.raises(NotMcapError):
        import_ros2(text, tmp_path / "out.mcap")
    bag = tmp_path / "ok.mcap"
    make_bag(bag, seconds=1.0)
    for names in (["a", "a"], [f"j{i}" for i in range(7)], []):
        with pytest.raises(ValueError, match="1-6 different names, one per leg"):
            import_ros2(bag, tmp_path / "out.mcap", joint_names=names)
    with pytest.raises(RecordingError, match=r"lacks joints \['a', 'b'\].*--joint-topic none"):
        import_ros2(bag, tmp_path / "out.mcap", joint_names=["a", "b"])
    with pytest.raises(ValueError, match="frame rate must be a number of Hz in 10-500"):
        import_ros2(bag, tmp_path / "out.mcap", rate_hz=1000.0)
    with pytest.raises(ValueError, match="'auto' or one of"):
        import_ros2(bag, tmp_path / "out.mcap", gait="Z")


def test_cli_import(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag.mcap"
    make_bag(bag, seconds=2.0)
    assert main(["import-ros2", str(bag), "-o", str(tmp_path / "r.mcap"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == len(Recording.open(tmp_path / "r.mcap").sensors())
    assert main(["import-ros2", str(bag), "-o", str(tmp_path / "r2.mcap"),
                 "--imu-topic", "/nope"]) == 2
    err = capsys.readouterr().err
    assert "no imu topic '/nope'" in err and "/joint_states" in err


def test_gait_estimate_from_leg_motion() -> None:
    from backend.sources.ros2 import estimate_gaits

    t = np.arange(500, dtype=np.int64) * 20_000_000
    ts = t / 1e9
    turning_d = np.stack([wrap_angle(2 * np.pi * get_gait("D").fc_hz * ts + leg)
                          for leg in range(6)], axis=1)
    assert set(estimate_gaits(t, turning_d)) == {"D"}
    flapping = np.stack([0.6 * np.cos(2 * np.pi * 1.5 * ts)] * 6, axis=1)
    assert set(estimate_gaits(t, flapping)) == {"swim"}
    # Half turning at A's rate, then flippers: the estimate follows per 2 s window.
    mixed = np.concatenate([
        np.stack([wrap_angle(2 * np.pi * get_gait("A").fc_hz * ts[:250])] * 6, axis=1),
        flapping[250:]])
    gaits = estimate_gaits(t, mixed)
    assert gaits[0] == "A" and gaits[-1] == "swim"


def test_battery_sign_can_be_kept(tmp_path: Path) -> None:
    bag = tmp_path / "bag.mcap"
    make_bag(bag, seconds=2.0)
    import_ros2(bag, tmp_path / "r.mcap", battery_discharge_positive=True)
    assert np.allclose(Recording.open(tmp_path / "r.mcap").sensors().block.battery_a, -2.0)


def test_effort_as_torque_is_divided_by_the_torque_constant(tmp_path: Path) -> None:
    bag = tmp_path / "bag.mcap"
    make_bag(bag, seconds=2.0)
    amps = import_ros2(bag, tmp_path / "a.mcap")
    torque = import_ros2(bag, tmp_path / "t.mcap", effort="torque",
                         torque_constant_nm_per_a=0.5)
    assert amps.effort == {"effort": "current", "torque_constant_nm_per_a": None}
    assert torque.effort == {"effort": "torque", "torque_constant_nm_per_a": 0.5}
    a = Recording.open(tmp_path / "a.mcap").sensors().block.motor_current_a
    rec = Recording.open(tmp_path / "t.mcap")
    np.testing.assert_allclose(rec.sensors().block.motor_current_a, a / 0.5)
    assert rec.metadata["effort"]["effort"] == "torque"


@pytest.mark.parametrize("flags, says", [
    (["--effort", "torque"], "needs the torque constant"),
    (["--effort", "torque", "--torque-constant", "0"], "finite number of N m per A > 0"),
    (["--effort", "torque", "--torque-constant", "nan"], "finite number"),
    (["--effort", "current", "--torque-constant", "0.1"], "but effort is 'current'"),
    (["--effort", "volts"], "invalid choice"),
])
def test_bad_effort_flags_are_one_line(flags: list[str], says: str, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag.mcap"
    make_bag(bag, seconds=1.0)
    try:
        code = main(["import-ros2", str(bag), "-o", str(tmp_path / "r.mcap"), *flags])
    except SystemExit as exc:  # argparse's own refusal of a bad choice
        code = int(exc.code or 0)
    assert code == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err
    assert not (tmp_path / "r.mcap").exists()


def test_the_import_report_says_which_effort_it_used(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag.mcap"
    make_bag(bag, seconds=2.0)

    def run(*flags: str) -> dict:
        out = tmp_path / f"r{len(list(tmp_path.iterdir()))}.mcap"
        assert main(["import-ros2", str(bag), "-o", str(out), "--json", *flags]) == 0
        return json.loads(capsys.readouterr().out)["effort"]

    default = run()
    assert default["effort"] == "current" and default["from"] == "default"
    assert "if your robot reports torque" in default["description"]
    flagged = run("--effort", "torque", "--torque-constant", "0.25")
    assert flagged["torque_constant_nm_per_a"] == 0.25 and flagged["from"] == "--effort"
    # The live link's profile format: effort, torque constant and joint names from it.
    profile = tmp_path / "robot.toml"
    profile.write_text('[joints]\neffort = "torque"\ntorque_constant_nm_per_a = 0.05\n')
    from_profile = run("--robot-profile", str(profile))
    assert from_profile["effort"] == "torque"
    assert from_profile["torque_constant_nm_per_a"] == 0.05
    assert from_profile["from"] == f"robot profile {profile}"
    assert "divided by the torque constant 0.05" in from_profile["description"]
    assert run("--robot-profile", str(profile), "--effort", "current")["effort"] == "current"
    # The human-readable report says it too.
    assert main(["import-ros2", str(bag), "-o", str(tmp_path / "h.mcap"),
                 "--robot-profile", str(profile)]) == 0
    assert "effort: JointState effort read as joint torque" in capsys.readouterr().out
