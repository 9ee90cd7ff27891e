"""Analysis-core benchmarks, each against a baseline measured in the same run.

    .venv/bin/python bench/bench_analysis.py [--quick]

Goals (issue #3):
- FCM vs scikit-fuzzy `cmeans`, n = 1e5, d = 20, c = 6, same initial memberships and iterations: >= 4x, same centres;
- all 40 F1+F2 features at every cell of a 1000 x 1000 DEM: <= 2 s, >= 100x a per-patch loop;
- exact Dunn at n = 2e4: no slower than `sklearn.metrics.silhouette_score`, without O(n²) memory;
- K-medoids (PAM option) at n = 5000: loss within 1% of FasterPAM (`kmedoids`, GPL, benchmark-only).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np


def timed(fn, repeats: int = 1):
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def bench_fcm(n: int, iters: int) -> None:
    import skfuzzy

    from analysis.cluster import FuzzyCMeans

    rng = np.random.default_rng(0)
    centres = rng.normal(0, 4, (6, 20))
    X = centres[rng.integers(6, size=n)] + rng.normal(0, 1, (n, 20))
    u0 = rng.random((6, n))
    u0 /= u0.sum(axis=0)
    t_sk, (_cntr, u, *_rest) = timed(lambda: skfuzzy.cmeans(X.T, 6, 2.0, error=0.0, maxiter=iters, init=u0.copy()))
    t_ours, fcm = timed(lambda: FuzzyCMeans(6, max_iter=iters, tol=0.0, init=u0.T.copy()).fit(X), repeats=2)
    um = u.T**2
    sk_final = um.T @ X / um.sum(axis=0)[:, None]  # skfuzzy returns the centres one step behind its u
    err = np.abs(sk_final - fcm.cluster_centers_).max()
    print(f"FCM n={n} d=20 c=6 {iters} it: scikit-fuzzy {t_sk:.3f} s, ours {t_ours:.3f} s -> {t_sk / t_ours:.1f}x "
          f"(goal >= 4x); max centre difference {err:.1e}")


def bench_feature_maps(size: int) -> None:
    from analysis.features import feature_maps, foothold_features

    rng = np.random.default_rng(1)
    dem = 0.3 + np.cumsum(np.cumsum(rng.normal(0, 1e-4, (size, size)), 0), 1) * 0.01
    t_map, (maps, names) = timed(lambda: feature_maps(dem, ("F1", "F2")), repeats=2)
    cells = [(i, j) for i in range(20, size - 20, max(1, size // 40)) for j in range(20, size - 20, 7)][:2000]
    t0 = time.perf_counter()
    for i, j in cells:
        foothold_features(dem[None, i - 20:i + 20, j - 20:j + 20], ("F1", "F2"))
    per_patch = (time.perf_counter() - t0) / len(cells)
    n_valid = int(np.isfinite(maps[0]).sum())
    loop = per_patch * n_valid
    print(f"F1+F2 maps ({len(names)} features) on {size}x{size}: {t_map:.2f} s (goal <= 2 s); per-patch loop "
          f"{per_patch * 1e3:.2f} ms/patch x {n_valid} patches = {loop:.0f} s -> {loop / t_map:.0f}x (goal >= 100x)")


def bench_dunn(n: int) -> None:
    from sklearn.metrics import silhouette_score

    from analysis.validity import dunn

    rng = np.random.default_rng(2)
    X = rng.normal(size=(n, 20)) + rng.integers(6, size=n)[:, None] * 2.0
    labels = np.argmin(((X[:, None, :2] - np.arange(6)[None, :, None] * 2.0) ** 2).sum(-1), axis=1)
    t_sil, _ = timed(lambda: silhouette_score(X, labels))
    tracemalloc.start()
    t_dunn, _ = timed(lambda: dunn(X, labels))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"Dunn n={n}: {t_dunn:.2f} s, sklearn silhouette_score {t_sil:.2f} s -> {t_sil / t_dunn:.2f}x "
          f"(goal >= 1x); peak memory {peak / 2**20:.0f} MiB vs an n x n matrix {n * n * 8 / 2**20:.0f} MiB")


def bench_kmedoids(n: int) -> None:
    try:
        import kmedoids
    except ImportError:
        print("K-medoids: `kmedoids` not installed (make bench installs the [bench] extra); skipped")
        return
    from scipy.spatial.distance import cdist

    from analysis.cluster import KMedoids

    rng = np.random.default_rng(3)
    X = rng.normal(size=(n, 10)) + rng.integers(8, size=n)[:, None] * 1.5
    D = cdist(X, X)
    t_ref, ref = timed(lambda: kmedoids.fasterpam(D, 8, random_state=0))
    t_ours, ours = timed(lambda: KMedoids(8, method="pam", random_state=0).fit(X))
    print(f"K-medoids n={n} k=8: loss ours {ours.loss_:.2f} vs FasterPAM {float(ref.loss):.2f} "
          f"({(ours.loss_ / float(ref.loss) - 1) * 100:+.2f}%, goal within 1%); time ours {t_ours:.2f} s, "
          f"FasterPAM (Rust, distances precomputed) {t_ref:.2f} s -> {t_ref / t_ours:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    q = parser.parse_args().quick
    bench_fcm(20_000 if q else 100_000, 50 if q else 100)
    bench_feature_maps(400 if q else 1000)
    bench_dunn(5_000 if q else 20_000)
    bench_kmedoids(1_000 if q else 5_000)


if __name__ == "__main__":
    main()
