"""Internal cluster validity indices (paper §II.C) and sweeps over the number of clusters.

Standard definitions:

========  ======================================================================  =====
key       index                                                                   best
========  ======================================================================  =====
CH        Calinski-Harabasz, [B/(k-1)] / [W/(n-k)]                                max
DI        Dunn, min inter-cluster point distance / max cluster diameter (exact)   max
S         silhouette, Euclidean, singletons 0 (as scikit-learn)                   max
XB        Xie-Beni (1991), Σ u^m ||x-v||² / (n min_{i≠j} ||v_i-v_j||²)             min
PC        partition coefficient, Σ u² / n (fuzzy partitions only)                 max
CE        classification entropy, -Σ u ln u / n, 0 ln 0 = 0 (fuzzy only)          min
DB        Davies-Bouldin                                                          min
========  ======================================================================  =====

The paper's tables evidently come from the MATLAB "Fuzzy Clustering and Data Analysis Toolbox"
(Balasko, Abonyi, Feil), whose indices differ; they are here under explicit names so that Tables I/II
can be reproduced and explained:

- ``XB_toolbox`` = Σ_i [Σ_k u_ki² d_ki] / (n min_k d_ki), d unsquared: divides by each cluster's *minimum*
  data-to-centre distance, so a singleton cluster (its centre is its only point) gives 0/0 = NaN - the
  NaN of Table I for k >= 7. The paper reads it as "max is best"; there is no principled reason for that.
- ``S_toolbox`` is the toolbox's *separation index* Σ_i p_i / (n min_i s_i) (not the silhouette), with
  p_i = Σ_k u_ki^(m/2) d_ki / Σ_k u_ki, s_i = Σ_j ||v_i - v_j||²; min is best.
- ``SC`` is the toolbox's partition index Σ_i p_i / s_i; min is best.
- ``S_matlab`` is MATLAB's ``silhouette`` default: squared Euclidean distances, singletons 1.

Undefined values are NaN (``null`` in JSON): PC and CE for crisp partitions, any index needing two
clusters at k = 1, the toolbox XB with a singleton.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from sklearn import metrics

from analysis.cluster import _sq_dists, make_estimator

Best = Literal["max", "min"]
_BLOCK_ELEMENTS = 1 << 18  # 256 k distances (2 MB, cache-sized) per block: no n x n matrix anywhere


# -- crisp indices ----------------------------------------------------------------------------
def _prepare(X: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    X = np.asarray(X, dtype=np.float64)
    _, labels = np.unique(np.asarray(labels), return_inverse=True)
    if X.ndim != 2 or len(X) != len(labels):
        raise ValueError(f"X must be (n, d) with one label per row, got {X.shape} and {labels.shape}")
    return X, labels, int(labels.max()) + 1 if len(labels) else 0


def calinski_harabasz(X: np.ndarray, labels: np.ndarray) -> float:
    """sklearn's score, NaN where it is undefined (one cluster, or one per point) instead of an error."""
    X, labels, k = _prepare(X, labels)
    if not 1 < k < len(X):
        return float("nan")
    return float(metrics.calinski_harabasz_score(X, labels))


def _sorted(X: np.ndarray, labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points sorted by cluster, each cluster's [start, end) in `bounds`, and the rows the distance
    blocks multiply: [x, 1] · [-2y, |y|²] = |y|² - 2x·y, so |x - y|² = |x|² + that, one GEMM and no
    elementwise pass over the block (the row's |x|² is added after the row's reduction)."""
    order = np.argsort(labels, kind="stable")
    X = X[order]
    bounds = np.searchsorted(labels[order], np.arange(k + 1))
    sq = np.einsum("ij,ij->i", X, X)
    return X, bounds, np.hstack([-2.0 * X, sq[:, None]])


def _rows(n_cols: int) -> int:
    return max(1, _BLOCK_ELEMENTS // max(1, n_cols))


def dunn(X: np.ndarray, labels: np.ndarray) -> float:
    """Exact Dunn index over all point pairs, by cluster blocks (O(n²) time, O(n) memory beyond a block).

    Points are sorted by cluster, so each row block meets its own cluster's columns as one slice (the
    diameter's maximum) and the later clusters' as another (the separation's minimum): no mask, and the
    upper triangle only. The two winning pairs are recomputed directly at the end."""
    X, labels, k = _prepare(X, labels)
    if k < 2:
        return float("nan")
    X, bounds, B = _sorted(X, labels, k)
    A = np.hstack([X, np.ones((len(X), 1))])
    sq = B[:, -1]
    far, near = (-np.inf, 0, 0), (np.inf, 0, 0)
    for c in range(k):
        s, e = int(bounds[c]), int(bounds[c + 1])
        step = _rows(len(X) - s)
        for r0 in range(s, e, step):
            r1 = min(e, r0 + step)
            G = A[r0:r1] @ B[s:].T
            far = _extreme(far, G[:, : e - s], sq[r0:r1], r0, s, np.argmax, max)
            if e < len(X):
                near = _extreme(near, G[:, e - s:], sq[r0:r1], r0, e, np.argmin, min)
    sep = float(np.linalg.norm(X[near[1]] - X[near[2]]))
    diam = float(np.linalg.norm(X[far[1]] - X[far[2]]))
    return sep / diam if diam > 0 else float("inf")


def _extreme(best: tuple[float, int, int], G: np.ndarray, sq: np.ndarray, r0: int, c0: int,
             arg: Callable, pick: Callable) -> tuple[float, int, int]:
    cols = arg(G, axis=1)
    values = G[np.arange(len(G)), cols] + sq
    i = int(arg(values))
    return pick(best, (float(values[i]), r0 + i, c0 + int(cols[i])), key=lambda t: t[0])


def silhouette(X: np.ndarray, labels: np.ndarray, metric: Literal["euclidean", "sqeuclidean"] = "euclidean",
               singleton: float = 0.0) -> float:
    """Mean silhouette. Defaults match ``sklearn.metrics.silhouette_score``."""
    return float(np.mean(silhouette_samples(X, labels, metric, singleton)))


def silhouette_samples(X: np.ndarray, labels: np.ndarray, metric: Literal["euclidean", "sqeuclidean"] = "euclidean",
                       singleton: float = 0.0) -> np.ndarray:
    """Per-point silhouette, in row blocks (no n x n matrix). Points are sorted by cluster, so each
    row's summed distance to every cluster is one `np.add.reduceat` over contiguous column slices.
    Equal to scikit-learn's `silhouette_samples` to ~1e-15 (the same |x|² - 2x·y + |y|² distances, the
    diagonal zeroed as scikit-learn does)."""
    X, labels, k = _prepare(X, labels)
    n = len(X)
    if not 1 < k < n:
        return np.full(n, np.nan)
    order = np.argsort(labels, kind="stable")
    Xs, bounds, B = _sorted(X, labels, k)
    A = np.hstack([Xs, np.ones((n, 1))])
    sq = B[:, -1]
    counts = np.diff(bounds).astype(np.float64)
    own_all = labels[order]
    step = max(1, 4 * _BLOCK_ELEMENTS // n)  # 8 MB blocks: the sqrt and reductions gain more than the cache
    s = np.empty(n)
    for i0 in range(0, n, step):
        i1 = min(n, i0 + step)
        rows = np.arange(i1 - i0)
        d = A[i0:i1] @ B.T
        d += sq[i0:i1, None]
        np.maximum(d, 0.0, out=d)
        d[rows, np.arange(i0, i1)] = 0.0  # the expansion leaves ~1e-14 on the diagonal
        if metric == "euclidean":
            np.sqrt(d, out=d)
        sums = np.add.reduceat(d, bounds[:-1], axis=1)  # _prepare leaves no empty cluster
        own = own_all[i0:i1]
        n_own = counts[own]
        a = sums[rows, own] / np.maximum(n_own - 1.0, 1.0)
        means = sums / counts[None, :]
        means[rows, own] = np.inf
        b = means.min(axis=1)
        denom = np.maximum(a, b)
        val = np.divide(b - a, denom, out=np.zeros_like(a), where=denom > 0)
        s[i0:i1] = np.where(n_own > 1, val, singleton)
    out = np.empty(n)
    out[order] = s
    return out


def silhouette_matlab(X: np.ndarray, labels: np.ndarray) -> float:
    """MATLAB ``silhouette`` defaults: squared Euclidean distances, singletons score 1."""
    return silhouette(X, labels, metric="sqeuclidean", singleton=1.0)


def davies_bouldin(X: np.ndarray, labels: np.ndarray) -> float:
    """Davies-Bouldin, equal to sklearn's score but for coincident centroids, which sklearn counts as perfectly
    separated (their ratio 0) and this as the worst case (inf). Written here for that and for speed: 20x
    sklearn's at n = 200 and 4.5x at n = 5000 (d = 20, k = 8), and the sweeps call it per k and repetition."""
    X, labels, k = _prepare(X, labels)
    if not 1 < k < len(X):
        return float("nan")
    centroids = np.stack([X[labels == c].mean(axis=0) for c in range(k)])
    spread = np.array([np.linalg.norm(X[labels == c] - centroids[c], axis=1).mean() for c in range(k)])
    sep = np.sqrt(_sq_dists(centroids, centroids))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (spread[:, None] + spread[None, :]) / sep
    np.fill_diagonal(r, -np.inf)
    r[~np.isfinite(r)] = np.inf
    np.fill_diagonal(r, -np.inf)
    return float(r.max(axis=1).mean())


# -- fuzzy indices ----------------------------------------------------------------------------
def partition_coefficient(U: np.ndarray) -> float:
    U = np.asarray(U, dtype=np.float64)
    return float((U * U).sum() / len(U))


def classification_entropy(U: np.ndarray) -> float:
    U = np.asarray(U, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(U > 0, U * np.log(U), 0.0)
    return float(-terms.sum() / len(U))


def xie_beni(X: np.ndarray, U: np.ndarray, centers: np.ndarray, m: float = 2.0) -> float:
    """Standard Xie-Beni: compactness over the minimum squared centre separation (min is best)."""
    X, U, centers = (np.asarray(a, dtype=np.float64) for a in (X, U, centers))
    if len(centers) < 2:
        return float("nan")
    compact = float((U**m * _sq_dists(X, centers)).sum())
    sep = _sq_dists(centers, centers)
    np.fill_diagonal(sep, np.inf)
    closest = float(sep.min())
    return compact / (len(X) * closest) if closest > 0 else float("inf")  # two centres coincide


def xie_beni_toolbox(X: np.ndarray, U: np.ndarray, centers: np.ndarray, m: float = 2.0) -> float:
    d = np.sqrt(_sq_dists(np.asarray(X, float), np.asarray(centers, float)))
    U = np.asarray(U, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(((d * U**2).sum(axis=0) / (len(X) * d.min(axis=0))).sum())


def _toolbox_p_s(X: np.ndarray, U: np.ndarray, centers: np.ndarray, m: float) -> tuple[np.ndarray, np.ndarray]:
    d = np.sqrt(_sq_dists(np.asarray(X, float), np.asarray(centers, float)))
    U = np.asarray(U, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = (d * U ** (m / 2.0)).sum(axis=0) / U.sum(axis=0)
    s = _sq_dists(np.asarray(centers, float), np.asarray(centers, float)).sum(axis=1)
    return p, s


def separation_toolbox(X: np.ndarray, U: np.ndarray, centers: np.ndarray, m: float = 2.0) -> float:
    p, s = _toolbox_p_s(X, U, centers, m)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(p.sum() / (len(X) * s.min()))


def partition_index_toolbox(X: np.ndarray, U: np.ndarray, centers: np.ndarray, m: float = 2.0) -> float:
    p, s = _toolbox_p_s(X, U, centers, m)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float((p / s).sum())


# -- the registry and the sweep ---------------------------------------------------------------
@dataclass(frozen=True)
class Partition:
    """One clustering result as the indices see it."""

    X: np.ndarray
    labels: np.ndarray
    U: np.ndarray  # memberships (n, k); one-hot for crisp methods
    centers: np.ndarray
    fuzzy: bool
    m: float = 2.0


@dataclass(frozen=True)
class ValidityIndex:
    key: str
    best: Best
    compute: Callable[[Partition], float]
    fuzzy_only: bool = False
    description: str = ""


INDICES: dict[str, ValidityIndex] = {i.key: i for i in (
    ValidityIndex("CH", "max", lambda p: calinski_harabasz(p.X, p.labels), description="Calinski-Harabasz"),
    ValidityIndex("DI", "max", lambda p: dunn(p.X, p.labels), description="Dunn"),
    ValidityIndex("S", "max", lambda p: silhouette(p.X, p.labels), description="silhouette (sklearn)"),
    ValidityIndex("XB", "min", lambda p: xie_beni(p.X, p.U, p.centers, p.m), description="Xie-Beni"),
    ValidityIndex("PC", "max", lambda p: partition_coefficient(p.U), fuzzy_only=True,
                  description="partition coefficient"),
    ValidityIndex("CE", "min", lambda p: classification_entropy(p.U), fuzzy_only=True,
                  description="classification entropy"),
    ValidityIndex("DB", "min", lambda p: davies_bouldin(p.X, p.labels), description="Davies-Bouldin"),
    ValidityIndex("S_matlab", "max", lambda p: silhouette_matlab(p.X, p.labels),
                  description="MATLAB silhouette (sq. Euclidean, singletons 1)"),
    ValidityIndex("XB_toolbox", "max", lambda p: xie_beni_toolbox(p.X, p.U, p.centers, p.m),
                  description="toolbox 'XB' (min data-centre distance; the paper reads max as best)"),
    ValidityIndex("S_toolbox", "min", lambda p: separation_toolbox(p.X, p.U, p.centers, p.m),
                  description="toolbox 'S': separation index"),
    ValidityIndex("SC", "min", lambda p: partition_index_toolbox(p.X, p.U, p.centers, p.m),
                  description="toolbox partition index"),
)}

TABLE_I = ("XB", "CH", "DI", "S")  # the paper's K-means table
TABLE_II = ("PC", "CE", "XB", "DI", "S")  # the paper's fuzzy C-means table


def partition_of(estimator: Any, X: np.ndarray) -> Partition:
    """The partition a fitted estimator found: sklearn's `labels_` and `cluster_centers_` (and `u_`, fuzzy)."""
    labels = np.asarray(estimator.labels_)
    centers = np.asarray(estimator.cluster_centers_)
    U = getattr(estimator, "u_", None)
    fuzzy = U is not None
    if U is None:
        U = np.zeros((len(X), len(centers)))
        U[np.arange(len(X)), labels] = 1.0
    return Partition(np.asarray(X, float), labels, np.asarray(U), centers, fuzzy, getattr(estimator, "m", 2.0))


def evaluate(partition: Partition, indices: Sequence[str]) -> dict[str, float]:
    out = {}
    for key in indices:
        spec = INDICES[key]
        if spec.fuzzy_only and not partition.fuzzy:
            out[key] = float("nan")
            continue
        with np.errstate(all="ignore"):
            value = float(spec.compute(partition))
        out[key] = value if not np.isnan(value) else float("nan")  # ±inf is a value (XB with coincident centres)
    return out


def best_k(ks: Sequence[int], values: Sequence[float] | np.ndarray, best: Best) -> int | None:
    v = np.asarray(values, dtype=np.float64)
    if np.all(np.isnan(v)):
        return None
    i = np.nanargmax(v) if best == "max" else np.nanargmin(v)
    return int(ks[int(i)])


Scale = Literal["range", "standard", "none"]


def scale_features(X: np.ndarray, scale: Scale = "range") -> np.ndarray:
    """Feature scaling before clustering. "range" maps each column to [0, 1], as the MATLAB toolbox's
    clustering functions do internally; "standard" is the z-score; constant columns become 0."""
    from sklearn.preprocessing import MinMaxScaler, StandardScaler

    X = np.asarray(X, dtype=np.float64)
    scalers = {"range": MinMaxScaler, "standard": StandardScaler}
    if scale == "none":
        return X
    if scale not in scalers:
        raise ValueError(f"unknown scale {scale!r}: range, standard or none")
    return scalers[scale]().fit_transform(X)


@dataclass
class Sweep:
    method: str
    features: str
    ks: list[int]
    values: dict[str, list[float]]
    labels: dict[int, np.ndarray]
    scale: str = "range"

    def best_k(self, key: str) -> int | None:
        return best_k(self.ks, self.values[key], INDICES[key].best)

    def as_dict(self) -> dict:
        """The JSON shape the command line prints (NaN -> null)."""
        return {
            "method": self.method, "features": self.features, "k": list(self.ks), "scale": self.scale,
            "indices": {
                key: {"values": [v if np.isfinite(v) else None for v in vals], "best": INDICES[key].best,
                      "best_k": self.best_k(key)}
                for key, vals in self.values.items()
            },
        }


def default_indices(method: str) -> tuple[str, ...]:
    if method == "fcm":
        return (*TABLE_II, "CH", "DB", "XB_toolbox", "S_toolbox", "SC", "S_matlab")
    return (*TABLE_I, "DB", "XB_toolbox", "S_toolbox", "SC", "S_matlab")


def sweep(X: np.ndarray, method: str = "kmeans", ks: Sequence[int] = range(3, 10),
          indices: Sequence[str] | None = None, features: str = "", random_state: int = 0,
          scale: Scale = "range") -> Sweep:
    """Cluster X (after `scale`) for every k with `method` and compute the validity indices there."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or not np.isfinite(X).all():
        raise ValueError("X must be a finite (n, d) array: drop or fill rows with NaN features first")
    if not ks or min(ks) < 1 or max(ks) > len(X):
        raise ValueError(f"cluster counts must lie in 1..{len(X)} (the number of samples), got {list(ks)}")
    X = scale_features(X, scale)
    indices = tuple(indices) if indices is not None else default_indices(method)
    unknown = [k for k in indices if k not in INDICES]
    if unknown:
        raise ValueError(f"unknown validity index {unknown}; choose from {', '.join(INDICES)}")
    ks = [int(k) for k in ks]
    values: dict[str, list[float]] = {key: [] for key in indices}
    labels = {}
    for k in ks:
        est = make_estimator(method, k, random_state).fit(X)
        result = evaluate(partition_of(est, X), indices)
        for key in indices:
            values[key].append(result[key])
        labels[k] = np.asarray(est.labels_)
    return Sweep(method, features, ks, values, labels, scale)
