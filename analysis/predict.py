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
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import clone

from analysis.choices import ORACLES
from analysis.dem import Dem, DemParams, foot_surface
from analysis.features import FeatureParams, FeatureSet, feature_maps, feature_names
from analysis.footholds import (
    Footholds,
    Split,
    Truth,
    described_surface,
    log_footholds,
    make_split,
    slope_map,
)
from analysis.forward import (
    CONTACT_SCALES,
    as_contacts,
    no_contacts,
    normal_map,
)
from analysis.hybrid import HybridModel
from analysis.intervals import bounds, calibrated
from analysis.models import make_model
from analysis.prediction import Prediction, PredictParams, best_calibrated
from analysis.predictors import (
    FALLBACK,
    ClusterModel,
    KnnModel,
    WithFallback,
    _Model,
    choose_contact_scale,
    fit_on,
    mae,
    predict_on,
    unknown_fraction,
)
from contract.errors import LogError
from contract.output import same_file, save_figure
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol

__all__ = ["near_to_far", "predict_to_files", "prediction_figure", "run"]


# -- the methods ------------------------------------------------------------------------------------------
def near_to_far(split: Split, params: PredictParams | None = None) -> tuple[Prediction, ClusterModel]:
    """The paper's method on the split (with its sweep over k), the kNN baseline, then every other model."""
    params = params or PredictParams()
    labelled = split.fit.labelled
    if labelled.sum() < 2:
        raise LogError(f"only {int(labelled.sum())} labelled footholds with complete patches to learn from")
    try:
        cluster = fit_on(ClusterModel(params.method, params.k, params.ks, params.index, params.random_state), split.fit)
    except ValueError as exc:
        raise LogError(str(exc)) from None
    test, mu_te = split.test, split.test.mu
    X_te = test.matrix(ClusterModel.inputs)
    rows: list[dict[str, Any]] = []
    for row in cluster.sweep_:
        pred = cluster.predict(X_te, int(row["k"]))
        rows.append({"k": row["k"], "mae": mae(pred, mu_te), "unknown_fraction": unknown_fraction(pred)}
                    | {key: v for key, v in row.items() if key != "k"})
    pred = cluster.predict(X_te)
    row = next(r for r in rows if r["k"] == cluster.k_)
    baseline = {"name": "knn", "mae": float("nan")}
    if len(test):
        knn = fit_on(KnnModel(params.knn_neighbours), split.fit)
        baseline = {"name": f"knn{knn.regressor_.n_neighbors}", "mae": mae(predict_on(knn, test), mu_te)}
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
    pred, source = cal["model"].predict_with_source(split.test.matrix(cal["model"].inputs))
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
        model = make_model(name, params.random_state, split.fit.protocol, split.fit.period_s)
        try:
            fit_on(model, split.fit)
        except ValueError as exc:
            if name not in ORACLES:
                raise LogError(f"model {name}: {exc}") from None
            prediction.models.append({"name": name, "mae": None, "unknown_fraction": None,
                                      "n_test": len(split.test), "note": str(exc)})
            continue
        pred = predict_on(model, split.test)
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
                  protocol: ProbeProtocol | None = None, period_s: float = CONTROL_PERIOD_S) -> Footholds:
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
                     alpha, true_alpha, friction, contacts, true_contacts, protocol or ProbeProtocol(), period_s)


def _sample(grid: np.ndarray, dem: Dem, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Nearest corner of `grid` (a slope_map of `dem`) at world (x, y); NaN outside."""
    i, j = dem.corner_index(x, y)
    inside = (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1])
    out = np.full(len(x), np.nan)
    out[inside] = grid[i[inside], j[inside]]
    return out


def predict_map(prediction: Prediction, models: Mapping[str, WithFallback], dem: Dem, surface: Dem, foot: Dem,
                sets: Sequence[FeatureSet], params: PredictParams, truth: Truth | None = None,
                feature_params: FeatureParams | None = None, protocol: ProbeProtocol | None = None,
                period_s: float = CONTROL_PERIOD_S) -> None:
    """μ_F of every cell's foothold on the DEM (Fig. 9), per calibrated model (:func:`calibrate_models`), as
    probed with `protocol` (the training labels'): the model's own map, NaN where it cannot say (no labelled
    cluster, holes), and its interval's lower bound with the fallback, NaN where no terrain says anything."""
    cells = map_footholds(surface, foot, sets, params, truth, feature_params, protocol, period_s)
    for name, model in models.items():
        if name in ORACLES and truth is None:
            continue
        # one prediction a cell: the map and its bound share it
        pred, source = model.predict_with_source(cells.matrix(model.inputs))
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


def set_contact_scale(split: Split, params: PredictParams) -> dict:
    """The forward models' contacts on the DEM at the scale `params.contact_scale` says, for the fit and the
    tested footholds alike: chosen by cross-validation inside the labelled training footholds (never the
    tested ones), or the fixed one. What was used and why (empty where no model reads the contacts)."""
    if not any("contacts" in make_model(m).inputs for m in params.models):
        return {}
    fixed = {"cell_m": params.contact_cell_m, "tolerance_m": params.contact_tolerance_m}
    fit = split.fit
    if params.contact_scale == "fixed":
        return fixed | {"chosen_by": "fixed"}
    if not fit.scaled_contacts.shape[1] or fit.protocol is None or not np.isfinite(fit.period_s):
        return fixed | {"chosen_by": "fixed: the footholds' contacts at other scales are not known"}
    default = CONTACT_SCALES.index((params.contact_cell_m, params.contact_tolerance_m)) \
        if (params.contact_cell_m, params.contact_tolerance_m) in CONTACT_SCALES else 0
    best, scores, folds = choose_contact_scale(fit.scaled_contacts, fit.mu, fit.protocol, fit.period_s, default,
                                        random_state=params.random_state)
    for part in (split.fit, split.test):
        part.contacts = part.scaled_contacts[:, best].copy()
    cell, tolerance = CONTACT_SCALES[best]
    how = "cross_validation" if np.isfinite(scores[best]) else "default: too few labelled footholds to choose"
    return {"cell_m": cell, "tolerance_m": tolerance, "chosen_by": how, "folds": folds,
            "scales": [list(sc) for sc in CONTACT_SCALES], "cv_mae": scores}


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
    prediction.contact_scale = set_contact_scale(split, params)
    prediction.features = feature_names(params.features)
    models = calibrate_models(split, prediction, {"cluster": cluster} | fit_models(split, prediction, params), params)
    foot = target_surface if params.surface == "foot" else foot_surface(target_dem, params.foot_radius_m)
    predict_map(prediction, models, target_dem, target_surface, foot, params.features, params, truth,
                protocol=split.fit.protocol, period_s=split.fit.period_s)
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
