"""Active exploration: which foothold to probe next (`footprobe explore`).

The paper probes a fixed grid. Here the rig probes one foothold at a time, chosen from the DEM and the
labels so far, and refits its predictor after each probe. The pieces:

- :class:`Candidates`: the footholds the leg may probe, a lattice over the reachable square whose foot
  patch is complete in the DEM (and the grid baseline's own points). The lattice is also the dense map the
  learning curve scores.
- Strategies, each a small class with one method, ``choose(state) -> Choice``: :class:`GridStrategy`
  (today's order), :class:`RandomStrategy`, :class:`CoverageStrategy` (feature-space clusters without
  labels first), :class:`UncertaintyStrategy` (the largest bootstrap spread of the predictor) and
  :class:`SpreadStrategy` (that spread weighted by how much of the map resembles the candidate).
- :class:`Explorer`: the state between probes: the fitted model, the learning curve, the stopping rule.

A candidate is available when it is at least ``min_distance_m`` (a foot radius) from every earlier probe.
The learning curve is the MAE of the predicted μ_F map against the ground-truth map (virtual rig: the
forward oracle of :mod:`analysis.predictors`, what the probe reads with the true friction where the simulated
ball rests, :func:`true_map`) or, without a ground truth, the cross-validated MAE over the probed footholds.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from sklearn.base import clone
from sklearn.cluster import KMeans
from sklearn.model_selection import KFold
from sklearn.preprocessing import MinMaxScaler

from analysis.choices import STRATEGIES
from analysis.dem import Dem, foot_surface
from analysis.features import FeatureParams, FeatureSet, foothold_features
from analysis.forward import SIM_CONTACT_TOLERANCE_M, foothold_contacts, forward_mu_f, no_contacts
from analysis.predict import Truth
from analysis.predictors import (
    ClusterModel,
    Footholds,
    ForwardModel,
    HybridModel,
    KnnModel,
    PhysicsModel,
    _Model,
    contact_slope,
    friction_angle_grid,
    group_mean,
    mae,
    planar_residuals,
)
from contract.leg import FOOT_RADIUS
from contract.probemaths import ProbeProtocol, foothold_grid, planar_mu_f


class ExploreParams(BaseModel):
    """Everything an exploration depends on but the rig."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    budget: int = Field(50, ge=1, le=10_000, description="probes at most")
    strategy: Literal["grid", "random", "coverage", "uncertainty", "spread"] = "spread"
    model: Literal["physics", "hybrid", "knn", "cluster", "forward"] = Field(
        "physics", description="the predictor refitted after each probe (analysis.predictors)")
    seed: int = 0
    reach_m: float = Field(0.10, gt=0, le=0.2, description="candidates within |x|, |y| <= reach")
    spacing_m: float = Field(0.005, ge=0.001, le=0.05, description="candidate lattice spacing")
    min_distance_m: float = Field(FOOT_RADIUS, ge=0, description="from every earlier probe (a foot radius)")
    grid: int | None = Field(None, ge=1, le=100, description="the grid strategy's N x N (default: ceil(sqrt(budget)))")
    features: tuple[FeatureSet, ...] = ("F2",)
    foot_radius_m: float = Field(FOOT_RADIUS, gt=0)
    slope_step_m: float = Field(0.004, gt=0, le=0.02)
    warmup: int = Field(3, ge=1, description="uncertainty and spread: coverage choices until this many labels")
    bootstrap: int = Field(32, ge=4, le=1000, description="resamples of the predictive spread")
    coverage_k: int = Field(10, ge=2, le=200, description="feature-space clusters of the coverage strategy")
    cluster_k: int = Field(20, ge=2, le=50, description="the cluster model's k (fixed: a sweep per probe is slow)")
    stop: Literal["budget", "map_change"] = Field(
        "budget", description="budget: run every probe; map_change: stop once the predicted map moves less "
                              "than stop_tolerance on average for stop_window refits in a row")
    stop_tolerance: float = Field(0.002, gt=0, description="mean |change| of the predicted map, mu_F")
    stop_window: int = Field(5, ge=1)
    holdout: int = Field(0, ge=0, le=30, description="an N x N grid of held-out footholds probed first, never fitted: "
                                                     "the learning curve's MAE on measured labels")
    min_probes: int = Field(10, ge=2, description="the stopping rule waits for this many labels")

    def grid_size(self) -> int:
        return self.grid or math.ceil(math.sqrt(self.budget))


# -- candidates -----------------------------------------------------------------------------------------
@dataclass
class Candidates:
    """Footholds the leg may probe, with everything a strategy or a model needs of them."""

    footholds: Footholds  # xy, features, contact slope (and the ground truth's, on a virtual rig)
    z: np.ndarray  # (n,) the foot surface: where the ball first touches
    on_map: np.ndarray  # (n,) bool: a lattice cell of the dense map the learning curve scores
    grid_order: np.ndarray  # indices of the grid strategy's points, in today's order (rows of x)

    def __len__(self) -> int:
        return len(self.z)

    @property
    def xy(self) -> np.ndarray:
        return self.footholds.xy

    def map_cells(self) -> Footholds:
        return self.footholds.take(self.on_map)


def lattice(reach_m: float, spacing_m: float) -> np.ndarray:
    n = int(math.floor(reach_m / spacing_m + 1e-9))
    u = np.arange(-n, n + 1) * spacing_m
    X, Y = np.meshgrid(u, u)
    return np.column_stack([X.ravel(), Y.ravel()])


def describe(dem: Dem, xy: np.ndarray, params: ExploreParams, truth: Truth | None = None,
             feature_params: FeatureParams | None = None, ids: Sequence[str] = (),
             protocol: ProbeProtocol | None = None) -> tuple[Footholds, np.ndarray]:
    """Footholds at `xy` as the models see them (features, contact slope, with the forward model the contacts
    where the ball rests and the `protocol` that will probe them, and, with a virtual rig's `truth`, the
    simulator's friction, the ground truth's slope and the contacts where its ball rests: the forward oracle's),
    and the foot surface's height there."""
    fp = feature_params or FeatureParams(cell_size_m=dem.cell_size)
    foot = foot_surface(dem, params.foot_radius_m)
    X, _ = foothold_features(foot.patches(xy, fp.patch_cells), params.features, fp)
    slope = contact_slope(foot, xy, params.slope_step_m)
    true_slope = friction = np.full(len(xy), np.nan)
    true_contacts = no_contacts(len(xy))
    if truth is not None:
        true_slope = contact_slope(truth.surface, xy, params.slope_step_m)
        friction = np.full(len(xy), truth.friction)
        true_contacts = foothold_contacts(truth.contact_surface, xy, params.foot_radius_m, SIM_CONTACT_TOLERANCE_M,
                                          truth.contact_surface.cell_size, truth.friction)
    contacts = foothold_contacts(dem, xy, params.foot_radius_m) if params.model == "forward" else no_contacts(len(xy))
    fh = Footholds(xy, X, np.full(len(xy), np.nan), ["explore"] * len(xy), list(ids), slope, true_slope, friction,
                   contacts, true_contacts, protocol or ProbeProtocol())
    return fh, _sample(foot, xy)


def candidate_set(dem: Dem, params: ExploreParams, truth: Truth | None = None,
                  feature_params: FeatureParams | None = None, protocol: ProbeProtocol | None = None) -> Candidates:
    """The lattice and the grid's points whose foot patch is complete in the DEM (see `describe`)."""
    cells = lattice(params.reach_m, params.spacing_m)
    n = params.grid_size()
    grid_ids, *grid_xy = zip(*foothold_grid(n, n, params.reach_m), strict=True)
    grid = np.column_stack(grid_xy)
    ids = [f"c{i:04d}" for i in range(len(cells))] + list(grid_ids)
    fh, z = describe(dem, np.concatenate([cells, grid]), params, truth, feature_params, ids, protocol)
    on_map = np.r_[np.ones(len(cells), bool), np.zeros(len(grid), bool)]
    order = np.r_[np.full(len(cells), -1), np.arange(len(grid))]
    # a lattice cell needs its whole foot patch in the DEM; the grid's points are probed wherever they fall,
    # as `probe --footholds grid:NxN` probes them (a model skips what it cannot describe)
    keep = np.where(on_map, fh.complete & np.isfinite(fh.slope), True) & np.isfinite(z)
    if not keep[on_map].any():
        raise ValueError(f"no candidate foothold within {params.reach_m} m has a complete foot patch in the DEM")
    kept_order = order[keep]
    grid_order = np.flatnonzero(kept_order >= 0)[np.argsort(kept_order[kept_order >= 0])]
    return Candidates(fh.take(keep), z[keep], on_map[keep], grid_order)


def check_candidates(dem: Dem, params: ExploreParams) -> None:
    """The checks `candidate_set` makes of a DEM, before a session opens anything: one ValueError line."""
    cells = FeatureParams().patch_cells
    if min(dem.shape) < cells:
        raise ValueError(f"the DEM is {dem.shape[1]} x {dem.shape[0]} cells, smaller than one foot patch "
                         f"({cells} x {cells})")
    candidate_set(dem, params)


def holdout_points(n: int, reach_m: float) -> np.ndarray:
    """An n x n grid of held-out footholds between the grid baseline's points (the midpoints of n + 1)."""
    u = np.linspace(-reach_m, reach_m, n + 1)
    u = 0.5 * (u[1:] + u[:-1])
    return np.array([(x, y) for y in u for x in u])


def _sample(dem: Dem, xy: np.ndarray) -> np.ndarray:
    """The DEM's height at the cell nearest each (x, y); NaN outside."""
    xs, ys = dem.axes()
    j = np.round((xy[:, 0] - xs[0]) / dem.cell_size).astype(int)
    i = np.round((xy[:, 1] - ys[0]) / dem.cell_size).astype(int)
    inside = (i >= 0) & (i < dem.shape[0]) & (j >= 0) & (j < dem.shape[1])
    out = np.full(len(xy), np.nan)
    out[inside] = dem.heights[i[inside], j[inside]]
    return out


# -- the state strategies see ---------------------------------------------------------------------------
@dataclass
class ExploreState:
    candidates: Candidates
    params: ExploreParams
    probed: list[int] = field(default_factory=list)  # candidate indices, in order
    mu: list[float] = field(default_factory=list)  # their labels (NaN: aborted)
    model: _Model | None = None  # fitted on the labels so far (None before two labels)
    rng: np.random.Generator = field(default_factory=np.random.default_rng)

    @property
    def labelled(self) -> int:
        return int(np.isfinite(self.mu).sum()) if self.mu else 0

    def available(self) -> np.ndarray:
        """Candidates at least min_distance from every earlier probe."""
        ok = np.ones(len(self.candidates), bool)
        if self.probed and self.params.min_distance_m > 0:
            xy = self.candidates.xy
            d2 = ((xy[:, None, :] - xy[self.probed][None, :, :]) ** 2).sum(-1).min(axis=1)
            ok &= d2 >= self.params.min_distance_m ** 2 - 1e-12
        return ok

    def training(self) -> Footholds:
        """The probed footholds with their labels, then every map cell unlabelled (the cluster model
        clusters them too, as the paper's near-to-far method does)."""
        probed = self.candidates.footholds.take(np.array(self.probed, dtype=int))
        probed.mu = np.array(self.mu, dtype=float)
        return Footholds.concat([probed, self.candidates.map_cells()])


@dataclass(frozen=True)
class Choice:
    index: int  # into the candidates
    score: float  # the strategy's (larger = more wanted)


class Strategy(Protocol):
    name: str

    def choose(self, state: ExploreState) -> Choice: ...


class NoCandidateError(ValueError):
    pass


def _best(scores: np.ndarray, available: np.ndarray) -> Choice:
    scores = np.where(available, scores, -np.inf)
    if not np.isfinite(scores).any():
        raise NoCandidateError("no candidate foothold is left at least min_distance_m from the earlier probes")
    i = int(np.argmax(scores))
    return Choice(i, float(scores[i]))


class GridStrategy:
    """Today's `probe --footholds grid:NxN`, in its order; score: the fraction of the grid still to go."""

    name = "grid"

    def choose(self, state: ExploreState) -> Choice:
        order = state.candidates.grid_order
        done = set(state.probed)
        todo = [i for i in order if i not in done]
        if not todo:
            raise NoCandidateError(f"the {state.params.grid_size()}x{state.params.grid_size()} grid is done")
        return Choice(int(todo[0]), len(todo) / max(len(order), 1))


class RandomStrategy:
    """Uniform over the available lattice cells; score 0."""

    name = "random"

    def choose(self, state: ExploreState) -> Choice:
        ok = state.available() & state.candidates.on_map
        if not ok.any():
            raise NoCandidateError("no candidate foothold is left at least min_distance_m from the earlier probes")
        return Choice(int(state.rng.choice(np.flatnonzero(ok))), 0.0)


class CoverageStrategy:
    """K-means over the map cells' features and contact slope (range-scaled): the cluster with the fewest
    labels so far, the largest of those (so every cluster gets a label before any gets two), and in it the
    available member nearest its centre. Score: the cluster's share of the map minus its labels."""

    name = "coverage"

    def __init__(self) -> None:
        self._labels: np.ndarray | None = None
        self._distance: np.ndarray | None = None

    @staticmethod
    def _fit(state: ExploreState) -> tuple[np.ndarray, np.ndarray]:
        """Each candidate's feature cluster (-1: a grid point the features cannot describe, never chosen here)
        and its distance to the cluster's centre."""
        c = state.candidates
        Z = _describe(c.footholds, c.on_map)
        km = KMeans(min(state.params.coverage_k, int(c.on_map.sum())), n_init=4,
                    random_state=state.params.seed).fit(Z[c.on_map])
        labels, distance = np.full(len(c), -1), np.zeros(len(c))
        known = np.isfinite(Z).all(axis=1)
        labels[known] = km.predict(Z[known])
        distance[known] = np.linalg.norm(Z[known] - km.cluster_centers_[labels[known]], axis=1)
        return labels, distance

    def scores(self, state: ExploreState) -> np.ndarray:
        if self._labels is None or self._distance is None:
            self._labels, self._distance = self._fit(state)
        labels, distance = self._labels, self._distance
        c = state.candidates
        k = int(labels.max()) + 1
        size = np.bincount(labels[c.on_map], minlength=k)
        labelled = [labels[i] for i, m in zip(state.probed, state.mu, strict=True) if np.isfinite(m)]
        labelled = [g for g in labelled if g >= 0]
        count = np.bincount(labelled, minlength=k) if labelled else np.zeros(k)
        # the fewest labels first, then the largest (size as a fraction of the map: below one label)
        wanted = size / (max(int(c.on_map.sum()), 1) + 1) - count
        # within a cluster, the most representative member wins (a tie-break far below the cluster score)
        return np.where(labels >= 0, wanted[labels] - 1e-6 * distance / (1 + distance.max()),
                        -np.inf)

    def choose(self, state: ExploreState) -> Choice:
        s = self.scores(state)
        best = _best(s, state.available() & state.candidates.on_map)
        return Choice(best.index, float(s[best.index]))


def _describe(fh: Footholds, on_map: np.ndarray) -> np.ndarray:
    """Features and contact slope, range-scaled over the map cells (NaN rows stay NaN)."""
    Z = np.column_stack([fh.X, fh.slope])
    return MinMaxScaler().fit(Z[on_map]).transform(Z)


class UncertaintyStrategy:
    """The largest predictive spread: the standard deviation of the model's μ_F over a bootstrap of the
    labels so far (`bootstrap_predictions`). Coverage choices until `warmup` labels. Score: the spread."""

    name = "uncertainty"

    def __init__(self) -> None:
        self._coverage = CoverageStrategy()

    def scores(self, state: ExploreState) -> np.ndarray:
        """The spread; where the model cannot predict at all (a cluster without a label), 1: more than any
        spread of μ_F (at most 0.6 on 0..1.2), so those footholds come first."""
        pred = bootstrap_predictions(state)
        known = np.isfinite(pred).sum(axis=0) >= 2
        spread = np.ones(pred.shape[1])
        spread[known] = np.nanstd(pred[:, known], axis=0)
        return spread

    def choose(self, state: ExploreState) -> Choice:
        if state.labelled < state.params.warmup or state.model is None:
            return self._coverage.choose(state)
        return _best(self.scores(state), state.available() & state.candidates.on_map)


class SpreadStrategy(UncertaintyStrategy):
    """The predictive spread times how much of the map the candidate stands for: the spread of μ_F is the
    error the model may make there, and a foothold like many others fixes that error for all of them.
    Representativeness: the fraction of map cells within `radius` in the scaled feature space (slope
    included), so an outlier with a large spread does not win over a typical foothold. Score: the product."""

    name = "spread"

    def __init__(self, radius: float = 0.15) -> None:
        super().__init__()
        self.radius = radius
        self._density: np.ndarray | None = None

    def density(self, state: ExploreState) -> np.ndarray:
        if self._density is None:
            from sklearn.neighbors import KDTree

            c = state.candidates
            Z = _describe(c.footholds, c.on_map)
            known = np.isfinite(Z).all(axis=1)
            self._density = np.zeros(len(c))
            tree = KDTree(Z[c.on_map])
            self._density[known] = tree.query_radius(Z[known], self.radius, count_only=True) / int(c.on_map.sum())
        return self._density

    def scores(self, state: ExploreState) -> np.ndarray:
        return super().scores(state) * self.density(state)


def make_strategy(name: str) -> Strategy:
    try:
        kinds: dict[str, type[Strategy]] = {"grid": GridStrategy, "random": RandomStrategy,
                                            "coverage": CoverageStrategy, "uncertainty": UncertaintyStrategy,
                                            "spread": SpreadStrategy}
        return kinds[name]()
    except KeyError:
        raise ValueError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}") from None


# -- models and their spread ------------------------------------------------------------------------------
class ExploreClusters(ClusterModel):
    """The paper's cluster method in a loop that refits after every probe. The clustering (of the map cells and
    the probed footholds) does not depend on the labels, so K-means runs at the first fit only (0.3-0.5 s on
    the 5 mm lattice, a tenth of a probe) and every later fit recomputes the clusters' mean μ_F."""

    def fit(self, footholds: Footholds, y: np.ndarray | None = None) -> ExploreClusters:
        if getattr(self, "estimator_", None) is None:
            return super().fit(footholds, y)
        self.cluster_mu_ = cluster_means(self, footholds.X, footholds.mu if y is None else np.asarray(y, float))
        self.fitted_[self.k_] = (self.estimator_, self.cluster_mu_)
        return self


def cluster_means(model: ClusterModel, X: np.ndarray, y: np.ndarray) -> np.ndarray:
    labels = model.clusters(X)
    ok = (labels >= 0) & np.isfinite(y)
    return group_mean(labels[ok], y[ok], model.k_)


def make_explore_model(params: ExploreParams) -> _Model:
    if params.model == "physics":
        return PhysicsModel()
    if params.model == "hybrid":
        return HybridModel(random_state=params.seed, alternatives=())  # refitted every probe: the corrections alone
    if params.model == "knn":
        return KnnModel()
    if params.model == "forward":
        return ForwardModel()
    return ExploreClusters(k=params.cluster_k, random_state=params.seed)


def bootstrap_predictions(state: ExploreState) -> np.ndarray:
    """(B, n candidates) μ_F predictions of the model refitted on bootstrap resamples of the labels. The
    physics model has one parameter: its B fits are one matrix product over a grid of frictions."""
    c, p = state.candidates, state.params
    idx = np.array([i for i, m in zip(state.probed, state.mu, strict=True) if np.isfinite(m)], dtype=int)
    y = np.array([m for m in state.mu if np.isfinite(m)])
    counts = state.rng.multinomial(len(idx), np.full(len(idx), 1 / len(idx)), size=p.bootstrap)
    if isinstance(state.model, PhysicsModel):
        alpha = c.footholds.slope[idx]
        counts = counts * np.isfinite(alpha)  # as the fit: a foothold without a slope does not count
        frictions = friction_bootstrap(np.nan_to_num(alpha), y, counts, state.model.mu_range)
        return planar_mu_f(frictions[:, None], c.footholds.slope[None, :])
    if isinstance(state.model, ExploreClusters):  # the clusters stay; their means are resampled
        labels = state.model.clusters(c.footholds.X)
        X = c.footholds.X[idx]
        means = np.stack([cluster_means(state.model, np.repeat(X, n, axis=0), np.repeat(y, n)) for n in counts])
        return np.where(labels >= 0, means[:, np.maximum(labels, 0)], np.nan)
    out = np.full((min(p.bootstrap, 8), len(c)), np.nan)  # a refit each: a few suffice for a spread
    for b in range(len(out)):
        take = np.repeat(np.arange(len(idx)), counts[b])
        fit = c.footholds.take(idx[take])
        fit.mu = y[take]
        try:
            model = clone(state.model).fit(Footholds.concat([fit, c.map_cells()]))
        except ValueError:
            continue
        out[b] = model.predict(c.footholds)
    return out


def friction_bootstrap(alpha: np.ndarray, mu: np.ndarray, counts: np.ndarray,
                       mu_range: tuple[float, float] = (0.05, 3.0)) -> np.ndarray:
    """Least-absolute-error friction of each resample (`counts`: (B, n) multiplicities), on the 1e-3 grid
    in atan μ that :func:`analysis.predictors.fit_friction` starts from."""
    grid = friction_angle_grid(mu_range)
    loss = planar_residuals(grid, alpha, mu) @ counts.T.astype(float)  # (G, B)
    return np.tan(grid[np.argmin(loss, axis=0)])


# -- the explorer -------------------------------------------------------------------------------------------
@dataclass
class CurvePoint:
    n: int  # probes so far
    labelled: int
    mae: float  # NaN until it can be computed
    mae_kind: str  # ground_truth or cross_validation
    map_change: float  # mean |change| of the predicted map since the previous refit (NaN at first)
    mae_holdout: float = float("nan")  # MAE on the held-out probed footholds (with a holdout)


def true_map(cells: Footholds) -> np.ndarray | None:
    """The learning curve's ground truth on a virtual rig: what the probe reads there, the forward oracle (the
    simulator's friction, the contacts where its ball rests, the protocol's sweep), which the labels follow; the
    planar oracle where its ball could not be placed. None without a ground truth."""
    if not np.isfinite(cells.friction).any():
        return None
    forward = forward_mu_f(cells.true_contacts, cells.friction, cells.protocol or ProbeProtocol())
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
        self._model = make_explore_model(params)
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
        return float(model.predict(self.state.candidates.footholds.take(np.array([index])))[0])

    def predicted_map(self) -> np.ndarray | None:
        model = self.state.model
        return None if model is None else model.predict(self.state.candidates.map_cells())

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
        point = CurvePoint(len(s.probed), s.labelled, *self._score(new_map), change, self._holdout_mae())
        self.curve.append(point)
        self._check_stop()
        return point

    def _refit(self) -> _Model | None:
        if self.state.labelled < 2:
            return None
        try:  # one instance throughout: a model may keep what the labels do not change (ExploreClusters)
            return self._model.fit(self.state.training())
        except ValueError:
            return None  # too few labelled footholds for this model yet

    def _score(self, new_map: np.ndarray | None) -> tuple[float, str]:
        if self._truth_map is not None:
            return (mae(new_map, self._truth_map) if new_map is not None else float("nan")), "ground_truth"
        return self.cross_validated(), "cross_validation"

    def _holdout_mae(self) -> float:
        if self.holdout is None or not len(self.holdout) or self.state.model is None:
            return float("nan")
        return mae(self.state.model.predict(self.holdout), self.holdout.mu)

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
                model = copy.deepcopy(s.model) if s.model is not None else make_explore_model(self.params)
                model = model.fit(Footholds.concat([train, c.map_cells()]))
            except ValueError:
                continue
            pred[test] = model.predict(c.footholds.take(idx[test]))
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
             "map_change": clean(c.map_change), "mae_holdout": clean(c.mae_holdout)} for c in curve]
