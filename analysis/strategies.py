"""How the explorer chooses the next foothold: the state a strategy sees (`ExploreState`), the strategies (grid,
random, coverage, uncertainty, spread) and the models' spread they read (bootstrap refits, cluster means).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from sklearn.base import clone
from sklearn.cluster import KMeans
from sklearn.model_selection import KFold
from sklearn.preprocessing import MinMaxScaler

from analysis.candidates import Candidates, ExploreParams
from analysis.choices import STRATEGIES
from analysis.footholds import Footholds
from analysis.hybrid import BLEND, HybridModel
from analysis.predictors import (
    ClusterModel,
    ForwardModel,
    KnnModel,
    PhysicsModel,
    _Model,
    fit_on,
    friction_angle_grid,
    friction_grid,
    grid_cv_residuals,
    group_mean,
    planar_residuals,
    predict_on,
)
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol, planar_mu_f, planar_mu_f_at_angle


# -- the state strategies see ---------------------------------------------------------------------------
@dataclass
class ExploreState:
    candidates: Candidates
    params: ExploreParams
    probed: list[int] = field(default_factory=list)  # candidate indices, in order
    mu: list[float] = field(default_factory=list)  # their labels (NaN: aborted)
    model: _Model | None = None  # fitted on the labels so far (None before two labels)
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    _columns: dict[int, np.ndarray] = field(default_factory=dict, repr=False)  # the forward model's look-ups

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

    def forward_columns(self, model: ForwardModel, columns: np.ndarray) -> np.ndarray:
        """(len(columns), candidates) μ_F of the forward model at the frictions `columns` of its grid: each
        column computed once (20 ms for 1681 candidates), as the candidates' contacts never change."""
        todo = [int(k) for k in np.unique(columns) if int(k) not in self._columns]
        if todo:
            table = model.grid_table(self.candidates.footholds.contacts, np.array(todo))
            self._columns.update(zip(todo, table.T, strict=True))
        return np.stack([self._columns[int(k)] for k in columns])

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

    def fit(self, X: np.ndarray, y: np.ndarray) -> ExploreClusters:
        if getattr(self, "estimator_", None) is None:
            super().fit(X, y)
            return self
        self.cluster_mu_ = cluster_means(self, self._fit_data(X, y)[0]["features"], np.asarray(y, float))
        self.fitted_[self.k_] = (self.estimator_, self.cluster_mu_)
        return self


def cluster_means(model: ClusterModel, X: np.ndarray, y: np.ndarray) -> np.ndarray:
    labels = model.clusters(X)
    ok = (labels >= 0) & np.isfinite(y)
    return group_mean(labels[ok], y[ok], model.k_)


def make_explore_model(params: ExploreParams, footholds: Footholds) -> _Model:
    """The explorer's model (`footholds`: the candidates, whose protocol and control period the forward model's sweep
    takes)."""
    if params.model == "physics":
        return PhysicsModel()
    if params.model == "hybrid":
        return HybridModel(random_state=params.seed, alternatives=())  # refitted every probe: the corrections alone
    if params.model == "knn":
        return KnnModel()
    if params.model == "forward":
        return ExploreForward(protocol=footholds.protocol, period_s=footholds.period_s)
    if params.model == "auto":
        return ExploreAuto(protocol=footholds.protocol, period_s=footholds.period_s, random_state=params.seed)
    return ExploreClusters(k=params.cluster_k, random_state=params.seed)


class ExploreForward(ForwardModel):
    """The forward model refitted after every probe: a foothold's μ_F over the fit's friction grid is computed
    once (its contacts do not change), so a refit's first step, and each bootstrap resample's, is a look-up
    (4 ms a new foothold; at 100 labels a refit took 0.3 s without)."""

    def __init__(self, mu_range: tuple[float, float] = (0.05, 3.0), protocol: ProbeProtocol | None = None,
                 period_s: float = CONTROL_PERIOD_S) -> None:
        super().__init__(mu_range, protocol, period_s)
        self._rows: dict[bytes, np.ndarray] = {}

    def grid_rows(self, contacts: np.ndarray) -> np.ndarray:
        keys = [c.tobytes() for c in np.ascontiguousarray(contacts)]
        new = {k: i for i, k in enumerate(keys) if k not in self._rows}
        if new:
            self._rows.update(zip(new, self.grid_table(contacts[list(new.values())]), strict=True))
        if not keys:
            return np.empty((0, len(friction_grid(self.mu_range))))
        return np.stack([self._rows[k] for k in keys])


class ExploreAuto(_Model):
    """The physics model, the forward model or their mean (`BLEND`, as `hybrid`'s), whichever predicts the labels
    so far best in `folds`-fold cross-validation (`choice_`, every refit). Both fit one friction, so each fold is a
    look-up on the grid their fits start from, and the mean's out-of-fold predictions are theirs. The forward
    model reads what the DEM's contacts say of steps and edges (bench_explore's `blocks`: 0.075 against the
    physics' 0.105), the physics only the slope; where the forward model's contacts at their fixed scale misread a
    surface (smooth hills on an exact DEM, tests/test_exploration.py) the physics cross-validates better, and where
    both err, differently, their mean. Where the forward model places no ball, the physics predicts."""

    name = "auto"
    inputs = ("slope", "contacts")

    def __init__(self, mu_range: tuple[float, float] = (0.05, 3.0), protocol: ProbeProtocol | None = None,
                 period_s: float = CONTROL_PERIOD_S, folds: int = 5, random_state: int = 0) -> None:
        self.mu_range, self.protocol, self.period_s = mu_range, protocol, period_s
        self.folds, self.random_state = folds, random_state
        self._forward = ExploreForward(mu_range, protocol, period_s)  # one throughout: its look-ups stay

    def fit(self, X: np.ndarray, y: np.ndarray) -> ExploreAuto:
        b, y = self._fit_data(X, y)
        slope, contacts = b["slope"], b["contacts"]
        self.physics_ = PhysicsModel(self.mu_range).fit(slope[:, None], y)
        placed = np.isfinite(contacts[:, 0, 2])
        residuals = self._cross_validate(slope, contacts, y)
        self.cv_mae_ = {name: float(np.nanmean(np.abs(r))) if np.isfinite(r).any() else float("nan")
                        for name, r in residuals.items()}
        forward = np.isfinite(y) & placed
        # the plain minimum, the physics first on a tie: favouring the forward model unless the physics is better
        # by two standard errors kept it on smooth hills where the physics predicts the map a third better (0.050
        # against 0.036, 40 labels)
        scores = [(self.cv_mae_[k], n, k) for n, k in enumerate(("physics", "forward", BLEND))
                  if np.isfinite(self.cv_mae_[k])]
        self.choice_ = min(scores)[2] if forward.any() and scores else "physics"
        self.cv_residuals_ = residuals[self.choice_]  # the explorer's interval (analysis.intervals)
        self.forward_ = self._forward.fit(contacts[forward].reshape(forward.sum(), -1), y[forward]) \
            if self.choice_ != "physics" else None
        return self

    def _cross_validate(self, slope: np.ndarray, contacts: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
        """Each model's out-of-fold residuals (μ̂_F - μ_F) over the same folds of the labelled footholds both can
        predict (none: fewer than 3), each fold's friction from the grid its fit starts on."""
        both = np.flatnonzero(np.isfinite(y) & np.isfinite(slope) & np.isfinite(contacts[:, 0, 2]))
        if len(both) < 3:
            return {"physics": np.empty(0), "forward": np.empty(0), BLEND: np.empty(0)}
        mu = y[both]
        planar = planar_mu_f_at_angle(friction_angle_grid(self.mu_range)[None, :], slope[both, None])  # fit_friction's
        split = list(KFold(min(self.folds, len(both)), shuffle=True, random_state=self.random_state).split(both))
        physics = grid_cv_residuals(planar, mu, split)
        forward = grid_cv_residuals(self._forward.grid_rows(contacts[both]), mu, split)
        return {"physics": physics, "forward": forward, BLEND: 0.5 * (physics + forward)}  # the mean's residual

    @property
    def chosen(self) -> _Model:
        """The fitted model this refit chose (the mean: this model itself)."""
        if self.choice_ == BLEND:
            return self
        return self.forward_ if self.forward_ is not None else self.physics_

    def predict(self, X: np.ndarray) -> np.ndarray:
        b = self._predict_data(X)
        pred = self.physics_.predict(b["slope"][:, None])
        if self.forward_ is not None:
            forward = self.forward_.predict(b["contacts"].reshape(len(pred), -1))
            pred = forward_physics_mean(forward, pred) if self.choice_ == BLEND else \
                np.where(np.isfinite(forward), forward, pred)
        return pred


def forward_physics_mean(forward: np.ndarray, physics: np.ndarray) -> np.ndarray:
    """`auto`'s mean of the forward model's and the physics model's μ_F (the physics alone where the forward model
    placed no ball)."""
    return 0.5 * (np.where(np.isfinite(forward), forward, physics) + physics)


def bootstrap_predictions(state: ExploreState) -> np.ndarray:
    """(B, n candidates) μ_F predictions of the model refitted on bootstrap resamples of the labels. The
    physics and the forward model have one parameter: their B fits are one matrix product over a grid of
    frictions (the forward model's μ_F of every candidate on that grid computed once)."""
    c, p = state.candidates, state.params
    idx = np.array([i for i, m in zip(state.probed, state.mu, strict=True) if np.isfinite(m)], dtype=int)
    y = np.array([m for m in state.mu if np.isfinite(m)])
    counts = state.rng.multinomial(len(idx), np.full(len(idx), 1 / len(idx)), size=p.bootstrap)
    model = state.model.chosen if isinstance(state.model, ExploreAuto) else state.model  # the refit's choice
    if isinstance(model, ExploreAuto):  # the mean: both resampled alike, as its refit fits both on the labels
        physics = _physics_bootstrap(state, model.physics_, idx, y, counts)
        forward = _forward_bootstrap(state, model.forward_, idx, y, counts)  # type: ignore[arg-type]  # fitted
        return forward_physics_mean(forward, physics)
    if isinstance(model, PhysicsModel):
        return _physics_bootstrap(state, model, idx, y, counts)
    if isinstance(model, ForwardModel):
        return _forward_bootstrap(state, model, idx, y, counts)
    if isinstance(model, ExploreClusters):  # the clusters stay; their means are resampled
        labels = model.clusters(c.footholds.X)
        X = c.footholds.X[idx]
        means = np.stack([cluster_means(model, np.repeat(X, n, axis=0), np.repeat(y, n)) for n in counts])
        return np.where(labels >= 0, means[:, np.maximum(labels, 0)], np.nan)
    out = np.full((min(p.bootstrap, 8), len(c)), np.nan)  # a refit each: a few suffice for a spread
    for b in range(len(out)):
        take = np.repeat(np.arange(len(idx)), counts[b])
        fit = c.footholds.take(idx[take])
        fit.mu = y[take]
        try:
            fitted = fit_on(clone(model), Footholds.concat([fit, c.map_cells()]))
        except ValueError:
            continue
        out[b] = predict_on(fitted, c.footholds)
    return out


def _physics_bootstrap(state: ExploreState, model: PhysicsModel, idx: np.ndarray, y: np.ndarray,
                       counts: np.ndarray) -> np.ndarray:
    slope = state.candidates.footholds.slope
    counts = counts * np.isfinite(slope[idx])  # as the fit: a foothold without a slope does not count
    frictions = friction_bootstrap(np.nan_to_num(slope[idx]), y, counts, model.mu_range)
    return planar_mu_f(frictions[:, None], slope[None, :])


def _forward_bootstrap(state: ExploreState, model: ForwardModel, idx: np.ndarray, y: np.ndarray,
                       counts: np.ndarray) -> np.ndarray:
    """As the fit's first step: each resample's grid friction of least error."""
    contacts = state.candidates.footholds.contacts
    counts = counts * np.isfinite(contacts[idx, 0, 2])  # as the fit: no contacts, no count
    errors = np.nan_to_num(np.abs(model.grid_rows(contacts[idx]) - y[:, None]), nan=0.0)
    loss = counts @ errors / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    return state.forward_columns(model, np.argmin(loss, axis=1))


def friction_bootstrap(alpha: np.ndarray, mu: np.ndarray, counts: np.ndarray,
                       mu_range: tuple[float, float] = (0.05, 3.0)) -> np.ndarray:
    """Least-absolute-error friction of each resample (`counts`: (B, n) multiplicities), on the 1e-3 grid
    in atan μ that :func:`analysis.predictors.fit_friction` starts from."""
    grid = friction_angle_grid(mu_range)
    loss = planar_residuals(grid, alpha, mu) @ counts.T.astype(float)  # (G, B)
    return np.tan(grid[np.argmin(loss, axis=0)])
