"""Footholds: where, their patch features, labels, contact slopes and contacts (`Footholds`), read from probe logs
and their DEMs (`log_footholds`), with the virtual rig's ground truth where there is one (`Truth`), and split into
the footholds a model learns from and those it predicts (`make_split`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from analysis.dem import Dem, DemParams, dem_from_log, foot_surface, ground_truth, terrain_dem
from analysis.features import FeatureParams, foothold_features
from analysis.forward import (
    CONTACT_SCALES,
    MAX_CONTACTS,
    SIM_CONTACT_TOLERANCE_M,
    foothold_contacts,
    no_contacts,
    scaled_contacts,
)
from analysis.labels import label_log, log_control_period_s, log_protocol
from analysis.prediction import PredictParams
from contract.probemaths import CONTROL_PERIOD_S, LABELLED, ProbeProtocol
from contract.terrain import Terrain, collision_terrain
from logformat.reader import Log

# The columns a predictor's X is made of (`Footholds.matrix`), by name, and how many each takes: the patch
# features all that remain, one α, one true α, one friction, MAX_CONTACTS normals (x, y, z) of each contact set.
COLUMNS: dict[str, int | None] = {"features": None, "slope": 1, "true_slope": 1, "friction": 1,
                                  "contacts": 3 * MAX_CONTACTS, "true_contacts": 3 * MAX_CONTACTS}


def split_columns(X: np.ndarray, inputs: Sequence[str]) -> dict[str, np.ndarray]:
    """The blocks `inputs` of a predictor's X, by name: features (n, F), a column (n,), contacts (n, K, 3). The
    named blocks are X's last columns, in the order of `inputs`; the features are all the columns before them (a
    model that takes no features ignores those), so that any array of enough columns is some model's X."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (footholds x columns), got shape {X.shape}")
    unknown = [b for b in inputs if b not in COLUMNS]
    if unknown or "features" in inputs[1:]:
        raise ValueError(f"columns {list(inputs)}: a foothold has {', '.join(COLUMNS)}, the features first")
    fixed = sum(COLUMNS[b] or 0 for b in inputs)
    free = X.shape[1] - fixed
    if free < ("features" in inputs):  # sklearn's words for a too narrow X, which its checks look for
        raise ValueError(f"X has {X.shape[1]} feature(s) (n_features = {X.shape[1]}); {', '.join(inputs)} take "
                         f"{fixed}" + (" and a feature at least" if "features" in inputs else ""))
    out: dict[str, np.ndarray] = {"features": np.ascontiguousarray(X[:, :free])} if "features" in inputs else {}
    at = free
    for b in inputs:
        width = COLUMNS[b]
        if width is None:
            continue
        block = np.ascontiguousarray(X[:, at:at + width])
        at += width
        out[b] = block[:, 0] if width == 1 else block.reshape(len(X), width // 3, 3)
    return out


def join_columns(blocks: Mapping[str, np.ndarray], inputs: Sequence[str]) -> np.ndarray:
    """X of the blocks `inputs`, in that order (split_columns' inverse)."""
    n = len(next(iter(blocks.values())))
    parts = []
    for b in inputs:
        block = np.asarray(blocks[b], dtype=float)
        width = COLUMNS[b] or (block.shape[1] if block.ndim == 2 else 0)  # no footholds: the widths still hold
        parts.append(block.reshape(n, width))
    return np.column_stack(parts) if parts else np.empty((n, 0))


def complete_rows(features: np.ndarray) -> np.ndarray:
    """The rows (footholds) whose patch features are all known: no hole in the patch."""
    return np.isfinite(features).all(axis=1) if features.size else np.zeros(len(features), dtype=bool)


def _not_given() -> np.ndarray:
    return np.empty(0)


@dataclass
class Footholds:
    """Footholds of one or more logs: where, their patch features, their labels and their contact slopes."""

    xy: np.ndarray  # (n, 2)
    X: np.ndarray  # (n, F) features, NaN rows = the patch has holes
    mu: np.ndarray  # (n,) μ_F, NaN = not labelled (aborted, incomplete, or hidden because it is tested)
    source: list[str] = field(default_factory=list)  # log of each foothold
    ids: list[str] = field(default_factory=list)
    # not given: unknown (NaN; contacts: none), filled in by __post_init__ to the footholds' count
    slope: np.ndarray = field(default_factory=_not_given)  # (n,) α from the DEM's foot surface, radians
    true_slope: np.ndarray = field(default_factory=_not_given)  # (n,) α from the ground truth (virtual rig)
    friction: np.ndarray = field(default_factory=_not_given)  # (n,) the simulator's friction (virtual rig)
    # (n, K, 3) contact normals where the ball rests (analysis.forward.foothold_contacts), NaN-padded: on the
    # DEM, and on the simulator's own contact surface (virtual rig)
    contacts: np.ndarray = field(default_factory=_not_given)
    true_contacts: np.ndarray = field(default_factory=_not_given)
    # how the labels were probed (the forward model's sweep); None for footholds pooled from logs whose
    # protocols differ, which only the forward models refuse
    protocol: ProbeProtocol | None = field(default_factory=ProbeProtocol)
    period_s: float = CONTROL_PERIOD_S  # the prober's control tick: the forward model's sweep steps by it
    # (n, S, K, 3): the contacts on the DEM at each scale of analysis.forward.CONTACT_SCALES, which the forward
    # model's is chosen from (analysis.predictors.choose_contact_scale); S = 0: not computed
    scaled_contacts: np.ndarray = field(default_factory=_not_given)

    def __post_init__(self) -> None:
        n = len(self.X)
        for name in ("slope", "true_slope", "friction"):
            if getattr(self, name) is None or not np.size(getattr(self, name)):
                setattr(self, name, np.full(n, np.nan))
        for name in ("contacts", "true_contacts"):
            if getattr(self, name) is None or not np.size(getattr(self, name)):
                setattr(self, name, no_contacts(n))
        if self.scaled_contacts is None or self.scaled_contacts.ndim != 4:
            self.scaled_contacts = np.full((n, 0, MAX_CONTACTS, 3), np.nan)
        if not self.source:
            self.source = [""] * n
        if not self.ids:
            self.ids = [str(i) for i in range(n)]

    def matrix(self, inputs: Sequence[str]) -> np.ndarray:
        """The columns `inputs` (`COLUMNS`' names) of these footholds: a predictor's X."""
        blocks = {"features": self.X, "slope": self.slope, "true_slope": self.true_slope, "friction": self.friction,
                  "contacts": self.contacts, "true_contacts": self.true_contacts}
        return join_columns(blocks, inputs)

    def __len__(self) -> int:
        return len(self.X)

    @property
    def complete(self) -> np.ndarray:
        return complete_rows(self.X)

    @property
    def labelled(self) -> np.ndarray:
        return np.isfinite(self.mu)

    def take(self, index: np.ndarray) -> Footholds:
        index = np.flatnonzero(index) if np.asarray(index).dtype == bool else np.asarray(index, dtype=int)
        return Footholds(self.xy[index], self.X[index], self.mu[index], [self.source[i] for i in index],
                         [self.ids[i] for i in index], self.slope[index], self.true_slope[index],
                         self.friction[index], self.contacts[index], self.true_contacts[index], self.protocol,
                         self.period_s, self.scaled_contacts[index])

    def unlabelled(self) -> Footholds:
        """The same footholds with their labels hidden (how a tested foothold joins a fit)."""
        return replace(self, mu=np.full(len(self), np.nan))

    @classmethod
    def concat(cls, parts: Sequence[Footholds]) -> Footholds:
        parts = [p for p in parts if len(p)] or list(parts[:1])
        protocols = {p.protocol.model_dump_json() if p.protocol else None for p in parts}
        return cls(np.concatenate([p.xy for p in parts]), np.concatenate([p.X for p in parts]),
                   np.concatenate([p.mu for p in parts]), [s for p in parts for s in p.source],
                   [i for p in parts for i in p.ids], np.concatenate([p.slope for p in parts]),
                   np.concatenate([p.true_slope for p in parts]), np.concatenate([p.friction for p in parts]),
                   np.concatenate([p.contacts for p in parts]), np.concatenate([p.true_contacts for p in parts]),
                   parts[0].protocol if len(protocols) == 1 else None,
                   parts[0].period_s if len({p.period_s for p in parts}) == 1 else float("nan"),
                   _pooled_scales([p.scaled_contacts for p in parts]))


def _pooled_scales(parts: Sequence[np.ndarray]) -> np.ndarray:
    """The footholds' contacts at every scale, pooled; none where a part has none (a log from elsewhere)."""
    if len({p.shape[1] for p in parts}) == 1:
        return np.concatenate(parts)
    return np.full((sum(len(p) for p in parts), 0, MAX_CONTACTS, 3), np.nan)


# -- the contact slope --------------------------------------------------------------------------------
def slope_map(surface: Dem, step_m: float = 0.004) -> np.ndarray:
    """α (radians) of every cell's foothold, on the corners the feature maps use
    (`analysis.features.feature_maps`: value [i, j] = the foothold centred before cell (i, j)).

    Central differences over ±`step_m` of the foot surface, then the mean of the 2 x 2 cells around the
    corner. NaN where the surface is unknown."""
    h = surface.heights
    s = max(1, int(round(step_m / surface.cell_size)))
    gx = np.full(h.shape, np.nan)
    gy = np.full(h.shape, np.nan)
    gx[:, s:-s] = (h[:, 2 * s:] - h[:, :-2 * s]) / (2 * s * surface.cell_size)
    gy[s:-s] = (h[2 * s:] - h[:-2 * s]) / (2 * s * surface.cell_size)
    alpha = np.arctan(np.hypot(gx, gy))
    corners = np.full(h.shape, np.nan)  # slices, not a running-sum filter, so a NaN stays local
    corners[1:, 1:] = 0.25 * (alpha[1:, 1:] + alpha[:-1, 1:] + alpha[1:, :-1] + alpha[:-1, :-1])
    return corners


def contact_slope(surface: Dem, xy: np.ndarray, step_m: float = 0.004) -> np.ndarray:
    """α at footholds (x, y): :func:`slope_map` read at the corner each foothold's patch is centred on."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float)).reshape(-1, 2)
    alpha = slope_map(surface, step_m)
    i, j = surface.corner_index(xy[:, 0], xy[:, 1])
    inside = (i >= 0) & (i < alpha.shape[0]) & (j >= 0) & (j < alpha.shape[1])
    out = np.full(len(xy), np.nan)
    out[inside] = alpha[i[inside], j[inside]]
    return out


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
        protocol, period_s = log_protocol(log), log_control_period_s(log)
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
                          protocol, period_s,
                          scaled_contacts(dem, xy, CONTACT_SCALES, params.foot_radius_m, params.settle_friction)
                          if params.contact_scale == "cv" else _not_given())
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
