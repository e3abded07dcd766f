"""The robot profile: the documented default, validation, the zenoh-bridge-ros2dds keys."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from backend.core.errors import GaitwiseError
from backend.sources.robot_profile import (
    DEFAULT_PROFILE_TOML,
    RobotProfile,
    load_profile,
    topic_to_key,
)
from backend.sources.rosmsg import COMMAND_TYPE, STATUS_TYPE, decode, encode, msg_class, time_msg


def test_documented_default_is_the_default() -> None:
    assert RobotProfile.model_validate(tomllib.loads(DEFAULT_PROFILE_TOML)) == RobotProfile()
    assert load_profile(None) == RobotProfile()


def test_keys_follow_zenoh_bridge_ros2dds() -> None:
    assert topic_to_key("/imu") == "imu"
    assert RobotProfile().key("/imu/data") == "imu/data"
    p = RobotProfile.model_validate({"topics": {"key_prefix": "aqua1"}})
    assert p.key("/joint_states") == "aqua1/joint_states"


@pytest.mark.parametrize(("text", "words"), [
    ('[joints]\nnames = ["a", "b"]', "joints.names"),
    ('[topics]\nimu = "imu"', "topics.imu"),
    ('[joints]\neffort = "torque"', "torque_constant"),
    ('[link]\ndeadman_action = "explode"', "link.deadman_action"),
    ('[rates]\nimu_hz = -1', "rates.imu_hz"),
    ('[nonsense]\nx = 1', "nonsense"),
    ('name = ', "not valid TOML"),
])
def test_bad_profile_names_the_key(tmp_path: Path, text: str, words: str) -> None:
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(GaitwiseError, match="p.toml") as err:
        load_profile(f)
    assert words in str(err.value)


def test_missing_profile_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(GaitwiseError, match="cannot read robot profile"):
        load_profile(tmp_path / "nope.toml")


def test_gaitwise_messages_round_trip_as_cdr() -> None:
    cmd = msg_class(COMMAND_TYPE)(stamp=time_msg(1_500_000_000), seq=41, kind=1, gait="B",
                                  fc_hz=1.5, mode="walk", reason="sand", heartbeat=False,
                                  heartbeat_seq=7)
    back = decode(encode(cmd), COMMAND_TYPE)
    assert (back.seq, back.gait, back.stamp.sec, back.stamp.nanosec) == (41, "B", 1, 500_000_000)
    st = msg_class(STATUS_TYPE)(stamp=time_msg(0), ack_seq=41, gait="B", fc_hz=1.5,
                                mode="walk", halted=False, deadman=False, heard_age_s=0.1,
                                heartbeats=3)
    assert decode(encode(st), STATUS_TYPE).ack_seq == 41
