"""Every prediction a value and a calibrated interval: a model's fallback where it cannot say, and a split-
conformal 90% interval from the residuals of cross-validation on the training footholds.

- **Fallback** (:class:`analysis.predictors.WithFallback`): a model predicts NaN where it cannot say (an unknown
  cluster, a ball the DEM cannot place). Those footholds get the `physics` model's prediction (the contact slope
  and one fitted friction: known wherever the DEM is), and where even that is unknown, the training labels'
  mean. Which footholds fell back, and to what, is in the output.
- **Interval** (:func:`conformal_half_width`): the model with its fallback is refitted on 10 folds of the labelled
  training footholds, each fold's labels hidden (the footholds stay in the fit unlabelled, as the predicted ones
  do); the out-of-fold absolute residuals' ⌈(n + 1) 0.9⌉-th smallest is the half-width: μ̂_F ± q covers a new
  foothold's label with probability >= 90% when the footholds are exchangeable (split conformal; cross-
  validation's residuals, so every label serves once). The lower bound is clipped at 0, the least μ_F there is.

Written here rather than taken from MAPIE (scikit-learn-contrib): its regressors validate X as an array, and
footprobe's estimators take `Footholds` (features, slopes, contact sets, protocol); what is left is a quantile of
residuals.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from analysis.footholds import Footholds
from analysis.prediction import COVERAGE
from analysis.predictors import WithFallback, _Model, mae, out_of_fold

# folds of the residuals: each fold's model fits 90% of the labels, nearer the model that predicts (fitted on all
# of them), whose errors the interval is for. With 5 (80%) the residuals overstate its errors: 4 of 7 models'
# intervals covered 93.2-93.6% on natural (bench/bench_predict.py, 2026-12-22), against 87-93%
INTERVAL_FOLDS = 10


def conformal_half_width(residuals: np.ndarray, coverage: float = COVERAGE) -> float:
    """The half-width q of μ̂ ± q that covers a new label with probability >= `coverage`, from n exchangeable
    absolute residuals: their ⌈(n + 1) coverage⌉-th smallest (a NaN residual, a fold the model could not fit,
    counts as the largest). inf with too few residuals to say."""
    r = np.sort(np.where(np.isfinite(residuals), np.abs(residuals), np.inf))
    rank = int(np.ceil((len(r) + 1) * coverage))
    return float(r[rank - 1]) if 0 < rank <= len(r) else float("inf")


def calibrated(model: _Model, footholds: Footholds, coverage: float = COVERAGE, seed: int = 0) -> dict[str, Any]:
    """The model with its fallback fitted on the footholds, and its interval: {"model": WithFallback,
    "half_width": q, "cv_mae": the out-of-fold MAE, "n_cv": labels}."""
    wrapped = WithFallback(model)
    X = footholds.matrix(wrapped.inputs)
    pred, truth = out_of_fold(wrapped, X, footholds.mu, INTERVAL_FOLDS, seed)
    q = conformal_half_width(pred - truth, coverage)
    return {"model": wrapped.fit(X, footholds.mu), "half_width": q, "cv_mae": mae(pred, truth), "n_cv": len(truth)}


def bounds(pred: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """The interval's lower and upper bound (the lower clipped at 0: no foothold bears less than nothing)."""
    return np.maximum(0.0, pred - half_width), pred + half_width
