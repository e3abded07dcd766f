"""Unknown terrain: the reject test's maths, its storage in the bank, and the engine holding
the gait on ground that fits no trained terrain (issue 10 §3).

The engine tests use a toy robot whose vertical-acceleration bounce says the terrain, and a
fake bank that names it from the bounce's spread (two trained terrains) and scores novelty
as the distance of that spread to the nearest trained one: "gravel" lies between and is
named wet sand with confidence 0.95 — the confident wrong name the test must catch.
"""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.bank import ClassifierBank
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision, PacketClassified, PipelineWarning, TerrainEstimate
from pipeline.frames import FRAME_PERIOD_NS, SensorFrame
from pipeline.gaits import LegClock, get_gait, wrap_angle
from pipeline.identify.unknown import (
    ShiftStretch,
    UnknownStretch,
    UnknownTest,
    fit_unknown_test,
    holdout_mask,
)
from pipeline.packets import AZ_ROW, Packet, Packetizer

AMPLITUDE = {"grass": 0.5, "wet_sand": 3.0, "gravel": 2.2, "pebbles": 2.2}
# Pebbles bounce like gravel and load the motors more: a new mean in the currents.
CURRENT_OFFSET = {"pebbles": 1.0}
SPREAD = {t: 2 * a for t, a in AMPLITUDE.items()}  # peak-to-peak of the Az bounce


class NoveltyBank:
    """Two trained terrains; names a packet by its Az spread; novelty = distance of the
    spread to the nearest trained terrain's, threshold 0.8. ``novelty=False``: an old model
    without the test (``novelty`` returns None)."""

    terrains = ("grass", "wet_sand")
    gaits = ("A", "B", "C", "D")

    def __init__(self, *, novelty: bool = True) -> None:
        self.has_test = novelty

    def classify(self, packet: Packet) -> tuple[np.ndarray, dict[str, float], str]:
        spread = float(np.ptp(packet.data[AZ_ROW]))
        label = "wet_sand" if spread > SPREAD["grass"] + 1.5 else "grass"
        other = "grass" if label == "wet_sand" else "wet_sand"
        return np.array([spread, 0.0]), {label: 0.95, other: 0.05}, label

    def novelty(self, packet: Packet) -> tuple[float, float] | None:
        if not self.has_test:
            return None
        spread = float(np.ptp(packet.data[AZ_ROW]))
        return min(abs(spread - SPREAD["grass"]), abs(spread - SPREAD["wet_sand"])), 0.8


class ToyRobot:
    """Frames at 50 Hz from a LegClock; terrain by time from a schedule [(t_s, terrain)]."""

    def __init__(self, gait: str, schedule: list[tuple[float, str]], *, noise: float = 0.0,
                 seed: int = 0) -> None:
        self.clock = LegClock(get_gait(gait))
        self.gait = gait
        self.schedule = schedule
        self.i = 0
        self.noise = noise  # sd of white noise on the accelerations and currents
        self.rng = np.random.default_rng(seed)

    def terrain(self, t_s: float) -> str:
        return [name for start, name in self.schedule if t_s >= start][-1]

    def frame(self) -> SensorFrame:
        t_s = self.i * FRAME_PERIOD_NS / 1e9
        phase = float(self.clock.phase(t_s))
        amp = AMPLITUDE[self.terrain(t_s)]
        self.i += 1
        n = self.rng.normal(0.0, self.noise, 9) if self.noise else np.zeros(9)
        return SensorFrame(
            t_ns=(self.i - 1) * FRAME_PERIOD_NS,
            leg_angle_rad=wrap_angle(self.clock.angles([t_s])[0]),
            motor_current_a=np.full(6, 1.0 + CURRENT_OFFSET.get(self.terrain(t_s), 0.0)
                                    + amp * math.sin(2 * math.pi * phase)) + n[:6],
            accel_mps2=np.array([0.1, 0.0, 9.81 + amp * math.cos(4 * math.pi * phase)]) + n[6:],
            gyro_radps=np.zeros(3), battery_v=24.0, battery_a=3.0)


def walk(engine: GaitAdaptation, schedule: list[tuple[float, str]], seconds: float,
         gait: str = "B", *, noise: float = 0.0, seed: int = 0) -> list:
    robot = ToyRobot(gait, schedule, noise=noise, seed=seed)
    events: list = []
    for _ in range(int(seconds * 50)):
        out = engine.step(robot.frame(), robot.gait)
        for e in out:
            if isinstance(e, GaitDecision) and e.switched:
                robot.clock.switch(get_gait(e.chosen_gait), robot.i * FRAME_PERIOD_NS / 1e9)
                robot.gait = e.chosen_gait
        events.extend(out)
    return events


GRAVEL_AFTER_GRASS = [(0.0, "grass"), (6.0, "gravel"), (14.0, "grass")]


def _after(events: list, kind: type, t0_s: float, t1_s: float) -> list:
    return [e for e in events if isinstance(e, kind) and t0_s * 1e9 <= e.t_ns < t1_s * 1e9]


def test_without_the_test_gravel_is_a_confident_wrong_switch() -> None:
    # The failure the reject option exists for: gravel is named wet sand and B -> D.
    engine = GaitAdaptation(NoveltyBank(), PipelineConfig(unknown_test=False), initial_gait="B")
    events = walk(engine, GRAVEL_AFTER_GRASS, 12.0)
    switches = [d for d in events if isinstance(d, GaitDecision) and d.switched]
    assert [(d.current_gait, d.chosen_gait) for d in switches] == [("B", "D")]


def test_unknown_terrain_holds_the_gait_and_says_why() -> None:
    engine = GaitAdaptation(NoveltyBank(), PipelineConfig(), initial_gait="B")
    events = walk(engine, GRAVEL_AFTER_GRASS, 20.0)
    assert not [d for d in events if isinstance(d, GaitDecision) and d.switched]
    on_gravel = _after(events, TerrainEstimate, 8.0, 14.0)
    assert on_gravel and all(e.terrain == "unknown" and e.unknown for e in on_gravel)
    assert all(e.nearest == "wet_sand" for e in on_gravel)
    decisions = _after(events, GaitDecision, 8.0, 14.0)
    assert decisions
    for d in decisions:
        assert d.explanation.terrain == "unknown" and d.chosen_gait == "B"
        assert "unknown terrain" in d.explanation.reason
        assert "fit no trained terrain" in d.explanation.reason
        assert "would say wet_sand" in d.explanation.reason
    packets = _after(events, PacketClassified, 8.0, 14.0)
    assert packets and all(p.novel and p.novelty_threshold == 0.8 for p in packets if p.usable)
    # Known ground again: named again, and the packets on grass were never flagged.
    back = _after(events, TerrainEstimate, 17.0, 20.0)
    assert back and all(e.terrain == "grass" and not e.unknown for e in back)
    assert not any(p.novel for p in _after(events, PacketClassified, 0.0, 6.0))


def test_a_boundary_straddle_is_not_unknown_by_default() -> None:
    # Crossing between two known terrains mixes them in up to 2 consecutive packets (feet
    # span 0.48 m, 0.28-0.59 m per cycle): those may be flagged; only a third in a row says
    # the ground itself is unknown.
    cfg = PipelineConfig()
    s = UnknownStretch(cfg.unknown_window, cfg.unknown_min_flagged)
    assert [s.update(f) for f in (False, True, True, False, False)] == [False] * 5
    assert [s.update(f) for f in (True, True, True)] == [False, False, True]


def test_one_odd_packet_is_not_a_stretch() -> None:
    s = UnknownStretch(window=3, min_flagged=2)
    assert [s.update(f) for f in (True, False, False, True, True, False, False)] == [
        False, False, False, False, True, True, False]
    with pytest.raises(ValueError, match="min_flagged"):
        UnknownStretch(window=2, min_flagged=3)


def test_safe_gait_is_walked_on_unknown_terrain() -> None:
    cfg = PipelineConfig(unknown_gait="A")
    engine = GaitAdaptation(NoveltyBank(), cfg, initial_gait="B")
    events = walk(engine, GRAVEL_AFTER_GRASS, 12.0)
    switches = [d for d in events if isinstance(d, GaitDecision) and d.switched]
    assert [(d.current_gait, d.chosen_gait) for d in switches] == [("B", "A")]
    assert "safe gait" in switches[0].explanation.reason
    assert switches[0].explanation.terrain == "unknown"


def test_operator_hold_is_kept_on_unknown_terrain() -> None:
    engine = GaitAdaptation(NoveltyBank(), PipelineConfig(unknown_gait="A"), initial_gait="B")
    engine.set_gait("B", source="operator")
    events = walk(engine, GRAVEL_AFTER_GRASS, 12.0)
    assert not [d for d in events if isinstance(d, GaitDecision) and d.switched]
    held = [d for d in events if isinstance(d, GaitDecision) and d.explanation.terrain == "unknown"]
    assert held and all("operator holds the gait" in d.explanation.reason for d in held)


def test_a_model_without_the_test_says_so_and_works_as_before() -> None:
    engine = GaitAdaptation(NoveltyBank(novelty=False), PipelineConfig(), initial_gait="B")
    events = walk(engine, GRAVEL_AFTER_GRASS, 12.0)
    warnings = [w for w in events if isinstance(w, PipelineWarning)]
    # Once per gait walked (B, then D after the switch), not once per packet.
    assert [w.code for w in warnings] == ["no_unknown_test"] * 2
    assert [w.message.split(":")[0] for w in warnings] == ["gait B", "gait D"]
    assert "older model file" in warnings[0].message
    switches = [d for d in events if isinstance(d, GaitDecision) and d.switched]
    assert [(d.current_gait, d.chosen_gait) for d in switches] == [("B", "D")]
    assert all(p.novelty is None for p in events if isinstance(p, PacketClassified))


def test_snapshot_restores_the_stretch() -> None:
    engine = GaitAdaptation(NoveltyBank(), PipelineConfig(), initial_gait="B")
    robot = ToyRobot("B", GRAVEL_AFTER_GRASS)
    frames = [robot.frame() for _ in range(600)]
    for f in frames[:400]:  # into the gravel
        engine.step(f, "B")
    snap = engine.snapshot()
    first = [e for f in frames[400:] for e in engine.step(f, "B")]
    engine.restore(snap)
    again = [e for f in frames[400:] for e in engine.step(f, "B")]
    assert first == again
    assert any(isinstance(e, TerrainEstimate) and e.unknown for e in first)


# ---------------------------------------------------------------- the reject test's maths


D = 10
AXIS = np.ones(D) / math.sqrt(D)  # the clusters differ along this direction


def _points(n: int, offset: float, rng: np.random.Generator) -> np.ndarray:
    return rng.normal(0.0, 1.0, (n, D)) + offset * AXIS


def _two_clusters(n: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = (np.arange(n) // 20) % 2  # blocks of 20, in time order
    X = _points(n, 0.0, rng) + 16.0 * y[:, None] * AXIS
    return X, y


def test_holdout_is_blocks_of_consecutive_packets() -> None:
    m = holdout_mask(45, block=5, every=3)
    assert m.tolist() == ([False] * 10 + [True] * 5) * 3


def test_far_points_score_above_the_threshold_and_cluster_points_below() -> None:
    X, y = _two_clusters()
    test = fit_unknown_test(X, y, n_components=3, quantile=0.95)
    # Cross-fitted: every packet is scored once by a test fitted without its block, and
    # about 5 % of those out-of-fold scores are flagged (not 0, not all).
    assert test.info is not None and test.info["n_held_out"] == 200
    assert 0.0 < test.info["held_out_flagged"] <= 0.1
    rng = np.random.default_rng(1)
    fresh = np.concatenate([_points(200, 0.0, rng), _points(200, 16.0, rng)])
    assert np.mean(test.scores(fresh) > test.threshold) < 0.15
    between = _points(100, 8.0, rng)  # halfway between the two clusters: fits neither
    # Halfway lies along the direction the clusters spread in (the pooled spread widens
    # it), yet it is flagged far more often than the 5 % of cluster points, and scores
    # above them.
    assert np.mean(test.scores(between) > test.threshold) > 0.5
    assert np.median(test.scores(between)) > np.quantile(test.scores(fresh), 0.9)
    off_axes = _points(100, 0.0, rng)
    off_axes[:, 5] += 6.0  # across the clusters' direction: off the principal axes
    off_axes[:, 6] -= 6.0
    assert np.mean(test.scores(off_axes) > test.threshold) > 0.9
    # One packet and many agree.
    assert test.score(between[0]) == pytest.approx(test.scores(between[:1])[0])


def test_unknown_test_round_trips_and_refuses_bad_input() -> None:
    X, y = _two_clusters()
    test = fit_unknown_test(X, y, n_components=3)
    back = UnknownTest.from_dict(test.to_dict())
    np.testing.assert_array_equal(back.scores(X), test.scores(X))
    broken = test.to_dict()
    broken["centers"] = [[0.0]]
    with pytest.raises(ValueError, match="shapes do not agree"):
        UnknownTest.from_dict(broken)
    with pytest.raises(ValueError, match="malformed"):
        UnknownTest.from_dict({"matrix": [[1.0]]})
    with pytest.raises(ValueError, match="too few"):
        fit_unknown_test(X[:20], y[:20])
    with pytest.raises(ValueError, match="quantile"):
        fit_unknown_test(X, y, quantile=1.0)
    bad = X.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_unknown_test(bad, y)


# ---------------------------------------------------------------- the bank stores it


def _packets(n: int = 160, seed: int = 0) -> tuple[list[Packet], list[str]]:
    rng = np.random.default_rng(seed)
    packets, labels = [], []
    for i in range(n):
        terrain = "grass" if (i // 20) % 2 == 0 else "wet_sand"
        data = rng.normal(0.0, 0.3, (13, 30))
        data[AZ_ROW] += 3.0 if terrain == "wet_sand" else 0.0
        packets.append(Packet(t_start_ns=i * 10**9, t_end_ns=(i + 1) * 10**9, cycle_index=i,
                              gait="B", data=data))
        labels.append(terrain)
    return packets, labels


def test_bank_fits_stores_and_reloads_the_test() -> None:
    packets, labels = _packets()
    bank = ClassifierBank().fit(packets, terrain_labels=labels, n_restarts=2)
    assert bank.has_unknown_test("B")
    out = bank.novelty(packets[0])
    assert out is not None and out[1] == bank.model("B").unknown.threshold  # type: ignore[union-attr]
    d = bank.to_dict()
    assert d["version"] == 2 and "unknown" in d["gaits"]["B"]
    again = ClassifierBank.from_dict(d)
    assert again.model_hash() == bank.model_hash() and not again.notes
    assert again.novelty(packets[0]) == out


def test_a_version_1_bank_loads_without_the_test_and_says_so() -> None:
    packets, labels = _packets()
    d = ClassifierBank().fit(packets, terrain_labels=labels, n_restarts=2).to_dict()
    d["version"] = 1
    for entry in d["gaits"].values():
        entry.pop("unknown")
    old = ClassifierBank.from_dict(d)
    assert not old.has_unknown_test("B") and old.novelty(packets[0]) is None
    assert old.notes and "no unknown-terrain test" in old.notes[0]
    d["version"] = 3
    with pytest.raises(ValueError, match="versions \\[1, 2\\]"):
        ClassifierBank.from_dict(d)


def test_the_online_score_is_the_batch_score_for_every_packet() -> None:
    # score() (one packet, the live path) and scores() (many) compute the same number by
    # different products; four clusters, packets near and far from them.
    rng = np.random.default_rng(3)
    centers = rng.normal(0.0, 3.0, (4, 13 * 6))
    y = np.repeat(np.arange(4), 60)
    X = centers[y] + rng.normal(0.0, 1.0, (240, 13 * 6))
    test = fit_unknown_test(X, y)
    fresh = np.concatenate([centers[rng.integers(0, 4, 30)] + rng.normal(0.0, 1.0, (30, 78)),
                            rng.normal(0.0, 6.0, (30, 78))])
    batch = test.scores(fresh)
    one = np.array([test.score(x) for x in fresh])
    np.testing.assert_allclose(one, batch, rtol=1e-9, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_clusters=st.integers(1, 5),
       width=st.integers(2, 8), spread=st.floats(0.1, 8.0), level=st.floats(-50.0, 50.0))
def test_one_packet_scores_as_in_the_batch_on_random_fitted_tests(
        seed: int, n_clusters: int, width: int, spread: float, level: float) -> None:
    # The live score (in-place buffers, every cluster in one product) is the batch score up
    # to rounding, for packets at the training mean (where ||z||^2 is small and a formula
    # through ||x / scale||^2 cancels), near the clusters and far away.
    rng = np.random.default_rng(seed)
    d = 13 * width
    centers = level + rng.normal(0.0, spread, (n_clusters, d))
    y = np.repeat(np.arange(n_clusters), 48)
    X = centers[y] + rng.normal(0.0, 1.0, (y.size, d)) * rng.uniform(0.2, 3.0, d)
    test = fit_unknown_test(X, y, n_components=int(rng.integers(1, 13)))
    fresh = np.concatenate([
        X.mean(axis=0) + 1e-6 * rng.normal(0.0, 1.0, (3, d)),
        centers[rng.integers(0, n_clusters, 5)] + rng.normal(0.0, 1.0, (5, d)),
        level + rng.normal(0.0, 10.0 * spread, (4, d))])
    batch = test.scores(fresh)
    one = np.array([test.score(x) for x in fresh])
    np.testing.assert_allclose(one, batch, rtol=1e-9, atol=1e-12)
    # While another thread holds the buffers (mid-call), a call makes its own arrays.
    held = test._buffers.pop()
    try:
        np.testing.assert_allclose([test.score(x) for x in fresh], batch, rtol=1e-9,
                                   atol=1e-12)
    finally:
        test._buffers.append(held)
    # A packet of the wrong size is refused and leaves the buffers in place.
    with pytest.raises(ValueError):
        test.score(np.zeros(d + 1))
    assert len(test._buffers) == 1 and test.score(fresh[0]) == pytest.approx(batch[0], rel=1e-9)


def test_a_copied_test_scores_as_the_original() -> None:
    # The bank is deep-copied to be extended (pipeline/extend.py) or retrained; the score's
    # buffers are views of each other, which a copy must not turn into stale arrays.
    X, y = _two_clusters()
    test = fit_unknown_test(X, y, n_components=3)
    rng = np.random.default_rng(5)
    fresh = np.concatenate([_points(5, 0.0, rng), _points(5, 8.0, rng)])
    want = test.scores(fresh)
    for other in (copy.deepcopy(test), pickle.loads(pickle.dumps(test))):
        np.testing.assert_allclose([other.score(x) for x in fresh], want, rtol=1e-9)
        np.testing.assert_array_equal(other.scores(fresh), want)


# ---------------------------------------------------------------- the stretch ("shift") test


D2 = 20  # more dimensions than the test's 12 axes, so the off-axes residual counts too
AXIS2 = np.ones(D2) / math.sqrt(D2)
ACROSS = np.r_[1.0, -1.0, np.zeros(D2 - 2)] / math.sqrt(2)  # orthogonal to AXIS2


def _clusters20(n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = (np.arange(n) // 20) % 2  # blocks of 20, in time order
    return rng.normal(0.0, 1.0, (n, D2)) + 16.0 * y[:, None] * AXIS2, y


def _stretch_flags(test: UnknownTest, X: np.ndarray, spread_factor: float = 4.0
                   ) -> list[bool]:
    s = ShiftStretch(spread_factor)
    out = []
    for x in X:
        v = s.step("B", x, test)[1]
        if v is not None:
            out.append(v.unknown)
    return out


def test_fit_calibrates_the_stretch_test_on_held_out_stretches() -> None:
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    assert test.stretch_window == 5 and 1.0 < test.stretch_threshold < 10.0
    assert test.score_median > 0 and test.info is not None
    assert test.info["n_held_out_stretches"] >= 100
    with pytest.raises(ValueError, match="stretch_window"):
        fit_unknown_test(X, y, stretch_window=11)


def test_the_stretch_test_flags_a_shifted_mean_not_a_noisier_known_cluster() -> None:
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    rng = np.random.default_rng(5)
    noisier = 1.5 * rng.normal(0.0, 1.0, (200, D2))         # cluster 0, noise x1.5
    shifted = rng.normal(0.0, 1.0, (200, D2)) + 4.0 * ACROSS  # a new mean, same noise
    # The per-packet flags call most of the noisier known cluster unknown (the bug)...
    per_packet = np.mean([test.score(x) > test.threshold for x in noisier])
    assert per_packet > 0.5
    # ... the stretch test hardly ever, and it flags the shifted mean nearly always.
    assert np.mean(_stretch_flags(test, noisier)) < 0.1
    assert np.mean(_stretch_flags(test, shifted)) > 0.9


def test_a_stretch_far_noisier_than_any_trained_terrain_is_unknown() -> None:
    # Loose gravel adds variance and no shift: caught by the level, not by the mean.
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    wild = 3.0 * np.random.default_rng(6).normal(0.0, 1.0, (100, D2))
    assert np.mean(_stretch_flags(test, wild)) > 0.9
    assert np.mean(_stretch_flags(test, wild, spread_factor=20.0)) < 0.2


def test_a_gait_change_starts_the_stretch_afresh() -> None:
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    s = ShiftStretch()
    out = [s.step(g, x, test)[1] is None
           for g, x in zip("BBBBBBDDDDD", X[:11], strict=True)]
    assert out == [True] * 4 + [False] * 2 + [True] * 4 + [False]
    with pytest.raises(ValueError, match="spread_factor"):
        ShiftStretch(1.0)


@settings(max_examples=15, derandomize=True, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.5, 1.6))
def test_known_ground_under_more_or_less_noise_is_rarely_unknown(seed: int, scale: float
                                                                   ) -> None:
    X, y = _clusters20(seed=seed)
    test = fit_unknown_test(X, y)
    rng = np.random.default_rng(seed + 1)
    walk_ = scale * rng.normal(0.0, 1.0, (120, D2)) + 16.0 * AXIS2  # cluster 1
    assert np.mean(_stretch_flags(test, walk_)) <= 0.2


def test_the_stretch_fields_round_trip_and_an_old_test_has_none() -> None:
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    back = UnknownTest.from_dict(test.to_dict())
    assert back.stretch_window == test.stretch_window
    assert back.stretch_threshold == test.stretch_threshold
    assert back.score_median == test.score_median
    old = {k: v for k, v in test.to_dict().items()
           if k not in ("stretch_window", "stretch_threshold", "score_median")}
    was = UnknownTest.from_dict(old)
    assert was.stretch_window == 0 and math.isinf(was.stretch_threshold)
    assert UnknownTest.from_dict(was.to_dict()).stretch_window == 0


class FittedBank(NoveltyBank):
    """NoveltyBank's names, with a real fitted test (the same for every gait)."""

    def __init__(self, test: UnknownTest) -> None:
        super().__init__()
        self.test = test

    def novelty(self, packet: Packet) -> tuple[float, float] | None:
        return self.test.score(packet.data.reshape(-1)), self.test.threshold

    def unknown_test(self, gait: str) -> UnknownTest | None:
        return self.test


TOY_NOISE = 0.3


@pytest.fixture(scope="module")
def toy_test() -> UnknownTest:
    # Gait B walked on grass and wet sand in turns of 8 s, nominal noise.
    schedule = [(8.0 * i, ("grass", "wet_sand")[i % 2]) for i in range(8)]
    robot = ToyRobot("B", schedule, noise=TOY_NOISE, seed=1)
    packetizer = Packetizer()
    packets = [p for _ in range(64 * 50) for p in packetizer.push(robot.frame(), "B")
               if p.usable]
    names = [NoveltyBank().classify(p)[2] for p in packets]
    X = np.stack([p.data.reshape(-1) for p in packets])
    return fit_unknown_test(X, np.array([n == "wet_sand" for n in names]))


def _unknown_share(events: list, t0_s: float, t1_s: float) -> float:
    est = _after(events, TerrainEstimate, t0_s, t1_s)
    assert est
    return float(np.mean([e.unknown for e in est]))


def test_noisier_known_ground_stays_known_and_gravel_is_unknown(toy_test: UnknownTest
                                                                 ) -> None:
    grass = [(0.0, "grass")]
    rough = 1.5 * TOY_NOISE
    # The per-packet rule calls the rougher grass unknown ...
    count = GaitAdaptation(FittedBank(toy_test), PipelineConfig(unknown_rule="count"),
                           initial_gait="B")
    assert _unknown_share(walk(count, grass, 30.0, noise=rough, seed=2), 5.0, 30.0) > 0.5
    # ... the stretch test does not, and still names grass.
    shift = GaitAdaptation(FittedBank(toy_test), PipelineConfig(), initial_gait="B")
    events = walk(shift, grass, 30.0, noise=rough, seed=2)
    assert _unknown_share(events, 5.0, 30.0) < 0.1
    assert all(e.terrain == "grass" for e in _after(events, TerrainEstimate, 5.0, 30.0)
               if not e.unknown)
    # Pebbles (a new mean) are unknown at nominal noise, and the gait is held.
    shift.reset()
    events = walk(shift, PEBBLES_AFTER_GRASS, 20.0, noise=TOY_NOISE, seed=3)
    assert _unknown_share(events, 0.0, 6.0) == 0.0
    assert _unknown_share(events, 10.0, 14.0) == 1.0
    assert _unknown_share(events, 18.0, 20.0) == 0.0
    assert not [d for d in events if isinstance(d, GaitDecision) and d.switched]
    on_pebbles = _after(events, GaitDecision, 10.0, 14.0)
    assert on_pebbles and all("unknown terrain" in d.explanation.reason for d in on_pebbles)
    assert any("off every trained terrain" in d.explanation.reason
               or "stray" in d.explanation.reason for d in on_pebbles)


PEBBLES_AFTER_GRASS = [(0.0, "grass"), (6.0, "pebbles"), (14.0, "grass")]


class SurfBank(NoveltyBank):
    """Names the gravel-like bounce "surf" (confident), and flags it as fitting nothing."""

    terrains = ("grass", "wet_sand", "surf")
    gaits = ("A", "B", "C", "D", "swim")

    def classify(self, packet: Packet) -> tuple[np.ndarray, dict[str, float], str]:
        spread = float(np.ptp(packet.data[AZ_ROW]))
        label = "surf" if spread > SPREAD["grass"] + 1.5 else "grass"
        other = "grass" if label == "surf" else "surf"
        return np.array([spread, 0.0]), {label: 0.95, other: 0.05, "wet_sand": 0.0}, label


def test_a_forced_switch_is_made_on_a_flagged_packet() -> None:
    # Walking where the classifiers say surf: B cannot move there, so swim at once, even
    # though the packet fits no trained terrain (before, it was held until the stretch
    # was unknown, 2 packets later).
    engine = GaitAdaptation(SurfBank(), PipelineConfig(), initial_gait="B")
    events = walk(engine, [(0.0, "grass"), (6.0, "gravel")], 12.0)
    surf = [e for e in events if isinstance(e, TerrainEstimate) and e.nearest == "surf"]
    switches = [d for d in events if isinstance(d, GaitDecision) and d.switched]
    assert surf and switches and switches[0].chosen_gait == "swim"
    assert switches[0].t_ns == surf[0].t_ns and not surf[0].unknown


def test_a_stretch_the_classifier_names_differently_is_not_tested() -> None:
    # Half one trained cluster, half the other: the mean lies between, off both; a change
    # of terrain, not a new one (the classifier names the two halves differently).
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    rng = np.random.default_rng(7)
    a = rng.normal(0.0, 1.0, (3, D2))
    b = rng.normal(0.0, 1.0, (2, D2)) + 16.0 * AXIS2
    mixed = np.concatenate([a, b])
    s = ShiftStretch()
    out = [s.step("B", x, test, label=n)[1]
           for x, n in zip(mixed, ["c0", "c0", "c0", "c1", "c1"], strict=True)]
    assert out == [None] * 5
    s.reset()
    same = [s.step("B", x, test, label="c1")[1] for x in mixed]
    assert same[:4] == [None] * 4 and same[4] is not None


@settings(max_examples=25, derandomize=True, deadline=None)
@given(seed=st.integers(0, 10_000), shift=st.floats(0.0, 30.0), noise=st.floats(0.3, 3.0))
def test_the_live_stretch_ratio_is_the_batch_one(seed: int, shift: float, noise: float) -> None:
    """ShiftStretch's ratio (from the terms of the stretch's mean and its packets') is
    stretch_score's (the stretch's own products), on known, noisier and shifted ground."""
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    rng = np.random.default_rng(seed)
    S = rng.normal(0.0, noise, (5, X.shape[1])) + shift * AXIS2 + X[:5].mean(axis=0)
    want, level = test.stretch_score(S)
    s = ShiftStretch(4.0)
    for x in S:
        v = s.step("B", x, test)[1]
    assert v is not None and v.ratio == pytest.approx(want / test.stretch_threshold, rel=1e-6)
    assert v.level == pytest.approx(level, rel=1e-12)


@settings(max_examples=25, derandomize=True, deadline=None)
@given(seed=st.integers(0, 10_000), shift=st.floats(0.0, 30.0), noise=st.floats(0.3, 3.0),
       gaits=st.lists(st.sampled_from("BD"), min_size=12, max_size=12))
def test_the_stretchs_own_packet_scores_and_verdicts_are_the_tests(
        seed: int, shift: float, noise: float, gaits: list[str]) -> None:
    """ShiftStretch.step scores each packet from its ring (the packet's row beside the
    stretch's): the same score as ``UnknownTest.score`` and the same verdict as
    ``stretch_score`` on the last W packets of the gait, across gait changes and after a
    packet it cannot score (which restarts the stretch)."""
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    other = fit_unknown_test(*_clusters20(seed=3))
    tests = {"B": test, "D": other}
    rng = np.random.default_rng(seed)
    S = rng.normal(0.0, noise, (12, X.shape[1])) + shift * AXIS2 + X[:5].mean(axis=0)
    S[7] = np.nan if seed % 3 == 0 else S[7]
    s = ShiftStretch(4.0)
    run: list[np.ndarray] = []
    w = test.stretch_window
    last: str | None = None
    for g, x in zip(gaits, S, strict=True):
        if run and (g != last or not np.isfinite(run[-1]).all()):
            run = []
        last = g
        run.append(x)
        score, v = s.step(g, x, tests[g])
        if not np.isfinite(x).all():
            assert v is None and not np.isfinite(score)
            continue
        assert score == pytest.approx(tests[g].score(x), rel=1e-9, abs=1e-9)
        if len(run) < w:
            assert v is None
        else:
            want, level = tests[g].stretch_score(np.array(run[-w:]))
            assert v is not None
            assert v.ratio == pytest.approx(want / tests[g].stretch_threshold, rel=1e-6)
            assert v.level == pytest.approx(level, rel=1e-9)


def test_a_copied_stretch_goes_on_as_the_original() -> None:
    """An engine snapshot deep-copies the stretch: the copy's ring is its own (views of its
    own matrix, not of the original's), and both give the same verdicts from there on."""
    import copy

    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    rng = np.random.default_rng(4)
    S = rng.normal(0.0, 1.0, (9, X.shape[1])) + X[:5].mean(axis=0)
    s = ShiftStretch()
    for x in S[:3]:
        s.step("B", x, test)
    c = copy.deepcopy(s)
    assert c._ring is c._rings["B"] and c._ring is not s._ring and c._ring.test is test
    a = [s.step("B", x, test) for x in S[3:]]
    b = [c.step("B", x, test) for x in S[3:]]
    assert a == b and a[-1][1] is not None


def test_project_gives_the_classifiers_features_and_an_unjudged_packet_leaves_no_trace(
) -> None:
    """The engine puts a packet into the stretch before the classifier names it, and takes
    the classifier's features from the same product. A packet the classifier then drops
    (here: NaN) is never judged, and the stretch goes on as if it had not come: each score
    is ``UnknownTest.score``, each verdict ``stretch_score`` of the last W judged packets."""
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    w = test.stretch_window
    rng = np.random.default_rng(5)
    S = X[:5].mean(axis=0) + rng.normal(0.0, 1.0, (16, D2))
    S[8:] += 25.0 * AXIS2  # a shifted stretch at the end, so some verdicts say unknown
    matrix, offset = rng.normal(size=(D2, 2)), rng.normal(size=2)
    s = ShiftStretch()
    verdicts = []
    for i, x in enumerate(S):
        if i in (3, 8):
            bad = x.copy()
            bad[4] = np.nan
            f_bad, _ = s.project("B", bad, test, (matrix, offset))
            assert not np.all(np.isfinite(f_bad))
        f, values = s.project("B", x, test, (matrix, offset))
        np.testing.assert_allclose(f, x @ matrix - offset, rtol=1e-12, atol=1e-12)
        assert values == f.tolist()
        score, verdict = s.judge("c0")
        assert score == pytest.approx(test.score(x), rel=1e-9, abs=1e-12)
        assert (verdict is None) == (i < w - 1)
        if verdict is not None:
            ratio, level = test.stretch_score(S[i - w + 1:i + 1])
            assert verdict.ratio == pytest.approx(ratio / test.stretch_threshold, rel=1e-6)
            assert verdict.level == pytest.approx(level, rel=1e-9)
            verdicts.append(verdict.unknown)
    assert True in verdicts and False in verdicts
    with pytest.raises(RuntimeError, match="project"):
        s.judge("c0")


def test_a_discarded_packet_does_not_restart_the_stretch() -> None:
    """A packet of another gait switches the stretch to that gait's ring in ``project``; if
    the classifier drops it (``discard``), or ``project`` fails on it, the stretch of the
    gait walked goes on: its next packets still get verdicts, none restarts the window."""
    X, y = _clusters20()
    test = fit_unknown_test(X, y)
    other = fit_unknown_test(*_clusters20(seed=1))
    w = test.stretch_window
    rng = np.random.default_rng(8)
    S = X[:5].mean(axis=0) + rng.normal(0.0, 1.0, (12, D2))
    s = ShiftStretch()
    for i, x in enumerate(S):
        if i == 6:
            s.project("A", np.full(D2, np.nan), other)  # another gait's packet, dropped
            s.discard()
        if i == 8:
            with pytest.raises(ValueError):
                s.project("A", np.zeros(3), other)  # the wrong size: project fails
            s.discard()
        s.project("B", x, test)
        score, verdict = s.judge("c0")
        assert score == pytest.approx(test.score(x), rel=1e-9, abs=1e-12)
        assert (verdict is None) == (i < w - 1), i
        if verdict is not None:
            ratio, _ = test.stretch_score(S[i - w + 1:i + 1])
            assert verdict.ratio == pytest.approx(ratio / test.stretch_threshold, rel=1e-6)

def _test_and_big(d: int, spread: float) -> tuple[UnknownTest, np.ndarray, np.ndarray,
                                                 np.random.Generator, float]:
    """A fitted test and a packet whose z.z and y.y overflow to inf while its distance to
    cluster 0 does not (the whitener's smallest singular value is below 1): its residual is
    inf - inf = NaN, which must spoil its score as in ``UnknownTest.score``."""
    rng = np.random.default_rng(0)
    n = 400
    lab = (np.arange(n) // 20) % 2
    ones = np.ones(d) / math.sqrt(d)
    ax = np.r_[1.0, -1.0, np.zeros(d - 2)] / math.sqrt(2)
    X = (rng.normal(0, 1, (n, d)) * 0.3 + rng.normal(0, spread, (n, 1)) * ones
         + 3.0 * lab[:, None] * ax)
    test = fit_unknown_test(X, lab)
    P = (test.matrix * test.scale[:, None]).T          # y = P z, rows orthonormal
    _, s, vt = np.linalg.svd(test.whiteners[0])
    # |y|^2 = f * DBL_MAX with f * s_min^2 < 1: y.y and z.z overflow, d2 to cluster 0 does not
    f = 0.5 / s[-1] ** 2
    y = vt[-1] * math.sqrt(np.finfo(float).max) * math.sqrt(f)
    big = test.mean + test.scale * (P.T @ y)
    base = X[lab == 0][:5].mean(axis=0)
    return test, big, base, rng, f


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning",
                            "ignore:invalid value:RuntimeWarning")
def test_an_overflowing_packet_is_not_scored_finite() -> None:
    test, big, base, rng, _ = _test_and_big(60, 10.0)
    assert not math.isfinite(test.score(big))
    s = ShiftStretch()
    for x in [base + rng.normal(0, 0.3, base.size) for _ in range(2)]:
        s.step("B", x, test, label="c0")
    score, verdict = s.step("B", big, test, label="c0")
    assert verdict is None
    assert not math.isfinite(score), score  # (a NaN clamped to 0 gave ~7.5e306)
    assert s._rows_n == 0  # the stretch starts afresh


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning",
                            "ignore:invalid value:RuntimeWarning")
def test_a_stretch_holding_an_overflowing_packet_gets_no_verdict() -> None:
    test, big, base, rng, f = _test_and_big(60, 10.0)
    w = test.stretch_window
    assert f > w * w                                # the mean's y.y overflows too
    s = ShiftStretch()
    seq = [base + rng.normal(0, 0.3, base.size) for _ in range(2)] + [big] + [
        base + rng.normal(0, 0.3, base.size) for _ in range(w - 1)]
    verdicts = [s.step("B", x, test, label="c0")[1] for x in seq]
    # no verdict until W packets after the restart at `big` (a NaN clamped to 0 gave
    # "known" verdicts, ratio ~0.57, on the stretches holding it, and raised known_level)
    assert verdicts[: 3 + w - 1] == [None] * (3 + w - 1), verdicts
    assert s.known_level == 1.0
