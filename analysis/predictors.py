"""Predictors of μ_F for footholds nobody has probed: the paper's cluster method and four others.

Every predictor is a scikit-learn estimator: parameters in ``__init__``, ``fit(footholds)``,
``predict(footholds)`` and fitted attributes with a trailing underscore, so ``sklearn.base.clone`` and
``get_params`` work. ``fit`` takes every foothold that may inform it: the labelled ones (finite ``mu``)
label, and the unlabelled ones (``mu`` NaN: the ones to predict, never their labels) join the
clustering as in the paper. ``predict`` returns NaN where a model cannot say (an unknown cluster, a
patch with holes).

- :class:`ClusterModel` (``cluster``): the paper. Clusters of the patch features (k by a validity index),
  each labelled with the mean μ_F of its labelled members.
- :class:`KnnModel` (``knn``): k-nearest-neighbours regression on the same features.
- :class:`PhysicsModel` (``physics``): μ̂_F = max(0, tan(atan μ̂ - α)), α the slope of the surface the
  ball meets (:func:`contact_slope`), μ̂ fitted to the labels (least absolute error).
- :class:`HybridModel` (``hybrid``): physics plus a learned correction of its residual from the patch
  features, the correction chosen by cross-validation on the training footholds.
- :class:`OracleModel` (``oracle``): the physics formula with the simulator's true friction and α from
  the logged ground-truth terrain: the limit of a geometric predictor there. Virtual-rig logs only;
  reported, never used to choose.

**The contact slope.** The ball rests on the terrain with its centre on the foot surface
(:func:`analysis.dem.foot_surface`, the terrain dilated by the ball); the contact normal is that
surface's normal, so α is its slope, by central differences over ±4 mm (``slope_step_m``). Valleys:
a ball in a valley touches both flanks, and the foot surface has a crease along the valley floor. The
central differences across the crease see both flanks, whose slopes cancel, and what remains is the
slope along the valley, the way the ball can slide. On the `natural` sessions (the README), the formula
with the true friction 0.8 misses the measured μ_F by 0.076 on average with the ±4 mm differences of
the ground truth, 0.078 with ±2 mm, 0.080 with ±8 mm; a steepest descent over 32 directions at 2 mm,
which models the valley explicitly, gives 0.077, and is worse on the DEM (0.094 against 0.085), whose
noise it picks the worst of.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.ensemble import GradientBoostingRegressor
from sklearn.model_selection import KFold
from sklearn.neighbors import KNeighborsRegressor
from sklearn.preprocessing import MinMaxScaler

from analysis.choices import MODELS
from analysis.cluster import make_estimator
from analysis.footholds import Footholds
from analysis.forward import forward_mu_f
from analysis.validity import INDICES, best_k, evaluate, partition_of
from contract.probemaths import ProbeProtocol, planar_mu_f, planar_mu_f_at_angle

FALLBACK = "physics"  # where a model cannot say (WithFallback): known wherever the DEM is
FOLDS = 5


def friction_angle_grid(mu_range: tuple[float, float]) -> np.ndarray:
    """The friction fits' search grid: 1e-3 rad steps in atan μ over `mu_range`."""
    lo, hi = np.arctan(mu_range)
    return np.arange(lo, hi, 1e-3)


def planar_residuals(grid: np.ndarray, alpha: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """|planar μ_F - μ_F| for every friction angle of `grid` (G,) and labelled foothold (n,): (G, n)."""
    return np.abs(planar_mu_f_at_angle(grid[:, None], alpha[None, :]) - mu[None, :])


# -- the models -------------------------------------------------------------------------------------------
class _Model(RegressorMixin, BaseEstimator):
    name = ""

    def score(self, footholds: Footholds, y: np.ndarray | None = None, sample_weight: None = None) -> float:
        """Negative MAE over the footholds it can predict (larger is better, as scikit-learn scores)."""
        return -mae(self.predict(footholds), footholds.mu if y is None else y)


class ClusterModel(_Model):
    """The paper's near-to-far method (§IV.C)."""

    name = "cluster"

    def __init__(self, method: str = "kmeans", k: int | None = None, ks: Sequence[int] = tuple(range(2, 31)),
                 index: str = "DI", random_state: int = 0, target: str = "mu") -> None:
        self.method, self.k, self.ks, self.index, self.random_state = method, k, ks, index, random_state
        self.target = target

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> ClusterModel:
        y = footholds.mu if y is None else np.asarray(y, dtype=float)
        ok = footholds.complete
        labelled = ok & np.isfinite(y)
        if labelled.sum() < 2:
            raise ValueError(f"only {int(labelled.sum())} labelled footholds with complete patches to learn from")
        self.scaler_ = MinMaxScaler().fit(footholds.X[ok])
        Z = self._scaled(footholds.X[ok])
        ks = [k for k in self.ks if k < len(Z)] if self.k is None else [self.k]
        if not ks or max(ks) > len(Z):
            raise ValueError(f"cannot make {self.k or min(self.ks)} clusters of {len(Z)} footholds")
        self.fitted_, self.sweep_ = {}, []
        for k in ks:
            est = make_estimator(self.method, k, self.random_state).fit(Z)
            labels = np.full(len(footholds), -1)
            labels[ok] = est.labels_
            self.fitted_[k] = (est, group_mean(labels[labelled], y[labelled], k))
            row: dict[str, float] = {"k": k}
            if self.k is None:
                row[self.index] = evaluate(partition_of(est, Z), [self.index])[self.index]
            self.sweep_.append(row)
        if self.k is not None:
            self.k_, self.k_rule_ = self.k, "given"
        else:
            values = np.array([r[self.index] for r in self.sweep_], dtype=float)
            values[~np.isfinite(values)] = np.nan
            self.k_, self.k_rule_ = best_k(ks, values, INDICES[self.index].best) or ks[0], self.index
        self.estimator_, self.cluster_mu_ = self.fitted_[self.k_]
        return self

    def _scaled(self, X: np.ndarray) -> np.ndarray:
        return np.clip(self.scaler_.transform(X), -1, 2) if len(X) else X

    def clusters(self, X: np.ndarray, k: int | None = None) -> np.ndarray:
        """The cluster of each feature row (-1 where the patch has holes)."""
        est = self.fitted_[k or self.k_][0]
        out = np.full(len(X), -1, dtype=np.int32)
        ok = np.isfinite(X).all(axis=1) if X.size else np.zeros(len(X), dtype=bool)
        if ok.any():
            out[ok] = est.predict(self._scaled(X[ok]))
        return out

    def predict(self, footholds: Footholds, k: int | None = None) -> np.ndarray:
        labels = self.clusters(footholds.X, k)
        cmu = self.fitted_[k or self.k_][1]
        return np.where(labels >= 0, cmu[np.maximum(labels, 0)], np.nan)


class KnnModel(_Model):
    """k-nearest-neighbours regression on the range-scaled features (the scaling of every foothold)."""

    name = "knn"

    def __init__(self, n_neighbors: int = 5) -> None:
        self.n_neighbors = n_neighbors

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> KnnModel:
        y = footholds.mu if y is None else np.asarray(y, dtype=float)
        ok = footholds.complete
        labelled = ok & np.isfinite(y)
        if not labelled.any():
            raise ValueError("no labelled footholds with complete patches to learn from")
        self.scaler_ = MinMaxScaler().fit(footholds.X[ok])
        self.regressor_ = KNeighborsRegressor(n_neighbors=min(self.n_neighbors, int(labelled.sum())))
        self.regressor_.fit(self._scaled(footholds.X[labelled]), y[labelled])
        return self

    def _scaled(self, X: np.ndarray) -> np.ndarray:
        return np.clip(self.scaler_.transform(X), -1, 2)

    def predict(self, footholds: Footholds) -> np.ndarray:
        out = np.full(len(footholds), np.nan)
        ok = footholds.complete
        if ok.any():
            out[ok] = self.regressor_.predict(self._scaled(footholds.X[ok]))
        return out


class PhysicsModel(_Model):
    """μ̂_F = max(0, tan(atan μ̂ - α)) with μ̂ the friction that fits the labels best (least absolute
    error, a 1-D search), α the contact slope of each foothold."""

    name = "physics"

    def __init__(self, mu_range: tuple[float, float] = (0.05, 3.0)) -> None:
        self.mu_range = mu_range

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> PhysicsModel:
        y = footholds.mu if y is None else np.asarray(y, dtype=float)
        ok = np.isfinite(y) & np.isfinite(footholds.slope)
        if not ok.any():
            raise ValueError("no labelled footholds with a known contact slope to fit the friction to")
        self.friction_ = fit_friction(footholds.slope[ok], y[ok], self.mu_range)
        return self

    def predict(self, footholds: Footholds) -> np.ndarray:
        return planar_mu_f(self.friction_, footholds.slope)


def fit_friction(alpha: np.ndarray, mu: np.ndarray, mu_range: tuple[float, float] = (0.05, 3.0)) -> float:
    """The μ minimising Σ |planar_mu_f(μ, α) - μ_F|: a grid of 1e-3 steps in atan μ, then a refinement."""
    from scipy.optimize import minimize_scalar

    lo, hi = np.arctan(mu_range)
    grid = friction_angle_grid(mu_range)
    loss = planar_residuals(grid, alpha, mu).mean(axis=1)
    g = grid[int(np.argmin(loss))]
    res = minimize_scalar(lambda a: np.abs(planar_mu_f(np.tan(a), alpha) - mu).mean(),
                          bounds=(max(lo, g - 1e-3), min(hi, g + 1e-3)), method="bounded")
    return float(np.tan(res.x))


class HybridModel(_Model):
    """The model that cross-validates best on the training footholds: physics plus a learned correction of its
    residual μ_F - μ̂_F from the patch features and α, or one of the `alternatives`, the forward model and the
    cluster method (each with the physics model where it cannot say).

    ``correction``: "cluster" (the mean residual of each feature cluster, no correction in an unknown
    one), "gbm" (scikit-learn's gradient boosting, small and regularised), "none", or "auto": the one
    with the smallest cross-validated MAE over the labelled training footholds (``cv`` folds; physics
    refitted in every fold), so a correction that does not help is not used. With "auto", the
    ``alternatives`` ("forward", "near_to_far") join the same folds, and the smallest MAE of all is used
    (``correction_`` names it). ``cv_mae_`` holds every candidate's."""

    name = "hybrid"

    def __init__(self, correction: str = "auto", cv: int = 5, random_state: int = 0, cluster_k: int = 12,
                 alternatives: tuple[str, ...] = ("forward", "near_to_far")) -> None:
        self.correction, self.cv, self.random_state, self.cluster_k = correction, cv, random_state, cluster_k
        self.alternatives = alternatives

    def _corrector(self, kind: str) -> BaseEstimator:
        if kind == "cluster":
            return ClusterModel(k=self.cluster_k, random_state=self.random_state)
        if kind == "none":
            return _NoCorrection()
        if kind == "gbm":
            return GradientBoostingRegressor(loss="absolute_error", n_estimators=150, max_depth=2,
                                             learning_rate=0.05, subsample=0.7, min_samples_leaf=8,
                                             random_state=self.random_state)
        raise ValueError(f"correction must be auto, none, cluster or gbm, got {kind!r}")

    def _alternative(self, kind: str) -> _Model:
        if kind == "forward":
            return ForwardModel()
        if kind == "near_to_far":
            return ClusterModel(random_state=self.random_state)
        raise ValueError(f"alternatives must be forward or near_to_far, got {kind!r}")

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> HybridModel:
        y = footholds.mu if y is None else np.asarray(y, dtype=float)
        kinds = ("none", "cluster", "gbm") if self.correction == "auto" else (self.correction,)
        alternatives = tuple(self.alternatives) if self.correction == "auto" else ()
        for kind in kinds:
            self._corrector(kind)  # a bad name fails before any fit
        for kind in alternatives:
            self._alternative(kind)
        self.cv_mae_ = self._cross_validate(footholds, y, kinds, alternatives) if len(kinds) > 1 else {}
        self.correction_ = min(self.cv_mae_, key=lambda k: self.cv_mae_[k]) if self.cv_mae_ else kinds[0]
        self.physics_, self.corrector_ = self._fit_once(footholds, y, self.correction_ if self.correction_ in kinds
                                                        else "none")
        self.alternative_ = WithFallback(self._alternative(self.correction_)).fit(footholds, y) \
            if self.correction_ in alternatives else None
        return self

    def _fit_once(self, footholds: Footholds, y: np.ndarray, kind: str) -> tuple[PhysicsModel, BaseEstimator]:
        physics = PhysicsModel().fit(footholds, y)
        residual = y - physics.predict(footholds)
        corrector = clone(self._corrector(kind))
        if kind == "none":
            return physics, corrector
        if kind == "cluster":
            corrector.fit(footholds, residual)
        else:
            ok = footholds.complete & np.isfinite(residual)
            corrector.fit(_gbm_inputs(footholds)[ok], residual[ok])
        return physics, corrector

    def _cross_validate(self, footholds: Footholds, y: np.ndarray, kinds: Sequence[str],
                        alternatives: Sequence[str] = ()) -> dict[str, float]:
        """Every candidate's MAE over the same folds; an alternative that cannot be fitted on a fold (no
        contacts known, footholds of mixed protocols) is no candidate."""
        labelled = np.flatnonzero(np.isfinite(y) & footholds.complete & np.isfinite(footholds.slope))
        folds = KFold(min(self.cv, len(labelled)), shuffle=True, random_state=self.random_state)
        errors: dict[str, list[np.ndarray]] = {k: [] for k in (*kinds, *alternatives)}
        truth = []
        failed: set[str] = set()
        for fit_idx, test_idx in folds.split(labelled):
            y_fold = np.full(len(y), np.nan)
            y_fold[labelled[fit_idx]] = y[labelled[fit_idx]]
            test = footholds.take(labelled[test_idx])
            truth.append(y[labelled[test_idx]])
            for kind in kinds:
                physics, corrector = self._fit_once(footholds, y_fold, kind)
                errors[kind].append(self._combine(physics, corrector, kind, test))
            for kind in alternatives:
                try:
                    errors[kind].append(WithFallback(self._alternative(kind)).fit(footholds, y_fold).predict(test))
                except ValueError:
                    failed.add(kind)
        t = np.concatenate(truth)
        return {k: mae(np.concatenate(v), t) for k, v in errors.items() if k not in failed}

    @staticmethod
    def _combine(physics: PhysicsModel, corrector: BaseEstimator, kind: str, footholds: Footholds) -> np.ndarray:
        base = physics.predict(footholds)
        if kind == "none":
            return base
        if kind == "cluster":
            correction = np.nan_to_num(corrector.predict(footholds), nan=0.0)  # unknown cluster: physics alone
        else:
            correction = np.zeros(len(footholds))
            ok = footholds.complete & np.isfinite(footholds.slope)
            if ok.any():
                correction[ok] = corrector.predict(_gbm_inputs(footholds)[ok])
        return np.maximum(0.0, base + correction)

    def predict(self, footholds: Footholds) -> np.ndarray:
        if self.alternative_ is not None:
            return self.alternative_.predict(footholds)
        return self._combine(self.physics_, self.corrector_, self.correction_, footholds)


class _NoCorrection(BaseEstimator):
    """The physics alone (a correction that cross-validation found not to help)."""


def _gbm_inputs(footholds: Footholds) -> np.ndarray:
    return np.column_stack([footholds.X, footholds.slope])


class OracleModel(_Model):
    """The physics formula with the true friction and the ground truth's contact slope. Fits nothing."""

    name = "oracle"

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> OracleModel:
        if not np.isfinite(footholds.friction).any() or not np.isfinite(footholds.true_slope).any():
            raise ValueError("the oracle needs virtual-rig logs (the simulator's friction and ground-truth terrain)")
        self.fitted_ = True
        return self

    def predict(self, footholds: Footholds) -> np.ndarray:
        return planar_mu_f(footholds.friction, footholds.true_slope)


class ForwardModel(_Model):
    """The probe's forward model (`analysis.forward`): the contacts where the ball rests on the DEM, what they
    bear per direction under Coulomb friction μ̂, and the protocol's sweep against it; μ̂ the one friction
    that fits the labels best (least absolute error: a grid of 0.01, then a bounded refinement)."""

    name = "forward"

    def __init__(self, mu_range: tuple[float, float] = (0.05, 3.0)) -> None:
        self.mu_range = mu_range

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> ForwardModel:
        from scipy.optimize import minimize_scalar

        y = footholds.mu if y is None else np.asarray(y, dtype=float)
        ok = np.isfinite(y) & np.isfinite(footholds.contacts[:, 0, 2])
        if not ok.any():
            raise ValueError("no labelled footholds where the ball's contacts on the DEM are known")
        normals, labels, (protocol, period) = footholds.contacts[ok], y[ok], _sweep(footholds)

        def loss(mu: float) -> float:
            return float(np.nanmean(np.abs(forward_mu_f(normals, mu, protocol, period) - labels)))

        grid = np.arange(self.mu_range[0], self.mu_range[1], 0.01)
        g = float(grid[int(np.argmin([loss(m) for m in grid]))])
        res = minimize_scalar(loss, bounds=(max(self.mu_range[0], g - 0.01), min(self.mu_range[1], g + 0.01)),
                              method="bounded", options={"xatol": 1e-4})
        self.friction_ = float(res.x) if res.fun <= loss(g) else g
        return self

    def predict(self, footholds: Footholds) -> np.ndarray:
        return forward_mu_f(footholds.contacts, self.friction_, *_sweep(footholds))


def _sweep(footholds: Footholds) -> tuple[ProbeProtocol, float]:
    """The protocol and the control period the forward model's sweep steps by: one of each for all footholds."""
    if footholds.protocol is None:
        raise ValueError("these footholds come from logs probed with different protocols: the forward model's sweep "
                         "is one protocol's (predict from logs of one protocol)")
    if not np.isfinite(footholds.period_s):
        raise ValueError("these footholds come from rigs of different control periods: the forward model's sweep "
                         "steps by one (predict from logs of one rig)")
    return footholds.protocol, footholds.period_s


class ForwardOracleModel(_Model):
    """The forward model with the simulator's friction and its own contact surface (the ground truth): the
    limit of a predictor of geometry and one friction. Fits nothing; virtual-rig logs only."""

    name = "forward_oracle"

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> ForwardOracleModel:
        _sweep(footholds)
        if not np.isfinite(footholds.friction).any() or not np.isfinite(footholds.true_contacts[:, 0, 2]).any():
            raise ValueError("the forward oracle needs virtual-rig logs (the simulator's friction and terrain)")
        self.fitted_ = True
        return self

    def predict(self, footholds: Footholds) -> np.ndarray:
        return forward_mu_f(footholds.true_contacts, footholds.friction, *_sweep(footholds))


class WithFallback(_Model):
    """`model`, and where it predicts NaN the physics model, then the training labels' mean."""

    def __init__(self, model: _Model) -> None:
        self.model = model

    @property
    def name(self) -> str:  # type: ignore[override]  # the wrapped model's
        return self.model.name

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> WithFallback:
        y = footholds.mu if y is None else np.asarray(y, dtype=float)
        self.model_ = clone(self.model).fit(footholds, y)
        try:
            self.fallback_: PhysicsModel | None = PhysicsModel().fit(footholds, y)
        except ValueError:  # no labelled foothold with a known slope: the mean alone
            self.fallback_ = None
        self.mean_ = float(np.nanmean(y)) if np.isfinite(y).any() else float("nan")
        return self

    def predict(self, footholds: Footholds) -> np.ndarray:
        return self.predict_with_source(footholds)[0]

    def predict_with_source(self, footholds: Footholds) -> tuple[np.ndarray, np.ndarray]:
        """Predictions and, per foothold, what made it: "model" (the model itself), FALLBACK or "mean"."""
        pred = np.asarray(self.model_.predict(footholds), dtype=float)
        source = np.full(len(pred), "model", dtype=object)
        missing = ~np.isfinite(pred)
        if missing.any() and self.fallback_ is not None:
            pred[missing] = self.fallback_.predict(footholds.take(missing))
            source[missing] = FALLBACK
        missing = ~np.isfinite(pred)
        pred[missing], source[missing] = self.mean_, "mean"
        return pred, source


def out_of_fold(model: _Model, footholds: Footholds, folds: int = FOLDS, seed: int = 0) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """(predictions, labels) of the labelled footholds, each predicted by `model` fitted with its fold's labels
    hidden. Fewer than 2 labels: empty."""
    labelled = np.flatnonzero(footholds.labelled)
    if len(labelled) < 2:
        return np.empty(0), np.empty(0)
    pred = np.full(len(labelled), np.nan)
    for fit_idx, test_idx in KFold(min(folds, len(labelled)), shuffle=True, random_state=seed).split(labelled):
        y = np.full(len(footholds), np.nan)
        y[labelled[fit_idx]] = footholds.mu[labelled[fit_idx]]
        try:
            fitted = clone(model).fit(footholds, y)
        except ValueError:  # a fold too small for this model: its footholds count as missed by the most
            continue
        pred[test_idx] = fitted.predict(footholds.take(labelled[test_idx]))
    return pred, footholds.mu[labelled]


def make_model(name: str, random_state: int = 0, **cluster: Any) -> _Model:
    if name == "cluster":
        return ClusterModel(random_state=random_state, **cluster)
    if name == "knn":
        return KnnModel()
    if name == "physics":
        return PhysicsModel()
    if name == "hybrid":
        return HybridModel(random_state=random_state)
    if name == "oracle":
        return OracleModel()
    if name == "forward":
        return ForwardModel()
    if name == "forward_oracle":
        return ForwardOracleModel()
    raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODELS)} or all")


def mae(pred: np.ndarray, truth: np.ndarray) -> float:
    known = np.isfinite(pred) & np.isfinite(truth)
    return float(np.mean(np.abs(pred[known] - truth[known]))) if known.any() else float("nan")


def unknown_fraction(pred: np.ndarray) -> float:
    return float(np.mean(~np.isfinite(pred))) if len(pred) else float("nan")


def group_mean(labels: np.ndarray, values: np.ndarray, k: int) -> np.ndarray:
    total = np.bincount(labels, weights=values, minlength=k)
    count = np.bincount(labels, minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)
