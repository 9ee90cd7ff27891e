"""Validity indices against sklearn, brute force, and the MATLAB toolbox's definitions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist, squareform
from sklearn import metrics
from sklearn.datasets import make_blobs

from analysis import validity
from analysis.cluster import FuzzyCMeans, KMeans
from analysis.validity import (
    INDICES,
    calinski_harabasz,
    classification_entropy,
    davies_bouldin,
    dunn,
    partition_coefficient,
    partition_of,
    silhouette,
    sweep,
    xie_beni,
    xie_beni_toolbox,
)


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    X, _ = make_blobs(n_samples=400, centers=5, n_features=6, cluster_std=2.0, random_state=1)
    return X, KMeans(5, n_init=3, random_state=0).fit(X).labels_


def test_against_sklearn(data: tuple[np.ndarray, np.ndarray]) -> None:
    X, labels = data
    assert calinski_harabasz(X, labels) == pytest.approx(metrics.calinski_harabasz_score(X, labels), rel=1e-10)
    assert silhouette(X, labels) == pytest.approx(metrics.silhouette_score(X, labels), rel=1e-10)
    assert davies_bouldin(X, labels) == pytest.approx(metrics.davies_bouldin_score(X, labels), rel=1e-10)
    singles = labels.copy()
    singles[:3] = [10, 11, 12]  # singletons count 0, as in sklearn
    assert silhouette(X, singles) == pytest.approx(metrics.silhouette_score(X, singles), rel=1e-10)


@pytest.mark.parametrize("block", [4096, 1 << 18])
def test_silhouette_samples_equal_sklearn_in_blocks(block: int, monkeypatch: pytest.MonkeyPatch) -> None:
    X, _ = make_blobs(n_samples=1500, centers=6, n_features=8, cluster_std=3.0, random_state=7)
    labels = KMeans(6, n_init=2, random_state=0).fit(X).labels_ * 3 + 2  # unsorted, non-contiguous labels
    monkeypatch.setattr(validity, "_BLOCK_ELEMENTS", block)
    np.testing.assert_allclose(validity.silhouette_samples(X, labels), metrics.silhouette_samples(X, labels),
                               rtol=0, atol=1e-10)


def test_xie_beni_of_coincident_centres_is_inf() -> None:
    X = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    U = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert xie_beni(X, U, np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])) == np.inf
    # the case that raised ZeroDivisionError: a noise-free set, 90° rotations, 7 clusters of 6 shapes
    from analysis.features import foothold_features
    from analysis.synthetic import synthetic_footholds

    patches, _ = synthetic_footholds(noise=0.0, rotation="quarter")
    X, _ = foothold_features(patches, ("F2",))
    table = sweep(X, "kmeans", [6, 7], indices=("XB",))  # 6 distinct points: two of K-means' 7 centres coincide
    assert np.isfinite(table.values["XB"][0]) and table.values["XB"][1] == np.inf
    assert table.best_k("XB") == 6 and table.as_dict()["indices"]["XB"]["values"][1] is None  # JSON has no inf
    # FCM's 7th centre on 6 points is a saddle: merged with another (inf) or between two (finite), as the last
    # bits of the arithmetic decide (numpy 2.4.6, scipy 1.17.1: between; the wheels before: merged); no error, 6 best
    table = sweep(X, "fcm", [6, 7], indices=("XB",))
    assert np.isfinite(table.values["XB"][0]) and table.values["XB"][1] > table.values["XB"][0]
    assert table.best_k("XB") == 6


def brute_dunn(X: np.ndarray, labels: np.ndarray) -> float:
    D = squareform(pdist(X))
    same = labels[:, None] == labels[None, :]
    return D[~same].min() / D[same].max()


@pytest.mark.parametrize("n", [50, 700])
def test_dunn_is_exact(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    X, _ = make_blobs(n_samples=n, centers=4, n_features=3, random_state=n)
    labels = KMeans(4, n_init=2, random_state=0).fit(X).labels_
    monkeypatch.setattr(validity, "_BLOCK_ELEMENTS", 4096)  # many blocks, as at large n
    assert dunn(X, labels) == pytest.approx(brute_dunn(X, labels), rel=1e-12)
    perm = np.random.default_rng(0).permutation(n)
    assert dunn(X[perm], labels[perm] + 7) == pytest.approx(brute_dunn(X, labels), rel=1e-12)


def test_fuzzy_indices(data: tuple[np.ndarray, np.ndarray]) -> None:
    X, labels = data
    crisp = np.eye(5)[labels]
    assert partition_coefficient(crisp) == 1.0 and classification_entropy(crisp) == 0.0
    uniform = np.full((len(X), 5), 0.2)
    assert partition_coefficient(uniform) == pytest.approx(0.2) and classification_entropy(uniform) == pytest.approx(
        np.log(5))
    fcm = FuzzyCMeans(5, random_state=0).fit(X)
    p = partition_of(fcm, X)
    d2 = cdist(X, fcm.cluster_centers_, "sqeuclidean")
    sep = cdist(fcm.cluster_centers_, fcm.cluster_centers_, "sqeuclidean")[~np.eye(5, dtype=bool)].min()
    assert xie_beni(X, p.U, p.centers) == pytest.approx((fcm.u_**2 * d2).sum() / (len(X) * sep), rel=1e-10)


def test_toolbox_xb_is_nan_with_a_singleton() -> None:
    """Table I's NaN: a singleton's centre is its point, so its min data-centre distance is 0 (0/0)."""
    X = np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.1, 5.0], [20.0, 0.0]])
    labels = np.array([0, 0, 1, 1, 2])
    centres = np.stack([X[labels == c].mean(axis=0) for c in range(3)])
    U = np.eye(3)[labels]
    assert np.isnan(xie_beni_toolbox(X, U, centres))
    assert np.isfinite(xie_beni_toolbox(X[:4], U[:4, :2], centres[:2]))


def test_every_index_states_its_best_direction() -> None:
    assert {"CH", "DI", "S", "XB", "PC", "CE"} <= set(INDICES)
    assert all(i.best in ("max", "min") for i in INDICES.values())
    assert INDICES["XB"].best == "min" and INDICES["CE"].best == "min" and INDICES["DI"].best == "max"


def test_sweep_json_shape_and_nulls() -> None:
    X, _ = make_blobs(n_samples=120, centers=4, n_features=3, cluster_std=0.5, random_state=4)
    km = sweep(X, "kmeans", range(2, 7), indices=("CH", "DI", "S", "XB", "PC", "CE"), features="blobs").as_dict()
    assert km["k"] == [2, 3, 4, 5, 6] and km["method"] == "kmeans" and km["features"] == "blobs"
    assert km["indices"]["PC"]["values"] == [None] * 5 and km["indices"]["PC"]["best_k"] is None
    assert km["indices"]["DI"]["best"] == "max" and km["indices"]["DI"]["best_k"] == 4
    fcm = sweep(X, "fcm", range(2, 7), indices=("PC", "CE")).as_dict()
    assert all(v is not None for v in fcm["indices"]["PC"]["values"])
    assert fcm["indices"]["PC"]["best_k"] == 4 == fcm["indices"]["CE"]["best_k"]
    with pytest.raises(ValueError, match="finite"):
        sweep(np.array([[np.nan, 1.0]] * 10), "kmeans", [2])
    with pytest.raises(ValueError, match="unknown validity index"):
        sweep(X, "kmeans", [2], indices=("nope",))
