"""Clustering estimators: sklearn conventions, and cross-checks against independent implementations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from sklearn.base import clone
from sklearn.datasets import make_blobs
from sklearn.utils.estimator_checks import parametrize_with_checks

from analysis.cluster import FuzzyCMeans, KMeans, KMedoids


@pytest.fixture(scope="module")
def blobs() -> tuple[np.ndarray, np.ndarray]:
    return make_blobs(n_samples=300, centers=4, n_features=5, cluster_std=1.5, random_state=2)


@pytest.mark.parametrize("est", [KMedoids(4, random_state=0), KMedoids(4, method="paper", random_state=0),
                                 KMedoids(4, method="alternate", random_state=0), FuzzyCMeans(4, random_state=0),
                                 KMeans(4, n_init=3, random_state=0)])
def test_sklearn_conventions(est: object, blobs: tuple[np.ndarray, np.ndarray]) -> None:
    X, _ = blobs
    fitted = clone(est).fit(X)
    assert fitted.labels_.shape == (len(X),) and fitted.cluster_centers_.shape == (4, X.shape[1])
    np.testing.assert_array_equal(fitted.predict(X), fitted.labels_)
    np.testing.assert_array_equal(clone(est).fit_predict(X), fitted.labels_)  # seeded: reproducible
    assert clone(est).get_params() == est.get_params()


def test_pam_finds_the_optimal_medoids_on_small_data() -> None:
    X, _ = make_blobs(n_samples=24, centers=3, n_features=2, cluster_std=2.0, random_state=5)
    D = cdist(X, X)
    best = min(D[:, list(c)].min(axis=1).sum() for c in itertools.combinations(range(len(X)), 3))
    for init in ("k-means++", "build", "random"):
        km = KMedoids(3, method="pam", init=init, random_state=1).fit(X)
        assert km.loss_ == pytest.approx(best, rel=1e-12), init


def test_pam_is_at_least_as_good_as_alternate(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    X, _ = blobs
    pam = KMedoids(6, method="pam", random_state=0).fit(X)
    alt = KMedoids(6, method="alternate", random_state=0).fit(X)
    assert pam.loss_ <= alt.loss_ + 1e-9
    assert set(pam.medoid_indices_) <= set(range(len(X))) and len(set(pam.medoid_indices_)) == 6


def test_paper_variant_uses_the_point_nearest_to_each_mean(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    X, _ = blobs
    km = KMedoids(4, method="paper", random_state=0).fit(X)
    for c, medoid in enumerate(km.medoid_indices_):
        members = X[np.argmin(cdist(X, km.cluster_centers_), axis=1) == c]
        nearest = int(np.argmin(cdist(X, members.mean(axis=0, keepdims=True))[:, 0]))
        assert nearest == medoid


def test_fcm_matches_scikit_fuzzy(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    skfuzzy = pytest.importorskip("skfuzzy")
    X, _ = blobs
    rng = np.random.default_rng(0)
    u0 = rng.random((4, len(X)))
    u0 /= u0.sum(axis=0)
    for m in (2.0, 1.7):
        _cntr, u, _, _, _, iters, fpc = skfuzzy.cmeans(X.T, 4, m, error=0.0, maxiter=40, init=u0.copy())
        ours = FuzzyCMeans(4, m=m, max_iter=40, tol=0.0, init=u0.T.copy()).fit(X)
        assert ours.n_iter_ == iters == 40
        # skfuzzy returns the centres of its last iteration, i.e. computed from the memberships before it
        np.testing.assert_allclose(ours.u_, u.T, atol=1e-10)
        from analysis.validity import partition_coefficient

        if m == 2.0:
            assert partition_coefficient(ours.u_) == pytest.approx(fpc, rel=1e-10)
        np.testing.assert_allclose(_centres(X, u.T, m), ours.cluster_centers_, atol=1e-9)
        assert np.all(np.diff(ours.objective_) <= 1e-9)  # FCM never increases its objective


def _centres(X: np.ndarray, U: np.ndarray, m: float) -> np.ndarray:
    um = U**m
    return um.T @ X / um.sum(axis=0)[:, None]


def test_fcm_init_and_errors(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    X, _ = blobs
    centres = KMeans(4, n_init=3, random_state=0).fit(X).cluster_centers_
    fcm = FuzzyCMeans(4, init=centres).fit(X)
    assert np.allclose(fcm.u_.sum(axis=1), 1.0) and fcm.objective_[-1] <= fcm.objective_[0]
    assert np.array_equal(fcm.predict(X), fcm.labels_)
    with pytest.raises(ValueError, match="m must be > 1"):
        FuzzyCMeans(3, m=1.0).fit(X)
    with pytest.raises(ValueError, match="init must be"):
        FuzzyCMeans(3, init=np.zeros((2, 2))).fit(X)
    with pytest.raises(ValueError, match="n_clusters"):
        KMedoids(500).fit(X)


@parametrize_with_checks([KMedoids(3, random_state=0), KMedoids(3, method="paper", random_state=0),
                          KMedoids(3, method="alternate", random_state=0), FuzzyCMeans(3, random_state=0)])
def test_the_estimators_pass_sklearns_checks(estimator: object, check: object) -> None:
    check(estimator)


def test_kmedoids_inertia_is_squared_like_kmeans(blobs: tuple[np.ndarray, np.ndarray]) -> None:
    X, _ = blobs
    km = KMedoids(4, random_state=0).fit(X)
    d = np.linalg.norm(X - km.cluster_centers_[km.labels_], axis=1)
    assert km.inertia_ == pytest.approx((d**2).sum()) and km.loss_ == pytest.approx(d.sum())
