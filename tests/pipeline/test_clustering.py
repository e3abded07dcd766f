"""TimeDependentClustering: the cost by hand, gradients, invariants, fits, sklearn contract."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import check_grad
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from pipeline.clustering.baselines import KMeansBaseline
from pipeline.clustering.estimator import (
    MIN_PAIRS,
    R_FLOOR,
    TimeDependentClustering,
    cost_and_grad,
    feature_weights,
    flip_polish,
    knn_graph,
    knn_objective,
    linear_objective,
    pair_mask,
    time_dependent_cost,
)
from pipeline.clustering.naming import apply_names, matched_accuracy, name_clusters


def blobs(n: int, n_classes: int, sep: float, *, run: int = 30, seed: int = 0
          ) -> tuple[np.ndarray, np.ndarray]:
    """2-D unit Gaussians on a circle (neighbours ``sep`` apart) visited in runs."""
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * np.arange(n_classes) / n_classes
    means = np.stack([np.cos(ang), np.sin(ang)], 1) * sep / (2 * np.sin(np.pi / n_classes))
    y: list[int] = []
    c = 0
    while len(y) < n:
        y += [c] * int(rng.integers(run // 2, 2 * run))
        c = int((c + rng.integers(1, n_classes)) % n_classes)
    labels = np.array(y[:n])
    return means[labels] + rng.normal(size=(n, 2)), labels


P4 = np.array([[0.9, 0.1], [0.8, 0.2], [0.3, 0.7], [0.2, 0.8]])


def test_cost_by_hand_four_samples_two_classes() -> None:
    # Class 0: differences -0.1, -0.5, -0.1 -> 0.01 + 0.25 + 0.01 = 0.27.
    # Mean 0.55, deviations +-0.35, +-0.25 -> variance (2*0.1225 + 2*0.0625) / 4 = 0.0925.
    # Class 1 mirrors class 0. Cost = 2 * 0.27 / 0.0925^2.
    assert time_dependent_cost(P4) == pytest.approx(2 * 0.27 / 0.0925**2, rel=1e-9)


def test_cost_by_hand_with_groups() -> None:
    # Groups [a, a, b, b]: only the pairs (0, 1) and (2, 3): 0.01 + 0.01 per class.
    assert time_dependent_cost(P4, groups=["a", "a", "b", "b"]) == pytest.approx(
        2 * 0.02 / 0.0925**2, rel=1e-9)
    # The variance still runs over all four samples: a constant-in-time split is cheap.
    assert time_dependent_cost(P4, groups=[0, 1, 2, 3]) == pytest.approx(0.0, abs=1e-9)


def test_hard_labels_count_switches() -> None:
    # Labels a a b b a a: class a switches twice, variance 2/9; same for b.
    P = np.eye(2)[[0, 0, 1, 1, 0, 0]]
    var = (2 / 3) * (1 / 3)
    assert time_dependent_cost(P) == pytest.approx(2 * 2 / var**2, rel=1e-9)


def test_gradient_wrt_posteriors() -> None:
    rng = np.random.default_rng(0)
    P = rng.uniform(size=(12, 3))
    mask = pair_mask(12, [0] * 5 + [1] * 7)
    for reg in (0.0, 0.1):
        def f(p: np.ndarray, reg: float = reg) -> float:
            return cost_and_grad(p.reshape(12, 3), mask, reg=reg)[0]

        def g(p: np.ndarray, reg: float = reg) -> np.ndarray:
            return cost_and_grad(p.reshape(12, 3), mask, reg=reg)[1].ravel()

        p0 = P.ravel()
        assert check_grad(f, g, p0) / np.linalg.norm(g(p0)) < 1e-5


@pytest.mark.parametrize("steepness", [1.0, 10.0])
def test_gradient_linear_objective(steepness: float) -> None:
    X, _ = blobs(40, 3, 3.0, run=5)
    X = (X - X.mean(0)) / X.std(0)
    mask = pair_mask(40, None)
    theta = np.random.default_rng(1).normal(size=2 * 3 + 3)

    def f(t: np.ndarray) -> float:
        return linear_objective(t, X, mask, 3, steepness)[0]

    def g(t: np.ndarray) -> np.ndarray:
        return linear_objective(t, X, mask, 3, steepness)[1]

    assert check_grad(f, g, theta) / np.linalg.norm(g(theta)) < 1e-5


def test_gradient_knn_objective() -> None:
    X, _ = blobs(30, 2, 3.0, run=5)
    A = knn_graph(X, 3)
    mask = pair_mask(30, None)
    u = np.random.default_rng(2).normal(size=30 * 2)

    def f(v: np.ndarray) -> float:
        return knn_objective(v, A, A.T.tocsr(), mask, 2)[0]

    def g(v: np.ndarray) -> np.ndarray:
        return knn_objective(v, A, A.T.tocsr(), mask, 2)[1]

    assert check_grad(f, g, u) / np.linalg.norm(g(u)) < 1e-5


def test_knn_graph_is_row_stochastic_and_matches_predict() -> None:
    X = np.array([[0.0], [1.0], [1.1], [5.0], [6.0]])
    A = knn_graph(X, 2).toarray()
    np.testing.assert_allclose(A.sum(axis=1), 1.0)
    # Each row: the point itself and its nearest other point.
    assert A[0].tolist() == [0.5, 0.5, 0, 0, 0]
    assert A[3].tolist() == [0, 0, 0, 0.5, 0.5]


posteriors = st.integers(4, 20).flatmap(lambda n: st.integers(2, 4).flatmap(
    lambda c: arrays(np.float64, (n, c), elements=st.floats(0.01, 1.0))))


@settings(max_examples=40, deadline=None)
@given(P=posteriors, data=st.data())
def test_cost_invariant_to_class_permutation(P: np.ndarray, data: st.DataObject) -> None:
    P = P / P.sum(axis=1, keepdims=True)
    assume(P.var(axis=0).min() > 1e-4)
    perm = data.draw(st.permutations(range(P.shape[1])))
    assert time_dependent_cost(P[:, perm]) == pytest.approx(time_dependent_cost(P), rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(P=posteriors, data=st.data())
def test_no_difference_crosses_a_group_boundary(P: np.ndarray, data: st.DataObject) -> None:
    P = P / P.sum(axis=1, keepdims=True)
    assume(P.var(axis=0).min() > 1e-4)  # the cost is undefined for a constant class
    n = P.shape[0]
    cuts = sorted(data.draw(st.sets(st.integers(1, n - 1), max_size=3)))
    groups = np.zeros(n, dtype=int)
    for c in cuts:
        groups[c:] += 1
    # Sum formula: per-group squared differences, variance over everything.
    var = P.var(axis=0)
    S = np.zeros(P.shape[1])
    for g in np.unique(groups):
        block = P[groups == g]
        S += (np.diff(block, axis=0) ** 2).sum(axis=0)
    expected = float(np.sum(S / var**2))
    got = time_dependent_cost(P, groups)
    assert got == pytest.approx(expected, rel=1e-6)
    # Reordering whole groups changes nothing either.
    order = np.concatenate([np.flatnonzero(groups == g) for g in np.unique(groups)[::-1]])
    assert time_dependent_cost(P[order], groups[order]) == pytest.approx(got, rel=1e-9)


@pytest.mark.parametrize("classifier", ["linear", "knn"])
def test_two_blobs_are_found(classifier: str) -> None:
    X, y = blobs(400, 2, 4.0, seed=1)
    m = TimeDependentClustering(2, classifier=classifier, random_state=0, n_restarts=3).fit(X)
    assert np.unique(m.labels_).size == 2
    assert matched_accuracy(m.labels_, y) > 0.95
    assert matched_accuracy(m.predict(X), y) > 0.95
    P = m.predict_proba(X)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    assert m.labels_[0] == 0  # classes numbered by first appearance


def test_four_blobs_use_all_classes_and_beat_chance_by_far() -> None:
    X, y = blobs(600, 4, 5.0, seed=4)
    m = TimeDependentClustering(4, random_state=0, n_restarts=3).fit(X)
    assert np.unique(m.predict(X)).size == 4
    assert matched_accuracy(m.predict(X), y) > 0.95


@pytest.mark.parametrize("classifier", ["linear", "knn"])
def test_time_order_beats_the_largest_variance_split(classifier: str) -> None:
    """The largest spread is i.i.d. noise; only the time runs reveal the classes.

    k-means (time-blind) cuts along the noisy axis; the time cost cuts along the one whose
    value persists over runs.
    """
    rng = np.random.default_rng(8)
    _, y = blobs(600, 2, 3.0, seed=8, run=40)
    X = np.column_stack([rng.normal(scale=4.0, size=600), 3.0 * y + rng.normal(size=600)])
    m = TimeDependentClustering(2, classifier=classifier, random_state=0, n_restarts=3).fit(X)
    km = KMeansBaseline(2, random_state=0).fit(X)
    assert matched_accuracy(km.labels_, y) < 0.75
    assert matched_accuracy(m.predict(X), y) > 0.9


def test_feature_weights_by_hand() -> None:
    """max(r_j, R_FLOOR) / sd_j, normalised to unit RMS spread: a feature that alternates
    (r < 0) counts the floor, a constant one 0; two persistent ones weigh r / sd."""
    up = np.repeat([0.0, 1.0], 12)  # sd 0.5; 23 pairs, one across the step: r = 21 / 23
    X = np.column_stack([up, 10 * up, np.tile([0.0, 1.0], 12), np.full(24, 3.0)])
    w = feature_weights(X, pair_mask(24, None))
    r = 21 / 23
    raw = np.array([r / 0.5, r / 5.0, R_FLOOR / 0.5, 0.0])
    spread = raw * np.array([0.5, 5.0, 0.5, 0.0])
    np.testing.assert_allclose(w, raw / np.sqrt(np.mean(spread ** 2)))
    assert w[2] < w[0] / 500 and w[3] == 0.0
    # fewer than MIN_PAIRS consecutive pairs say nothing: plain standardising, each live
    # feature at one spread
    groups = np.concatenate([np.repeat(np.arange(5), 2), np.arange(5, 19)])
    assert int(pair_mask(24, groups).sum()) == 5 < MIN_PAIRS
    few = feature_weights(X, pair_mask(24, groups))
    np.testing.assert_allclose(few[:3] * [0.5, 5.0, 0.5], few[0] * 0.5)
    assert few[3] == 0.0
    # no feature persists: plain standardising (nothing to prefer one by)
    alt = np.column_stack([np.tile([0.0, 1.0], 12), np.tile([0.0, 2.0], 12)])
    np.testing.assert_allclose(feature_weights(alt, pair_mask(24, None)) * [0.5, 1.0], 1.0)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(-12, 12), min_size=3, max_size=3))
def test_linear_clusters_do_not_depend_on_the_features_units(powers: list[int]) -> None:
    """Each feature scaled by its own power of two (exact in floating point: metres or
    millimetres, counts or g) gives the same clusters and posteriors."""
    X, _ = blobs(240, 3, 3.0, seed=5)
    X = np.column_stack([X, np.random.default_rng(5).normal(size=240)])
    scale = np.ldexp(1.0, powers)
    a = TimeDependentClustering(3, random_state=0, n_restarts=2).fit(X)
    b = TimeDependentClustering(3, random_state=0, n_restarts=2).fit(X * scale)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_allclose(a.predict_proba(X), b.predict_proba(X * scale), atol=1e-12)


@pytest.mark.parametrize("classifier", ["linear", "knn"])
def test_common_scaling_is_for_principal_axes_and_depends_on_units(classifier: str) -> None:
    """``scaling="common"`` (the product's, on principal axes) lets the widest feature
    decide: the terrain in a narrow feature beside wide noise is lost, as before the
    weights; the default finds it with either classifier."""
    rng = np.random.default_rng(4)
    _, y = blobs(400, 2, 3.0, seed=4, run=40)
    X = np.column_stack([0.05 * y + 0.01 * rng.normal(size=400),
                         rng.normal(scale=300.0, size=(400, 2))])
    common = TimeDependentClustering(2, classifier=classifier, random_state=0, n_restarts=3,
                                     scaling="common").fit(X)
    ours = TimeDependentClustering(2, classifier=classifier, random_state=0,
                                   n_restarts=3).fit(X)
    assert matched_accuracy(common.predict(X), y) < 0.7
    assert matched_accuracy(ours.predict(X), y) > 0.95


def test_a_small_spread_feature_that_persists_is_used_among_large_unit_noise() -> None:
    """Terrain in a small unit (a current in A, spread ~0.05) beside wide features in
    other units that do not persist (vibration counts): clustered on the small one. With
    one common RMS scale (before) its weights could not reach it: accuracy ~chance."""
    rng = np.random.default_rng(3)
    _, y = blobs(500, 2, 3.0, seed=3, run=40)
    X = np.column_stack([0.05 * y + 0.01 * rng.normal(size=500),
                         rng.normal(scale=300.0, size=(500, 2))])
    m = TimeDependentClustering(2, random_state=0, n_restarts=3).fit(X)
    assert matched_accuracy(m.labels_, y) > 0.95
    assert m.x_weight_[0] > 100 * m.x_weight_[1:].max()


@pytest.mark.parametrize("classifier", ["linear", "knn"])
def test_units_ten_orders_apart_and_extreme_magnitudes_give_the_same_clusters(
        classifier: str) -> None:
    """The terrain in a feature 1e10 times narrower than a noise feature (a current in kA
    beside counts), and the whole array at 1e-170 or 1e160: the same clusters, found."""
    rng = np.random.default_rng(6)
    _, y = blobs(300, 2, 3.0, seed=6, run=40)
    X = np.column_stack([y + 0.2 * rng.normal(size=300), rng.normal(size=300)])
    ref = TimeDependentClustering(2, classifier=classifier, random_state=0,
                                  n_restarts=2).fit(X).labels_
    assert matched_accuracy(ref, y) > 0.95
    for scale in ([1e-5, 1e5], [1e-170, 1e-170], [1e160, 1e160]):
        m = TimeDependentClustering(2, classifier=classifier, random_state=0,
                                    n_restarts=2).fit(X * np.asarray(scale))
        assert matched_accuracy(m.labels_, ref) > 0.99, scale


def test_features_that_cannot_be_weighed_are_refused_with_the_reason() -> None:
    X = np.column_stack([np.repeat([1.0, 1.0 + 1e-15], 25), np.full(50, 7.0)])
    with pytest.raises(ValueError, match="no feature varies beyond rounding"):
        TimeDependentClustering(2, n_restarts=1).fit(X)
    X = np.column_stack([np.repeat([0.0, 5e-324], 25), np.repeat([0.0, 1.0], 25)])
    with pytest.raises(ValueError, match="cannot be weighed in floating point"):
        TimeDependentClustering(2, n_restarts=1).fit(X)


def test_deterministic_per_random_state() -> None:
    X, _ = blobs(300, 3, 3.0, seed=2)
    for classifier in ("linear", "knn"):
        a = TimeDependentClustering(3, classifier=classifier, random_state=7,
                                    n_restarts=2).fit(X)
        b = TimeDependentClustering(3, classifier=classifier, random_state=7,
                                    n_restarts=2).fit(X)
        np.testing.assert_array_equal(a.labels_, b.labels_)
        np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
        assert a.cost_ == b.cost_


def test_groups_change_the_fit_input_not_the_interface() -> None:
    X, y = blobs(300, 2, 4.0, seed=3)
    groups = np.arange(300) // 50
    m = TimeDependentClustering(2, random_state=0, n_restarts=2).fit(X, groups=groups)
    assert matched_accuracy(m.labels_, y) > 0.95
    assert m.score_cost(X, groups) <= m.score_cost(X) + 1e-9


def test_sklearn_contract() -> None:
    est = TimeDependentClustering(3, classifier="knn", k=5, n_restarts=2, random_state=1)
    params = est.get_params()
    assert params["n_classes"] == 3 and params["k"] == 5 and params["classifier"] == "knn"
    twin = clone(est)
    assert twin.get_params() == params and twin is not est
    # No work or validation in __init__: bad values only fail in fit.
    bad = TimeDependentClustering(1, classifier="svm")
    with pytest.raises(NotFittedError):
        est.predict(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="classifier"):
        bad.fit(np.zeros((20, 2)))
    X, _ = blobs(60, 3, 5.0)
    assert est.fit(X) is est
    assert not any(k.endswith("_") for k in vars(clone(est)))


@pytest.mark.parametrize("kwargs, X, match", [
    ({"n_classes": 1}, np.zeros((50, 2)), "n_classes"),
    ({"n_classes": 4}, np.zeros((8, 2)), "at least 12 samples"),
    ({"n_classes": 2}, np.zeros(50), "2D array"),
    ({"n_classes": 2}, np.full((50, 2), np.nan), "NaN"),
    ({"n_classes": 2}, np.ones((50, 2)), "identical"),
    ({"n_classes": 2, "n_restarts": 0}, np.zeros((50, 2)), "n_restarts"),
    ({"n_classes": 2, "steepness": (0.0,)}, np.zeros((50, 2)), "steepness"),
    ({"n_classes": 2, "scaling": "minmax"}, np.zeros((50, 2)),
     r"scaling must be one of \['persistence', 'common'\], got 'minmax'"),
])
def test_bad_input_raises_value_error(kwargs: dict, X: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TimeDependentClustering(**kwargs).fit(X)


def test_bad_groups_and_wrong_feature_count() -> None:
    X, _ = blobs(40, 2, 4.0)
    with pytest.raises(ValueError, match="groups must have shape"):
        TimeDependentClustering(2).fit(X, groups=[0, 1])
    with pytest.raises(ValueError, match="no two consecutive"):
        TimeDependentClustering(2).fit(X, groups=np.arange(40))
    m = TimeDependentClustering(2, n_restarts=1, random_state=0).fit(X)
    with pytest.raises(ValueError, match="features"):
        m.predict(np.zeros((3, 5)))


def test_name_clusters_hungarian() -> None:
    pred = [0, 0, 1, 1, 1, 2, 2]
    true = ["sand", "sand", "grass", "grass", "sand", "tile", "tile"]
    assert name_clusters(pred, true) == {0: "sand", 1: "grass", 2: "tile"}
    # Greedy majority would name both clusters "sand"; Hungarian gives each its own.
    pred2 = [0, 0, 0, 1, 1, 1]
    true2 = ["sand", "sand", "grass", "sand", "sand", "grass"]
    m = name_clusters(pred2, true2)
    assert sorted(str(v) for v in m.values()) == ["grass", "sand"]
    # More clusters than terrains: the extra cluster takes its majority terrain.
    m3 = name_clusters([0, 0, 1, 1, 2], ["a", "a", "b", "b", "b"])
    assert m3 == {0: "a", 1: "b", 2: "b"}
    assert apply_names([2, 0], m3) == ["b", "a"]
    assert matched_accuracy([0, 0, 1, 1], ["x", "y", "y", "y"]) == 0.75
    with pytest.raises(ValueError, match="equal length"):
        name_clusters([0, 1], ["a"])


def test_flip_polish_reaches_a_true_local_optimum() -> None:
    """The incremental cost changes of the flip search agree with full recomputation."""
    X, _ = blobs(60, 3, 2.0, run=8, seed=9)
    A = knn_graph(X, 3)
    mask = pair_mask(60, np.arange(60) // 25)
    start = np.random.default_rng(0).integers(0, 3, size=60)

    def cost(lab: np.ndarray) -> float:
        return cost_and_grad(A @ np.eye(3)[lab], mask, reg=1 / 60)[0]

    out = flip_polish(start, A, mask, 3, max_passes=50)
    assert cost(out) < cost(start)
    base = cost(out)
    for i in range(60):
        for c in range(3):
            if c != out[i]:
                trial = out.copy()
                trial[i] = c
                assert cost(trial) >= base - 1e-9


def test_never_one_class_on_structured_data() -> None:
    X, y = blobs(300, 2, 4.0, seed=6)
    for classifier in ("linear", "knn"):
        m = TimeDependentClustering(3, classifier=classifier, random_state=0,
                                    n_restarts=2).fit(X)
        assert np.unique(m.predict(X)).size >= 2
        assert matched_accuracy(m.predict(X), y) > 0.9


# scikit-learn itself skips its array-API check unless SCIPY_ARRAY_API is set; we take
# numpy arrays only, so that one skip is expected (every other check runs).
@pytest.mark.filterwarnings("ignore:Skipping check check_array_api_input")
def test_scikit_learn_estimator_checks_linear() -> None:
    """The full scikit-learn estimator check suite (linear variant; the kNN variant fails
    only ``check_clustering``, which scores 50 shuffled blob points: no time order)."""
    from sklearn.utils.estimator_checks import check_estimator

    results = check_estimator(TimeDependentClustering(2, n_restarts=1, random_state=0),
                              on_fail=None)
    failed = [r["check_name"] for r in results if r["status"] == "failed"]
    assert failed == []
