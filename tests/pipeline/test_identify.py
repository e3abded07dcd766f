"""Terrain decision strategies and the Bayes filter: hand-computed cases and invariants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.identify.bayes import (
    BayesTerrainFilter,
    bayes_step,
    confusion_likelihood,
    posterior_likelihood,
    transition_matrix,
)
from pipeline.identify.trust import fit_temperature, temper
from pipeline.identify.window import (
    WindowIdentifier,
    certainty,
    consecutive_similarity,
    identify_sequence,
    max_appearance,
)

T2 = ("grass", "dry_sand")
T3 = ("concrete", "grass", "dry_sand")


# ------------------------------------------------------------------ the three thesis rules


def test_max_appearance_majority() -> None:
    post = np.array([[0.9, 0.1, 0.0], [0.2, 0.7, 0.1], [0.6, 0.3, 0.1]])
    assert max_appearance([0, 1, 0], post) == 0


def test_max_appearance_tie_prefers_previous_then_mean_posterior() -> None:
    # Labels 0, 1, 2 once each: a three-way tie.
    post = np.array([[0.5, 0.3, 0.2], [0.1, 0.8, 0.1], [0.2, 0.2, 0.6]])
    # Previous decision among the tied labels -> kept (a tie is no evidence of a change).
    assert max_appearance([0, 1, 2], post, previous=2) == 2
    # No usable previous: highest mean posterior: means (0.267, 0.433, 0.3) -> 1.
    assert max_appearance([0, 1, 2], post, previous=None) == 1
    # Equal means among tied labels -> the most recent of them.
    flat = np.full((2, 2), 0.5)
    assert max_appearance([0, 1], flat) == 1
    assert max_appearance([1, 0], flat) == 0


def test_certainty_is_highest_mean_posterior_not_majority() -> None:
    # Majority says 0 (two weak votes); certainty says 1 (one very sure packet).
    post = np.array([[0.55, 0.45], [0.55, 0.45], [0.0, 1.0]])
    # means: 0.367 vs 0.633
    assert max_appearance([0, 0, 1], post) == 0
    assert certainty(post) == 1


def test_consecutive_similarity_needs_agreement() -> None:
    assert consecutive_similarity([1, 1, 1], previous=0) == 1
    assert consecutive_similarity([1, 0, 1], previous=0) == 0
    assert consecutive_similarity([1, 0, 1], previous=None) is None


def test_window_identifier_waits_for_dps_and_reports() -> None:
    ident = WindowIdentifier(T2, strategy="max_appearance", dps=3)
    assert ident.update({"grass": 0.9, "dry_sand": 0.1}) is None
    assert ident.update({"grass": 0.8, "dry_sand": 0.2}) is None
    out = ident.update({"grass": 0.3, "dry_sand": 0.7})
    assert out is not None
    assert out.terrain == "grass" and out.packets_used == 3 and out.strategy == "max_appearance"
    assert out.confidence == pytest.approx(2 / 3)
    assert out.posteriors["grass"] == pytest.approx((0.9 + 0.8 + 0.3) / 3)
    assert out.changed
    # Two dry-sand packets now outvote the remaining grass one.
    out = ident.update({"grass": 0.2, "dry_sand": 0.8})
    assert out is not None and out.terrain == "dry_sand" and out.changed


def test_window_identifier_consecutive_similarity_keeps_previous() -> None:
    ident = WindowIdentifier(T2, strategy="consecutive_similarity", dps=2)
    assert ident.update([0.9, 0.1]) is None
    first = ident.update([0.8, 0.2])
    assert first is not None and first.terrain == "grass"
    held = ident.update([0.1, 0.9])  # window (grass, dry): disagree -> keep grass
    assert held is not None and held.terrain == "grass" and not held.changed
    flipped = ident.update([0.2, 0.8])
    assert flipped is not None and flipped.terrain == "dry_sand" and flipped.changed


def test_window_identifier_label_overrides_argmax_and_validates() -> None:
    ident = WindowIdentifier(T2, strategy="max_appearance", dps=1)
    out = ident.update([0.6, 0.4], label="dry_sand")
    assert out is not None and out.terrain == "dry_sand"
    with pytest.raises(ValueError, match="not one of"):
        ident.update([0.6, 0.4], label="lava")
    with pytest.raises(ValueError, match="strategy"):
        WindowIdentifier(T2, strategy="vote")
    with pytest.raises(ValueError, match="dps"):
        WindowIdentifier(T2, dps=0)
    with pytest.raises(ValueError, match="shape"):
        ident.update([0.2, 0.3, 0.5])


# ------------------------------------------------------------------ Bayes filter by hand


def test_transition_matrix() -> None:
    t = transition_matrix(3, 0.8)
    assert np.allclose(t, [[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8]])
    assert np.allclose(transition_matrix(1, 0.8), [[1.0]])


def test_bayes_recursion_two_terrains_three_packets_by_hand() -> None:
    """Persistence 0.8, uniform start, floor 0.02, posteriors used as likelihoods.

    packet 1: p = (0.9, 0.1). predict (0.5, 0.5); x L -> (0.45, 0.05) -> (0.9, 0.1).
    packet 2: p = (0.3, 0.7). predict (0.9*0.8+0.1*0.2, 0.9*0.2+0.1*0.8) = (0.74, 0.26);
              x L -> (0.222, 0.182) -> (0.549505, 0.450495).
    packet 3: p = (0.05, 0.95). predict (0.549505*0.8+0.450495*0.2, ...) = (0.529703, 0.470297);
              x L -> (0.026485, 0.446782) -> (0.055962, 0.944038).
    """
    f = BayesTerrainFilter(T2, persistence=0.8, confidence=0.9, likelihood_floor=0.02)
    out1 = f.update([0.9, 0.1])
    assert np.allclose(f.belief, [0.9, 0.1])
    assert out1 is not None and out1.terrain == "grass" and out1.confidence == pytest.approx(0.9)
    out2 = f.update([0.3, 0.7])
    assert np.allclose(f.belief, [0.549505, 0.450495], atol=1e-6)
    # Nothing is confident now: the grass decision stands on the packets since it was made.
    assert out2 is not None and out2.terrain == "grass" and not out2.changed
    assert out2.confidence == pytest.approx(0.549505, abs=1e-6)
    out3 = f.update([0.05, 0.95])
    assert np.allclose(f.belief, [0.055962, 0.944038], atol=1e-6)
    assert out3 is not None and out3.terrain == "dry_sand" and out3.changed
    assert out3.packets_used == 1
    assert out3.posteriors["dry_sand"] == pytest.approx(0.944038, abs=1e-6)


def test_bayes_class_prior_divides_posteriors() -> None:
    # A classifier trained on 75 % grass: p(c|x) = (0.6, 0.4) is evidence *for* dry sand.
    like = posterior_likelihood(np.array([0.6, 0.4]), np.array([0.75, 0.25]), 0.02)
    assert np.allclose(like, [0.8, 1.6])
    f = BayesTerrainFilter(T2, persistence=0.8, confidence=0.6)
    out = f.update({"grass": 0.6, "dry_sand": 0.4}, class_prior={"grass": 0.75, "dry_sand": 0.25})
    assert out is not None and out.terrain == "dry_sand"
    assert out.confidence == pytest.approx(1.6 / 2.4)


def test_bayes_floor_bounds_one_packet() -> None:
    f = BayesTerrainFilter(T2, persistence=0.8, confidence=0.9, likelihood_floor=0.02)
    f.update([1.0, 0.0])  # kNN-style zero is floored, not fatal
    assert np.allclose(f.belief, [1 / 1.02, 0.02 / 1.02])
    f.update([0.0, 1.0])
    assert np.all(f.belief > 0) and np.isclose(f.belief.sum(), 1.0)


def test_bayes_confusion_likelihood() -> None:
    conf = np.array([[0.9, 0.1], [0.2, 0.8]])  # p(label | true)
    assert np.allclose(confusion_likelihood(1, conf, 0.02), [0.1, 0.8])
    f = BayesTerrainFilter(T2, persistence=0.8, confidence=0.5)
    out = f.update([0.4, 0.6], label="dry_sand", confusion=conf)
    # predict (0.5, 0.5) x (0.1, 0.8) -> (1/9, 8/9)
    assert out is not None and out.confidence == pytest.approx(8 / 9)


def test_bayes_skip_predicts_towards_uniform() -> None:
    f = BayesTerrainFilter(T2, persistence=0.8)
    f.update([0.99, 0.01])
    b = f.belief
    f.skip()
    assert np.allclose(f.belief, b @ transition_matrix(2, 0.8))


def test_bayes_decides_after_one_clear_packet_where_majority_needs_two() -> None:
    steady = [[0.98, 0.02]] * 10
    change = [[0.02, 0.98]] * 3
    f = BayesTerrainFilter(T2, persistence=0.8, confidence=0.9)
    w = WindowIdentifier(T2, strategy="max_appearance", dps=3)
    for p in steady:
        f.update(p)
        w.update(p)
    bayes = [f.update(p).terrain for p in change]  # type: ignore[union-attr]
    window = [w.update(p).terrain for p in change]  # type: ignore[union-attr]
    assert bayes == ["dry_sand"] * 3
    assert window == ["grass", "dry_sand", "dry_sand"]


def test_bayes_state_roundtrip() -> None:
    f = BayesTerrainFilter(T3)
    f.update([0.7, 0.2, 0.1])
    state = f.get_state()
    a = f.update([0.1, 0.1, 0.8])
    f.set_state(state)
    b = f.update([0.1, 0.1, 0.8])
    assert a == b


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3), min_size=1, max_size=30),
    st.floats(0.05, 0.95),
)
def test_bayes_belief_stays_a_distribution(rows: list[list[float]], persistence: float) -> None:
    f = BayesTerrainFilter(T3, persistence=persistence)
    for r in rows:
        f.update(r)
        b = f.belief
        assert np.all(np.isfinite(b)) and np.all(b >= 0) and np.isclose(b.sum(), 1.0)


def test_bayes_step_ignores_useless_likelihood() -> None:
    b = np.array([0.7, 0.3])
    t = transition_matrix(2, 0.9)
    assert np.allclose(bayes_step(b, np.zeros(2), t), b @ t)


# ------------------------------------------------------------------ sequences


def test_identify_sequence_alternating_ts2() -> None:
    """Terrain alternates every 2 packets (Ts = 2 < DPs = 3), perfect-ish classifier."""
    truth = np.array([0, 0, 1, 1] * 10)
    post = np.where(truth[:, None] == np.arange(2), 0.97, 0.03)
    maj, _ = identify_sequence(post, T2, strategy="max_appearance", dps=3)
    bay, conf = identify_sequence(post, T2, strategy="bayes")
    maj_err = np.mean(maj[3:] != truth[3:])
    bay_err = np.mean(bay[3:] != truth[3:])
    assert maj_err >= 0.45  # the thesis rule fails when Ts < DPs
    assert bay_err == 0.0
    assert np.all(conf[3:] >= 0.9)


def test_identify_sequence_nan_row_is_skipped_and_undecided_is_minus_one() -> None:
    post = np.array([[0.9, 0.1], [np.nan, np.nan], [0.9, 0.1], [0.9, 0.1]])
    dec, conf = identify_sequence(post, T2, strategy="max_appearance", dps=3)
    assert dec.tolist() == [-1, -1, -1, 0]
    assert np.isnan(conf[0]) and conf[3] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="shape"):
        identify_sequence(np.zeros((3, 3)), T2, strategy="bayes")


# ------------------------------------------------------------------ learned persistence


def _alternating(ts: int, n: int, rng: np.random.Generator, sep: float = 3.0) -> tuple:
    """Terrain alternating every ``ts`` packets; trusted posteriors of a 1-D Gaussian
    feature (means 0 and ``sep``, unit variance): p(1|x) = sigmoid(sep * (x - sep / 2))."""
    truth = (np.arange(n) // ts) % 2
    x = rng.normal(truth * sep, 1.0)
    p1 = 1.0 / (1.0 + np.exp(-sep * (x - sep / 2)))
    return truth, np.column_stack([1 - p1, p1])


def test_mixture_learns_how_persistent_the_course_is() -> None:
    rng = np.random.default_rng(1)
    fast = BayesTerrainFilter(T2)
    slow = BayesTerrainFilter(T2)
    _, p_fast = _alternating(2, 200, rng)
    _, p_slow = _alternating(50, 200, rng)
    for a, b in zip(p_fast, p_slow, strict=True):
        fast.update(a)
        slow.update(b)
    grid = np.array(fast.persistence)
    assert grid[np.argmax(fast.weights)] <= 0.75
    assert grid[np.argmax(slow.weights)] >= 0.9
    assert np.isclose(fast.weights.sum(), 1.0) and np.all(fast.weights > 0)


@pytest.mark.parametrize("ts", [1, 2, 3, 5, 10, 20, 50, 100])
def test_bayes_gait_choice_error_not_above_majority(ts: int) -> None:
    """The design target on trusted posteriors: error <= the thesis rule at every Ts,
    and <= half of it at Ts = 2 (seeded, 3000 packets; first 50 are burn-in)."""
    rng = np.random.default_rng(ts)
    truth, post = _alternating(ts, 3000, rng)
    maj, _ = identify_sequence(post, T2, strategy="max_appearance", dps=3)
    bay, _ = identify_sequence(post, T2, strategy="bayes")
    e_maj = np.mean(maj[50:] != truth[50:])
    e_bay = np.mean(bay[50:] != truth[50:])
    assert e_bay <= e_maj
    if ts == 2:
        assert e_bay <= e_maj / 2


def test_fit_temperature_undoes_overconfidence() -> None:
    rng = np.random.default_rng(3)
    truth, trusted = _alternating(5, 4000, rng)
    overconfident = temper(trusted, 1 / 4.0)  # posteriors ** 4: far too sure
    t = fit_temperature(overconfident, truth)
    assert 2.5 <= t <= 6.0
    assert fit_temperature(trusted, truth) == pytest.approx(1.0, rel=0.35)
    with pytest.raises(ValueError, match="labels"):
        fit_temperature(trusted, truth + 5)


def test_bayes_drops_a_refuted_decision_for_the_best_guess() -> None:
    """Three terrains; the classifier cannot tell grass from dry sand. After concrete the
    belief splits between those two (neither reaches the confidence): the concrete decision
    must not stand on a belief near zero."""
    f = BayesTerrainFilter(T3, persistence=0.9, confidence=0.6)
    for _ in range(5):
        f.update([0.96, 0.02, 0.02])
    assert f.terrain == "concrete"
    outs = [f.update([0.02, 0.49, 0.49]) for _ in range(6)]
    last = outs[-1]
    assert last is not None and last.terrain in ("grass", "dry_sand")
    assert last.confidence < 0.6  # a best guess, not a confident decision
    # A weakly contrary packet leaves concrete credible (>= 0.4): the decision holds.
    g = BayesTerrainFilter(T3, persistence=0.9, confidence=0.6)
    for _ in range(5):
        g.update([0.96, 0.02, 0.02])
    held = g.update([0.3, 0.35, 0.35])
    assert held is not None and held.terrain == "concrete" and not held.changed
