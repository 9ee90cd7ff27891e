"""Predictors of μ_F for footholds nobody has probed: the paper's cluster method and four others.

Every predictor is a scikit-learn estimator: parameters in ``__init__``, ``fit(X, y)``, ``predict(X)`` and
fitted attributes with a trailing underscore, so that ``clone``, ``cross_val_score``, ``GridSearchCV`` and a
``Pipeline`` take them, and scikit-learn's estimator checks pass (tests/test_predictors.py). X holds the columns a
model's ``inputs`` name (the patch features, the contact slope α, the contacts, the virtual rig's truth):
``Footholds.matrix(model.inputs)`` builds it, ``fit_on`` and ``predict_on`` do both. ``fit`` takes every foothold
that may inform it: the labelled ones (finite y) label, and the unlabelled ones (y NaN: the ones to predict, never
their labels) join the clustering as in the paper. ``predict`` returns NaN where a model cannot say (an unknown
cluster, a patch with holes).

- :class:`ClusterModel` (``cluster``): the paper. Clusters of the patch features (k by a validity index),
  each labelled with the mean μ_F of its labelled members.
- :class:`KnnModel` (``knn``): k-nearest-neighbours regression on the same features.
- :class:`PhysicsModel` (``physics``): μ̂_F = max(0, tan(atan μ̂ - α)), α the slope of the surface the
  ball meets (:func:`contact_slope`), μ̂ fitted to the labels (least absolute error).
- `analysis.hybrid.HybridModel` (``hybrid``): physics plus a learned correction of its residual from the patch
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

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.model_selection import KFold
from sklearn.neighbors import KNeighborsRegressor
from sklearn.preprocessing import MinMaxScaler
from sklearn.utils import Tags
from sklearn.utils.validation import check_is_fitted, column_or_1d, validate_data

from analysis.cluster import make_estimator
from analysis.footholds import Footholds, complete_rows, join_columns, split_columns
from analysis.forward import forward_mu_f, forward_table
from analysis.validity import INDICES, best_k, evaluate, partition_of
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol, planar_mu_f, planar_mu_f_at_angle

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
    """A predictor of μ_F: ``fit(X, y)`` and ``predict(X)`` on the columns `inputs` names, in that order
    (`analysis.footholds.Footholds.matrix` builds them; `split_columns` says how any array is read). A label NaN is a
    foothold to predict, which informs the fit only where a model learns from unlabelled footholds (the cluster
    method's clustering); a NaN in X (a patch with holes, a contact not found) is a foothold it may not know."""

    name = ""
    inputs: tuple[str, ...] = ("features",)
    _min_samples = 1

    def _fit_data(self, X: np.ndarray, y: np.ndarray | None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        if y is None:
            raise ValueError(f"{type(self).__name__} requires y to be passed, but the target y is None")
        X = validate_data(self, X, reset=True, ensure_all_finite="allow-nan", dtype=np.float64,
                          ensure_min_samples=self._min_samples)
        y = column_or_1d(y, warn=True).astype(float)
        if np.isinf(y).any():  # NaN is a foothold to predict; infinity is no label
            raise ValueError("Input y contains infinity")
        if not np.isfinite(y).any():
            raise ValueError(f"{type(self).__name__}: no labelled foothold (every label is NaN)")
        if len(y) != len(X):
            raise ValueError(f"{len(y)} labels for {len(X)} footholds")
        return split_columns(X, self.inputs), y

    def _predict_data(self, X: np.ndarray) -> dict[str, np.ndarray]:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, ensure_all_finite="allow-nan", dtype=np.float64, ensure_min_samples=0)
        return split_columns(X, self.inputs)  # no footholds to predict: no predictions

    def score(self, X: np.ndarray, y: np.ndarray, sample_weight: None = None) -> float:
        """Negative MAE over the footholds it can predict (larger is better, as scikit-learn scores)."""
        return -mae(self.predict(X), np.asarray(y, dtype=float))

    def __sklearn_tags__(self) -> Tags:
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True  # a patch with holes, a contact not found: NaN in, NaN (unknown) out
        if tags.regressor_tags is not None:
            tags.regressor_tags.poor_score = True  # the score is -MAE, never the R² > 0.5 sklearn's checks ask
        return tags


class ClusterModel(_Model):
    """The paper's near-to-far method (§IV.C) on the patch features (X: the features)."""

    name = "cluster"
    _min_samples = 2

    def __init__(self, method: str = "kmeans", k: int | None = None, ks: Sequence[int] = tuple(range(2, 31)),
                 index: str = "DI", random_state: int = 0, target: str = "mu") -> None:
        self.method, self.k, self.ks, self.index, self.random_state = method, k, ks, index, random_state
        self.target = target

    def fit(self, X: np.ndarray, y: np.ndarray) -> ClusterModel:
        b, y = self._fit_data(X, y)
        features = b["features"]
        ok = complete_rows(features)
        labelled = ok & np.isfinite(y)
        if labelled.sum() < 2:
            raise ValueError(f"only {int(labelled.sum())} labelled footholds with complete patches to learn from")
        self.scaler_ = MinMaxScaler().fit(features[ok])
        Z = self._scaled(features[ok])
        ks = [k for k in self.ks if k < len(Z)] if self.k is None else [self.k]
        if not ks or max(ks) > len(Z):
            raise ValueError(f"cannot make {self.k or min(self.ks)} clusters of {len(Z)} footholds")
        self.fitted_, self.sweep_ = {}, []
        for k in ks:
            est = make_estimator(self.method, k, self.random_state).fit(Z)
            labels = np.full(len(features), -1)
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
        ok = complete_rows(X)
        if ok.any():
            out[ok] = est.predict(self._scaled(X[ok]))
        return out

    def predict(self, X: np.ndarray, k: int | None = None) -> np.ndarray:
        labels = self.clusters(self._predict_data(X)["features"], k)
        cmu = self.fitted_[k or self.k_][1]
        return np.where(labels >= 0, cmu[np.maximum(labels, 0)], np.nan)


class KnnModel(_Model):
    """k-nearest-neighbours regression on the range-scaled features (the scaling of every foothold; X: the features)."""

    name = "knn"

    def __init__(self, n_neighbors: int = 5) -> None:
        self.n_neighbors = n_neighbors

    def fit(self, X: np.ndarray, y: np.ndarray) -> KnnModel:
        b, y = self._fit_data(X, y)
        features = b["features"]
        ok = complete_rows(features)
        labelled = ok & np.isfinite(y)
        if not labelled.any():
            raise ValueError("no labelled footholds with complete patches to learn from")
        self.scaler_ = MinMaxScaler().fit(features[ok])
        self.regressor_ = KNeighborsRegressor(n_neighbors=min(self.n_neighbors, int(labelled.sum())))
        self.regressor_.fit(self._scaled(features[labelled]), y[labelled])
        return self

    def _scaled(self, X: np.ndarray) -> np.ndarray:
        return np.clip(self.scaler_.transform(X), -1, 2)

    def predict(self, X: np.ndarray) -> np.ndarray:
        features = self._predict_data(X)["features"]
        out = np.full(len(features), np.nan)
        ok = complete_rows(features)
        if ok.any():
            out[ok] = self.regressor_.predict(self._scaled(features[ok]))
        return out


class PhysicsModel(_Model):
    """μ̂_F = max(0, tan(atan μ̂ - α)) with μ̂ the friction that fits the labels best (least absolute
    error, a 1-D search), α the contact slope of each foothold (X: α)."""

    name = "physics"
    inputs = ("slope",)

    def __init__(self, mu_range: tuple[float, float] = (0.05, 3.0)) -> None:
        self.mu_range = mu_range

    def fit(self, X: np.ndarray, y: np.ndarray) -> PhysicsModel:
        b, y = self._fit_data(X, y)
        slope = b["slope"]
        ok = np.isfinite(y) & np.isfinite(slope)
        if not ok.any():
            raise ValueError("no labelled footholds with a known contact slope to fit the friction to")
        self.friction_ = fit_friction(slope[ok], y[ok], self.mu_range)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        slope = self._predict_data(X)["slope"]
        return planar_mu_f(self.friction_, slope)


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


class OracleModel(_Model):
    """The physics formula with the true friction and the ground truth's contact slope. Fits nothing."""

    name = "oracle"
    inputs = ("true_slope", "friction")

    def fit(self, X: np.ndarray, y: np.ndarray) -> OracleModel:
        b, _ = self._fit_data(X, y)
        if not np.isfinite(b["friction"]).any() or not np.isfinite(b["true_slope"]).any():
            raise ValueError("the oracle needs virtual-rig logs (the simulator's friction and ground-truth terrain)")
        self.fitted_ = True
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        b = self._predict_data(X)
        return planar_mu_f(b["friction"], b["true_slope"])


class ForwardModel(_Model):
    """The probe's forward model (`analysis.forward`): the contacts where the ball rests on the DEM, what they
    bear per direction under Coulomb friction μ̂, and the protocol's sweep against it (`protocol`, stepped by the
    control period `period_s`); μ̂ the one friction that fits the labels best (least absolute error: a grid of
    0.01, then a bounded refinement). X: the contacts."""

    name = "forward"
    inputs = ("contacts",)

    def __init__(self, mu_range: tuple[float, float] = (0.05, 3.0), protocol: ProbeProtocol | None = None,
                 period_s: float = CONTROL_PERIOD_S) -> None:
        self.mu_range, self.protocol, self.period_s = mu_range, protocol, period_s

    def fit(self, X: np.ndarray, y: np.ndarray) -> ForwardModel:
        from scipy.optimize import minimize_scalar

        b, y = self._fit_data(X, y)
        contacts = b["contacts"]
        protocol, period = _sweep(self.protocol, self.period_s)
        ok = np.isfinite(y) & np.isfinite(contacts[:, 0, 2])
        if not ok.any():
            raise ValueError("no labelled footholds where the ball's contacts on the DEM are known")
        normals, labels = contacts[ok], y[ok]

        def loss(mu: float) -> float:
            return float(np.nanmean(np.abs(forward_mu_f(normals, mu, protocol, period) - labels)))

        grid = friction_grid(self.mu_range)
        g = float(grid[grid_friction(self.grid_rows(normals), labels)])
        res = minimize_scalar(loss, bounds=(max(self.mu_range[0], g - 0.01), min(self.mu_range[1], g + 0.01)),
                              method="bounded", options={"xatol": 1e-4})
        self.friction_ = float(res.x) if res.fun <= loss(g) else g
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        contacts = self._predict_data(X)["contacts"]
        return forward_mu_f(contacts, self.friction_, *_sweep(self.protocol, self.period_s))

    def grid_rows(self, contacts: np.ndarray) -> np.ndarray:
        """The fit's first step's table: μ_F of the contact sets (n, K, 3) at every friction of its grid."""
        return self.grid_table(contacts)

    def grid_table(self, contacts: np.ndarray, columns: np.ndarray | None = None) -> np.ndarray:
        """μ_F of the contact sets (n, K, 3) at the frictions of the fit's first grid (`friction_grid`; those of
        `columns`, or all): (n, G)."""
        grid = friction_grid(self.mu_range)
        grid = grid if columns is None else grid[columns]
        return forward_table(contacts, grid[None], *_sweep(self.protocol, self.period_s))


def friction_grid(mu_range: tuple[float, float]) -> np.ndarray:
    """The frictions the forward model's fit tries first, 0.01 apart."""
    return np.arange(mu_range[0], mu_range[1], 0.01)


def grid_friction(table: np.ndarray, labels: np.ndarray) -> int:
    """The column of `table` (footholds x frictions tried: μ_F) of the least absolute error against `labels`
    (the first of equal ones); each column's errors contiguous, summed as one friction's alone would be."""
    errors = np.ascontiguousarray(np.abs(table - labels[:, None]).T)
    return int(np.argmin(np.nanmean(errors, axis=1)))


def grid_cv_residuals(table: np.ndarray, mu: np.ndarray, split: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Out-of-fold residuals μ̂_F - μ_F of a one-friction fit on a grid: `table` (n, G) holds each foothold's μ_F
    at every friction tried, and each fold of `split` predicts its held-out footholds with the column of least
    error on its training ones (`grid_friction`)."""
    out = np.full(len(mu), np.nan)
    for train, held in split:
        out[held] = table[held, grid_friction(table[train], mu[train])] - mu[held]
    return out


CONTACT_FOLDS = 5
# a scale that places the ball at fewer of the labelled training footholds than this share of the best-placing
# scale's is no candidate: its cross-validation would be scored on the easy footholds only
MIN_SCALE_PLACED = 0.9
MIN_SCALE_FOOTHOLDS = 4  # fewer labelled footholds than this keep the default scale (fewer: leave-one-out folds)


def choose_contact_scale(scaled: np.ndarray, mu: np.ndarray, protocol: ProbeProtocol, period_s: float,
                         default: int, folds: int = CONTACT_FOLDS, random_state: int = 0,
                         mu_range: tuple[float, float] = (0.05, 3.0)) -> tuple[int, list[float], int]:
    """The scale (index into `scaled`'s second axis: (n, S, K, 3) contacts at S scales) whose forward model
    predicts the labels `mu` best in `folds`-fold cross-validation inside these footholds, every scale's CV MAE
    (NaN: no candidate) and the folds used. Each fold fits the friction on the grid (the fit's first step: comparing the
    scales needs no finer one), on the footholds every candidate places, so they are scored on the same ones;
    leave-one-out where there are fewer of them than folds. `default` where fewer than MIN_SCALE_FOOTHOLDS, and
    unless the best is better by more than two standard errors (`_clearly_better`)."""
    placed = np.isfinite(scaled[:, :, 0, 2]) & np.isfinite(mu)[:, None]
    counts = placed.sum(axis=0)
    candidates = np.flatnonzero(counts >= MIN_SCALE_PLACED * counts.max()) if counts.max() else np.zeros(0, int)
    common = np.flatnonzero(placed[:, candidates].all(axis=1))
    scores = [float("nan")] * scaled.shape[1]
    if len(common) < MIN_SCALE_FOOTHOLDS:
        return default, scores, 0
    grid = friction_grid(mu_range)
    folds = min(folds, len(common))
    split = list(KFold(folds, shuffle=True, random_state=random_state).split(common))
    errors: dict[int, np.ndarray] = {}
    for s in candidates.tolist():
        table = forward_table(scaled[common, s], grid[None], protocol, period_s)
        errors[s] = np.abs(grid_cv_residuals(table, mu[common], split))
        scores[s] = float(np.nanmean(errors[s]))
    finite = [s for s in candidates if np.isfinite(scores[s])]
    if not finite:
        return default, scores, 0
    best = int(min(finite, key=lambda s: (scores[s], s != default)))  # a tie keeps the default
    if best != default and default in finite and not _clearly_better(errors[best], errors[default]):
        best = default
    return int(best), scores, folds


def _clearly_better(errors: np.ndarray, default: np.ndarray) -> bool:
    """Whether a scale's paired per-foothold CV errors beat the default's by more than two standard errors of
    their difference. The least of nine CV scores is optimistic: with a hundred labels their differences are
    mostly the folds' noise, and on the bench's sessions the plain minimum chose scales that tested worse than
    the default on both terrains. One standard error (the usual rule) still switched between two equally good
    scales in a third of seeded trials, two in a tenth."""
    diff = (default - errors)[np.isfinite(default) & np.isfinite(errors)]
    return len(diff) > 1 and float(diff.mean()) > 2 * float(diff.std(ddof=1)) / np.sqrt(len(diff))


def _sweep(protocol: ProbeProtocol | None, period_s: float) -> tuple[ProbeProtocol, float]:
    """The protocol and the control period the forward model's sweep steps by: one of each for all footholds."""
    if protocol is None:
        raise ValueError("these footholds come from logs probed with different protocols: the forward model's sweep "
                         "is one protocol's (predict from logs of one protocol)")
    if not np.isfinite(period_s):
        raise ValueError("these footholds come from rigs of different control periods: the forward model's sweep "
                         "steps by one (predict from logs of one rig)")
    return protocol, period_s


class ForwardOracleModel(_Model):
    """The forward model with the simulator's friction and its own contact surface (the ground truth): the
    limit of a predictor of geometry and one friction. Fits nothing; virtual-rig logs only."""

    name = "forward_oracle"
    inputs = ("true_contacts", "friction")

    def __init__(self, protocol: ProbeProtocol | None = None, period_s: float = CONTROL_PERIOD_S) -> None:
        self.protocol, self.period_s = protocol, period_s

    def fit(self, X: np.ndarray, y: np.ndarray) -> ForwardOracleModel:
        b, _ = self._fit_data(X, y)
        _sweep(self.protocol, self.period_s)
        if not np.isfinite(b["friction"]).any() or not np.isfinite(b["true_contacts"][:, 0, 2]).any():
            raise ValueError("the forward oracle needs virtual-rig logs (the simulator's friction and terrain)")
        self.fitted_ = True
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        b = self._predict_data(X)
        return forward_mu_f(b["true_contacts"], b["friction"], *_sweep(self.protocol, self.period_s))


class WithFallback(_Model):
    """`model`, and where it predicts NaN the physics model, then the training labels' mean. X: the model's
    columns, then α if the model does not take it."""

    def __init__(self, model: _Model) -> None:
        self.model = model

    @property
    def name(self) -> str:  # type: ignore[override]  # the wrapped model's
        return self.model.name

    @property
    def inputs(self) -> tuple[str, ...]:  # type: ignore[override]  # the wrapped model's, and α
        own = tuple(self.model.inputs)
        return own if "slope" in own else (*own, "slope")

    def fit(self, X: np.ndarray, y: np.ndarray) -> WithFallback:
        b, y = self._fit_data(X, y)
        self.model_ = clone(self.model).fit(join_columns(b, self.model.inputs), y)
        try:
            self.fallback_: PhysicsModel | None = PhysicsModel().fit(join_columns(b, PhysicsModel.inputs), y)
        except ValueError:  # no labelled foothold with a known slope: the mean alone
            self.fallback_ = None
        self.mean_ = float(np.nanmean(y)) if np.isfinite(y).any() else float("nan")
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.predict_with_source(X)[0]

    def predict_with_source(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predictions and, per foothold, what made it: "model" (the model itself), FALLBACK or "mean"."""
        b = self._predict_data(X)
        pred = np.asarray(self.model_.predict(join_columns(b, self.model.inputs)), dtype=float)
        source = np.full(len(pred), "model", dtype=object)
        missing = ~np.isfinite(pred)
        if missing.any() and self.fallback_ is not None:
            pred[missing] = self.fallback_.predict(join_columns(b, PhysicsModel.inputs)[missing])
            source[missing] = FALLBACK
        missing = ~np.isfinite(pred)
        pred[missing], source[missing] = self.mean_, "mean"
        return pred, source


def out_of_fold(model: _Model, X: np.ndarray, y: np.ndarray, folds: int = FOLDS, seed: int = 0) -> tuple[
        np.ndarray, np.ndarray]:
    """(predictions, labels) of the labelled footholds, each predicted by `model` fitted with its fold's labels
    hidden (the unlabelled footholds join every fit). Fewer than 2 labels: empty."""
    y = np.asarray(y, dtype=float)
    labelled = np.flatnonzero(np.isfinite(y))
    if len(labelled) < 2:
        return np.empty(0), np.empty(0)
    pred = np.full(len(labelled), np.nan)
    for fit_idx, test_idx in KFold(min(folds, len(labelled)), shuffle=True, random_state=seed).split(labelled):
        y_fold = np.full(len(y), np.nan)
        y_fold[labelled[fit_idx]] = y[labelled[fit_idx]]
        try:
            fitted = clone(model).fit(X, y_fold)
        except ValueError:  # a fold too small for this model: its footholds count as missed by the most
            continue
        pred[test_idx] = fitted.predict(X[labelled[test_idx]])
    return pred, y[labelled]


def fit_on(model: _Model, footholds: Footholds, y: np.ndarray | None = None) -> _Model:
    """`model` fitted on the footholds' columns it takes (`Footholds.matrix`) and their labels (or `y`)."""
    return model.fit(footholds.matrix(model.inputs), footholds.mu if y is None else y)


def predict_on(model: _Model, footholds: Footholds) -> np.ndarray:
    """`model`'s μ̂_F at the footholds."""
    return np.asarray(model.predict(footholds.matrix(model.inputs)), dtype=float)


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
