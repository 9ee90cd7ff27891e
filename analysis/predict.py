"""Near-to-far prediction of foothold robustness (paper §IV.C, Figs. 7-9).

The footholds of the training logs (probed) and of the target (probed or only seen) are described by
the features of their 40 mm patch and clustered without their labels. The patch is cut from the DEM as
the ball foot meets it (`analysis.dem.foot_surface`, the default) or from the bare DEM (`surface =
"terrain"`, the paper's choice): μ_F follows the contact slope the ball finds (the README has the
measured difference). Each cluster is labelled
with the mean offline μ_F of its labelled training members; every other foothold in the cluster gets
that prediction.
A cluster without a labelled member predicts "unknown". The cluster count is the one an internal
validity index prefers (Dunn, as in the paper), and the whole sweep is reported with it.

With the target among the training logs, its labelled probes are split in half (seeded): one half
labels the clusters, the other is predicted. With a separate target, all training labels are used and
every labelled target probe is predicted. A supervised k-nearest-neighbours regressor on the same
features and split is the baseline.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sklearn.neighbors import KNeighborsRegressor
from sklearn.preprocessing import MinMaxScaler

from analysis.cluster import make_estimator
from analysis.dem import Dem, DemParams, dem_from_log, foot_surface
from analysis.features import FeatureParams, FeatureSet, feature_maps, feature_names, foothold_features
from analysis.labels import LABELLED, label_log
from analysis.log import LogError
from analysis.validity import INDICES, best_k, evaluate, partition_of
from rig.output import same_file, save_figure


class PredictParams(BaseModel):
    """Everything the near-to-far prediction depends on."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    features: tuple[FeatureSet, ...] = ("F2",)
    method: str = "kmeans"
    k: int | None = Field(None, ge=2, description="None: chosen by `index` over `ks`")
    ks: tuple[int, ...] = tuple(range(2, 31))
    index: str = Field("DI", description="validity index choosing k (analysis.validity.INDICES)")
    split_seed: int = 0
    random_state: int = 0
    knn_neighbours: int = Field(5, ge=1)
    surface: Literal["foot", "terrain"] = Field(
        "foot", description="features of the DEM as the ball foot meets it (analysis.dem.foot_surface), "
                            "or of the bare DEM as in the paper")
    foot_radius_m: float = Field(0.02, gt=0, description="the ball foot's radius (4 cm diameter)")

    @field_validator("index")
    @classmethod
    def _known_index(cls, v: str) -> str:
        if v not in INDICES or INDICES[v].fuzzy_only:
            raise ValueError(f"index must be one of {', '.join(k for k, i in INDICES.items() if not i.fuzzy_only)}")
        return v


@dataclass
class Footholds:
    """The probed footholds of one log: where, their patch features and their offline labels."""

    xy: np.ndarray  # (n, 2)
    X: np.ndarray  # (n, F) features, NaN rows = the patch has holes
    mu: np.ndarray  # (n,) μ_F, NaN = not labelled (aborted, incomplete)
    source: list[str]  # log of each foothold
    ids: list[str]


@dataclass
class Prediction:
    k: int
    k_rule: str
    mae: float
    unknown_fraction: float
    n_train: int
    n_test: int
    sweep: list[dict]
    baseline: dict
    global_mean_mae: float
    test_mu: np.ndarray
    test_pred: np.ndarray
    cluster_mu: np.ndarray  # (k,) NaN = unknown
    features: list[str]
    mu_map: np.ndarray | None = None
    cluster_map: np.ndarray | None = None
    dem: Dem | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        return _clean({"k": self.k, "k_rule": self.k_rule, "mae": self.mae, "unknown_fraction": self.unknown_fraction,
                       "n_train": self.n_train, "n_test": self.n_test, "sweep": self.sweep,
                       "baseline": self.baseline, "global_mean_mae": self.global_mean_mae,
                       "cluster_mu": self.cluster_mu.tolist(), "features": self.features})

    def save(self, path: str | Path, inputs: Sequence[str | Path] = (), force: bool = False) -> Path:
        """Written whole or not at all; `out` becomes out.npz (the path returned)."""
        from rig.output import atomic_output, npz_path

        path = npz_path(path)
        extra = {}
        if self.mu_map is not None and self.dem is not None:
            extra = {"mu_map": self.mu_map.astype(np.float32), "unknown": ~np.isfinite(self.mu_map),
                     "cluster_map": self.cluster_map, "heights": self.dem.heights.astype(np.float32),
                     "cell_size": self.dem.cell_size, "origin": np.asarray(self.dem.origin)}
        import json

        with atomic_output(path, inputs, force) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, k=self.k, cluster_mu=self.cluster_mu, test_mu=self.test_mu,
                                test_pred=self.test_pred, summary=json.dumps(self.as_dict()), **extra)
        return path


# -- footholds from logs ------------------------------------------------------------------------------
def described_surface(dem: Dem, params: PredictParams) -> Dem:
    """The surface whose patches the features describe."""
    return foot_surface(dem, params.foot_radius_m) if params.surface == "foot" else dem


def log_footholds(path: str | Path, params: PredictParams, dem_params: DemParams | None = None,
                  feature_params: FeatureParams | None = None) -> tuple[Footholds, Dem, Dem]:
    """The probed footholds of a log, its DEM, and the `described_surface` their features describe."""
    labels, _ = label_log(path)
    dem = dem_from_log(path, dem_params)
    surface = described_surface(dem, params)
    xy = np.array([[lb.target_x, lb.target_y] for lb in labels]).reshape(-1, 2)
    patches = surface.patches(xy, (feature_params or FeatureParams()).patch_cells)
    X, _ = foothold_features(patches, params.features, feature_params) if len(xy) else (np.empty((0, 0)), [])
    mu = np.array([lb.mu_f if lb.outcome in LABELLED else np.nan for lb in labels], dtype=float)
    return Footholds(xy, X, mu, [str(path)] * len(labels), [lb.foothold_id for lb in labels]), dem, surface


def half_split(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[: (n + 1) // 2]), np.sort(order[(n + 1) // 2:])


@dataclass
class Split:
    """Which footholds cluster (all with complete patches), label the clusters, and are predicted."""

    X_fit: np.ndarray
    X_train: np.ndarray
    mu_train: np.ndarray
    X_test: np.ndarray
    mu_test: np.ndarray


def make_split(train: Sequence[Footholds], target: Footholds | None, target_in_train: int | None,
               seed: int = 0) -> Split:
    """All training labels; with the target being training log `target_in_train`, half of its labelled
    probes label the clusters and the other half are the test; with a separate target, all its labelled
    probes are the test; with a bare DEM as target, there is no test."""
    complete = [np.isfinite(f.X).all(axis=1) for f in train]
    labelled = [c & np.isfinite(f.mu) for f, c in zip(train, complete, strict=True)]
    X_fit = [f.X[c] for f, c in zip(train, complete, strict=True)]
    tr_X, tr_mu, te_X, te_mu = [], [], [np.empty((0, train[0].X.shape[1]))], [np.empty(0)]
    for n, (f, lab) in enumerate(zip(train, labelled, strict=True)):
        idx = np.flatnonzero(lab)
        if n == target_in_train:
            a, b = half_split(len(idx), seed)
            te_X.append(f.X[idx[b]])
            te_mu.append(f.mu[idx[b]])
            idx = idx[a]
        tr_X.append(f.X[idx])
        tr_mu.append(f.mu[idx])
    if target is not None and target_in_train is None:
        ok = np.isfinite(target.X).all(axis=1)
        X_fit.append(target.X[ok])
        te_X.append(target.X[ok & np.isfinite(target.mu)])
        te_mu.append(target.mu[ok & np.isfinite(target.mu)])
    return Split(np.concatenate(X_fit), np.concatenate(tr_X), np.concatenate(tr_mu), np.concatenate(te_X),
                 np.concatenate(te_mu))


# -- the method -----------------------------------------------------------------------------------------
def near_to_far(split: Split, params: PredictParams | None = None) -> tuple[Prediction, object, MinMaxScaler]:
    """Cluster every foothold by its features, label clusters from the training labels, predict the test."""
    params = params or PredictParams()
    if len(split.X_train) < 2:
        raise LogError(f"only {len(split.X_train)} labelled footholds with complete patches to learn from")
    scaler = MinMaxScaler().fit(split.X_fit)
    Z_fit, Z_tr, Z_te = (np.clip(scaler.transform(v), -1, 2) if len(v) else v
                         for v in (split.X_fit, split.X_train, split.X_test))
    mu_tr, mu_te = split.mu_train, split.mu_test
    ks = [k for k in params.ks if k < len(Z_fit)] if params.k is None else [params.k]
    if not ks or max(ks) > len(Z_fit):
        raise LogError(f"cannot make {params.k or min(params.ks)} clusters of {len(Z_fit)} footholds")
    rows, fitted = [], {}
    for k in ks:
        est = make_estimator(params.method, k, params.random_state).fit(Z_fit)
        cmu = _cluster_mu(est.predict(Z_tr), mu_tr, k)
        pred = cmu[est.predict(Z_te)] if len(Z_te) else np.empty(0)
        index = evaluate(partition_of(est, Z_fit), [params.index])[params.index]
        rows.append({"k": k, "mae": _mae(pred, mu_te), "unknown_fraction": _unknown(pred), params.index: index})
        fitted[k] = (est, cmu, pred)
    k, rule = (params.k, "given") if params.k is not None else (_choose(ks, rows, params.index), params.index)
    est, cmu, pred = fitted[k]
    row = next(r for r in rows if r["k"] == k)
    baseline = {"name": "knn", "mae": float("nan")}
    if len(Z_te):
        knn = KNeighborsRegressor(n_neighbors=min(params.knn_neighbours, len(Z_tr))).fit(Z_tr, mu_tr)
        baseline = {"name": f"knn{knn.n_neighbors}", "mae": _mae(knn.predict(Z_te), mu_te)}
    prediction = Prediction(k, rule, row["mae"], row["unknown_fraction"], len(Z_tr), len(Z_te), rows, baseline,
                            _mae(np.full(len(mu_te), mu_tr.mean()), mu_te), mu_te, pred, cmu, [])
    return prediction, est, scaler


def _choose(ks: list[int], rows: list[dict], index: str) -> int:
    values = np.array([r[index] for r in rows], dtype=float)
    values[~np.isfinite(values)] = np.nan
    k = best_k(ks, values, INDICES[index].best)
    return ks[0] if k is None else k


def _unknown(pred: np.ndarray) -> float:
    return float(np.mean(~np.isfinite(pred))) if len(pred) else float("nan")


def predict_map(prediction: Prediction, estimator: object, scaler: MinMaxScaler, dem: Dem, surface: Dem,
                sets: Sequence[FeatureSet], feature_params: FeatureParams | None = None) -> None:
    """μ_F of every cell's foothold on the DEM (Fig. 9), from the features of `surface` (the DEM as
    described, see `described_surface`); NaN where unknown (no labelled cluster, or holes)."""
    maps, _ = feature_maps(surface.heights, sets, feature_params)
    F = maps.reshape(maps.shape[0], -1).T
    ok = np.isfinite(F).all(axis=1)
    cluster = np.full(len(F), -1, dtype=np.int32)
    if ok.any():
        cluster[ok] = estimator.predict(np.clip(scaler.transform(F[ok]), -1, 2))
    mu = np.where(cluster >= 0, prediction.cluster_mu[np.maximum(cluster, 0)], np.nan)
    prediction.mu_map, prediction.cluster_map, prediction.dem = mu.reshape(dem.shape), cluster.reshape(dem.shape), dem


def _cluster_mu(labels: np.ndarray, mu: np.ndarray, k: int) -> np.ndarray:
    total = np.bincount(labels, weights=mu, minlength=k)
    count = np.bincount(labels, minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _mae(pred: np.ndarray, truth: np.ndarray) -> float:
    known = np.isfinite(pred)
    return float(np.mean(np.abs(pred[known] - truth[known]))) if known.any() else float("nan")


def _clean(v: object) -> object:
    """JSON-ready: NaN -> None, numpy scalars -> Python."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v




def read_prediction(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a `footprobe predict` output, checked (a one-line LogError otherwise)."""
    from rig.npz import NpzError, read_npz

    try:
        d = read_npz(path, ("k", "cluster_mu"), "prediction")
    except NpzError as exc:
        raise LogError(str(exc)) from None
    if "mu_map" in d:
        shapes = {k: d[k].shape for k in ("mu_map", "cluster_map", "heights") if k in d}
        if len(shapes) != 3 or len(set(shapes.values())) != 1 or d["mu_map"].ndim != 2:
            raise LogError(f"{path}: mu_map, cluster_map and heights must be 2-D grids of one shape, got {shapes}")
    return d


def run(train: Sequence[str | Path], target: str | Path, params: PredictParams | None = None,
        dem_params: DemParams | None = None, mapper: Callable | None = None) -> tuple[Prediction, list[Footholds]]:
    """The `footprobe predict` pipeline: footholds of every log, the split, the sweep and the target's map.
    `mapper(func, paths)` computes the training logs' footholds (a campaign fans them out on Dask); the
    default is the built-in map, in this process."""
    params = params or PredictParams()
    train = [Path(p) for p in train]
    per_log = list((mapper or map)(partial(log_footholds, params=params, dem_params=dem_params), train))
    parts = [fh for fh, _, _ in per_log]
    dems = [(dem, surface) for _, dem, surface in per_log]
    target = Path(target)
    same = [n for n, p in enumerate(train) if same_file(p, target)]
    target_fh = None
    if same:
        target_dem, target_surface = dems[same[0]]
    elif target.suffix == ".npz":
        target_dem = Dem.load(target)
        target_surface = described_surface(target_dem, params)
    else:
        target_fh, target_dem, target_surface = log_footholds(target, params, dem_params)
    split = make_split(parts, target_fh, same[0] if same else None, params.split_seed)
    prediction, estimator, scaler = near_to_far(split, params)
    prediction.features = feature_names(params.features)
    predict_map(prediction, estimator, scaler, target_dem, target_surface, params.features)
    probes = [parts[same[0]]] if same else ([target_fh] if target_fh is not None else [])
    return prediction, probes


def prediction_figure(prediction: Prediction, png: str | Path, probes: Sequence[Footholds] = (),
                      force: bool = False) -> Path:
    """Fig. 9: the target DEM, the predicted μ_F of every cell's foothold (unknown in grey) and the probes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dem = prediction.dem
    if dem is None or prediction.mu_map is None:
        raise ValueError("no map to draw: run predict_map first")
    xs, ys = dem.axes()
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), dpi=110)
    im = axes[0].imshow(dem.heights * 1e3, origin="lower", extent=extent, cmap="terrain")
    fig.colorbar(im, ax=axes[0], label="height (mm)")
    axes[0].set_title("DEM")
    axes[1].imshow(np.where(np.isfinite(prediction.mu_map), np.nan, 1.0), origin="lower", extent=extent,
                   cmap="Greys", vmin=0, vmax=2)
    im = axes[1].imshow(prediction.mu_map, origin="lower", extent=extent, cmap="RdYlGn", vmin=0, vmax=1)
    fig.colorbar(im, ax=axes[1], label="predicted μ_F (grey: unknown)")
    for f in probes:
        ok = np.isfinite(f.mu)
        axes[1].scatter(f.xy[ok, 0], f.xy[ok, 1], c=f.mu[ok], cmap="RdYlGn", vmin=0, vmax=1, s=18,
                        edgecolors="k", linewidths=0.5)
    axes[1].set_title(f"near-to-far prediction, k = {prediction.k} ({prediction.k_rule})")
    for ax in axes:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    return save_figure(fig, png, force=force)


def format_prediction(p: Prediction) -> str:
    d = p.as_dict()
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines = [f"k = {d['k']} ({d['k_rule']}): MAE {fmt(d['mae'])}, unknown {fmt(d['unknown_fraction'])} "
             f"({d['n_train']} labelled footholds train, {d['n_test']} tested)",
             f"baseline {d['baseline']['name']}: MAE {fmt(d['baseline']['mae'])}; global mean: MAE "
             f"{fmt(d['global_mean_mae'])}", "     k    MAE  unknown  index"]
    key = next((k for k in d["sweep"][0] if k not in ("k", "mae", "unknown_fraction")), None) if d["sweep"] else None
    for r in d["sweep"]:
        mark = " <" if r["k"] == d["k"] else ""
        lines.append(f"  {r['k']:4d}  {fmt(r['mae'])}    {fmt(r['unknown_fraction'])}  {fmt(r.get(key))}{mark}")
    return "\n".join(lines)
