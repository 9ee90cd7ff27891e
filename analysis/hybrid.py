"""The hybrid predictor: physics plus a learned correction of its residual, or the forward model, or the cluster
method, or the mean of the forward model and the physics model or the cluster method, whichever cross-validates
best on the training footholds (`HybridModel`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.base import BaseEstimator, clone
from sklearn.ensemble import GradientBoostingRegressor
from sklearn.model_selection import KFold

from analysis.footholds import complete_rows, join_columns
from analysis.predictors import ClusterModel, ForwardModel, PhysicsModel, WithFallback, _Model, mae
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol

# the hybrid's means: the forward model's with the physics model's everywhere, or with the cluster method's where
# that knows the foothold's cluster (the forward model's alone elsewhere)
BLEND, CLUSTER_BLEND = "forward+physics", "forward+cluster"
_BLENDS = {BLEND: "physics", CLUSTER_BLEND: "near_to_far"}


class HybridModel(_Model):
    """The model that cross-validates best on the training footholds: physics plus a learned correction of its
    residual μ_F - μ̂_F from the patch features and α, or one of the `alternatives`, the forward model and the
    cluster method (each with the physics model where it cannot say). X: the features, α and the contacts.

    ``correction``: "cluster" (the mean residual of each feature cluster, no correction in an unknown
    one), "gbm" (scikit-learn's gradient boosting, small and regularised), "none", or "auto": the one
    with the smallest cross-validated MAE over the labelled training footholds (``cv`` folds; physics
    refitted in every fold), so a correction that does not help is not used. With "auto", the
    ``alternatives`` ("forward", "near_to_far", "forward+physics", "forward+cluster") join the same folds, and
    the smallest MAE of all is used (``correction_`` names it). ``cv_mae_`` holds every candidate's. `protocol`,
    `period_s`: the forward alternative's sweep."""

    name = "hybrid"
    inputs = ("features", "slope", "contacts")

    def __init__(self, correction: str = "auto", cv: int = 5, random_state: int = 0, cluster_k: int = 12,
                 alternatives: tuple[str, ...] = ("forward", "near_to_far", BLEND, CLUSTER_BLEND),
                 protocol: ProbeProtocol | None = None, period_s: float = CONTROL_PERIOD_S) -> None:
        self.correction, self.cv, self.random_state, self.cluster_k = correction, cv, random_state, cluster_k
        self.alternatives, self.protocol, self.period_s = alternatives, protocol, period_s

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
            return ForwardModel(protocol=self.protocol, period_s=self.period_s)
        if kind == "near_to_far":
            return ClusterModel(random_state=self.random_state)
        if kind in _BLENDS:
            return ForwardMean(_BLENDS[kind], self.random_state, self.protocol, self.period_s)
        raise ValueError(f"alternatives must be forward, near_to_far, {BLEND} or {CLUSTER_BLEND}, got {kind!r}")

    def fit(self, X: np.ndarray, y: np.ndarray) -> HybridModel:
        b, y = self._fit_data(X, y)
        kinds = ("none", "cluster", "gbm") if self.correction == "auto" else (self.correction,)
        alternatives = tuple(self.alternatives) if self.correction == "auto" else ()
        for kind in kinds:
            self._corrector(kind)  # a bad name fails before any fit
        for kind in alternatives:
            self._alternative(kind)
        self.cv_mae_ = self._cross_validate(b, y, kinds, alternatives) if len(kinds) > 1 else {}
        self.correction_ = min(self.cv_mae_, key=lambda k: self.cv_mae_[k]) if self.cv_mae_ else kinds[0]
        self.physics_, self.corrector_ = self._fit_once(b, y, self.correction_ if self.correction_ in kinds
                                                        else "none")
        self.alternative_ = self._fit_alternative(self.correction_, b, y) if self.correction_ in alternatives else None
        return self

    def _fit_alternative(self, kind: str, b: dict[str, np.ndarray], y: np.ndarray) -> WithFallback:
        model = WithFallback(self._alternative(kind))
        return model.fit(join_columns(b, model.inputs), y)

    def _fit_once(self, b: dict[str, np.ndarray], y: np.ndarray, kind: str) -> tuple[PhysicsModel, BaseEstimator]:
        slope = join_columns(b, PhysicsModel.inputs)
        physics = PhysicsModel().fit(slope, y)
        residual = y - physics.predict(slope)
        corrector = clone(self._corrector(kind))
        if kind == "none":
            return physics, corrector
        if kind == "cluster":
            corrector.fit(b["features"], residual)
        else:
            ok = complete_rows(b["features"]) & np.isfinite(residual)
            corrector.fit(_gbm_inputs(b)[ok], residual[ok])
        return physics, corrector

    def _cross_validate(self, b: dict[str, np.ndarray], y: np.ndarray, kinds: Sequence[str],
                        alternatives: Sequence[str] = ()) -> dict[str, float]:
        """Every candidate's MAE over the same folds; an alternative that cannot be fitted on a fold (no
        contacts known, footholds of mixed protocols) is no candidate."""
        labelled = np.flatnonzero(np.isfinite(y) & complete_rows(b["features"]) & np.isfinite(b["slope"]))
        folds = KFold(min(self.cv, len(labelled)), shuffle=True, random_state=self.random_state)
        errors: dict[str, list[np.ndarray]] = {k: [] for k in (*kinds, *alternatives)}
        truth = []
        failed: set[str] = set()
        for fit_idx, test_idx in folds.split(labelled):
            y_fold = np.full(len(y), np.nan)
            y_fold[labelled[fit_idx]] = y[labelled[fit_idx]]
            test = {name: block[labelled[test_idx]] for name, block in b.items()}
            truth.append(y[labelled[test_idx]])
            for kind in kinds:
                physics, corrector = self._fit_once(b, y_fold, kind)
                errors[kind].append(self._combine(physics, corrector, kind, test))
            fold: dict[str, np.ndarray] = {"physics": errors["none"][-1]} if "none" in kinds else {}
            known: dict[str, np.ndarray] = {}
            for kind in alternatives:
                if kind in _BLENDS:
                    continue  # the mean of its two's predictions of this fold, below, as the fitted mean's are
                try:
                    model = self._fit_alternative(kind, b, y_fold)
                    fold[kind], source = model.predict_with_source(join_columns(test, model.inputs))
                    known[kind] = source == "model"
                    errors[kind].append(fold[kind])
                except ValueError:
                    failed.add(kind)
            for kind in set(alternatives) & set(_BLENDS):
                other = _BLENDS[kind]
                if "forward" not in fold or other not in fold:
                    failed.add(kind)
                    continue
                mean = 0.5 * (fold["forward"] + fold[other])
                errors[kind].append(np.where(known[other], mean, fold["forward"]) if other in known else mean)
        t = np.concatenate(truth)
        return {k: mae(np.concatenate(v), t) for k, v in errors.items() if k not in failed}

    @staticmethod
    def _combine(physics: PhysicsModel, corrector: BaseEstimator, kind: str, b: dict[str, np.ndarray]) -> np.ndarray:
        base = physics.predict(join_columns(b, PhysicsModel.inputs))
        if kind == "none":
            return base
        if kind == "cluster":
            correction = np.nan_to_num(corrector.predict(b["features"]), nan=0.0)  # unknown cluster: physics alone
        else:
            correction = np.zeros(len(base))
            ok = complete_rows(b["features"]) & np.isfinite(b["slope"])
            if ok.any():
                correction[ok] = corrector.predict(_gbm_inputs(b)[ok])
        return np.maximum(0.0, base + correction)

    def predict(self, X: np.ndarray) -> np.ndarray:
        b = self._predict_data(X)
        if self.alternative_ is not None:
            return self.alternative_.predict(join_columns(b, self.alternative_.inputs))
        return self._combine(self.physics_, self.corrector_, self.correction_, b)


class ForwardMean(_Model):
    """The mean of the forward model (with the physics model where it cannot place the ball) and `other`: the
    physics model ("physics"), or the cluster method ("near_to_far") where it knows the foothold's cluster, the
    forward model's alone elsewhere. Each fitted on the same labels. X: the features, α and the contacts."""

    name = "forward mean"
    inputs = ("features", "slope", "contacts")

    def __init__(self, other: str = "physics", random_state: int = 0, protocol: ProbeProtocol | None = None,
                 period_s: float = CONTROL_PERIOD_S) -> None:
        self.other, self.random_state, self.protocol, self.period_s = other, random_state, protocol, period_s

    def fit(self, X: np.ndarray, y: np.ndarray) -> ForwardMean:
        b, y = self._fit_data(X, y)
        if self.other not in ("physics", "near_to_far"):
            raise ValueError(f"other must be physics or near_to_far, got {self.other!r}")
        forward = WithFallback(ForwardModel(protocol=self.protocol, period_s=self.period_s))
        other: _Model = PhysicsModel() if self.other == "physics" else \
            WithFallback(ClusterModel(random_state=self.random_state))
        self.forward_ = forward.fit(join_columns(b, forward.inputs), y)
        self.other_ = other.fit(join_columns(b, other.inputs), y)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        b = self._predict_data(X)
        forward = self.forward_.predict(join_columns(b, self.forward_.inputs))
        X_other = join_columns(b, self.other_.inputs)
        if isinstance(self.other_, WithFallback):  # the cluster method: only where it knows the cluster
            other, source = self.other_.predict_with_source(X_other)
            return np.where(source == "model", 0.5 * (forward + other), forward)
        return 0.5 * (forward + self.other_.predict(X_other))


class _NoCorrection(BaseEstimator):
    """The physics alone (a correction that cross-validation found not to help)."""


def _gbm_inputs(b: dict[str, np.ndarray]) -> np.ndarray:
    return np.column_stack([b["features"], b["slope"]])
