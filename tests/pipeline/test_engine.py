"""GaitAdaptation with a toy robot and a fake bank: events, switching, bad input, snapshots.

The toy robot turns its legs with the real Buehler clock (``LegClock``) and makes the
vertical acceleration bounce with a terrain-dependent amplitude; the fake bank reads that
amplitude. So the real Packetizer runs, and the test knows what the classifier will say.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision, PacketClassified, PipelineWarning, TerrainEstimate
from pipeline.frames import FRAME_PERIOD_NS, FrameBlock, SensorFrame
from pipeline.gaits import LegClock, get_gait, wrap_angle
from pipeline.identify.trust import GaitTrust
from pipeline.learning import packet_terrain, packetize_runs
from pipeline.packets import AZ_ROW, Packet

AMPLITUDE = {"grass": 0.5, "wet_sand": 3.0}


class FakeBank:
    """Two terrains; a packet's Az spread says which. Same method as ClassifierBank."""

    terrains = ("grass", "wet_sand")
    gaits = ("A", "B", "C", "D")

    def __init__(self, sure: float = 0.95) -> None:
        self.sure = sure
        self.calls = 0

    def classify(self, packet: Packet) -> tuple[np.ndarray, dict[str, float], str]:
        self.calls += 1
        spread = float(np.ptp(packet.data[AZ_ROW]))
        label = (
            "wet_sand" if spread > 2 * (AMPLITUDE["grass"] + AMPLITUDE["wet_sand"]) / 2 else "grass"
        )
        other = "grass" if label == "wet_sand" else "wet_sand"
        return np.array([spread, 0.0]), {label: self.sure, other: 1 - self.sure}, label


class ToyRobot:
    """Frames at 50 Hz from a LegClock; terrain by time from a schedule [(t_s, terrain)]."""

    def __init__(self, gait: str, schedule: list[tuple[float, str]]) -> None:
        self.clock = LegClock(get_gait(gait))
        self.gait = gait
        self.schedule = schedule
        self.i = 0

    def terrain(self, t_s: float) -> str:
        name = self.schedule[0][1]
        for start, terrain in self.schedule:
            if t_s >= start:
                name = terrain
        return name

    def command(self, gait: str) -> None:
        self.clock.switch(get_gait(gait), self.i * FRAME_PERIOD_NS / 1e9)
        self.gait = gait

    def frame(self) -> SensorFrame:
        t_s = self.i * FRAME_PERIOD_NS / 1e9
        angles = wrap_angle(self.clock.angles([t_s])[0])
        phase = float(self.clock.phase(t_s))
        amp = AMPLITUDE[self.terrain(t_s)]
        frame = SensorFrame(
            t_ns=self.i * FRAME_PERIOD_NS,
            leg_angle_rad=angles,
            motor_current_a=np.full(6, 1.0 + amp * math.sin(2 * math.pi * phase)),
            accel_mps2=np.array([0.1, 0.0, 9.81 + amp * math.cos(4 * math.pi * phase)]),
            gyro_radps=np.zeros(3),
            battery_v=24.0,
            battery_a=3.0,
        )
        self.i += 1
        return frame


def run_closed_loop(engine: GaitAdaptation, robot: ToyRobot, seconds: float) -> list:
    events: list = []
    for _ in range(int(seconds * 50)):
        out = engine.step(robot.frame(), robot.gait)
        for e in out:
            if isinstance(e, GaitDecision) and e.switched:
                robot.command(e.chosen_gait)
        events.extend(out)
    return events


def block_of(robot: ToyRobot, n: int) -> tuple[FrameBlock, list[str]]:
    frames, gaits = [], []
    for _ in range(n):
        frames.append(robot.frame())
        gaits.append(robot.gait)
    return FrameBlock.from_frames(frames), gaits


def test_events_per_packet_and_switch_to_mapped_gait() -> None:
    cfg = PipelineConfig(strategy="max_appearance", dps=3, min_dwell_cycles=2,
                         decision="map")
    engine = GaitAdaptation(FakeBank(), cfg, initial_gait="B")
    robot = ToyRobot("B", [(0.0, "grass"), (8.0, "wet_sand")])
    events = run_closed_loop(engine, robot, 16.0)
    packets = [e for e in events if isinstance(e, PacketClassified)]
    estimates = [e for e in events if isinstance(e, TerrainEstimate)]
    decisions = [e for e in events if isinstance(e, GaitDecision)]
    # About fc = 1.703 Hz for 8 s, then 2.05 Hz: one packet per cycle.
    assert 20 <= len(packets) <= 32
    assert estimates and all(
        e.strategy == "max_appearance" and e.packets_used == 3 for e in estimates
    )
    switches = [d for d in decisions if d.switched]
    assert [(d.current_gait, d.chosen_gait) for d in switches] == [("B", "D")]
    sw = switches[0]
    assert sw.t_ns > 8e9  # only after the terrain changed
    assert sw.explanation.terrain == "wet_sand"
    assert sw.explanation.value == pytest.approx(0.666 / 0.516)
    assert engine.current_gait == "D" and robot.gait == "D"
    # Before the change every decision kept B and said why.
    assert all(
        not d.switched and "already the mapped gait" in d.explanation.reason
        for d in decisions
        if d.t_ns < 8e9
    )
    # The cycle that spans the switch is dropped quietly (expected, not bad input).
    spans = [p for p in packets if not p.usable]
    assert spans and all(p.reason == "gait_change" for p in spans)
    assert not [e for e in events if isinstance(e, PipelineWarning)]


def test_bayes_decides_faster_than_majority() -> None:
    lat = {}
    for strategy in ("max_appearance", "bayes"):
        engine = GaitAdaptation(
            FakeBank(sure=0.99), PipelineConfig(strategy=strategy), initial_gait="B"
        )
        robot = ToyRobot("B", [(0.0, "grass"), (8.0, "wet_sand")])
        events = run_closed_loop(engine, robot, 14.0)
        first = next(
            e for e in events if isinstance(e, TerrainEstimate) and e.terrain == "wet_sand"
        )
        after = [
            e
            for e in events
            if isinstance(e, PacketClassified) and e.usable and e.t_start_ns >= 8e9
        ]
        lat[strategy] = sum(1 for p in after if p.t_ns <= first.t_ns)
    assert lat["bayes"] < lat["max_appearance"]
    assert lat["bayes"] <= 1


def test_operator_override_tracks_but_does_not_decide() -> None:
    engine = GaitAdaptation(FakeBank(), PipelineConfig(strategy="max_appearance"), initial_gait="B")
    engine.set_gait("D", source="operator")
    assert not engine.auto and engine.current_gait == "D"
    robot = ToyRobot("D", [(0.0, "grass")])
    events = run_closed_loop(engine, robot, 6.0)
    decisions = [e for e in events if isinstance(e, GaitDecision)]
    assert decisions and not any(d.switched for d in decisions)
    assert all("operator" in d.explanation.reason for d in decisions)
    engine.auto = True
    events = run_closed_loop(engine, robot, 4.0)
    assert any(isinstance(e, GaitDecision) and e.switched and e.chosen_gait == "B" for e in events)
    with pytest.raises(ValueError, match="gait must be one of"):
        engine.set_gait("Z")


def test_source_gait_change_is_adopted() -> None:
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="A")
    robot = ToyRobot("B", [(0.0, "grass")])
    engine.step(robot.frame(), "B")
    assert engine.current_gait == "B"
    engine.step(robot.frame(), "halt")  # not a catalogue gait: not adopted
    assert engine.current_gait == "B"


def test_step_block_equals_step() -> None:
    robot = ToyRobot("B", [(0.0, "grass"), (5.0, "wet_sand"), (9.0, "grass")])
    block, gaits = block_of(robot, 600)
    gaits = ["B"] * 300 + ["D"] * 300  # a replayed recording with a gait change
    a = GaitAdaptation(FakeBank(), PipelineConfig(min_dwell_cycles=0), initial_gait="B")
    b = GaitAdaptation(FakeBank(), PipelineConfig(min_dwell_cycles=0), initial_gait="B")
    per_frame = [e for i in range(len(block)) for e in a.step(block.frame(i), gaits[i])]
    batch = b.step_block(block, gaits)
    assert per_frame == batch
    assert any(isinstance(e, GaitDecision) for e in batch)
    assert a.current_gait == b.current_gait


def test_snapshot_restore_replays_identically() -> None:
    robot = ToyRobot("B", [(0.0, "grass"), (4.0, "wet_sand")])
    block, gaits = block_of(robot, 500)
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="B")
    engine.step_block(block.slice(0, 237), gaits[:237])  # mid-cycle
    snap = engine.snapshot()
    first = engine.step_block(block.slice(237, 500), gaits[237:])
    gait_after = engine.current_gait
    engine.restore(snap)
    second = engine.step_block(block.slice(237, 500), gaits[237:])
    assert first == second and first
    assert engine.current_gait == gait_after
    engine.restore(snap)  # a snapshot can be restored again
    assert engine.step_block(block.slice(237, 500), gaits[237:]) == first
    engine.reset()
    assert engine.current_gait == "B" and engine.dropped == {}


def test_bad_frames_give_counted_warnings() -> None:
    robot = ToyRobot("B", [(0.0, "grass")])
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="B")
    events = []
    for i in range(400):
        f = robot.frame()
        if i == 100:
            f = SensorFrame(
                f.t_ns,
                f.leg_angle_rad,
                f.motor_current_a,
                np.array([np.nan, 0.0, 9.8]),
                f.gyro_radps,
                24.0,
                3.0,
            )
        if i == 200:
            f = SensorFrame(
                f.t_ns - 10 * FRAME_PERIOD_NS,
                f.leg_angle_rad,
                f.motor_current_a,
                f.accel_mps2,
                f.gyro_radps,
                24.0,
                3.0,
            )
        if i == 300:
            robot.i += 20  # 0.4 s gap
        events.extend(engine.step(f, "B"))
    warnings = [e for e in events if isinstance(e, PipelineWarning)]
    assert {w.code for w in warnings} == {"non_finite", "time_backwards", "gap"}
    assert all(w.count == 1 for w in warnings)
    assert engine.dropped == {"non_finite": 1, "time_backwards": 1, "gap": 1}
    dropped = [e for e in events if isinstance(e, PacketClassified) and not e.usable]
    assert sorted(str(p.reason) for p in dropped) == ["gap", "non_finite", "time_backwards"]


def test_no_classifier_for_gait_and_classifier_failure() -> None:
    class Broken(FakeBank):
        def classify(self, packet: Packet):  # type: ignore[override]
            raise RuntimeError("boom")

    robot = ToyRobot("swim", [(0.0, "grass")])
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="swim")
    events = run_closed_loop(engine, robot, 6.0)
    codes = {e.code for e in events if isinstance(e, PipelineWarning)}
    assert codes == {"no_classifier"}
    robot = ToyRobot("B", [(0.0, "grass")])
    engine = GaitAdaptation(Broken(), PipelineConfig(), initial_gait="B")
    events = run_closed_loop(engine, robot, 3.0)
    warns = [e for e in events if isinstance(e, PipelineWarning)]
    assert warns and all(w.code == "classifier_error" and "boom" in w.message for w in warns)


_floats = st.floats(allow_nan=True, allow_infinity=True, width=32)
# Any character but a lone surrogate, as ``st.text()``'s default, but drawn from the Unicode
# categories: the default's utf-8 codec table costs 20-40 s to build on a fresh checkout
# (no .hypothesis/ cache yet) and a loaded machine.
_chars = st.characters()
_garbage = st.one_of(
    st.none(),
    st.integers(-5, 5),
    st.text(_chars, max_size=3),
    st.lists(_floats, max_size=8).map(np.array),
    st.builds(lambda: np.zeros((2, 2))),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.one_of(st.integers(-(2**63), 2**63 - 1), _floats, st.none(),
                      st.text(_chars, max_size=2)),
            _garbage,
            _garbage,
            _garbage,
            _garbage,
            _garbage,
            _garbage,
            st.sampled_from([None, "B", "D", "swim", "halt", ""]),
        ),
        max_size=40,
    )
)
def test_engine_never_raises_on_garbage_frames(rows: list) -> None:
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="B")
    good = _good_frames()
    for frame in good[:60]:  # a good start, so a cycle is open when the garbage arrives
        engine.step(frame, "B")
    for t, a, c, acc, g, bv, ba, gait in rows:
        frame = SensorFrame(t, a, c, acc, g, bv, ba)  # type: ignore[arg-type]
        out = engine.step(frame, gait)
        assert isinstance(out, list)
    for frame in good[60:]:  # and it recovers on good frames
        engine.step(frame, "B")


@functools.cache
def _good_frames() -> tuple[SensorFrame, ...]:
    """160 frames of ToyRobot("B") on grass, made once: the same for every example (making
    them was 10x the engine's work on them). Read-only, so no step can change them."""
    robot = ToyRobot("B", [(0.0, "grass")])
    frames = tuple(robot.frame() for _ in range(160))
    for f in frames:
        for a in (f.leg_angle_rad, f.motor_current_a, f.accel_mps2, f.gyro_radps):
            a.flags.writeable = False
    return frames


def test_calibration_and_training_helpers() -> None:
    robot = ToyRobot("B", [(0.0, "grass"), (6.0, "wet_sand")])
    block, gaits = block_of(robot, 600)
    terrains = [robot.terrain(i * 0.02) for i in range(600)]
    packets, labels = packetize_runs([(block, gaits, terrains)])
    assert len(packets) == len(labels) >= 10
    assert labels[0] == "grass" and labels[-1] == "wet_sand"
    t = np.asarray(block.t_ns)
    assert all(
        packet_terrain(p, t, terrains) == lab for p, lab in zip(packets, labels, strict=True)
    )

    class Trainable(FakeBank):
        def __init__(self) -> None:
            super().__init__(sure=0.999)
            self.fitted: tuple | None = None

        def fit(self, packets, *, terrain_labels, classifier, random_state, progress):  # type: ignore[no-untyped-def]
            self.fitted = (len(packets), classifier)
            return self

    engine = GaitAdaptation.train(
        [(block, gaits, terrains)],
        config=PipelineConfig(classifier="knn"),
        bank_factory=Trainable,
        initial_gait="B",
    )
    assert engine.bank.fitted == (len(packets), "knn")  # type: ignore[attr-defined]
    cal = engine.trust["B"]
    assert isinstance(cal, GaitTrust) and cal.temperature > 0
    assert set(cal.class_prior or {}) == {"grass", "wet_sand"}
    assert GaitTrust.from_dict(cal.to_dict()) == cal
    with pytest.raises(ValueError, match="terrain labels"):
        packetize_runs([(block, gaits, terrains[:10])])
    with pytest.raises(ValueError, match="terrain names"):
        GaitAdaptation(object())  # type: ignore[arg-type]


def test_confusion_likelihood_from_calibration() -> None:
    """With a trust, the default likelihood is the classifier's confusion column:
    a bank known to mistake wet sand for grass half the time is not believed at once."""
    confusion = {
        "grass": {"grass": 0.9, "wet_sand": 0.1},
        "wet_sand": {"grass": 0.5, "wet_sand": 0.5},
    }
    cal = {"B": GaitTrust(temperature=1.0, confusion=confusion)}
    engine = GaitAdaptation(
        FakeBank(sure=0.99), PipelineConfig(), initial_gait="B", trust=cal
    )
    assert engine.config.likelihood == "confusion"
    matrix = engine._ident.tables["B"][2]
    assert matrix is not None and np.allclose(matrix, [[0.9, 0.1], [0.5, 0.5]])
    robot = ToyRobot("B", [(0.0, "wet_sand")])
    events = run_closed_loop(engine, robot, 4.0)
    est = [e for e in events if isinstance(e, TerrainEstimate)]
    # Label wet_sand has likelihood (0.1, 0.5): evidence 5:1 per packet, not 99:1.
    assert est[0].posteriors["wet_sand"] == pytest.approx(5 / 6)
    posterior_engine = GaitAdaptation(
        FakeBank(sure=0.99),
        PipelineConfig(likelihood="posterior"),
        initial_gait="B",
        trust=cal,
    )
    assert posterior_engine._ident.tables["B"][2] is None


def test_stalled_leg_warns() -> None:
    robot = ToyRobot("B", [(0.0, "grass")])
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="B")
    events = []
    for _ in range(100):
        events.extend(engine.step(robot.frame(), "B"))
    frozen = robot.frame()
    for i in range(400):  # 8 s with the leg stopped (the packetizer gives up after 5 s)
        f = SensorFrame(
            frozen.t_ns + (i + 1) * FRAME_PERIOD_NS,
            frozen.leg_angle_rad,
            frozen.motor_current_a,
            frozen.accel_mps2,
            frozen.gyro_radps,
            24.0,
            3.0,
        )
        events.extend(engine.step(f, "B"))
    warns = [e for e in events if isinstance(e, PipelineWarning)]
    assert [w.code for w in warns] == ["stalled"] and engine.dropped["stalled"] == 1


def test_halted_legs_are_not_a_warning() -> None:
    robot = ToyRobot("B", [(0.0, "grass")])
    engine = GaitAdaptation(FakeBank(), PipelineConfig(), initial_gait="B")
    events = []
    for _ in range(100):
        events.extend(engine.step(robot.frame(), "B"))
    frozen = robot.frame()
    for i in range(400):
        f = SensorFrame(
            frozen.t_ns + (i + 1) * FRAME_PERIOD_NS,
            frozen.leg_angle_rad,
            frozen.motor_current_a,
            frozen.accel_mps2,
            frozen.gyro_radps,
            24.0,
            3.0,
        )
        events.extend(engine.step(f, "halt"))
    assert not [e for e in events if isinstance(e, PipelineWarning)]
    assert engine.dropped == {"halted": 1} and engine.current_gait == "B"


_ROBOT = ToyRobot("B", [(0.0, "grass"), (3.0, "wet_sand"), (6.0, "grass")])
_BLOCK, _GAITS = block_of(_ROBOT, 450)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 449), max_size=6, unique=True), st.integers(0, 449))
def test_chunked_step_block_equals_one_block(cuts: list[int], change_at: int) -> None:
    gaits = ["B"] * change_at + ["D"] * (450 - change_at)
    whole = GaitAdaptation(FakeBank(), PipelineConfig(min_dwell_cycles=0), initial_gait="B")
    expected = whole.step_block(_BLOCK, gaits)
    chunked = GaitAdaptation(FakeBank(), PipelineConfig(min_dwell_cycles=0), initial_gait="B")
    got = []
    bounds = [0, *sorted(cuts), 450]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        got.extend(chunked.step_block(_BLOCK.slice(a, b), gaits[a:b]))
    assert got == expected
    assert chunked.current_gait == whole.current_gait


def test_each_utility_starts_from_its_own_gait_map() -> None:
    from pipeline.config import DEFAULT_GAIT_MAP, default_gait_map

    # speed: Table 5-1 as the thesis gives it (A on concrete, C on dry sand)
    assert PipelineConfig().gait_map == DEFAULT_GAIT_MAP
    # energy, hand-read from the J/m tables in pipeline/adapt.py (A 1.5175 Hz and C 1.8765 Hz
    # interpolated): concrete A 44 < B 46; grass B 45 < C 47; dry sand B 52 < C 58.5 < D 65;
    # wet sand D 38 < C 42 < B 46.
    energy = PipelineConfig(utility="energy").gait_map
    assert {t: energy[t] for t in ("concrete", "tile", "grass", "dry_sand", "wet_sand")} == {
        "concrete": "A", "tile": "A", "grass": "B", "dry_sand": "B", "wet_sand": "D"}
    assert energy["surf"] == energy["water"] == "swim"
    # tradeoff, w = 0.5: sqrt(speed / (J/m)); concrete B sqrt(0.90/46) = 0.140 > A
    # sqrt(0.77/44) = 0.132; dry sand D sqrt(0.60/65) = 0.0961 > C 0.0956 > B 0.0951
    trade = default_gait_map("tradeoff", 0.5)
    assert (trade["concrete"], trade["grass"], trade["dry_sand"], trade["wet_sand"]) == (
        "B", "B", "D", "D")
    # all speed (w = 1) is the speed table's argmax, not Table 5-1: B on concrete
    assert default_gait_map("tradeoff", 1.0)["concrete"] == "B"
    # a map given explicitly wins; a partial map from a file merges over its utility's map
    assert PipelineConfig(utility="energy", gait_map={"grass": "D"}).gait_map == {"grass": "D"}
    merged = PipelineConfig.from_dict({"utility": "energy", "gait_map": {"grass": "D"}})
    assert merged.gait_map == {**energy, "grass": "D"}
    with pytest.raises(ValueError, match="'speed', 'energy', 'tradeoff'"):
        default_gait_map("joy")


def test_pipeline_config_validation_and_toml() -> None:
    import dataclasses
    import tomllib

    cfg = PipelineConfig()
    assert PipelineConfig.from_dict(cfg.to_dict()) == cfg
    assert hash(cfg) == hash(PipelineConfig())
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.dps = 5  # type: ignore[misc]
    text = """
    strategy = "max_appearance"
    dps = 5
    persistence = [0.8, 0.95]
    [gait_map]
    grass = "D"
    """
    loaded = PipelineConfig.from_dict(tomllib.loads(text))
    assert loaded.strategy == "max_appearance" and loaded.dps == 5
    assert loaded.persistence == (0.8, 0.95)
    assert loaded.gait_map["grass"] == "D" and loaded.gait_map["surf"] == "swim"
    bad = {
        "strategy": ("vote", "strategy must be one of"),
        "utility": ("joy", "'speed', 'energy', 'tradeoff'"),
        "classifier": ("svm", "'linear', 'knn'"),
        "likelihood": ("x", "'posterior', 'confusion'"),
        "dps": (0, "dps must be >= 1"),
        "min_dwell_cycles": (-1, "min_dwell_cycles must be >= 0"),
        "tradeoff_weight": (1.5, r"tradeoff_weight must be in \[0, 1\]"),
        "switch_threshold": (0.0, "switch_threshold must be > 0"),
        "persistence": ([0.5, 1.0], r"persistence values must be in \(0, 1\)"),
        "confidence": (0.0, "confidence must be in"),
        "likelihood_floor": (0.7, "likelihood_floor must be in"),
        "gait_map": ({"grass": "Z"}, r"gait_map\['grass'\] must be one of"),
    }
    for name, (value, message) in bad.items():
        with pytest.raises(ValueError, match=message):
            PipelineConfig.from_dict({name: value})
    with pytest.raises(ValueError, match="unknown PipelineConfig field"):
        PipelineConfig.from_dict({"speed": 1})
    with pytest.raises(ValueError, match="must be an integer"):
        PipelineConfig(dps=2.5)  # type: ignore[arg-type]


def test_expected_decision_walks_the_fastest_gait_where_the_map_does_not() -> None:
    class DryBank(FakeBank):
        """The high-spread terrain is dry sand, where Table 5-1 maps C but D is fastest."""

        terrains = ("grass", "dry_sand")

        def classify(self, packet: Packet) -> tuple[np.ndarray, dict[str, float], str]:
            f, post, label = super().classify(packet)
            ren = {"wet_sand": "dry_sand"}
            return f, {ren.get(k, k): v for k, v in post.items()}, ren.get(label, label)

    got = {}
    for decision in ("map", "expected"):
        engine = GaitAdaptation(DryBank(sure=0.99), PipelineConfig(decision=decision),
                                initial_gait="B")
        robot = ToyRobot("B", [(0.0, "grass"), (6.0, "wet_sand")])
        switches = [d for d in run_closed_loop(engine, robot, 14.0)
                    if isinstance(d, GaitDecision) and d.switched]
        got[decision] = [(d.current_gait, d.chosen_gait) for d in switches]
        if decision == "expected":
            # D's expected speed over B's reaches 1.05 once p(dry sand) >= 0.568
            # ((0.6 p + 0.717 (1 - p)) / (0.47 p + 0.816 (1 - p)); sure of dry sand it is
            # 0.60 / 0.47 = 1.28, where Table 5-1's C would be 0.535 / 0.47).
            assert 1.05 <= switches[0].explanation.value <= 0.60 / 0.47 + 1e-9
            assert "expected utility" in switches[0].explanation.rule
    assert got == {"map": [("B", "C")], "expected": [("B", "D")]}
    with pytest.raises(ValueError, match="decision must be one of"):
        PipelineConfig(decision="greedy")
    assert PipelineConfig.from_dict(PipelineConfig(decision="expected").to_dict()).decision \
        == "expected"
