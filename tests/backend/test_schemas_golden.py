"""Golden snapshots of every wire schema: a change to the wire is a reviewed diff.

The JSON schema of every pydantic model in backend/core/schemas.py is compared with
tests/backend/golden/<Model>.json. After an intended change, regenerate and review the diff:

    GAITWISE_UPDATE_GOLDEN=1 .venv/bin/python -m pytest tests/backend/test_schemas_golden.py
"""

from __future__ import annotations

import inspect
import json
import os
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel

from backend.core import schemas
from pipeline.events import (
    Alternative,
    DecisionExplanation,
    GaitDecision,
    PacketClassified,
    PipelineWarning,
    TerrainEstimate,
)
from pipeline.frames import SensorFrame

GOLDEN = Path(__file__).parent / "golden"
UPDATE = os.environ.get("GAITWISE_UPDATE_GOLDEN") == "1"
HOW = ("if the change is intended, regenerate with GAITWISE_UPDATE_GOLDEN=1 .venv/bin/python "
       "-m pytest tests/backend/test_schemas_golden.py and review the diff")


def _models() -> dict[str, type[BaseModel]]:
    return {name: obj for name, obj in vars(schemas).items()
            if inspect.isclass(obj) and issubclass(obj, BaseModel) and not name.startswith("_")
            and obj.__module__ == schemas.__name__}


def _text(model: type[BaseModel]) -> str:
    return json.dumps(schemas.json_schema(model), indent=2, sort_keys=True) + "\n"


@pytest.mark.parametrize("name", sorted(_models()))
def test_schema_matches_its_golden_snapshot(name: str) -> None:
    path = GOLDEN / f"{name}.json"
    text = _text(_models()[name])
    if UPDATE:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(text)
    assert path.exists(), f"no golden snapshot for {name} ({path}); {HOW}"
    assert path.read_text() == text, f"wire schema of {name} changed; {HOW}"


def test_no_golden_snapshot_without_a_model() -> None:
    orphans = sorted(p.stem for p in GOLDEN.glob("*.json")) if GOLDEN.exists() else []
    stale = [n for n in orphans if n not in _models()]
    if UPDATE:
        for n in stale:
            (GOLDEN / f"{n}.json").unlink()
        stale = []
    assert not stale, f"golden snapshots of removed models: {stale}; {HOW}"


def test_every_channel_has_a_model_and_a_websocket_type() -> None:
    assert set(schemas.CHANNELS) == set(schemas.TOPIC_TO_WS)
    for topic, model in schemas.CHANNELS.items():
        assert "t_ns" in model.model_fields, topic


def _explanation() -> DecisionExplanation:
    return DecisionExplanation(
        terrain="wet_sand", confidence=0.93, strategy="bayes", packets_used=3,
        rule="switch if V >= 1.05", utility="speed", value=1.29, threshold=1.05,
        alternatives=(Alternative(gait="D", utility=0.666, value=1.29),), reason="faster")


def test_converters_map_pipeline_events_to_their_channels() -> None:
    packet = PacketClassified(t_ns=5, cycle_index=2, gait="A", t_start_ns=1,
                              features=(0.5, np.float64(1.5)), posteriors={"grass": 1.0},
                              label="grass")
    topic, msg = schemas.from_event(packet)
    assert topic == "/pipeline/packet" and msg.features == [0.5, 1.5] and msg.usable
    topic, msg = schemas.from_event(TerrainEstimate(t_ns=6, terrain="grass", confidence=0.7,
                                                    strategy="bayes", packets_used=3))
    assert topic == "/pipeline/terrain" and msg.terrain == "grass"
    topic, msg = schemas.from_event(GaitDecision(t_ns=7, current_gait="B", chosen_gait="D",
                                                 switched=True, explanation=_explanation()))
    assert topic == "/pipeline/gait" and msg.explanation.alternatives[0].gait == "D"
    topic, msg = schemas.from_event(PipelineWarning(t_ns=8, code="gap", message="gap", count=2))
    assert topic == "/operator/event" and msg.severity == "warning"
    assert msg.details == {"code": "gap", "count": 2}
    for topic, msg in [schemas.from_event(e) for e in (packet,)]:
        assert isinstance(msg, schemas.CHANNELS[topic])
    with pytest.raises(ValueError, match="accepted: PacketClassified"):
        schemas.from_event(object())


def test_sensor_and_truth_converters() -> None:
    from backend.core.samples import Truth
    from pipeline.gaits import get_gait

    frame = SensorFrame(t_ns=20, leg_angle_rad=np.arange(6.0), motor_current_a=np.ones(6),
                        accel_mps2=np.zeros(3), gyro_radps=np.zeros(3), battery_v=12.5,
                        battery_a=np.float64(1.25))  # type: ignore[arg-type]
    msg = schemas.sensors_msg(frame, get_gait("B"))
    assert msg.gait == "B" and msg.leg_angle_rad == [0, 1, 2, 3, 4, 5] and msg.battery_a == 1.25
    assert schemas.sensors_msg(frame, "swim").gait == "swim"
    truth = schemas.truth_msg(Truth(t_ns=20, terrain="surf", x_m=1, y_m=2, yaw_rad=0.1,
                                    speed_mps=0.3, depth_m=0.4, heave_m=0.05))
    assert truth.terrain == "surf" and truth.heave_m == 0.05
