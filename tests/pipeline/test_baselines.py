"""Baselines: k-means, Gaussian mixture, numpy HMM (cross-checked with hmmlearn), logistic."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from pipeline.clustering.baselines import (
    GaussianMixtureBaseline,
    HMMBaseline,
    KMeansBaseline,
    SupervisedLogistic,
    forward_backward,
)
from pipeline.clustering.naming import matched_accuracy


def runs(n: int, n_classes: int, sep: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * np.arange(n_classes) / n_classes
    means = np.stack([np.cos(ang), np.sin(ang)], 1) * sep
    y = np.repeat(rng.integers(0, n_classes, size=n // 25 + 1), 25)[:n]
    return means[y] + rng.normal(size=(n, 2)), y


def test_forward_backward_by_hand() -> None:
    # Two states, two steps; emissions b = [[0.5, 0.1], [0.2, 0.4]].
    start = np.array([0.6, 0.4])
    A = np.array([[0.7, 0.3], [0.2, 0.8]])
    b = np.array([[0.5, 0.1], [0.2, 0.4]])
    ll, gamma, xi = forward_backward(np.log(b), start, A)
    # Enumerate the four paths.
    paths = {(i, j): start[i] * b[0, i] * A[i, j] * b[1, j] for i in (0, 1) for j in (0, 1)}
    total = sum(paths.values())
    assert ll == pytest.approx(np.log(total))
    assert gamma[0, 0] == pytest.approx((paths[0, 0] + paths[0, 1]) / total)
    assert gamma[1, 1] == pytest.approx((paths[0, 1] + paths[1, 1]) / total)
    assert xi[0, 1] == pytest.approx(paths[0, 1] / total)
    assert xi.sum() == pytest.approx(1.0)


def _matching_hmmlearn(ours: HMMBaseline) -> GaussianHMM:
    h = GaussianHMM(n_components=ours.n_classes, covariance_type="full", n_iter=1,
                    init_params="", params="stmc", covars_prior=0.0, covars_weight=0.0,
                    min_covar=0.0)
    h.startprob_ = ours.startprob_.copy()
    h.transmat_ = ours.transmat_.copy()
    h.means_ = ours.means_.copy()
    h.covars_ = ours.covars_.copy()
    return h


def test_hmm_likelihood_posteriors_and_one_em_step_match_hmmlearn() -> None:
    X, _ = runs(300, 3, 3.0, seed=1)
    ours = HMMBaseline(3, min_covar=0.0, random_state=0)
    ours._init_params(X)
    ref = _matching_hmmlearn(ours)
    assert ours.score(X) == pytest.approx(ref.score(X), rel=1e-10)
    np.testing.assert_allclose(ours.predict_proba(X), ref.predict_proba(X), atol=1e-9)
    ll, gamma, xi, start = ours._estep(X, None)
    ours._mstep(X, gamma, xi, start)
    ref.fit(X)  # one EM iteration from the same parameters
    np.testing.assert_allclose(ours.startprob_, ref.startprob_, atol=1e-9)
    np.testing.assert_allclose(ours.transmat_, ref.transmat_, atol=1e-9)
    np.testing.assert_allclose(ours.means_, ref.means_, atol=1e-9)
    np.testing.assert_allclose(ours.covars_, ref.covars_, atol=1e-9)


def test_hmm_groups_are_separate_sequences_like_hmmlearn_lengths() -> None:
    X, _ = runs(200, 2, 3.0, seed=2)
    ours = HMMBaseline(2, min_covar=0.0, random_state=0)
    ours._init_params(X)
    ref = _matching_hmmlearn(ours)
    groups = np.repeat([0, 1, 2], [50, 70, 80])
    assert ours.score(X, groups) == pytest.approx(ref.score(X, lengths=[50, 70, 80]),
                                                  rel=1e-10)


def test_hmm_uses_time_and_beats_time_blind_baselines_on_overlap() -> None:
    X, y = runs(900, 3, 1.3, seed=3)
    hmm = HMMBaseline(3, random_state=0).fit(X)
    gmm = GaussianMixtureBaseline(3, random_state=0).fit(X)
    acc_hmm = matched_accuracy(hmm.labels_, y)
    assert acc_hmm > matched_accuracy(gmm.labels_, y) + 0.05
    assert acc_hmm > 0.9
    assert hmm.transmat_.diagonal().min() > 0.8  # learned persistence
    assert hmm.n_iter_ >= 2


@pytest.mark.parametrize("cls", [KMeansBaseline, GaussianMixtureBaseline, HMMBaseline])
def test_unsupervised_interface(cls: type) -> None:
    X, y = runs(400, 2, 4.0)
    est = cls(2, random_state=0)
    assert clone(est).get_params() == est.get_params()
    with pytest.raises(NotFittedError):
        est.predict(X)
    assert est.fit(X) is est
    P = est.predict_proba(X)
    assert P.shape == (400, 2)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    assert matched_accuracy(est.predict(X), y) > 0.97
    assert est.labels_[0] == 0  # first appearance numbering
    with pytest.raises(ValueError, match="n_classes"):
        cls(1).fit(X)
    with pytest.raises(ValueError, match="at least"):
        cls(2).fit(X[:5])


def test_supervised_logistic_upper_bound() -> None:
    X, y = runs(400, 3, 2.0)
    names = np.array(["sand", "grass", "tile"])[y]
    m = SupervisedLogistic().fit(X, names)
    assert set(m.classes_) == {"sand", "grass", "tile"}
    assert np.mean(m.predict(X) == names) > 0.85
    with pytest.raises(ValueError, match="two classes"):
        SupervisedLogistic().fit(X, np.zeros(400))
    with pytest.raises(ValueError, match="shape"):
        SupervisedLogistic().fit(X, y[:-1])


def test_hmm_decodes_a_transition_it_never_saw_in_training() -> None:
    # Trained on grounds 0 -> 1 -> 2, tested on 2 -> 0 -> 1: EM gave 2 -> 0 probability 0,
    # and the test's forward pass divided by a scale of 0 (NaN posteriors, a RuntimeWarning).
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(10 * i, 0.1, size=(60, 2)) for i in range(3)])
    Xt = np.concatenate([rng.normal(10 * i, 0.1, size=(30, 2)) for i in (2, 0, 1)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = HMMBaseline(3, random_state=0).fit(X)
        P = m.predict_proba(Xt)
    assert np.isfinite(P).all() and m.transmat_.min() > 0
    np.testing.assert_allclose(m.transmat_.sum(axis=1), 1.0)
    assert [np.bincount(m.predict(Xt)[k:k + 30]).max() for k in (0, 30, 60)] == [30, 30, 30]
