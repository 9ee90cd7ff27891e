"""Active exploration: which foothold to probe next (`footprobe explore`).

The paper probes a fixed grid. Here the rig probes one foothold at a time, chosen from the DEM and the
labels so far, and refits its predictor after each probe. The pieces:

- :class:`Candidates` (`analysis.candidates`): the footholds the leg may probe, a lattice over the reachable
  square whose foot patch is complete in the DEM (and the grid baseline's own points). The lattice is also the
  dense map the learning curve scores.
- Strategies (`analysis.strategies`), each a small class with one method, ``choose(state) -> Choice``:
  :class:`GridStrategy` (today's order), :class:`RandomStrategy`, :class:`CoverageStrategy` (feature-space
  clusters without labels first), :class:`UncertaintyStrategy` (the largest bootstrap spread of the predictor)
  and :class:`SpreadStrategy` (that spread weighted by how much of the map resembles the candidate).
- :class:`Explorer`: the state between probes: the fitted model, the learning curve, the stopping rule.

A candidate is available when it is at least ``min_distance_m`` (a foot radius) from every earlier probe.
The learning curve is the MAE of the predicted μ_F map against the ground-truth map (virtual rig: the
forward oracle of :mod:`analysis.predictors`, what the probe reads with the true friction where the simulated
ball rests, :func:`true_map`) or, without a ground truth, the cross-validated MAE over the probed footholds.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.model_selection import KFold

from analysis.candidates import Candidates, ExploreParams
from analysis.footholds import Footholds
from analysis.forward import forward_mu_f
from analysis.intervals import conformal_half_width
from analysis.predictors import _Model, fit_on, mae, predict_on
from analysis.strategies import Choice, ExploreState, NoCandidateError, make_explore_model, make_strategy
from contract.probemaths import ProbeProtocol, planar_mu_f


# -- the explorer -------------------------------------------------------------------------------------------
@dataclass
class CurvePoint:
    n: int  # probes so far
    labelled: int
    mae: float  # NaN until it can be computed
    mae_kind: str  # ground_truth or cross_validation
    map_change: float  # mean |change| of the predicted map since the previous refit (NaN at first)
    mae_holdout: float = float("nan")  # MAE on the held-out probed footholds (with a holdout)
    interval: float = float("nan")  # the 90% interval's half-width (a model that cross-validates itself; inf: too few)
    interval_covers: float = float("nan")  # the share of the ground-truth map within it (virtual rig)


def true_map(cells: Footholds) -> np.ndarray | None:
    """The learning curve's ground truth on a virtual rig: what the probe reads there, the forward oracle (the
    simulator's friction, the contacts where its ball rests, the protocol's sweep), which the labels follow; the
    planar oracle where its ball could not be placed. None without a ground truth."""
    if not np.isfinite(cells.friction).any():
        return None
    forward = forward_mu_f(cells.true_contacts, cells.friction, cells.protocol or ProbeProtocol(), cells.period_s)
    return np.where(np.isfinite(forward), forward, planar_mu_f(cells.friction, cells.true_slope))


class Explorer:
    """The exploration between probes: `choose()` the next candidate, `observe()` its label (refit and
    score), until `done`."""

    def __init__(self, candidates: Candidates, params: ExploreParams, holdout: Footholds | None = None) -> None:
        self.params = params
        self.holdout = holdout.take(holdout.labelled & holdout.complete & np.isfinite(holdout.slope)) \
            if holdout is not None else None
        self.state = ExploreState(candidates, params, rng=np.random.default_rng(params.seed))
        self.strategy = make_strategy(params.strategy)
        self.curve: list[CurvePoint] = []
        self.stop_reason = ""
        self._map: np.ndarray | None = None
        self._model = make_explore_model(params, candidates.footholds)
        self._truth_map = true_map(candidates.map_cells())

    @property
    def has_truth(self) -> bool:
        return self._truth_map is not None

    @property
    def done(self) -> bool:
        return bool(self.stop_reason)

    def choose(self) -> Choice:
        try:
            return self.strategy.choose(self.state)
        except NoCandidateError as exc:
            self.stop_reason = str(exc)
            raise

    def predicted(self, index: int) -> float:
        model = self.state.model
        if model is None:
            return float("nan")
        return float(predict_on(model, self.state.candidates.footholds.take(np.array([index])))[0])

    def predicted_map(self) -> np.ndarray | None:
        model = self.state.model
        return None if model is None else predict_on(model, self.state.candidates.map_cells())

    def observe(self, index: int, mu_f: float) -> CurvePoint:
        """Record the probe's label (NaN: aborted), refit, and append the learning curve's point."""
        s = self.state
        s.probed.append(int(index))
        s.mu.append(float(mu_f) if np.isfinite(mu_f) else float("nan"))
        s.model = self._refit()
        new_map = self.predicted_map()
        change = float(np.nanmean(np.abs(new_map - self._map))) if new_map is not None and self._map is not None \
            else float("nan")
        self._map = new_map
        point = CurvePoint(len(s.probed), s.labelled, *self._score(new_map), change, self._holdout_mae(),
                           *self._interval(new_map))
        self.curve.append(point)
        self._check_stop()
        return point

    def _refit(self) -> _Model | None:
        if self.state.labelled < 2:
            return None
        try:  # one instance throughout: a model may keep what the labels do not change (ExploreClusters)
            return fit_on(self._model, self.state.training())
        except ValueError:
            return None  # too few labelled footholds for this model yet

    def _score(self, new_map: np.ndarray | None) -> tuple[float, str]:
        if self._truth_map is not None:
            return (mae(new_map, self._truth_map) if new_map is not None else float("nan")), "ground_truth"
        return self.cross_validated(), "cross_validation"

    def _interval(self, new_map: np.ndarray | None) -> tuple[float, float]:
        """The split-conformal half-width of the model's cross-validation residuals on the labels so far
        (analysis.intervals), and on a virtual rig the share of the true map it covers; NaN for a model that
        does not cross-validate itself at each refit (only `auto` does: its folds are look-ups)."""
        residuals = getattr(self.state.model, "cv_residuals_", None)
        if residuals is None:
            return float("nan"), float("nan")
        half = conformal_half_width(residuals)
        if self._truth_map is None or new_map is None or not np.isfinite(half):
            return half, float("nan")  # an infinite interval covers everything and says nothing
        known = np.isfinite(new_map) & np.isfinite(self._truth_map)
        return half, float(np.mean(np.abs(new_map[known] - self._truth_map[known]) <= half)) if known.any() \
            else float("nan")

    def _holdout_mae(self) -> float:
        if self.holdout is None or not len(self.holdout) or self.state.model is None:
            return float("nan")
        return mae(predict_on(self.state.model, self.holdout), self.holdout.mu)

    def cross_validated(self, folds: int = 5) -> float:
        """MAE of each labelled probe predicted by the model fitted without it (k folds)."""
        s = self.state
        idx = np.array([i for i, m in zip(s.probed, s.mu, strict=True) if np.isfinite(m)], dtype=int)
        y = np.array([m for m in s.mu if np.isfinite(m)])
        if len(idx) < 3:
            return float("nan")
        c = s.candidates
        pred = np.full(len(idx), np.nan)
        for fit, test in KFold(min(folds, len(idx)), shuffle=True, random_state=self.params.seed).split(idx):
            train = c.footholds.take(idx[fit])
            train.mu = y[fit]
            try:  # a copy of the fitted model: what it keeps across fits, it keeps here too
                model = copy.deepcopy(s.model) if s.model is not None else make_explore_model(self.params, c.footholds)
                model = fit_on(model, Footholds.concat([train, c.map_cells()]))
            except ValueError:
                continue
            pred[test] = predict_on(model, c.footholds.take(idx[test]))
        return mae(pred, y)

    def _check_stop(self) -> None:
        p, s = self.params, self.state
        if len(s.probed) >= p.budget:
            self.stop_reason = f"the budget of {p.budget} probes is spent"
            return
        if p.stop != "map_change" or s.labelled < p.min_probes or len(self.curve) < p.stop_window:
            return
        recent = [c.map_change for c in self.curve[-p.stop_window:]]
        if all(np.isfinite(recent)) and max(recent) < p.stop_tolerance:
            self.stop_reason = (f"the predicted map moved less than {p.stop_tolerance:g} on average in each of the "
                                f"last {p.stop_window} refits")


def curve_json(curve: Sequence[CurvePoint]) -> list[dict]:
    clean = lambda v: None if not np.isfinite(v) else round(float(v), 5)  # noqa: E731
    return [{"n": c.n, "labelled": c.labelled, "mae": clean(c.mae), "mae_kind": c.mae_kind,
             "map_change": clean(c.map_change), "mae_holdout": clean(c.mae_holdout), "interval": clean(c.interval),
             "interval_covers": clean(c.interval_covers)} for c in curve]
