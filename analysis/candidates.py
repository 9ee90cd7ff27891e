"""Where the explorer may probe: its parameters (`ExploreParams`), the candidate footholds on a lattice within the
leg's reach, described by their patch features, contact slopes and contacts on the DEM, and the held-out points
its learning curve is scored on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from analysis.choices import EXPLORE_MODEL
from analysis.dem import Dem, foot_surface
from analysis.features import FeatureParams, FeatureSet, foothold_features
from analysis.footholds import Footholds, Truth, contact_slope
from analysis.forward import SIM_CONTACT_TOLERANCE_M, foothold_contacts, no_contacts
from contract.leg import FOOT_RADIUS
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol, foothold_grid


class ExploreParams(BaseModel):
    """Everything an exploration depends on but the rig."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    budget: int = Field(50, ge=1, le=10_000, description="probes at most")
    strategy: Literal["grid", "random", "coverage", "uncertainty", "spread"] = "spread"
    model: Literal["physics", "hybrid", "knn", "cluster", "forward", "auto"] = Field(
        EXPLORE_MODEL, description="the predictor refitted after each probe (analysis.predictors)")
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
             protocol: ProbeProtocol | None = None, period_s: float = CONTROL_PERIOD_S) -> tuple[Footholds, np.ndarray]:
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
    contacts = foothold_contacts(dem, xy, params.foot_radius_m) if params.model in ("forward", "auto") \
        else no_contacts(len(xy))
    fh = Footholds(xy, X, np.full(len(xy), np.nan), ["explore"] * len(xy), list(ids), slope, true_slope, friction,
                   contacts, true_contacts, protocol or ProbeProtocol(), period_s)
    return fh, _sample(foot, xy)


def candidate_set(dem: Dem, params: ExploreParams, truth: Truth | None = None,
                  feature_params: FeatureParams | None = None, protocol: ProbeProtocol | None = None,
                  period_s: float = CONTROL_PERIOD_S) -> Candidates:
    """The lattice and the grid's points whose foot patch is complete in the DEM (see `describe`)."""
    cells = lattice(params.reach_m, params.spacing_m)
    n = params.grid_size()
    grid_ids, *grid_xy = zip(*foothold_grid(n, n, params.reach_m), strict=True)
    grid = np.column_stack(grid_xy)
    ids = [f"c{i:04d}" for i in range(len(cells))] + list(grid_ids)
    fh, z = describe(dem, np.concatenate([cells, grid]), params, truth, feature_params, ids, protocol, period_s)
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
