"""Wire models: the one schema for REST, the /ws WebSocket and MCAP channels.

Every MCAP channel is JSON with a jsonschema generated from the model here (``CHANNELS``), so
Foxglove reads recordings as they are. A golden snapshot in tests/ keeps changes reviewed.
Times are integer nanoseconds; units are in the field names.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from pipeline.events import GaitDecision, PacketClassified, PipelineWarning, TerrainEstimate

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
    novelty: float | None = Field(None, description="score of the unknown-terrain test "
                                  "(larger = less like any trained terrain); null when the "
                                  "model has no test")
    novelty_threshold: float | None = Field(None, description="the test's calibrated "
                                            "threshold: above it the packet is flagged")
    novel: bool = Field(False, description="the packet fits no trained terrain")


class TerrainMsg(_Model):
    """/pipeline/terrain: the terrain estimate after a decision strategy."""

    t_ns: int
    terrain: str
    confidence: float
    strategy: str
    packets_used: int
    posteriors: dict[str, float] = Field(default_factory=dict)
    unknown: bool = Field(False, description="the recent packets fit no trained terrain: "
                          "``terrain`` is \"unknown\"")
    nearest: str | None = Field(None, description="the terrain the classifiers name (on "
                                "unknown terrain: what they would have said, not trusted)")
    unknown_reason: str | None = Field(None, description="why the terrain is unknown")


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
    wanted_gait: str | None = None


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


AckStatus = Literal["pending", "acknowledged", "not_acknowledged", "superseded"]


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
    code: str = Field("ok", description="``ok``, or the refusal code (``lease_held``, "
                      "``needs_confirmation``, ...: backend.core.errors.HTTP_STATUS)")
    http_status: int = 200
    # The live robot link (additive): a command that went out to the robot carries its seq
    # and ``pending``; the robot's answer is a later record (``command="ack"``, operator
    # ``robot``, ``args.of`` = this record's command_id) with the outcome and the latency.
    link_seq: int | None = Field(None, description="the command's seq on the robot link")
    ack: AckStatus | None = Field(None, description="``pending`` (sent, no ack yet); on an "
                                  "ack record: ``acknowledged``, ``not_acknowledged`` (none "
                                  "within the ack timeout, 0.5 s; an ack may still follow) or "
                                  "``superseded`` (a later command was acked first)")
    ack_latency_ms: float | None = Field(None, description="command sent -> robot ack seen")


Severity = Literal["info", "warning", "error"]


class OperatorEventMsg(_Model):
    """/operator/event: what the operator must know: warnings, stalls, lease and sink changes."""

    t_ns: int
    kind: str
    severity: Severity = "info"
    message: str
    details: dict[str, Any] = Field(default_factory=dict)
    # Set by the runtime as it publishes the event (None in older recordings and headless
    # runs): names this one event, as command_id does a command, so a console that gets it
    # from GET /history, GET /log and /ws lists it once, and two events alike at one t_ns
    # (the runtime's clock holds while frames are late) stay two.
    event_id: str | None = None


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


class RecorderStatusMsg(_Model):
    """The recording now, or the last one that failed (until a new one starts)."""

    status: Literal["recording", "finished", "failed"]
    path: str
    reason: str | None = Field(None, description="why it failed, e.g. ``write failed: No "
                               "space left on device (ENOSPC)``")
    messages: int = 0
    messages_kept: int = Field(0, description="messages in complete chunks on disk: what "
                               "``gaitwise recover`` gets from an unfinished file")
    kept_until_s: float | None = Field(None, description="the last kept message, seconds "
                                       "after the recording's first")


class LinkCommandMsg(_Model):
    """The latest command sent to the robot over the link, and its acknowledgement."""

    seq: int = Field(description="its sequence number (0: none sent yet)")
    kind: Literal["gait", "halt", "resume"]
    gait: str
    command: str | None = Field(None, description="the operator command that sent it "
                                "(``override``, ``mode``, ``halt``...); None: the pipeline "
                                "or the initial gait")
    command_id: str | None = Field(None, description="the audit record of that command")
    acked_seq: int = Field(description="the latest seq the robot acknowledged")
    status: Literal["acknowledged", "pending_ack", "not_acknowledged"] = Field(
        description="``not_acknowledged``: no ack after the profile's ack timeout (0.5 s)")
    acknowledged: bool
    not_acknowledged: bool
    ack_latency_ms: float | None = Field(None, description="send -> ack seen, of the latest "
                                         "acknowledged command")
    sent_age_s: float | None = None


class LinkRobotMsg(_Model):
    """The robot's own view, from its last GaitStatus."""

    gait: str = Field(description="the gait the legs walk (``halt``: they stand)")
    mode: str
    halted: bool
    deadman: bool = Field(description="the robot's dead-man fired: it holds its safe gait")
    heard_age_s: float = Field(description="since the robot last heard the console (-1: "
                               "never)")
    heartbeats: int
    status_age_s: float


class LinkMsg(_Model):
    """The live robot link (source=robot): up or lost, the robot's clock, counters, the
    latest command with its ack, the robot's view (``backend/sources/robot.py``)."""

    up: bool
    ever_up: bool
    last_message_age_s: float | None = None
    clock_offset_ms: float | None = Field(None, description="robot stamp -> receipt, the "
                                          "minimum over the last seconds")
    jitter_ms: float | None = Field(None, description="the 5-95 % spread of stamp -> receipt")
    received: dict[str, int] = Field(default_factory=dict, description="messages per topic")
    malformed: dict[str, int] = Field(default_factory=dict, description="per topic")
    dropped: dict[str, int] = Field(default_factory=dict, description="per reason: late, "
                                    "duplicate, out_of_order")
    gap_frames: int = 0
    queue_dropped: int = 0
    command: LinkCommandMsg
    robot: LinkRobotMsg | None = None


class PresenceMsg(_Model):
    """Who is here: the lease holder and how many /ws connections watch."""

    holder: str | None = Field(None, description="the operator holding the control lease")
    watchers: int = Field(0, description="/ws connections besides the lease holder's one "
                          "(clients - 1 while a lease is held: /ws carries no identity, so "
                          "the holder is counted as one page)")
    clients: int = Field(0, description="/ws connections now")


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
    # On unknown terrain (``terrain`` "unknown", additive): what the classifiers would have
    # named, and why it is unknown (the unknown-terrain test, pipeline/identify/unknown.py).
    terrain_nearest: str | None = None
    terrain_unknown_reason: str | None = None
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
    # What the source logs (additive): an IMU-only robot's log has no leg angles, so no leg
    # phase, and the console greys what needs one (fc, walk/swim, the wave-timed switch).
    sensors: list[str] | None = Field(None, description="the packet rows the source logs "
                                      "(``pipeline.packets.SENSOR_NAMES``: its robot "
                                      "profile); null: not known (a CSV import made before "
                                      "imports named them)")
    recording: str | None = None
    replay: dict[str, Any] | None = None
    # Added for the console runtime (additive): countdown, the pipeline's own choice while
    # overridden, and counters that let a client see freshness and missed states.
    override_remaining_s: float | None = None
    auto_gait: str | None = None
    frames: int = 0
    seq: int = 0
    wall_ns: int | None = None
    refused_unauthenticated: int = 0
    # Data faults (additive): the recorder's status (``recording`` is only the name of one
    # that is writing; a failed one stays here until a new recording starts), sensors gone
    # bad (backend/live/sensor_health.py), and what a sensor stall really did.
    recorder: RecorderStatusMsg | None = None
    failed_sensors: list[str] = Field(default_factory=list, description="sensors that have "
                                      "read NaN or infinity for longer than one leg cycle, "
                                      "e.g. ``motor_current_a[left_front]``")
    stall_message: str | None = Field(None, description="while ``stalled``: what the stall "
                                      "did (safe halt commanded; in a replay, where the "
                                      "recording stalled, nothing halted)")
    # The live robot link (source=robot): up/lost, clock offset and jitter, counters, the
    # latest command with its ack, the robot's view (backend/sources/robot.py link_info).
    link: LinkMsg | None = None
    # Who is here (additive): the lease holder and the /ws watchers.
    presence: PresenceMsg = Field(default_factory=PresenceMsg)
    # While a wave switch is armed (additive): seconds to the next wave trough, from the
    # period of the latest troughs (run time); None until two troughs were seen.
    wave_switch_eta_s: float | None = Field(None, description="while a wave switch is "
                                            "armed: seconds to the next wave trough (when "
                                            "it fires); null until waves are detected")


CHANNELS: dict[str, type[_Model]] = {
    "/robot/sensors": SensorsMsg,
    "/robot/truth": TruthMsg,
    "/pipeline/packet": PacketMsg,
    "/pipeline/terrain": TerrainMsg,
    "/pipeline/gait": GaitDecisionMsg,
    "/operator/command": OperatorCommandMsg,
    # Commands refused for a missing or wrong token: recorded, rate-limited, kept out of the
    # operator's log and off /ws (backend/live/control.py).
    "/operator/refused": OperatorCommandMsg,
    "/operator/event": OperatorEventMsg,
    "/power": PowerMsg,
}

WsType = Literal["state", "sensors", "truth", "packet", "terrain", "gait", "command", "event",
                 "power", "refused"]
TOPIC_TO_WS: dict[str, str] = {
    "/robot/sensors": "sensors", "/robot/truth": "truth", "/pipeline/packet": "packet",
    "/pipeline/terrain": "terrain", "/pipeline/gait": "gait", "/operator/command": "command",
    "/operator/refused": "refused", "/operator/event": "event", "/power": "power",
}


class WsMessage(_Model):
    """One WebSocket message: ``{"type": ..., "data": ...}``."""

    type: WsType
    data: dict[str, Any]


def json_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The jsonschema of a wire model, as stored in MCAP schema records."""
    return model.model_json_schema()


# --- converters from pipeline / source dataclasses (one place, so every sink agrees) ---------

def _floats(values: Any) -> list[float]:
    # tolist() turns numpy scalars into Python floats, which pydantic validates fastest.
    return values.tolist() if hasattr(values, "tolist") else [float(v) for v in values]


def sensors_msg(frame: Any, gait: Any) -> SensorsMsg:
    """The /robot/sensors message of a ``pipeline.frames.SensorFrame`` walked with ``gait``.

    Parameters
    ----------
    frame : SensorFrame
        ``leg_angle_rad`` and ``motor_current_a`` shape (6,), ``accel_mps2`` and
        ``gyro_radps`` shape (3,).
    gait : Gait or str
        The gait (or its catalogue name) the frame was walked with.
    """
    return SensorsMsg(
        t_ns=int(frame.t_ns),
        leg_angle_rad=_floats(frame.leg_angle_rad),
        motor_current_a=_floats(frame.motor_current_a),
        accel_mps2=_floats(frame.accel_mps2),
        gyro_radps=_floats(frame.gyro_radps),
        battery_v=float(frame.battery_v),
        battery_a=float(frame.battery_a),
        gait=gait if isinstance(gait, str) else str(gait.name),
    )


def truth_msg(truth: Any) -> TruthMsg:
    """The /robot/truth message of a ``backend.sources.base.Truth``."""
    return TruthMsg(
        t_ns=int(truth.t_ns), terrain=str(truth.terrain), x_m=float(truth.x_m),
        y_m=float(truth.y_m), yaw_rad=float(truth.yaw_rad), speed_mps=float(truth.speed_mps),
        depth_m=float(truth.depth_m), heave_m=float(truth.heave_m),
    )


def _explanation_msg(e: Any) -> ExplanationMsg:
    return ExplanationMsg(
        terrain=e.terrain, confidence=float(e.confidence), strategy=e.strategy,
        packets_used=int(e.packets_used), rule=e.rule, utility=e.utility, value=float(e.value),
        threshold=float(e.threshold),
        alternatives=[AlternativeMsg(gait=a.gait, utility=float(a.utility), value=float(a.value))
                      for a in e.alternatives],
        reason=e.reason, wanted_gait=getattr(e, "wanted_gait", None),
    )


def from_event(event: Any) -> tuple[str, _Model]:
    """The (MCAP topic, wire model) of one ``pipeline.events`` event.

    ``PacketClassified`` -> /pipeline/packet, ``TerrainEstimate`` -> /pipeline/terrain,
    ``GaitDecision`` -> /pipeline/gait, ``PipelineWarning`` -> /operator/event (kind
    ``"pipeline_warning"``, severity ``"warning"``, details ``{"code", "count"}``).
    Raises ValueError naming the accepted types for anything else.
    """
    if isinstance(event, PacketClassified):
        return "/pipeline/packet", PacketMsg(
            t_ns=int(event.t_ns), t_start_ns=int(event.t_start_ns),
            cycle_index=int(event.cycle_index), gait=event.gait,
            features=[float(v) for v in event.features],
            posteriors={k: float(v) for k, v in event.posteriors.items()},
            label=event.label, usable=bool(event.usable), reason=event.reason,
            novelty=event.novelty, novelty_threshold=event.novelty_threshold,
            novel=bool(event.novel),
        )
    if isinstance(event, TerrainEstimate):
        return "/pipeline/terrain", TerrainMsg(
            t_ns=int(event.t_ns), terrain=event.terrain, confidence=float(event.confidence),
            strategy=event.strategy, packets_used=int(event.packets_used),
            posteriors={k: float(v) for k, v in event.posteriors.items()},
            unknown=bool(event.unknown), nearest=event.nearest,
            unknown_reason=event.unknown_reason,
        )
    if isinstance(event, GaitDecision):
        return "/pipeline/gait", GaitDecisionMsg(
            t_ns=int(event.t_ns), current_gait=event.current_gait,
            chosen_gait=event.chosen_gait, switched=bool(event.switched),
            explanation=_explanation_msg(event.explanation),
        )
    if isinstance(event, PipelineWarning):
        return "/operator/event", OperatorEventMsg(
            t_ns=int(event.t_ns), kind="pipeline_warning", severity="warning",
            message=event.message, details={"code": event.code, "count": int(event.count)},
        )
    raise ValueError(
        f"from_event: unsupported event type {type(event).__name__}; accepted: "
        "PacketClassified, TerrainEstimate, GaitDecision, PipelineWarning"
    )


# --- the replay timeline's index of a recording (GET /api/v1/replay/index), additive -------

class IndexStretchMsg(_Model):
    """One terrain from ``start_s`` to ``end_s`` (seconds since the replay's first frame)."""

    start_s: float
    end_s: float
    terrain: str


class IndexMarkerMsg(_Model):
    """A gait switch, operator command or event at ``t_s`` (seconds since the first frame)."""

    t_s: float
    kind: Literal["gait", "command", "event"]
    label: str
    severity: Severity = "info"


class ReplayIndexMsg(_Model):
    """The whole loaded recording as the replay timeline draws it, built once per file."""

    name: str
    path: str
    duration_s: float = Field(description="first to last sensor frame: the replay's length")
    start_ns: int = Field(description="t_ns of the first sensor frame (the replay's 0)")
    truth: list[IndexStretchMsg] = Field(description="ground-truth terrain (simulated runs; "
                                         "empty for real ones)")
    estimate: list[IndexStretchMsg] = Field(description="the terrain estimated when the run "
                                            "was recorded (/pipeline/terrain)")
    markers: list[IndexMarkerMsg]
    truth_total: int = Field(description="truth stretches in the recording, before thinning")
    estimate_total: int = Field(description="estimate stretches in the recording, before "
                                "thinning")
    markers_total: int = Field(description="markers in the recording, before thinning")
    thinned: bool = Field(description="stretches or markers were thinned (``notes`` says how)")
    max_bands: int = Field(description="at most this many stretches per terrain row")
    complete: bool = Field(description="false: the file is damaged or unfinished and the "
                           "index holds what the scan kept (``problem`` says what is missing)")
    problem: str | None = None
    notes: list[str] = Field(default_factory=list)
    build_s: float = Field(description="seconds the index took to build (once per file)")
    cached: bool = Field(False, description="served from the cache (built before)")


# --- shared alarm acknowledgements (POST /api/v1/alarms/ack), additive ----------------------

class AlarmAckMsg(_Model):
    """An alarm acknowledged by an operator: every console greys it while it is active."""

    alarm: str = Field(description="the console's alarm id, e.g. ``battery``, "
                       "``sensor:imu``, ``robot-link``")
    raised_at_ns: int | None = Field(None, description="run time the acknowledging page saw "
                                     "it raised")
    t_ns: int = Field(description="run time of the acknowledgement")
    operator: str
    command_id: str
