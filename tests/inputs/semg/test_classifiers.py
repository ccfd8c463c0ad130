"""AdaBoost-SVM (seed 003, Algorithm 1): scikit-learn's estimator checks, the sigma schedule,
SAMME weights, and the compiled prediction against scikit-learn's SVC."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.datasets import make_blobs, make_circles
from sklearn.svm import SVC
from sklearn.utils.estimator_checks import parametrize_with_checks

from sparsectl.plugins.inputs.semg.classifiers import AdaBoostSVM, CompiledSVC


@parametrize_with_checks([AdaBoostSVM(n_estimators=5)])
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


@pytest.mark.parametrize("k", [2, 3, 5])
def test_compiled_svc_predicts_like_sklearn(k):
    rng = np.random.default_rng(k)
    X = rng.normal(size=(300, 6))
    y = rng.integers(0, k, 300)
    X[:, 0] += y  # some structure, many support vectors
    svc = SVC(gamma=0.3, C=3.0).fit(X, y)
    comp = CompiledSVC.from_sklearn(svc, svc.classes_.astype(np.int64))
    Xt = 2 * rng.normal(size=(500, 6))
    np.testing.assert_array_equal(comp.predict_index(Xt), svc.predict(Xt))


def test_sigma_decreases_by_the_step_until_components_are_accepted():
    # concentric circles: a very wide RBF (almost linear) cannot beat 50 % weighted error
    X, y = make_circles(400, factor=0.4, noise=0.05, random_state=0)
    est = AdaBoostSVM(
        sigma_ini=20.0, sigma_min=0.05, sigma_step=2.0, C=1.0, n_estimators=10, scale_sigma=False
    ).fit(X, y)
    assert est.n_rejected_ > 0
    # every accepted sigma is sigma_ini minus a whole number of steps, never increasing
    steps = (20.0 - est.sigmas_) / 2.0
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.all(np.diff(est.sigmas_) <= 0)
    assert np.all(est.estimator_errors_ <= 0.5)
    assert est.score(X, y) > 0.95


def test_alpha_is_the_seeds_binary_rule_and_samme_for_more_classes():
    X, y = make_blobs(300, centers=2, cluster_std=3.0, random_state=1)
    est = AdaBoostSVM(n_estimators=4).fit(X, y)
    e = np.clip(est.estimator_errors_, 1e-10, 1 - 1e-10)
    np.testing.assert_allclose(est.estimator_weights_, 0.5 * np.log((1 - e) / e))
    X3, y3 = make_blobs(300, centers=4, cluster_std=3.0, random_state=2)
    est3 = AdaBoostSVM(n_estimators=4).fit(X3, y3)
    e3 = np.clip(est3.estimator_errors_, 1e-10, 1 - 1e-10)
    np.testing.assert_allclose(est3.estimator_weights_, 0.5 * (np.log((1 - e3) / e3) + np.log(3)))


def test_boosting_reweights_towards_the_errors():
    # overlapping blobs: a component cannot be perfect, so later components see other weights
    X, y = make_blobs(400, centers=3, cluster_std=4.0, random_state=3)
    est = AdaBoostSVM(n_estimators=6, sigma_ini=2.0, sigma_min=0.1, sigma_step=0.5).fit(X, y)
    assert len(est.components_) >= 2
    # the first component is fit on uniform weights and has the lowest weighted error; the
    # re-weighted sets are harder for the later ones
    assert est.estimator_errors_[0] <= est.estimator_errors_[1:].min() + 1e-12
    p = est.predict_proba(X)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    np.testing.assert_array_equal(est.classes_[p.argmax(axis=1)], est.predict(X))


def test_bad_parameters_are_rejected_with_a_message():
    X, y = make_blobs(60, centers=2, random_state=0)
    with pytest.raises(ValueError, match="sigma_ini > sigma_min"):
        AdaBoostSVM(sigma_ini=0.1, sigma_min=1.0).fit(X, y)
    with pytest.raises(ValueError, match="at least 2 classes"):
        AdaBoostSVM().fit(X, np.zeros(60))


def test_stacked_ensemble_votes_equal_the_components_one_by_one():
    X, y = make_blobs(500, centers=4, cluster_std=3.5, random_state=4)
    est = AdaBoostSVM(n_estimators=8, sigma_ini=3.0, sigma_min=0.2, sigma_step=0.7).fit(X, y)
    assert len(est.components_) >= 2
    Xt = np.random.default_rng(5).normal(scale=8.0, size=(300, 2))
    by_hand = np.zeros((300, 4))
    for comp, alpha in zip(est.components_, est.estimator_weights_, strict=True):
        # each component on its own (CompiledSVC is checked against SVC.predict above)
        by_hand[np.arange(300), comp.predict_index(Xt)] += alpha
    np.testing.assert_allclose(est.ensemble_.votes(Xt), by_hand)
