"""Recorder -> Recording round trip, schemas on the wire, names, read-only reading."""

from __future__ import annotations

import json
import re
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader

from backend.core.schemas import CHANNELS, PowerMsg, SensorsMsg, json_schema
from backend.recording import Recorder, Recording, recording_path
from backend.recording.catalogue import describe
from backend.recording.synthetic import synthetic_samples, write_run
from pipeline.frames import SensorFrame


def test_sensors_truth_and_events_round_trip_exactly(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    samples = write_run(path, n=300)
    rec = Recording.open(path)
    assert rec.complete and rec.problem is None
    track = rec.sensors()
    assert len(track) == 300
    np.testing.assert_array_equal(track.block.t_ns, [s.frame.t_ns for s in samples])
    # JSON keeps the shortest round-trip repr, so floats come back bit-identical.
    np.testing.assert_array_equal(track.block.leg_angle_rad,
                                  np.array([s.frame.leg_angle_rad for s in samples]))
    np.testing.assert_array_equal(track.block.motor_current_a,
                                  np.array([s.frame.motor_current_a for s in samples]))
    np.testing.assert_array_equal(track.block.battery_v, [s.frame.battery_v for s in samples])
    assert track.gaits == [s.gait for s in samples]
    assert rec.truth() == [s.truth for s in samples]
    assert rec.topics == {"/robot/sensors": 300, "/robot/truth": 300, "/power": 300,
                          "/pipeline/terrain": 12, "/pipeline/gait": 1,
                          "/operator/command": 1}
    gait = rec.models("/pipeline/gait")[0]
    assert gait.switched and gait.chosen_gait == "D"
    assert rec.metadata["config"] == {"strategy": "bayes", "dps": 3}
    assert rec.metadata["course"] == "beach" and rec.metadata["seed"] == 0
    assert rec.metadata["model_hash"] == "abc123" and rec.metadata["leg_type"] == "rhex"
    assert "version" in rec.metadata
    assert rec.summary["gait_switches"] == 1 and rec.summary["operator_commands"] == 1
    assert rec.summary["terrains"] == ["concrete", "wet_sand"]
    assert rec.start_ns == 0 and rec.end_ns == 299 * 20_000_000


def test_nan_sensor_values_come_back_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    s = synthetic_samples(3)
    bad = SensorFrame(s[1].frame.t_ns, np.array([np.nan, 0, 0, 0, 0, 0.0]), np.zeros(6),
                      np.zeros(3), np.zeros(3), 12.0, 1.0)
    with Recorder(path, metadata={}) as rec:
        for frame in (s[0].frame, bad, s[2].frame):
            rec.record_sample(type(s[0])(frame, None, "A"))
    track = Recording.open(path).sensors()
    assert np.isnan(track.block.leg_angle_rad[1, 0])
    assert not np.isnan(track.block.leg_angle_rad[[0, 2]]).any()


def test_channels_are_json_with_the_schemas_of_schemas_py(run_file: Path) -> None:
    """Foxglove-style reading with mcap's own reader and a plain JSON decoder."""

    class Json(DecoderFactory):
        def decoder_for(self, message_encoding, schema):  # type: ignore[no-untyped-def]
            return json.loads if message_encoding == "json" else None

    with open(run_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[Json()])
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            model = CHANNELS[channel.topic]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert schema.name == model.__name__
            assert json.loads(schema.data) == json_schema(model)
        first = next(reader.iter_decoded_messages(topics=["/robot/sensors"]))
        SensorsMsg.model_validate(first.decoded_message)


def test_wrong_topic_or_model_is_refused_with_the_accepted_values(tmp_path: Path) -> None:
    with Recorder(tmp_path / "x.mcap", metadata={}) as rec:
        with pytest.raises(ValueError, match="accepted"):
            rec.write("/nope", PowerMsg(t_ns=0, battery_v=1, battery_a=1, power_w=1,
                                        energy_j=0, distance_m=0))
        with pytest.raises(ValueError, match="SensorsMsg"):
            rec.write("/robot/sensors", PowerMsg(t_ns=0, battery_v=1, battery_a=1, power_w=1,
                                                 energy_j=0, distance_m=0))


def test_recording_names_are_sortable_unique_and_follow_the_pattern(tmp_path: Path) -> None:
    early = recording_path(tmp_path, course="beach", seed=3,
                           now=datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC))
    late = recording_path(tmp_path, course="beach", seed=3,
                          now=datetime(2026, 1, 2, 3, 4, 6, tzinfo=UTC))
    same = recording_path(tmp_path, course="beach", seed=3,
                          now=datetime(2026, 1, 2, 3, 4, 6, tzinfo=UTC))
    assert re.fullmatch(r"20260102T030405Z-beach-3-[0-9a-f]{8}\.mcap", early.name)
    assert sorted([late.name, early.name])[0] == early.name
    assert same != late and early.parent == tmp_path


def test_reading_never_modifies_a_recording(run_file: Path, hash_of) -> None:  # type: ignore[no-untyped-def]
    from backend.recording.recover import recover
    from backend.sources.replay import ReplaySource

    before = hash_of(run_file)
    Recording.open(run_file).sensors()
    describe(run_file)
    with ReplaySource(run_file, speed=None) as src:
        sum(1 for _ in src)
    recover(run_file, run_file.with_name("copy.mcap"))
    assert hash_of(run_file) == before


def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    """The loop thread and the API thread (operator commands) write at the same time."""
    import threading

    from backend.core.schemas import OperatorCommandMsg

    path = tmp_path / "threads.mcap"
    samples = synthetic_samples(400)
    with Recorder(path, metadata={}, flush_interval_s=0.05) as rec:
        def commands() -> None:
            for i in range(300):
                rec.write("/operator/command", OperatorCommandMsg(
                    t_ns=i, command_id=f"c{i}", operator="op", command="override",
                    accepted=True))

        worker = threading.Thread(target=commands)
        worker.start()
        for s in samples:
            rec.record_sample(s)
        worker.join()
    r = Recording.open(path)
    assert r.topics == {"/robot/sensors": 400, "/robot/truth": 400, "/operator/command": 300}
    assert sorted(m["command_id"] for m in r.messages("/operator/command")) == sorted(
        f"c{i}" for i in range(300))
    assert r.summary["operator_commands"] == 300
