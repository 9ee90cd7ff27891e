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

Beside the paper's method, `PredictParams.models` runs the other predictors of
:mod:`analysis.predictors` (knn, physics, hybrid, oracle) on the same split and the same map, each
reported with its MAE on the same tested footholds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sklearn.base import clone

from analysis.choices import MODELS, ORACLES
from analysis.dem import Dem, DemParams, dem_from_log, foot_surface, ground_truth, terrain_dem
from analysis.features import FeatureParams, FeatureSet, feature_maps, feature_names, foothold_features
from analysis.forward import (
    DEM_CONTACT_CELL_M,
    DEM_CONTACT_TOLERANCE_M,
    DEM_SETTLE_FRICTION,
    SIM_CONTACT_TOLERANCE_M,
    as_contacts,
    foothold_contacts,
    no_contacts,
    normal_map,
)
from analysis.intervals import COVERAGE, bounds, calibrated
from analysis.labels import label_log, log_protocol
from analysis.predictors import (
    FALLBACK,
    ClusterModel,
    Footholds,
    HybridModel,
    KnnModel,
    WithFallback,
    _Model,
    contact_slope,
    mae,
    make_model,
    slope_map,
    unknown_fraction,
)
from analysis.validity import INDICES
from contract.leg import FOOT_RADIUS
from contract.output import json_ready, same_file, save_figure
from contract.probemaths import LABELLED, ProbeProtocol
from contract.terrain import Terrain, collision_terrain
from logformat.reader import Log, LogError

__all__ = ["Footholds", "PredictParams", "Prediction", "log_footholds", "make_split", "run"]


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
    foot_radius_m: float = Field(FOOT_RADIUS, gt=0, description="the ball foot's radius (4 cm diameter)")
    models: tuple[str, ...] = Field(("cluster",), description="predictors to run (analysis.predictors.MODELS); "
                                                              "the cluster method always runs: it is the reference")
    slope_step_m: float = Field(0.004, gt=0, le=0.02, description="central differences of the contact slope α")
    # the forward model's contacts on the DEM. Chosen on the bench's natural sessions (bench/bench_predict.py,
    # one log fitted, the other predicted): 4 mm and 0.2 mm, the simulator's own, gave 0.054; 6 mm and 1 mm
    # 0.044, the DEM's depth noise averaged out
    contact_cell_m: float = Field(DEM_CONTACT_CELL_M, gt=0, le=0.02, description="the forward model: the DEM "
                                  "averaged over blocks this wide for the ball's contacts")
    contact_tolerance_m: float = Field(DEM_CONTACT_TOLERANCE_M, gt=0, le=0.005, description="the forward model: a "
                                       "point this close to the resting ball on the DEM shares its load")
    settle_friction: float = Field(DEM_SETTLE_FRICTION, gt=0, le=3, description="the forward model: the friction "
                                   "a ball put down on the DEM slides under until it rests (the oracle: the true one)")
    coverage: float = Field(COVERAGE, gt=0, lt=1, description="every prediction's interval covers a label with "
                            "this probability (split conformal on the training footholds' cross-validation)")

    @field_validator("models")
    @classmethod
    def _known_models(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        names = MODELS if "all" in v else v
        unknown = [m for m in names if m not in MODELS]
        if unknown or not names:
            raise ValueError(f"unknown model(s) {unknown}; choose from {', '.join(MODELS)} or all")
        return tuple(dict.fromkeys(("cluster", *names)))

    @field_validator("index")
    @classmethod
    def _known_index(cls, v: str) -> str:
        if v not in INDICES or INDICES[v].fuzzy_only:
            raise ValueError(f"index must be one of {', '.join(k for k, i in INDICES.items() if not i.fuzzy_only)}")
        return v


@dataclass
class Prediction:
    """The cluster method's result (the paper's reference: today's fields) and every model's."""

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
    models: list[dict] = field(default_factory=list)  # {"name", "mae", "unknown_fraction", "n_test", ...}
    model_preds: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # on the tested footholds
    model_maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # μ_F map per model
    # every model with its fallback: the tested footholds' predictions and 90% bounds, and its maps' lower bound
    filled_preds: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    test_bounds: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)
    lower_maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    test_ids: list[str] = field(default_factory=list, repr=False)
    mu_map: np.ndarray | None = None  # the cluster method's map (the paper's Fig. 9)
    cluster_map: np.ndarray | None = None
    dem: Dem | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        return json_ready({"k": self.k, "k_rule": self.k_rule, "mae": self.mae,
                           "unknown_fraction": self.unknown_fraction,
                           "n_train": self.n_train, "n_test": self.n_test, "sweep": self.sweep,
                           "baseline": self.baseline, "global_mean_mae": self.global_mean_mae,
                           "cluster_mu": self.cluster_mu.tolist(), "features": self.features, "models": self.models})

    def save(self, path: str | Path, inputs: Sequence[str | Path] = (), force: bool = False) -> Path:
        """Written whole or not at all; `out` becomes out.npz (the path returned)."""
        import json

        from contract.output import atomic_output, npz_path

        path = npz_path(path)
        extra: dict[str, np.ndarray | float | None] = {}
        if self.mu_map is not None and self.dem is not None:
            extra = {"mu_map": self.mu_map.astype(np.float32), "unknown": ~np.isfinite(self.mu_map),
                     "cluster_map": self.cluster_map, "heights": self.dem.heights.astype(np.float32),
                     "cell_size": self.dem.cell_size, "origin": np.asarray(self.dem.origin)}
            extra |= {f"mu_map_{name}": m.astype(np.float32) for name, m in self.model_maps.items()}
            extra |= {f"mu_lower_{name}": m.astype(np.float32) for name, m in self.lower_maps.items()}
        extra |= {f"test_pred_{name}": v for name, v in self.model_preds.items()}
        extra |= {f"test_filled_{name}": v for name, v in self.filled_preds.items()}
        extra |= {f"test_{side}_{name}": b[k] for name, b in self.test_bounds.items()
                  for k, side in enumerate(("lower", "upper"))}
        extra["test_ids"] = np.array(self.test_ids, dtype=str)
        with atomic_output(path, inputs, force) as tmp, open(tmp, "wb") as f:
            # numpy's stub types **kwds like its allow_pickle argument
            np.savez_compressed(f, k=self.k, cluster_mu=self.cluster_mu, test_mu=self.test_mu,
                                test_pred=self.test_pred, summary=json.dumps(self.as_dict()),
                                **extra)  # type: ignore[arg-type]  # numpy stubs: see above
        return path


# -- footholds from logs ------------------------------------------------------------------------------
def described_surface(dem: Dem, params: PredictParams) -> Dem:
    """The surface whose patches the features describe."""
    return foot_surface(dem, params.foot_radius_m) if params.surface == "foot" else dem


@dataclass
class Truth:
    """What only a virtual rig's log knows: the simulator's friction, the ground truth's foot surface and the
    surface the simulated ball really met (the terrain resampled at the log's `collision_cell_m`)."""

    friction: float
    surface: Dem
    contact_surface: Dem


def log_truth(path: str | Path, params: PredictParams) -> Truth | None:
    with Log.open(path) as log:
        terrain = ground_truth(log)
        config = log.config() or {}
    sim = config.get("sim") or {}
    friction = sim.get("friction")
    if terrain is None or not isinstance(friction, (int, float)):
        return None
    cell = sim.get("collision_cell_m")
    return sim_truth(terrain, float(friction), float(cell) if isinstance(cell, (int, float)) else None,
                     params.foot_radius_m)


def sim_truth(terrain: Terrain, friction: float, collision_cell_m: float | None, foot_radius_m: float) -> Truth:
    """The Truth of a simulated terrain: its foot surface, and the surface its ball met (the terrain resampled at
    the simulator's `collision_cell_m`, the terrain itself without one)."""
    contact = collision_terrain(terrain, collision_cell_m) if collision_cell_m is not None else terrain
    return Truth(friction, foot_surface(terrain_dem(terrain), foot_radius_m), terrain_dem(contact))


def log_footholds(path: str | Path, params: PredictParams, dem_params: DemParams | None = None,
                  feature_params: FeatureParams | None = None) -> tuple[Footholds, Dem, Dem, Truth | None]:
    """The probed footholds of a log, its DEM, the `described_surface` their features describe, and the
    log's ground truth (None from a real rig)."""
    labels, _ = label_log(path)
    with Log.open(path) as log:
        protocol = log_protocol(log)
    dem = dem_from_log(path, dem_params)
    surface = described_surface(dem, params)
    xy = np.array([[lb.target_x, lb.target_y] for lb in labels]).reshape(-1, 2)
    patches = surface.patches(xy, (feature_params or FeatureParams()).patch_cells)
    X, _ = foothold_features(patches, params.features, feature_params) if len(xy) else (np.empty((0, 0)), [])
    mu = np.array([lb.mu_f if lb.outcome in LABELLED else np.nan for lb in labels], dtype=float)
    truth = log_truth(path, params)
    # α is the contact slope, whatever the features describe
    foot = surface if params.surface == "foot" else foot_surface(dem, params.foot_radius_m)
    footholds = Footholds(xy, X, mu, [str(path)] * len(labels), [lb.foothold_id for lb in labels],
                          contact_slope(foot, xy, params.slope_step_m),
                          contact_slope(truth.surface, xy, params.slope_step_m) if truth else np.full(len(xy), np.nan),
                          np.full(len(xy), truth.friction if truth else np.nan),
                          foothold_contacts(dem, xy, params.foot_radius_m, params.contact_tolerance_m,
                                            params.contact_cell_m, params.settle_friction),
                          foothold_contacts(truth.contact_surface, xy, params.foot_radius_m, SIM_CONTACT_TOLERANCE_M,
                                            truth.contact_surface.cell_size, truth.friction) if truth
                          else no_contacts(len(xy)),
                          protocol)
    return footholds, dem, surface, truth


def half_split(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[: (n + 1) // 2]), np.sort(order[(n + 1) // 2:])


@dataclass
class Split:
    """The footholds the models fit on (every one with a complete patch; the tested ones unlabelled) and
    the tested footholds with their labels."""

    fit: Footholds
    test: Footholds


def make_split(train: Sequence[Footholds], target: Footholds | None, target_in_train: int | None,
               seed: int = 0) -> Split:
    """All training labels; with the target being training log `target_in_train`, half of its labelled
    probes label and the other half are the test; with a separate target, all its labelled probes are
    the test; with a bare DEM as target, there is no test."""
    fit, tests = [], []
    for n, f in enumerate(train):
        f = f.take(f.complete)
        if n == target_in_train:
            idx = np.flatnonzero(f.labelled)
            _, b = half_split(len(idx), seed)
            tests.append(f.take(idx[b]))
            f = replace(f, mu=f.mu.copy())
            f.mu[idx[b]] = np.nan  # tested: in the fit (its patch clusters), its label hidden; order kept
        fit.append(f)
    if target is not None and target_in_train is None:
        t = target.take(target.complete)
        tests.append(t.take(t.labelled))
        fit.append(t.unlabelled())
    empty = train[0].take(np.zeros(len(train[0]), dtype=bool))
    return Split(Footholds.concat(fit), Footholds.concat(tests) if tests else empty)


# -- the methods ------------------------------------------------------------------------------------------
def near_to_far(split: Split, params: PredictParams | None = None) -> tuple[Prediction, ClusterModel]:
    """The paper's method on the split (with its sweep over k), the kNN baseline, then every other model."""
    params = params or PredictParams()
    labelled = split.fit.labelled
    if labelled.sum() < 2:
        raise LogError(f"only {int(labelled.sum())} labelled footholds with complete patches to learn from")
    try:
        cluster = ClusterModel(params.method, params.k, params.ks, params.index, params.random_state).fit(split.fit)
    except ValueError as exc:
        raise LogError(str(exc)) from None
    test, mu_te = split.test, split.test.mu
    rows: list[dict[str, Any]] = []
    for row in cluster.sweep_:
        pred = cluster.predict(test, int(row["k"]))
        rows.append({"k": row["k"], "mae": mae(pred, mu_te), "unknown_fraction": unknown_fraction(pred)}
                    | {key: v for key, v in row.items() if key != "k"})
    pred = cluster.predict(test)
    row = next(r for r in rows if r["k"] == cluster.k_)
    baseline = {"name": "knn", "mae": float("nan")}
    if len(test):
        knn = KnnModel(params.knn_neighbours).fit(split.fit)
        baseline = {"name": f"knn{knn.regressor_.n_neighbors}", "mae": mae(knn.predict(test), mu_te)}
    mu_tr = split.fit.mu[labelled]
    prediction = Prediction(cluster.k_, cluster.k_rule_, row["mae"], row["unknown_fraction"], int(labelled.sum()),
                            len(test), rows, baseline, mae(np.full(len(mu_te), mu_tr.mean()), mu_te), mu_te, pred,
                            cluster.cluster_mu_, [])
    prediction.models.append(_model_row("cluster", pred, mu_te, {"k": cluster.k_}))
    prediction.model_preds["cluster"] = pred
    prediction.test_ids = list(test.ids)
    return prediction, cluster


def calibrate(name: str, model: _Model, split: Split, prediction: Prediction, params: PredictParams) -> _Model:
    """The model `name` (unfitted) with its fallback and its interval (analysis.intervals) on the split: the
    tested footholds' values, bounds and fallbacks into the prediction and its row; the fitted model returned."""
    cal = calibrated(model, split.fit, params.coverage, params.random_state)
    pred, source = cal["model"].predict_with_source(split.test)
    lower, upper = bounds(pred, cal["half_width"])
    truth = split.test.mu
    known = np.isfinite(truth)
    inside = (truth[known] >= lower[known]) & (truth[known] <= upper[known])
    row = next(r for r in prediction.models if r["name"] == name)
    row |= {"mae_with_fallback": mae(pred, truth),
            "fallback": {"model": FALLBACK, "footholds": [i for i, s in zip(split.test.ids, source, strict=True)
                                                           if s == FALLBACK],
                         "mean": [i for i, s in zip(split.test.ids, source, strict=True) if s == "mean"]},
            "interval": {"coverage": params.coverage, "half_width": cal["half_width"], "cv_mae": cal["cv_mae"],
                         "n_cv": cal["n_cv"], "median_width": float(np.median(upper - lower)) if len(pred) else None,
                         "test_coverage": float(np.mean(inside)) if known.any() else None}}
    prediction.filled_preds[name] = pred
    prediction.test_bounds[name] = (lower, upper)
    return cal["model"]


def fit_models(split: Split, prediction: Prediction, params: PredictParams) -> dict[str, _Model]:
    """Every model but the cluster one fitted on the split and scored on its test; the fitted models."""
    fitted = {}
    for name in params.models:
        if name == "cluster":
            continue
        model = make_model(name, params.random_state)
        try:
            model.fit(split.fit)
        except ValueError as exc:
            if name not in ORACLES:
                raise LogError(f"model {name}: {exc}") from None
            prediction.models.append({"name": name, "mae": None, "unknown_fraction": None,
                                      "n_test": len(split.test), "note": str(exc)})
            continue
        pred = model.predict(split.test)
        prediction.models.append(_model_row(name, pred, split.test.mu, _model_info(model)))
        prediction.model_preds[name] = pred
        fitted[name] = model
    return fitted


def calibrate_models(split: Split, prediction: Prediction, models: Mapping[str, _Model],
                     params: PredictParams) -> dict[str, _Model]:
    """Every fitted model's fallback and interval (:func:`calibrate`), refitted in each fold with what it chose
    on all the training footholds (`as_chosen`): the calibrated models, to map with."""
    return {name: calibrate(name, as_chosen(model), split, prediction, params) for name, model in models.items()}


def as_chosen(model: _Model) -> _Model:
    """An unfitted copy of a fitted model that refits without choosing again: the cluster method with the k
    its index chose, hybrid with the candidate its cross-validation chose. The intervals' folds then cost one
    fit each, not a sweep of 29 k or a nested cross-validation (the choice, made on every training label, is
    the one thing the folds do not redo)."""
    if isinstance(model, ClusterModel) and model.k is None:
        return clone(model).set_params(k=model.k_)
    if isinstance(model, HybridModel):
        alternative = getattr(model, "alternative_", None)
        return as_chosen(alternative.model_) if alternative is not None else \
            clone(model).set_params(correction=model.correction_, alternatives=())
    return clone(model)


def _model_row(name: str, pred: np.ndarray, truth: np.ndarray, info: dict) -> dict:
    return {"name": name, "mae": mae(pred, truth), "unknown_fraction": unknown_fraction(pred),
            "n_test": len(truth)} | info


def _model_info(model: Any) -> dict:
    if hasattr(model, "correction_"):
        return {"friction": model.physics_.friction_, "correction": model.correction_, "cv_mae": model.cv_mae_}
    if hasattr(model, "friction_"):
        return {"friction": model.friction_}
    return {}


def map_footholds(surface: Dem, foot: Dem, sets: Sequence[FeatureSet], params: PredictParams,
                  truth: Truth | None = None, feature_params: FeatureParams | None = None,
                  protocol: ProbeProtocol | None = None) -> Footholds:
    """Every cell's foothold of a DEM as `Footholds`: the features of `surface` (see `described_surface`),
    the contact slope and normal of `foot` and, with a ground truth, its slope and normal read at the same
    corners."""
    maps, _ = feature_maps(surface.heights, sets, feature_params)
    X = maps.reshape(maps.shape[0], -1).T
    alpha = slope_map(foot, params.slope_step_m).ravel()
    contacts = as_contacts(normal_map(foot).reshape(-1, 3))
    true_alpha = friction = np.full(len(X), np.nan)
    true_contacts = no_contacts(len(X))
    if truth is not None:
        xs, ys = foot.axes()
        cx, cy = np.meshgrid(xs - 0.5 * foot.cell_size, ys - 0.5 * foot.cell_size)  # the patches' corners
        true_alpha = _sample(slope_map(truth.surface, params.slope_step_m), truth.surface, cx.ravel(), cy.ravel())
        normals = normal_map(truth.surface)
        true_contacts = as_contacts(np.stack([_sample(normals[..., k], truth.surface, cx.ravel(), cy.ravel())
                                              for k in range(3)], axis=-1))
        friction = np.full(len(X), truth.friction)
    return Footholds(np.empty((len(X), 2)), X, np.full(len(X), np.nan), ["map"] * len(X), ["map"] * len(X),
                     alpha, true_alpha, friction, contacts, true_contacts, protocol or ProbeProtocol())


def _sample(grid: np.ndarray, dem: Dem, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Nearest corner of `grid` (a slope_map of `dem`) at world (x, y); NaN outside."""
    i, j = dem.corner_index(x, y)
    inside = (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1])
    out = np.full(len(x), np.nan)
    out[inside] = grid[i[inside], j[inside]]
    return out


def predict_map(prediction: Prediction, models: Mapping[str, WithFallback], dem: Dem, surface: Dem, foot: Dem,
                sets: Sequence[FeatureSet], params: PredictParams, truth: Truth | None = None,
                feature_params: FeatureParams | None = None, protocol: ProbeProtocol | None = None) -> None:
    """μ_F of every cell's foothold on the DEM (Fig. 9), per calibrated model (:func:`calibrate_models`), as
    probed with `protocol` (the training labels'): the model's own map, NaN where it cannot say (no labelled
    cluster, holes), and its interval's lower bound with the fallback, NaN where no terrain says anything."""
    cells = map_footholds(surface, foot, sets, params, truth, feature_params, protocol)
    for name, model in models.items():
        if name in ORACLES and truth is None:
            continue
        pred, source = model.predict_with_source(cells)  # one prediction a cell: the map and its bound share it
        mu = np.where(source == "model", pred, np.nan).reshape(dem.shape)
        if name == "cluster":
            prediction.mu_map = mu
            prediction.cluster_map = model.model_.clusters(cells.X).reshape(dem.shape)
        else:
            prediction.model_maps[name] = mu
        half_width = next(r for r in prediction.models if r["name"] == name)["interval"]["half_width"]
        lower, _ = bounds(np.where(source == "mean", np.nan, pred), half_width)
        prediction.lower_maps[name] = lower.reshape(dem.shape)
    prediction.dem = dem


def read_prediction(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a `footprobe predict` output, checked (a one-line LogError otherwise)."""
    from contract.npz import NpzError, read_npz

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
    """The `footprobe predict` pipeline: footholds of every log, the split, the models and the target's
    maps. `mapper(func, paths)` computes the training logs' footholds (a campaign fans them out on Dask);
    the default is the built-in map, in this process."""
    params = params or PredictParams()
    train = [Path(p) for p in train]
    if not train:
        raise ValueError("nothing to train on: no log given, or no finished session in the campaign folders")
    target = Path(target)
    given = Dem.load(target) if target.suffix == ".npz" else None  # a bad target fails before the training work
    per_log = list((mapper or map)(partial(log_footholds, params=params, dem_params=dem_params), train))
    parts = [fh for fh, *_ in per_log]
    same = [n for n, p in enumerate(train) if same_file(p, target)]
    target_fh = None
    if same:
        _, target_dem, target_surface, truth = per_log[same[0]]
    elif given is not None:
        target_dem, truth = given, None
        target_surface = described_surface(target_dem, params)
    else:
        target_fh, target_dem, target_surface, truth = log_footholds(target, params, dem_params)
    split = make_split(parts, target_fh, same[0] if same else None, params.split_seed)
    prediction, cluster = near_to_far(split, params)
    prediction.features = feature_names(params.features)
    models = calibrate_models(split, prediction, {"cluster": cluster} | fit_models(split, prediction, params), params)
    foot = target_surface if params.surface == "foot" else foot_surface(target_dem, params.foot_radius_m)
    predict_map(prediction, models, target_dem, target_surface, foot, params.features, params, truth,
                protocol=split.fit.protocol)
    probes = [parts[same[0]]] if same else ([target_fh] if target_fh is not None else [])
    return prediction, probes


def predict_to_files(train: Sequence[str | Path], target: str | Path, params: PredictParams, output: str | Path,
                     png: str | Path | None = None, force: bool = False, mapper: Callable | None = None,
                     ) -> tuple[Prediction, Path, Path]:
    """`footprobe predict`: both outputs (the .npz and its figure, default beside it) checked against the inputs
    before any work, then :func:`run`, written whole. Returns the prediction and the paths written."""
    from contract.output import check_output, npz_path

    out = npz_path(output)
    figure = Path(png) if png else out.with_suffix(".png")
    inputs = [*train, target]
    if npz_path(figure) == out or figure == out:
        raise ValueError(f"--png {figure} is the prediction's own output")
    for path in (out, figure):
        check_output(path, inputs, force)
    prediction, probes = run(train, target, params, mapper=mapper)
    out = prediction.save(out, inputs, force)
    return prediction, out, prediction_figure(prediction, figure, probes, force)


def prediction_figure(prediction: Prediction, png: str | Path, probes: Sequence[Footholds] = (),
                      force: bool = False) -> Path:
    """Fig. 9: the target DEM, then the predicted μ_F of every cell's foothold per model (unknown in grey)
    with the probes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dem = prediction.dem
    if dem is None or prediction.mu_map is None:
        raise ValueError("no map to draw: run predict_map first")
    xs, ys = dem.axes()
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    maps = {"cluster": prediction.mu_map} | prediction.model_maps
    scores = {m["name"]: m.get("mae") for m in prediction.as_dict()["models"]}
    best = best_calibrated(prediction.models)
    if best is not None and best in prediction.lower_maps:  # what a planner choosing by the lower bound reads
        maps[f"{best}: {prediction.models[0]['interval']['coverage']:.0%} lower bound"] = prediction.lower_maps[best]
    cols = min(3, len(maps) + 1)
    rows = -(-(len(maps) + 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4.4 * rows), dpi=100, squeeze=False, layout="constrained")
    axes = axes.ravel()
    im = axes[0].imshow(dem.heights * 1e3, origin="lower", extent=extent, cmap="terrain")
    fig.colorbar(im, ax=axes[0], label="height (mm)")
    axes[0].set_title("DEM")
    for ax, (name, mu) in zip(axes[1:], maps.items(), strict=False):
        ax.imshow(np.where(np.isfinite(mu), np.nan, 1.0), origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=2)
        im = ax.imshow(mu, origin="lower", extent=extent, cmap="RdYlGn", vmin=0, vmax=1)
        for f in probes:
            ok = np.isfinite(f.mu)
            ax.scatter(f.xy[ok, 0], f.xy[ok, 1], c=f.mu[ok], cmap="RdYlGn", vmin=0, vmax=1, s=14,
                       edgecolors="k", linewidths=0.5)
        score = scores.get(name)
        title = f"{name}" + (f", k = {prediction.k} ({prediction.k_rule})" if name == "cluster" else "")
        ax.set_title(title + (f": MAE {score:.3f}" if score is not None else ""))
    fig.colorbar(im, ax=list(axes[1:len(maps) + 1]), label="predicted μ_F (grey: unknown)", shrink=0.8)
    for ax in axes[len(maps) + 1:]:
        ax.axis("off")
    for ax in axes[:len(maps) + 1]:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    return save_figure(fig, png, force=force)


def best_calibrated(models: Sequence[dict]) -> str | None:
    """The non-oracle model of the smallest cross-validated MAE on the training footholds (never the test's)."""
    rows = [m for m in models if m["name"] not in ORACLES and (m.get("interval") or {}).get("cv_mae") is not None
            and np.isfinite(m["interval"]["cv_mae"])]
    return min(rows, key=lambda m: m["interval"]["cv_mae"])["name"] if rows else None


def format_models(models: Sequence[dict]) -> str:
    """The comparison table: one line per model; with its fallback, every tested foothold's MAE, and the 90%
    interval's half-width (its coverage of the tested labels)."""
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines = ["  model            MAE  unknown  all (fallback)  interval +-  covers  tested  notes"]
    for m in models:
        notes = ", ".join(f"{k} {fmt(v) if isinstance(v, float) else v}" for k, v in m.items()
                          if k in ("k", "friction", "correction", "note"))
        iv, fb = m.get("interval") or {}, m.get("fallback") or {}
        n_fb = len(fb.get("footholds", ())) + len(fb.get("mean", ()))
        lines.append(f"  {m['name']:<14} {fmt(m['mae'])}    {fmt(m['unknown_fraction'])}  "
                     f"{fmt(m.get('mae_with_fallback'))} ({n_fb:3d})     {fmt(iv.get('half_width'))}   "
                     f"{fmt(iv.get('test_coverage'))}  {m['n_test']:6d}  {notes}")
    return "\n".join(lines)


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
    if len(d["models"]) > 1:
        lines += ["models on the same tested footholds:", format_models(d["models"])]
    return "\n".join(lines)
