"""Wire models: the one schema for REST, the /ws WebSocket and MCAP channels.

Every MCAP channel is JSON with a jsonschema generated from the model here (``CHANNELS``), so
Foxglove reads recordings as they are. A golden snapshot in tests/ keeps changes reviewed.
Times are integer nanoseconds; units are in the field names.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

SCHEMA_VERSION = 1


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SensorsMsg(_Model):
    """/robot/sensors: one SensorFrame and the gait it was walked with."""

    t_ns: int
    leg_angle_rad: list[float] = Field(min_length=6, max_length=6)
    motor_current_a: list[float] = Field(min_length=6, max_length=6)
    accel_mps2: list[float] = Field(min_length=3, max_length=3)
    gyro_radps: list[float] = Field(min_length=3, max_length=3)
    battery_v: float
    battery_a: float
    gait: str


class TruthMsg(_Model):
    """/robot/truth: simulator ground truth (absent for real or imported runs)."""

    t_ns: int
    terrain: str
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    depth_m: float
    heave_m: float = 0.0


class PacketMsg(_Model):
    """/pipeline/packet: one leg cycle, its features, posteriors and label."""

    t_ns: int
    t_start_ns: int
    cycle_index: int
    gait: str
    features: list[float]
    posteriors: dict[str, float]
    label: str | None
    usable: bool
    reason: str | None = None


class TerrainMsg(_Model):
    """/pipeline/terrain: the terrain estimate after a decision strategy."""

    t_ns: int
    terrain: str
    confidence: float
    strategy: str
    packets_used: int
    posteriors: dict[str, float] = Field(default_factory=dict)


class AlternativeMsg(_Model):
    gait: str
    utility: float
    value: float


class ExplanationMsg(_Model):
    """Why the decision came out as it did: inputs, rule, value, threshold, alternatives."""

    terrain: str
    confidence: float
    strategy: str
    packets_used: int
    rule: str
    utility: str
    value: float
    threshold: float
    alternatives: list[AlternativeMsg]
    reason: str


class GaitDecisionMsg(_Model):
    """/pipeline/gait: a gait decision (auto) with its explanation."""

    t_ns: int
    current_gait: str
    chosen_gait: str
    switched: bool
    explanation: ExplanationMsg


CommandName = Literal[
    "lease", "release", "override", "auto", "mode", "halt", "resume", "arm_wave_switch",
    "recording_start", "recording_stop", "replay_load", "replay_play", "replay_pause",
    "replay_seek", "replay_speed", "training_start",
]


class OperatorCommandMsg(_Model):
    """/operator/command: the audit record of one operator command, accepted or refused."""

    t_ns: int
    command_id: str
    operator: str
    command: str
    args: dict[str, Any] = Field(default_factory=dict)
    reason: str = ""
    from_state: str = ""
    to_state: str = ""
    accepted: bool
    refusal: str | None = None
    http_status: int = 200


Severity = Literal["info", "warning", "error"]


class OperatorEventMsg(_Model):
    """/operator/event: what the operator must know: warnings, stalls, lease and sink changes."""

    t_ns: int
    kind: str
    severity: Severity = "info"
    message: str
    details: dict[str, Any] = Field(default_factory=dict)


class PowerMsg(_Model):
    """/power: electrical power and the running energy per metre."""

    t_ns: int
    battery_v: float
    battery_a: float
    power_w: float
    energy_j: float
    distance_m: float
    energy_per_metre_j: float | None = None


ControlMode = Literal["auto", "override", "halted"]


class LeaseInfo(_Model):
    holder: str
    lease_id_hint: str
    since_ns: int
    expires_ns: int


class StateMsg(_Model):
    """WebSocket ``state`` (>= 10 Hz) and GET /api/v1/state: everything the console shows."""

    t_ns: int
    source: str
    running: bool
    stalled: bool
    gait: str
    mode: Literal["walk", "swim"]
    fc_hz: float
    control: ControlMode
    override_expires_ns: int | None = None
    terrain: str | None = None
    terrain_confidence: float | None = None
    truth_terrain: str | None = None
    speed_mps: float | None = None
    distance_m: float = 0.0
    power_w: float = 0.0
    energy_j: float = 0.0
    energy_per_metre_j: float | None = None
    battery_v: float = 0.0
    battery_a: float = 0.0
    heave_m: float | None = None
    wave_switch_armed: str | None = None
    lease: LeaseInfo | None = None
    recording: str | None = None
    replay: dict[str, Any] | None = None


CHANNELS: dict[str, type[_Model]] = {
    "/robot/sensors": SensorsMsg,
    "/robot/truth": TruthMsg,
    "/pipeline/packet": PacketMsg,
    "/pipeline/terrain": TerrainMsg,
    "/pipeline/gait": GaitDecisionMsg,
    "/operator/command": OperatorCommandMsg,
    "/operator/event": OperatorEventMsg,
    "/power": PowerMsg,
}

WsType = Literal["state", "sensors", "truth", "packet", "terrain", "gait", "command", "event",
                 "power"]
TOPIC_TO_WS: dict[str, str] = {
    "/robot/sensors": "sensors", "/robot/truth": "truth", "/pipeline/packet": "packet",
    "/pipeline/terrain": "terrain", "/pipeline/gait": "gait", "/operator/command": "command",
    "/operator/event": "event", "/power": "power",
}


class WsMessage(_Model):
    """One WebSocket message: ``{"type": ..., "data": ...}``."""

    type: WsType
    data: dict[str, Any]


def json_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The jsonschema of a wire model, as stored in MCAP schema records."""
    return model.model_json_schema()
