"""Analysis-core benchmarks, each against a baseline measured in the same run.

    .venv/bin/python bench/bench_analysis.py [--quick]

Goals (issue #3):
- FCM vs scikit-fuzzy `cmeans`, n = 1e5, d = 20, c = 6, same initial memberships and iterations: >= 4x, same centres;
- all 40 F1+F2 features at every cell of a 1000 x 1000 DEM: <= 0.6 s warm, the first call in a process
  <= 1.5x warm, >= 100x a per-patch loop, the same values to 1e-9 (issues #3, #13);
- exact Dunn at n = 2e4: >= 4x faster than `sklearn.metrics.silhouette_score`, <= 200 MB extra (#13);
- our exact silhouette: >= 3x sklearn's at n >= 1e4, the same values to 1e-10 (#13);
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


FIRST_CALL = """
import sys, time
import numpy as np
from analysis.features import feature_maps
size = int(sys.argv[1])
rng = np.random.default_rng(1)
dem = 0.3 + np.cumsum(np.cumsum(rng.normal(0, 1e-4, (size, size)), 0), 1) * 0.01
t = time.perf_counter()
feature_maps(dem, ("F1", "F2"))
print(time.perf_counter() - t)
"""


def bench_feature_maps(size: int) -> None:
    import subprocess
    import sys
    from pathlib import Path

    from analysis.features import feature_maps, foothold_features

    root = Path(__file__).resolve().parents[1]
    first = float(subprocess.run([sys.executable, "-c", FIRST_CALL, str(size)], cwd=root, check=True,
                                 capture_output=True, text=True).stdout)
    rng = np.random.default_rng(1)
    dem = 0.3 + np.cumsum(np.cumsum(rng.normal(0, 1e-4, (size, size)), 0), 1) * 0.01
    t_map, (maps, names) = timed(lambda: feature_maps(dem, ("F1", "F2")), repeats=3)
    cells = [(i, j) for i in range(20, size - 20, max(1, size // 40)) for j in range(20, size - 20, 7)][:2000]
    t0 = time.perf_counter()
    X, _ = foothold_features(np.stack([dem[i - 20:i + 20, j - 20:j + 20] for i, j in cells]), ("F1", "F2"))
    batch = time.perf_counter() - t0
    D = np.stack([maps[:, i, j] for i, j in cells])
    rel = float(np.max(np.abs(D - X) / (1e-12 + 1e-9 * np.abs(X))))  # the tests' rtol 1e-9, atol 1e-12
    t0 = time.perf_counter()
    for i, j in cells[:300]:
        foothold_features(dem[None, i - 20:i + 20, j - 20:j + 20], ("F1", "F2"))
    per_patch = (time.perf_counter() - t0) / 300
    n_valid = int(np.isfinite(maps[0]).sum())
    loop = per_patch * n_valid
    print(f"F1+F2 maps ({len(names)} features) on {size}x{size}: warm {t_map:.2f} s (goal <= 0.6 s), first call in "
          f"a process {first:.2f} s = {first / t_map:.2f}x warm (goal <= 1.5x); per-patch loop {per_patch * 1e3:.2f} "
          f"ms/patch x {n_valid} patches = {loop:.0f} s -> {loop / t_map:.0f}x (goal >= 100x); batch of {len(cells)} "
          f"patches {batch:.2f} s; worst |map - per-patch| / (1e-12 + 1e-9 |per-patch|) {rel:.2f} (goal <= 1)")


def bench_dunn(n: int) -> None:
    from sklearn.metrics import silhouette_samples as sk_samples
    from sklearn.metrics import silhouette_score

    from analysis.validity import dunn, silhouette_samples

    rng = np.random.default_rng(2)
    X = rng.normal(size=(n, 20)) + rng.integers(6, size=n)[:, None] * 2.0
    labels = np.argmin(((X[:, None, :2] - np.arange(6)[None, :, None] * 2.0) ** 2).sum(-1), axis=1)
    t_sil, ref = timed(lambda: silhouette_score(X, labels))
    tracemalloc.start()
    t_dunn, _ = timed(lambda: dunn(X, labels), repeats=2)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    t_ours, ours = timed(lambda: silhouette_samples(X, labels), repeats=2)
    m = min(n, 4000)
    diff = float(np.abs(silhouette_samples(X[:m], labels[:m]) - sk_samples(X[:m], labels[:m])).max())
    print(f"exact Dunn n={n}: {t_dunn:.2f} s, sklearn silhouette_score {t_sil:.2f} s -> {t_sil / t_dunn:.2f}x "
          f"(goal >= 4x); peak memory {peak / 2**20:.0f} MiB (goal <= 200) vs an n x n matrix "
          f"{n * n * 8 / 2**20:.0f} MiB")
    print(f"our silhouette n={n}: {t_ours:.2f} s -> {t_sil / t_ours:.2f}x sklearn's (goal >= 3x); mean "
          f"{np.mean(ours):.12f} vs {ref:.12f}; per-sample max difference at n={m}: {diff:.1e} (goal <= 1e-10)")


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
    bench_dunn(10_000 if q else 20_000)
    bench_kmedoids(1_000 if q else 5_000)


if __name__ == "__main__":
    main()
