"""Clustering estimators in the scikit-learn style: K-means, K-medoids, fuzzy C-means.

All follow sklearn's conventions (parameters in ``__init__``, ``fit`` returns self, ``labels_``,
``cluster_centers_``, ``predict``, ``fit_predict``, ``random_state``), so they work with sklearn's tools
(``clone``, pipelines, ``get_params``).

K-medoids and fuzzy C-means are written here because scikit-learn has neither, scikit-learn-extra's
release is broken with numpy 2, and the maintained fast K-medoids package (``kmedoids``) is GPL-3.0.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.cluster import KMeans, kmeans_plusplus
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

__all__ = ["FuzzyCMeans", "KMeans", "KMedoids", "make_estimator"]


def _sq_dists(X: np.ndarray, C: np.ndarray, x_sq: np.ndarray | None = None) -> np.ndarray:
    """Squared Euclidean distances (n, k) through one BLAS product."""
    x_sq = np.einsum("ij,ij->i", X, X) if x_sq is None else x_sq
    d = x_sq[:, None] - 2.0 * (X @ C.T) + np.einsum("ij,ij->i", C, C)[None, :]
    return np.maximum(d, 0.0, out=d)


class KMedoids(ClusterMixin, BaseEstimator):
    """K-medoids with Euclidean distances.

    method:
      - ``"paper"``: the paper's (and the MATLAB toolbox's) variant, a K-means loop in which each centre
        becomes the data point nearest to its cluster mean (that point may lie in another cluster);
      - ``"alternate"``: Voronoi iteration, each medoid the member minimising the within-cluster sum;
      - ``"pam"``: PAM quality, FasterPAM swaps (Schubert & Rousseeuw 2021) from a k-means++ or BUILD
        start. It holds an n x n distance matrix (n = 5000: 200 MB).
    ``loss_`` is the K-medoids objective, the sum of distances of the points to their medoid; ``inertia_`` is
    the sum of *squared* distances, as sklearn's ``KMeans.inertia_``, so the two compare.
    """

    def __init__(self, n_clusters: int = 8, method: Literal["paper", "alternate", "pam"] = "pam",
                 init: Literal["k-means++", "build", "random"] = "k-means++", max_iter: int = 300,
                 random_state: int | None = None) -> None:
        self.n_clusters = n_clusters
        self.method = method
        self.init = init
        self.max_iter = max_iter
        self.random_state = random_state

    def fit(self, X: np.ndarray, y: object = None) -> KMedoids:
        X = validate_data(self, X, dtype=np.float64)
        k = self.n_clusters
        if not 1 <= k <= len(X):
            raise ValueError(f"n_clusters={k} must be between 1 and the number of samples ({len(X)})")
        if self.method not in ("paper", "alternate", "pam"):
            raise ValueError(f"unknown method {self.method!r}")
        rng = check_random_state(self.random_state)
        if self.method == "pam":
            D = np.sqrt(_sq_dists(X, X))
            medoids = self._initial(X, D, rng)
            medoids, self.n_iter_ = _faster_pam(D, medoids, self.max_iter)
        else:
            medoids = self._initial(X, None, rng)
            step = _paper_step if self.method == "paper" else _alternate_step
            for it in range(1, self.max_iter + 1):  # noqa: B007 - the count is kept
                new = step(X, medoids)
                if np.array_equal(np.sort(new), np.sort(medoids)):
                    break
                medoids = new
            self.n_iter_ = it
        self.medoid_indices_ = np.asarray(medoids)
        self.cluster_centers_ = X[self.medoid_indices_].copy()
        d = np.sqrt(_sq_dists(X, self.cluster_centers_))
        self.labels_ = np.argmin(d, axis=1)
        nearest = d[np.arange(len(X)), self.labels_]
        self.loss_ = float(nearest.sum())
        self.inertia_ = float((nearest**2).sum())
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        return np.argmin(_sq_dists(X, self.cluster_centers_), axis=1)

    def _initial(self, X: np.ndarray, D: np.ndarray | None, rng: np.random.RandomState) -> np.ndarray:
        k = self.n_clusters
        if self.init == "random":
            return rng.choice(len(X), k, replace=False)
        if self.init == "build":
            if D is None:
                D = np.sqrt(_sq_dists(X, X))
            return _build(D, k)
        _, idx = kmeans_plusplus(X, k, random_state=rng)
        return _unique_medoids(idx, k, len(X), rng)


def _unique_medoids(idx: np.ndarray, k: int, n: int, rng: np.random.RandomState) -> np.ndarray:
    """k distinct indices: k-means++ can repeat an index when points coincide."""
    chosen = list(dict.fromkeys(int(i) for i in idx))
    taken = set(chosen)
    for i in rng.permutation(n):
        if len(chosen) == k:
            break
        if int(i) not in taken:
            chosen.append(int(i))
            taken.add(int(i))
    return np.asarray(chosen)


def _paper_step(X: np.ndarray, medoids: np.ndarray) -> np.ndarray:
    labels = np.argmin(_sq_dists(X, X[medoids]), axis=1)
    new = medoids.copy()
    for c in range(len(medoids)):
        members = labels == c
        if members.any():
            mean = X[members].mean(axis=0, keepdims=True)
            new[c] = int(np.argmin(_sq_dists(X, mean)[:, 0]))  # nearest among ALL points
    return new


def _alternate_step(X: np.ndarray, medoids: np.ndarray) -> np.ndarray:
    labels = np.argmin(_sq_dists(X, X[medoids]), axis=1)
    new = medoids.copy()
    for c in range(len(medoids)):
        members = np.flatnonzero(labels == c)
        if len(members):
            Xc = X[members]
            new[c] = members[np.argmin(np.sqrt(_sq_dists(Xc, Xc)).sum(axis=1))]
    return new


def _build(D: np.ndarray, k: int) -> np.ndarray:
    """PAM's greedy BUILD: each new medoid is the one that lowers the loss most."""
    medoids = [int(np.argmin(D.sum(axis=1)))]
    nearest = D[medoids[0]].copy()
    for _ in range(1, k):
        gain = np.maximum(nearest[None, :] - D, 0.0).sum(axis=1)
        gain[medoids] = -1.0
        m = int(np.argmax(gain))
        medoids.append(m)
        np.minimum(nearest, D[m], out=nearest)
    return np.asarray(medoids)


def _faster_pam(D: np.ndarray, medoids: np.ndarray, max_iter: int) -> tuple[np.ndarray, int]:
    """FasterPAM: eager swaps, each candidate's k swap gains computed in one O(n) pass."""
    n, k = len(D), len(medoids)
    medoids = np.asarray(medoids, dtype=np.int64).copy()
    if k == 1:
        return np.array([int(np.argmin(D.sum(axis=1)))]), 1
    near, dn, ds = _nearest_two(D, medoids)
    is_medoid = np.zeros(n, dtype=bool)
    is_medoid[medoids] = True
    removal = np.bincount(near, weights=ds - dn, minlength=k)  # loss of dropping each medoid
    last_swap = -1
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is kept
        swapped = False
        for c in range(n):
            if c == last_swap:
                break  # a full cycle since the last swap without improvement: converged
            if is_medoid[c]:
                continue
            doc = D[c]
            delta = removal.copy()
            closer = doc < dn
            shared = float((doc[closer] - dn[closer]).sum())
            delta += np.bincount(near[closer], weights=(dn - ds)[closer], minlength=k)
            second = ~closer & (doc < ds)
            delta += np.bincount(near[second], weights=(doc - ds)[second], minlength=k)
            m = int(np.argmin(delta))
            if delta[m] + shared < -1e-12 * max(1.0, float(dn.sum())):
                is_medoid[medoids[m]] = False
                medoids[m] = c
                is_medoid[c] = True
                near, dn, ds = _nearest_two(D, medoids)
                removal = np.bincount(near, weights=ds - dn, minlength=k)
                last_swap = c
                swapped = True
        if not swapped:
            break
    return medoids, it


def _nearest_two(D: np.ndarray, medoids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Dm = D[medoids].T  # (n, k)
    order = np.argpartition(Dm, 1, axis=1)[:, :2]
    rows = np.arange(len(Dm))
    d0, d1 = Dm[rows, order[:, 0]], Dm[rows, order[:, 1]]
    swap = d1 < d0
    near = np.where(swap, order[:, 1], order[:, 0])
    return near, np.minimum(d0, d1), np.maximum(d0, d1)


class FuzzyCMeans(ClusterMixin, BaseEstimator):
    """Fuzzy C-means (Bezdek), vectorised.

    Minimises J_m = Σ_k Σ_i u_ki^m ||x_k - v_i||², with memberships u_ki = 1 / Σ_j (d_ki/d_kj)^(2/(m-1))
    and centres v_i = Σ_k u_ki^m x_k / Σ_k u_ki^m. Each iteration computes the centres from the
    memberships, then the memberships from the centres (the order of scikit-fuzzy's ``cmeans``), and
    stops when max |U - U_previous| < ``tol`` or after ``max_iter`` iterations.

    ``init``: None (random memberships from ``random_state``), or an (n, c) membership matrix, or a
    (c, d) array of initial centres. Attributes: ``u_`` (n, c), ``cluster_centers_``, ``labels_``
    (argmax membership), ``objective_`` (J_m per iteration), ``n_iter_``.
    """

    def __init__(self, n_clusters: int = 8, m: float = 2.0, max_iter: int = 300, tol: float = 1e-5,
                 init: np.ndarray | None = None, random_state: int | None = None) -> None:
        self.n_clusters = n_clusters
        self.m = m
        self.max_iter = max_iter
        self.tol = tol
        self.init = init
        self.random_state = random_state

    def fit(self, X: np.ndarray, y: object = None) -> FuzzyCMeans:
        X = validate_data(self, X, dtype=np.float64)
        if self.m <= 1.0:
            raise ValueError(f"fuzzifier m must be > 1, got {self.m}")
        if not 1 <= self.n_clusters <= len(X):
            raise ValueError(f"n_clusters={self.n_clusters} must be between 1 and {len(X)}")
        # Internally memberships are (c, n): reductions over the c clusters then run along long
        # contiguous rows, several times faster than over a length-c axis of an (n, c) array.
        x_sq = np.einsum("ij,ij->i", X, X)
        U = self._initial_memberships(X, x_sq)
        objective = []
        it = 0
        for it in range(1, self.max_iter + 1):  # noqa: B007 - the count is kept
            um = _fuzzified(U, self.m)
            centers = (um @ X) / um.sum(axis=1)[:, None]
            d2 = _sq_dists_cn(X, centers, x_sq)
            objective.append(float(np.vdot(um, d2)))
            U_new = _fcm_memberships_cn(d2, self.m)
            np.subtract(U_new, U, out=U)
            change = float(np.abs(U, out=U).max())
            U = U_new
            if change < self.tol:
                break
        um = _fuzzified(U, self.m)
        self.u_ = np.ascontiguousarray(U.T)
        self.cluster_centers_ = (um @ X) / um.sum(axis=1)[:, None]
        self.labels_ = np.argmax(U, axis=0)
        self.objective_ = np.asarray(objective)
        self.n_iter_ = it
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return np.argmax(self.predict_memberships(X), axis=1)

    def predict_memberships(self, X: np.ndarray) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        return _fcm_memberships_cn(_sq_dists_cn(X, self.cluster_centers_), self.m).T

    def _initial_memberships(self, X: np.ndarray, x_sq: np.ndarray) -> np.ndarray:
        n, c = len(X), self.n_clusters
        if self.init is None:
            U = check_random_state(self.random_state).rand(c, n)
            return U / U.sum(axis=0, keepdims=True)
        init = np.asarray(self.init, dtype=np.float64)
        if init.shape == (n, c):
            return np.ascontiguousarray((init / init.sum(axis=1, keepdims=True)).T)
        if init.shape == (c, X.shape[1]):
            return _fcm_memberships_cn(_sq_dists_cn(X, init, x_sq), self.m)
        raise ValueError(f"init must be memberships ({n}, {c}) or centres ({c}, {X.shape[1]}), got {init.shape}")


def _fuzzified(U: np.ndarray, m: float) -> np.ndarray:
    return U * U if m == 2.0 else U**m


def _sq_dists_cn(X: np.ndarray, C: np.ndarray, x_sq: np.ndarray | None = None) -> np.ndarray:
    """Squared distances as (c, n), floored at the smallest positive double (a point on a centre)."""
    x_sq = np.einsum("ij,ij->i", X, X) if x_sq is None else x_sq
    d = C @ X.T
    d *= -2.0
    d += x_sq[None, :]
    d += np.einsum("ij,ij->i", C, C)[:, None]
    return np.maximum(d, np.finfo(np.float64).tiny, out=d)


def _fcm_memberships_cn(d2: np.ndarray, m: float) -> np.ndarray:
    # u_ki ∝ d_ki^(-2/(m-1)) = (d²)^(-1/(m-1)); m = 2 needs no power at all. Overwrites d2.
    w = np.reciprocal(d2, out=d2) if m == 2.0 else np.power(d2, -1.0 / (m - 1.0), out=d2)
    w /= w.sum(axis=0, keepdims=True)
    return w


def make_estimator(method: str, k: int, random_state: int = 0) -> BaseEstimator:
    """The estimator a command line or a sweep names: kmeans, kmedoids[-paper|-alternate], fcm."""
    if method == "kmeans":
        return KMeans(n_clusters=k, n_init=10, random_state=random_state)
    if method in ("kmedoids", "kmedoids-pam"):
        return KMedoids(n_clusters=k, method="pam", random_state=random_state)
    if method in ("kmedoids-paper", "kmedoids-alternate"):
        return KMedoids(n_clusters=k, method="paper" if method == "kmedoids-paper" else "alternate",
                        random_state=random_state)
    if method == "fcm":
        return FuzzyCMeans(n_clusters=k, random_state=random_state)
    raise ValueError(f"unknown method {method!r}: kmeans, kmedoids, kmedoids-paper, kmedoids-alternate, fcm")
