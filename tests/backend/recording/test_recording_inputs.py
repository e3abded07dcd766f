"""Foreign content and the committed sample: notes instead of crashes, a replayable sample."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import Writer

from backend.core.schemas import SensorsMsg, json_schema, sensors_msg
from backend.recording import Recording, describe
from backend.recording.synthetic import synthetic_samples
from backend.sources.replay import ReplaySource

ROOT = Path(__file__).resolve().parents[3]
SAMPLE = ROOT / "recordings" / "sample" / "beach-seed0-adaptive.mcap"


def test_unknown_channels_are_ignored_with_a_note(tmp_path: Path) -> None:
    """A file written by another tool: extra topics and a CDR channel beside gaitwise's."""
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="someone else")
        sid = w.register_schema("SensorsMsg", "jsonschema",
                                json.dumps(json_schema(SensorsMsg)).encode())
        sensors = w.register_channel("/robot/sensors", "json", sid)
        extra = w.register_channel("/camera/info", "json", 0)
        cdr = w.register_channel("/robot/sensors_raw", "cdr", 0)
        for s in synthetic_samples(60):
            t = s.frame.t_ns
            w.add_message(sensors, t, sensors_msg(s.frame, s.gait).model_dump_json().encode(),
                          t)
            w.add_message(extra, t, b'{"fps": 30}', t)
            w.add_message(cdr, t, b"\x00\x01\x00\x00", t)
        w.finish()
    rec = Recording.open(path)
    assert rec.topics == {"/robot/sensors": 60}
    assert len(rec.notes) == 1
    assert "/camera/info (json): 60 messages" in rec.notes[0]
    assert "/robot/sensors_raw (cdr)" in rec.notes[0]
    with pytest.raises(ValueError, match="gaitwise channels"):
        rec.messages("/camera/info")
    with ReplaySource(path, speed=None) as src:
        assert len(list(src)) == 60 and src.notes == rec.notes
    info = describe(path)
    assert info.status == "ok" and info.channels["/camera/info"] == 60 and info.course is None


def test_a_message_that_is_not_json_is_named(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/robot/sensors", "json", 0)
        w.add_message(ch, 0, b'{"t_ns": 0}', 0)
        w.add_message(ch, 1, b"{not json", 1)
        w.finish()
    with pytest.raises(Exception, match="message 1 on /robot/sensors is not valid JSON"):
        Recording.open(path).sensors()


def test_wrong_shapes_are_named(tmp_path: Path) -> None:
    path = tmp_path / "shape.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/robot/sensors", "json", 0)
        w.add_message(ch, 0, json.dumps({
            "t_ns": 0, "leg_angle_rad": [0.0] * 5, "motor_current_a": [0.0] * 7,
            "accel_mps2": [0.0] * 3, "gyro_radps": [0.0] * 3, "battery_v": 1.0,
            "battery_a": 1.0, "gait": "A"}).encode(), 0)
        w.finish()
    with pytest.raises(Exception, match=r"leg_angle_rad\[6\]"):
        Recording.open(path).sensors()


def test_the_committed_sample_is_a_small_replayable_beach_run(hash_of) -> None:  # type: ignore[no-untyped-def]
    assert SAMPLE.is_file(), "recordings/sample/ must hold the committed sample run"
    assert SAMPLE.stat().st_size <= 2_000_000
    before = hash_of(SAMPLE)
    info = describe(SAMPLE)
    assert info.status == "ok" and info.course == "beach" and info.seed == 0
    assert {"/robot/sensors", "/robot/truth", "/power", "/pipeline/gait"} <= set(info.channels)
    assert "surf" in info.terrains and info.gait_switches and info.gait_switches >= 1
    with ReplaySource(SAMPLE, speed=None) as src:
        assert sum(1 for _ in src) == info.channels["/robot/sensors"]
    assert hash_of(SAMPLE) == before
