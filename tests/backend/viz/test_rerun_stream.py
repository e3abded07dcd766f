"""The rerun sink, read back from the .rrd it saved (``rerun.chunk.RrdReader``)."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from backend.core.schemas import (
    AlternativeMsg,
    ExplanationMsg,
    GaitDecisionMsg,
    OperatorCommandMsg,
    OperatorEventMsg,
    PacketMsg,
    PowerMsg,
    SensorsMsg,
    StateMsg,
    TerrainMsg,
    TruthMsg,
)
from backend.core.settings import Settings
from backend.live.sinks import RuntimeInfo, Sink
from backend.viz.rerun_stream import RerunStream, make_sink

FRAME_NS = 20_000_000
# The live .rrd is written without a footer (rerun_stream._open_sinks: its manifest grew the
# console's memory with every chunk); RrdReader says so and scans the whole file.
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")


def _run(stream: RerunStream, n: int, *, t0_ns: int = 0, recording: Any = None) -> None:
    """A small synthetic run: sensors/truth/power every frame, a packet, estimate and
    decision every 25 frames, state every 5; the gait switches B -> D half way."""
    for i in range(n):
        t = t0_ns + i * FRAME_NS
        gait = "B" if i < n // 2 else "D"
        stream.handle("/robot/sensors", SensorsMsg(
            t_ns=t, leg_angle_rad=[0.0] * 6, motor_current_a=[0.5] * 6,
            accel_mps2=[0.0, 0.0, 9.81], gyro_radps=[0.0] * 3, battery_v=24.0 - i * 1e-3,
            battery_a=2.0, gait=gait), t)
        stream.handle("/robot/truth", TruthMsg(
            t_ns=t, terrain="grass" if i < n // 2 else "wet_sand", x_m=0.01 * i, y_m=0.0,
            yaw_rad=0.0, speed_mps=0.5, depth_m=0.0, heave_m=0.0), t)
        stream.handle("/power", PowerMsg(
            t_ns=t, battery_v=24.0, battery_a=2.0, power_w=48.0, energy_j=0.96 * i,
            distance_m=0.01 * i, energy_per_metre_j=96.0 if i else None), t)
        if i % 5 == 0:
            rec = recording(i) if callable(recording) else recording
            stream.handle("state", StateMsg(
                t_ns=t, source="sim", running=True, stalled=False, gait=gait, mode="walk",
                fc_hz=1.703 if gait == "B" else 2.05, control="auto", recording=rec), t)
        if i % 25 == 24:
            label = "grass" if i < n // 2 else "wet_sand"
            stream.handle("/pipeline/packet", PacketMsg(
                t_ns=t, t_start_ns=t - 24 * FRAME_NS, cycle_index=i // 25, gait=gait,
                features=[float(i), -float(i)], posteriors={label: 0.9, "concrete": 0.1},
                label=label, usable=True), t)
            stream.handle("/pipeline/terrain", TerrainMsg(
                t_ns=t, terrain=label, confidence=0.9, strategy="bayes", packets_used=3), t)
            stream.handle("/pipeline/gait", GaitDecisionMsg(
                t_ns=t, current_gait=gait, chosen_gait="D", switched=gait != "D",
                explanation=ExplanationMsg(
                    terrain=label, confidence=0.9, strategy="bayes", packets_used=3,
                    rule="switch when U(mapped)/U(current) >= threshold", utility="speed",
                    value=1.29, threshold=1.05, alternatives=[
                        AlternativeMsg(gait="D", utility=0.666, value=1.29)],
                    reason="wet sand: D is faster")), t)


def _read(path: Path) -> dict[str, list[Any]]:
    """Entity path -> list of chunks (as pyarrow record batches)."""
    out: dict[str, list[Any]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        out[chunk.entity_path].append(chunk.to_record_batch())
    return out


def _rows(batches: list[Any]) -> int:
    """Rows on the ``time`` line (static rows, e.g. series styles, are not counted)."""
    return sum(b.num_rows for b in batches if "time" in b.schema.names)


def _column(batches: list[Any], suffix: str) -> list[Any]:
    values: list[Any] = []
    for b in batches:
        names = [n for n in b.schema.names if n.endswith(suffix)]
        if names:
            values += b.column(names[0]).to_pylist()
    return values


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(rerun_port=0, rerun_web_port=0, recordings_dir=tmp_path)


def test_saves_every_stream_with_a_blueprint(settings: Settings, tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    stream = RerunStream(settings, rrd_path=rrd, serve=False)
    assert isinstance(stream, Sink)
    _run(stream, 200)
    t = 199 * FRAME_NS
    stream.handle("/operator/command", OperatorCommandMsg(
        t_ns=t, command_id="c1", operator="alice", command="override", args={"gait": "D"},
        reason="wet sand ahead", from_state="auto:B", to_state="override:D", accepted=True), t)
    stream.handle("/operator/command", OperatorCommandMsg(
        t_ns=t, command_id="c2", operator="bob", command="mode", from_state="override:D",
        to_state="override:D", accepted=False, refusal="lease held by alice",
        http_status=409), t)
    stream.handle("/operator/event", OperatorEventMsg(
        t_ns=t, kind="stall", severity="warning", message="no frames for 0.5 s"), t)
    stream.close()
    stream.close()  # idempotent

    reader = RrdReader(rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    data = _read(rrd)
    for entity in ("/power/voltage_v", "/power/current_a", "/power/power_w",
                   "/terrain/truth", "/robot/speed_mps"):
        assert _rows(data[entity]) == 200, entity
    assert _rows(data["/power/energy_per_metre_jpm"]) == 199  # None at the first frame
    # Bulk data went out in batches (send_columns), not one chunk per frame.
    assert len(data["/power/power_w"]) < 20
    # Time line "time" is the runtime's t_ns, as a duration.
    times = _column(data["/power/power_w"], "time")
    assert len(times) == 200
    assert [int(np.timedelta64(v, "ns").astype(np.int64)) for v in times[:3]] == [
        0, FRAME_NS, 2 * FRAME_NS]
    # Feature space: one point per usable packet, coloured by class (class ids), per gait.
    assert _rows(data["/features/B"]) == 4 and _rows(data["/features/D"]) == 4
    assert _column(data["/features/B"], "cycle")[:2] == [0, 1]
    assert _rows(data["/classifier/posterior/grass"]) == 4
    assert _rows(data["/terrain/estimate"]) == 8 and _rows(data["/terrain/confidence"]) == 8
    assert _rows(data["/gait/fc_hz"]) == 40
    decisions = [v[0] for v in _column(data["/gait/decisions"], "TextLog:text")]
    assert len(decisions) == 8
    assert "B -> D (switch)" in decisions[0] and "value 1.290 vs threshold 1.050" in decisions[0]
    changes = [v[0] for v in _column(data["/gait/changes"], "TextLog:text")]
    assert changes == ["gait - -> B", "gait B -> D"]
    commands = [v[0] for v in _column(data["/operator/commands"], "TextLog:text")]
    assert commands[0].startswith("alice: override auto:B -> override:D reason: 'wet sand")
    assert commands[0].endswith("accepted")
    assert "REFUSED (409): lease held by alice" in commands[1]
    levels = [v[0] for v in _column(data["/operator/commands"], "TextLog:level")]
    assert levels == ["INFO", "WARN"]
    events = _column(data["/operator/events"], "TextLog:text")
    assert events == [["[stall] no frames for 0.5 s"]]


def test_feature_points_carry_the_class_of_their_label(settings: Settings,
                                                       tmp_path: Path) -> None:
    rrd = tmp_path / "classes.rrd"
    stream = RerunStream(settings, rrd_path=rrd, serve=False)
    _run(stream, 200)
    stream.close()
    data = _read(rrd)
    ids_b = {v[0] for v in _column(data["/features/B"], "class_ids")}
    ids_d = {v[0] for v in _column(data["/features/D"], "class_ids")}
    terrains = stream._terrains
    assert ids_b == {terrains.index("grass") + 1}
    assert ids_d == {terrains.index("wet_sand") + 1}
    # The annotation context (static) names every class id the points use.
    assert sum(b.num_rows for b in data["/features"]) >= 1


def test_wall_clock_times_become_timestamps(settings: Settings, tmp_path: Path) -> None:
    rrd = tmp_path / "live.rrd"
    stream = RerunStream(settings, rrd_path=rrd, serve=False)
    t0 = 1_797_000_000_000_000_000  # a live robot's Unix-time t_ns
    _run(stream, 20, t0_ns=t0)
    stream.close()
    times = _column(_read(rrd)["/power/power_w"], "time")
    assert int(np.datetime64(times[0], "ns").astype(np.int64)) == t0


def test_follows_the_recordings_beside_their_mcap(settings: Settings, tmp_path: Path) -> None:
    stream = RerunStream(settings, rrd_path=None, serve=False)

    def recording(i: int) -> str | None:
        if i < 50:
            return None  # not recording: nothing is kept
        if i < 150:
            return "run-a.mcap"
        return None if i < 200 else "run-b.mcap"

    _run(stream, 300, recording=recording)
    assert stream.finished == [tmp_path / "run-a.rrd"]  # closed when its recording stopped
    stream.close()
    assert stream.saved == stream.finished == [tmp_path / "run-a.rrd", tmp_path / "run-b.rrd"]
    a, b = _read(tmp_path / "run-a.rrd"), _read(tmp_path / "run-b.rrd")
    assert _rows(a["/power/power_w"]) == pytest.approx(100, abs=5)
    assert _rows(b["/power/power_w"]) == pytest.approx(100, abs=5)
    # Each file is complete on its own: legend and styles are in both.
    assert "/features" in a and "/features" in b


def test_needs_somewhere_to_log(settings: Settings) -> None:
    with pytest.raises(ValueError, match="rrd_path"):
        RerunStream(settings, rrd_path=None, serve=False, follow_recordings=False)
    with pytest.raises(ValueError, match="flush_interval_s"):
        RerunStream(settings, rrd_path=None, serve=False, flush_interval_s=0)
    with pytest.raises(ValueError, match="live_rate_hz"):
        RerunStream(settings, rrd_path=None, serve=False, live_rate_hz=0)


def test_make_sink_saves_beside_the_mcap(tmp_path: Path) -> None:
    info = RuntimeInfo(source="sim:beach", course="beach", seed=0, leg_type="rhex",
                       recording_path=tmp_path / "x.mcap")
    assert make_sink(Settings(rerun=False), runtime_info=info) is None
    sink = make_sink(Settings(rerun_port=0, rerun_web_port=0, recordings_dir=tmp_path),
                     runtime_info=info)
    try:
        assert sink is not None and sink.rrd_path == tmp_path / "x.rrd"
        assert sink.url is not None and sink.url.startswith("http://127.0.0.1:")
    finally:
        sink.close()
    assert (tmp_path / "x.rrd").is_file()


def _live_run(tmp_path: Path, frames: int, **options: Any) -> tuple[RerunStream, Path]:
    """A served stream fed ``frames`` frames, what goes to the viewer caught in a file
    (same stream, other sink); flushed in ``handle`` (no thread: batches by run time)."""
    stream = RerunStream(Settings(rerun_port=0, rerun_web_port=0, recordings_dir=tmp_path),
                         rrd_path=tmp_path / "run.rrd", serve=True, flush_in_thread=False,
                         **options)
    try:
        assert stream._live is not None
        stream._live.rec.set_sinks(rr.FileSink(str(tmp_path / "live.rrd"), write_footer=False))
        stream._log_static(lanes=[stream._live])
        _run(stream, frames)
    finally:
        stream.close()
    return stream, tmp_path / "live.rrd"


def test_the_live_viewer_gets_one_entity_at_10_hz_and_the_rrd_every_frame(
        tmp_path: Path) -> None:
    """Issue 12: the full 50 Hz stream made the web viewer fall behind; the live view gets
    one entity for all its plots (a component each), a row every 100 ms with each series'
    latest value; the .rrd keeps every frame."""
    stream, live_path = _live_run(tmp_path, 250)  # 5 s of run time at 50 Hz
    full, live = _read(tmp_path / "run.rrd"), _read(live_path)
    for entity in ("/power/power_w", "/power/voltage_v", "/terrain/truth", "/robot/speed_mps"):
        assert _rows(full[entity]) == 250, entity  # the .rrd: every frame
    assert _rows(full["/gait/fc_hz"]) == 50
    assert _rows(full["/gait/decisions"]) == 10  # every decision, "stay" too
    temporal = sorted(e for e, b in live.items() if _rows(b))
    assert temporal == ["/gait/changes", "/gait/decisions", "/live"], temporal
    # A row each 100 ms, from the first sample that has a value (at t=0 it was taken after
    # the sensors, before truth and power came).
    assert _rows(live["/live"]) == 49
    times = [int(np.timedelta64(v, "ns").astype(np.int64)) for v in _column(live["/live"], "time")]
    assert times[:3] == [100_000_000, 200_000_000, 300_000_000]
    first = {c: _column(live["/live"], f"gaitwise_live:{c}")[0]
             for c in ("terrain", "motion", "power", "classifier")}
    grass = stream._terrains.index("grass")
    np.testing.assert_equal(first["terrain"], [np.nan, grass + 1.0])  # no estimate yet
    np.testing.assert_equal(first["motion"], [0.5, 0.0, 1.703])
    np.testing.assert_equal(first["power"], [48.0, 96.0, 24.0, 2.0])
    # The classifier: [confidence, p per terrain], from the first packet (0.48 s) on.
    rows = _column(live["/live"], "gaitwise_live:classifier")
    assert len(rows) == 49 and len(rows[0]) == 1 + len(stream._terrains)
    assert np.isnan(rows[3]).all() and rows[4][0] == pytest.approx(0.9)
    assert rows[4][1 + grass] == pytest.approx(0.9)
    # Texts: the gait changes, and only the decisions that switch (the first half).
    changes = [text for batch in _column(live["/gait/changes"], "TextLog:text") for text in batch]
    assert changes == ["gait - -> B", "gait B -> D"]
    assert _rows(live["/gait/decisions"]) == 5
    assert "/terrain/classes" in live  # the legend (static) went to the viewer too
    stats = stream.stats()
    assert stats["live"]["/live"][0] == 49 and stats["file"]["/power/power_w"][0] == 250


@pytest.mark.parametrize("live_flush_s", [0.5, 1.0])
def test_the_live_lane_sends_a_chunk_per_view_and_batch(tmp_path: Path, live_flush_s: float,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 12: the viewer takes in about a chunk a frame; the old live lane sent it 18.2
    chunks per second of run (bench/bench_rerun.py). Counted at the SDK: every
    ``send_columns`` call is a chunk."""
    calls: Counter[int] = Counter()
    send = rr.send_columns

    def counting(entity: str, *args: Any, recording: Any = None, **kwargs: Any) -> None:
        calls[id(recording)] += 1
        send(entity, *args, recording=recording, **kwargs)

    monkeypatch.setattr(rr, "send_columns", counting)
    run_s = 60.0
    stream, _ = _live_run(tmp_path / "run", int(run_s * 1e9 / FRAME_NS),
                          live_flush_s=live_flush_s)
    assert stream._live is not None
    live = calls[id(stream._live.rec)]
    batches = run_s / live_flush_s + 1
    # One entity a batch for all plots, plus the rare texts (this run switches gait every
    # packet for 30 s: a decision text in every batch of the first half).
    assert live <= batches + batches / 2 + 2, live
    assert live / run_s <= 1.5 / live_flush_s + 0.1
    assert sum(v[2] for v in stream.stats()["live"].values()) == live
    # The .rrd still gets every frame.
    assert stream.stats()["file"]["/power/power_w"][0] == run_s * 1e9 / FRAME_NS


def test_a_value_that_stops_coming_leaves_a_gap_in_the_live_rows(tmp_path: Path) -> None:
    """Held values stand for "now" only briefly: power that stops is not drawn as flat."""
    stream = RerunStream(Settings(rerun_port=0, rerun_web_port=0, recordings_dir=tmp_path),
                         rrd_path=None, serve=True, follow_recordings=False,
                         flush_in_thread=False)
    live_path = tmp_path / "live.rrd"
    try:
        assert stream._live is not None
        stream._live.rec.set_sinks(rr.FileSink(str(live_path), write_footer=False))
        stream.handle("/power", PowerMsg(t_ns=0, battery_v=24.0, battery_a=2.0, power_w=48.0,
                                         energy_j=0.0, distance_m=0.0), 0)
        for i in range(1, 20):  # 2 s of state messages only
            t = i * 100_000_000
            stream.handle("state", StateMsg(t_ns=t, source="sim", running=True, stalled=False,
                                            gait="B", mode="walk", fc_hz=1.7, control="auto",
                                            recording=None), t)
    finally:
        stream.close()
    assert stream.stats()["live"]["/live"][0] == 20  # a row every 100 ms
    rows = _column(_read(live_path)["/live"], "gaitwise_live:power")
    assert [r[0] for r in rows[:6]] == [48.0] * 6  # held 0 .. 0.5 s,
    assert np.isnan(rows[6]).all()  # then a gap: power that stops is not drawn flat


def test_without_live_rate_the_viewer_shares_the_full_stream(tmp_path: Path) -> None:
    stream = RerunStream(Settings(rerun_port=0, rerun_web_port=0, recordings_dir=tmp_path),
                         rrd_path=tmp_path / "run.rrd", serve=True, live_rate_hz=None,
                         flush_in_thread=False)
    try:
        _run(stream, 50)
    finally:
        stream.close()
    assert set(stream.stats()) == {"viewer+file"}
    assert _rows(_read(tmp_path / "run.rrd")["/power/power_w"]) == 50
