"""Digital elevation maps from logged depth frames (paper §III.A: a 1 mm DEM of the probed terrain).

The pipeline is a chain of small filters sharing one parameter object, :class:`DemParams`:

1. ``temporal_fuse``  frames taken from the same pose: per pixel, the mean of the middle half of its
   depths over the frames (robust like a median; unlike the median of mm-rounded, disparity-quantised
   depths it does not stick to the quantisation steps). Fusing per pixel before back-projecting matters:
   a noisy depth also moves its point sideways, so a cell at the edge of a pixel's footprint would only
   collect that pixel's deeper samples (a bias on cells with few points; the README has the measurements);
2. ``back_project``   the fused image -> points in the world frame (`contract.pinhole`), cropped to the extent;
3. ``drop_outliers``  open3d's statistical outlier removal (flying pixels, specks);
4. ``fuse``           points into 1 mm cells, again the interquartile mean per cell (poses differ between
   groups of frames); cells with fewer than ``min_points`` are holes;
5. ``remove_spikes``  cells further than ``spike_m`` from the median of their 5x5 neighbourhood -> holes;
6. ``fill_small_holes`` holes narrower than ``max_fill_width_m`` are interpolated from their rim (the
   pixels are ~1.3 mm apart at 0.75 m, so a 1 mm grid has single-cell gaps everywhere); larger holes
   (occlusion behind steps, no return) stay NaN, so no foothold is ever described by invented terrain.

``foot_surface`` (used by the prediction, not by the DEM itself) turns the DEM into the surface the 4 cm
ball foot meets.

Heights are world z. Rows run along +y and columns along +x, as in the terrain and feature conventions;
cell ``[i, j]`` is centred at ``(x0 + j * cell, y0 + i * cell)``.
"""

from __future__ import annotations

import io
import json
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy import ndimage

from contract import pinhole
from contract.errors import LogError
from contract.leg import FOOT_RADIUS
from contract.output import save_figure
from contract.terrain import Terrain
from logformat.reader import DepthFrame, Log, cached_per_file

MAX_DEM_CELLS = 25_000_000  # 5 m x 5 m at 1 mm: ~1.6 GiB while the filters run


class DemParams(BaseModel):
    """Every setting of the DEM pipeline."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    cell_size_m: float = Field(1e-3, gt=0, le=0.05)
    extent_m: tuple[float, float, float, float] = Field(
        (-0.15, 0.15, -0.15, 0.15), description="x_min, x_max, y_min, y_max of the DEM, world frame")
    min_range_m: float = Field(0.3, ge=0, description="closer returns are dropped (Kinect: 0.4-0.5 m)")
    max_range_m: float = Field(3.0, gt=0)
    outlier_neighbours: int = Field(16, ge=0, description="statistical outlier removal; 0 turns it off")
    outlier_std_ratio: float = Field(3.0, gt=0)
    fusion: Literal["interquartile_mean", "median"] = Field(
        "interquartile_mean", description="how a cell's points become its height")
    min_points: int = Field(1, ge=1, description="points a cell needs to have a height")
    spike_m: float = Field(0.008, gt=0, description="deviation from the 5x5 median that makes a spike")
    max_fill_width_m: float = Field(0.004, ge=0, description="holes narrower than this are interpolated")
    max_frames: int = Field(0, ge=0, description="use at most this many frames (0: all)")

    @model_validator(mode="after")
    def _check(self) -> DemParams:
        x0, x1, y0, y1 = self.extent_m
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"extent_m must be (x_min, x_max, y_min, y_max) with max > min, got {self.extent_m}")
        if self.max_range_m <= self.min_range_m:
            raise ValueError("max_range_m must exceed min_range_m")
        cells = (x1 - x0) / self.cell_size_m * (y1 - y0) / self.cell_size_m
        if cells > MAX_DEM_CELLS:  # checked before anything is allocated: the filters hold ~8 such grids
            raise ValueError(f"a DEM of {x1 - x0:g} m x {y1 - y0:g} m in {self.cell_size_m * 1e3:g} mm cells has "
                             f"{cells:.3g} cells (~{cells * 64 / 2**30:.3g} GiB to build); at most "
                             f"{MAX_DEM_CELLS:.3g}: use larger cells or a smaller extent")
        return self

    def grid(self) -> tuple[float, float, int, int]:
        """x0, y0 (first cell centre) and nx, ny."""
        x0, x1, y0, y1 = self.extent_m
        c = self.cell_size_m
        return x0, y0, int(round((x1 - x0) / c)) + 1, int(round((y1 - y0) / c)) + 1


@dataclass
class Dem:
    heights: np.ndarray  # (ny, nx) world z, m; NaN = unknown
    cell_size: float
    origin: tuple[float, float]  # world x, y of cell [0, 0]'s centre
    counts: np.ndarray | None = None  # points fused per cell (before filling)
    filled: np.ndarray | None = None  # cells interpolated by fill_small_holes
    info: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        ny, nx = self.heights.shape
        return ny, nx

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.heights.shape
        return self.origin[0] + np.arange(nx) * self.cell_size, self.origin[1] + np.arange(ny) * self.cell_size

    def corner_index(self, x: float | np.ndarray, y: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (i, j) whose feature-map patch dem[i-20:i+20, j-20:j+20] is centred nearest to (x, y)."""
        j = np.round((np.asarray(x) - self.origin[0]) / self.cell_size + 0.5).astype(int)
        i = np.round((np.asarray(y) - self.origin[1]) / self.cell_size + 0.5).astype(int)
        return i, j

    def patches(self, xy: np.ndarray, cells: int = 40) -> np.ndarray:
        """(N, cells, cells) height patches centred at the footholds (x, y); NaN where outside the DEM."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        i, j = self.corner_index(xy[:, 0], xy[:, 1])
        h = cells // 2
        padded = np.pad(self.heights, h, constant_values=np.nan)
        return np.stack([padded[a:a + cells, b:b + cells] for a, b in zip(i, j, strict=True)]) if len(xy) else \
            np.empty((0, cells, cells))

    def save(self, path: str | Path, inputs: Sequence[str | Path] = (), force: bool = False) -> Path:
        """Written whole or not at all; `out` becomes out.npz (the path returned)."""
        from contract.output import atomic_output, npz_path

        path = npz_path(path)
        extra = {k: v for k, v in (("counts", self.counts), ("filled", self.filled)) if v is not None}
        with atomic_output(path, inputs, force) as tmp, open(tmp, "wb") as f:
            # numpy's stub types **kwds like its allow_pickle argument
            np.savez_compressed(f, heights=self.heights.astype(np.float32), cell_size=self.cell_size,
                                origin=np.asarray(self.origin), frame="world", info=json.dumps(self.info),
                                **extra)  # type: ignore[arg-type]  # numpy stubs: see above
        return path

    @classmethod
    def load(cls, path: str | Path) -> Dem:
        from contract.npz import NpzError, grid, read_npz, scalar

        try:
            d = read_npz(path, ("heights", "cell_size", "origin"), "DEM")
            heights, cell = grid(d, "heights", path), scalar(d, "cell_size", path)
            if np.isinf(heights).any():  # NaN marks a cell without data; an infinite height is no height
                raise NpzError(f"{path}: heights has {int(np.isinf(heights).sum())} infinite cells (NaN marks "
                               "cells without data)")
            origin = np.asarray(d["origin"], dtype=float).ravel()
            if origin.shape != (2,) or not np.isfinite(origin).all() or cell <= 0:
                raise NpzError(f"{path}: origin must be 2 finite numbers and cell_size > 0")
            info = json.loads(str(d["info"])) if "info" in d else {}
        except (NpzError, json.JSONDecodeError) as exc:
            raise LogError(str(exc)) from None
        return cls(heights, cell, (float(origin[0]), float(origin[1])), d.get("counts"), d.get("filled"), info)


# -- the filters ------------------------------------------------------------------------------------
def temporal_fuse(frames: Iterable[DepthFrame], max_frames: int = 0) -> list[tuple[DepthFrame, int]]:
    """One fused frame per camera pose (and intrinsics), with the number of frames behind it."""
    groups: dict[bytes, list[DepthFrame]] = {}
    for n, frame in enumerate(frames):
        if max_frames and n >= max_frames:
            break
        key = np.round(np.concatenate([frame.K.ravel(), frame.T_world_camera.ravel()]), 6).tobytes()
        groups.setdefault(key + str(frame.depth_m.shape).encode(), []).append(frame)
    out = []
    for members in groups.values():
        stack = np.stack([f.depth_m for f in members]).astype(np.float64)
        first = members[0]
        fused = interquartile_mean(stack, axis=0).astype(np.float32)
        out.append((DepthFrame(first.t_ns, fused, first.K, first.T_world_camera, first.frame_id), len(members)))
    return out


def interquartile_mean(a: np.ndarray, axis: int = 0) -> np.ndarray:
    """Mean of the middle half of the finite values along `axis` (all of them for fewer than 4); NaN if none."""
    a = np.moveaxis(np.sort(a, axis=axis), axis, 0)  # NaN sorts last
    n = np.isfinite(a).sum(axis=0)
    cs = np.concatenate([np.zeros((1, *a.shape[1:])), np.cumsum(np.nan_to_num(a), axis=0)])
    lo, hi = n // 4, n - n // 4
    total = np.take_along_axis(cs, hi[None], 0)[0] - np.take_along_axis(cs, lo[None], 0)[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(hi - lo, 1), np.nan)


def back_project(frame: DepthFrame, params: DemParams) -> np.ndarray:
    """(N, 3) world points of one depth frame within the camera's range, inside the DEM extent (the pinhole
    model the rig's own targeting uses: `contract.pinhole`)."""
    depth = frame.depth_m.astype(np.float32)  # the sensor's precision: float32, as the frames are stored
    ok = np.isfinite(depth) & (depth >= params.min_range_m) & (depth <= params.max_range_m) & (depth > 0)
    points = pinhole.back_project(depth, frame.K, frame.T_world_camera)[ok]
    x0, x1, y0, y1 = params.extent_m
    half = 0.5 * params.cell_size_m
    inside = (points[:, 0] >= x0 - half) & (points[:, 0] <= x1 + half) & (points[:, 1] >= y0 - half) & \
        (points[:, 1] <= y1 + half)
    return points[inside]


def drop_outliers(points: np.ndarray, params: DemParams) -> np.ndarray:
    if params.outlier_neighbours == 0 or len(points) <= params.outlier_neighbours:
        return points
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, keep = cloud.remove_statistical_outlier(params.outlier_neighbours, params.outlier_std_ratio)
    return points[np.asarray(keep, dtype=np.int64)]


def fuse(points: np.ndarray, params: DemParams) -> tuple[np.ndarray, np.ndarray]:
    """Height per cell (``params.fusion``: the interquartile mean by default, or the median) and point count."""
    x0, y0, nx, ny = params.grid()
    c = params.cell_size_m
    j = np.round((points[:, 0] - x0) / c).astype(np.int64)
    i = np.round((points[:, 1] - y0) / c).astype(np.int64)
    inside = (i >= 0) & (i < ny) & (j >= 0) & (j < nx) & np.isfinite(points[:, 2])
    cell, z = i[inside] * nx + j[inside], points[inside, 2]
    order = np.lexsort((z, cell))
    cell, z = cell[order], z[order]
    cells, start, count = np.unique(cell, return_index=True, return_counts=True)
    if params.fusion == "median":
        fused = 0.5 * (z[start + (count - 1) // 2] + z[start + count // 2])
    else:  # the mean of the middle half of each cell's sorted heights
        cs = np.concatenate([[0.0], np.cumsum(z)])
        lo, hi = start + count // 4, start + count - count // 4
        fused = (cs[hi] - cs[lo]) / (hi - lo)
    heights = np.full(nx * ny, np.nan)
    counts = np.zeros(nx * ny, dtype=np.int32)
    heights[cells], counts[cells] = fused, count
    heights[counts < params.min_points] = np.nan
    return heights.reshape(ny, nx), counts.reshape(ny, nx)


def remove_spikes(heights: np.ndarray, params: DemParams) -> np.ndarray:
    local = _nanmedian5(heights)
    out = heights.copy()
    out[np.abs(heights - local) > params.spike_m] = np.nan
    return out


def fill_small_holes(heights: np.ndarray, params: DemParams) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate holes narrower than ``max_fill_width_m``; returns the heights and the filled mask.

    A hole is "large" where a disc of that width fits inside it (morphological opening); the rest is
    filled by repeated normalised 3x3 averaging from the rim, which is linear interpolation across the
    1-2 cell gaps the pixel pitch leaves."""
    holes = np.isnan(heights)
    r = int(round(0.5 * params.max_fill_width_m / params.cell_size_m))
    if r == 0 or not holes.any():
        return heights, np.zeros_like(holes)
    disc = np.hypot(*np.mgrid[-r:r + 1, -r:r + 1]) <= r
    large = ndimage.binary_opening(holes, structure=disc, border_value=0)
    todo = holes & ~large
    out = heights.copy()
    kernel = np.ones((3, 3))
    for _ in range(2 * r + 2):
        pending = todo & np.isnan(out)
        if not pending.any():
            break
        valid = np.isfinite(out)
        total = ndimage.convolve(np.where(valid, out, 0.0), kernel, mode="constant")
        n = ndimage.convolve(valid.astype(float), kernel, mode="constant")
        ready = pending & (n > 0)
        out[ready] = total[ready] / n[ready]
    return out, todo & np.isfinite(out)


def foot_surface(dem: Dem, radius_m: float = FOOT_RADIUS) -> Dem:
    """The terrain as the ball foot meets it: per cell, the height of the ball's lowest point when it rests
    on the terrain with its centre above the cell (a grey dilation by the ball's cap).

    A ball descending into a valley touches both flanks and holds; on a crest or a slope it touches a
    single point whose normal is the slope of this surface, not of the terrain under the centre (the
    README's prediction section has the measured difference on the `natural` terrain).

    Holes do not hold the ball up: the camera looks down, so what it misses inside the DEM lies in the
    shadow of higher terrain it did see, which is in the footprint too. (Marking every cell within a
    radius of a hole unknown lost many `natural` footholds, near the camera's blind corners.) A cell
    is unknown where its own height is, and where its footprint leaves the DEM."""
    r = int(round(radius_m / dem.cell_size))
    if r < 1:
        return dem
    u = np.arange(-r, r + 1) * dem.cell_size
    d2 = u[:, None] ** 2 + u[None, :] ** 2
    disc = d2 <= radius_m ** 2
    cap = np.where(disc, np.sqrt(np.maximum(radius_m ** 2 - d2, 0.0)) - radius_m, 0.0)
    holes = ~np.isfinite(dem.heights)
    lifted = ndimage.grey_dilation(np.where(holes, -np.inf, dem.heights), footprint=disc, structure=cap,
                                   mode="constant", cval=-np.inf)
    lifted[holes] = np.nan  # every other cell lies in its own footprint, so it is finite
    lifted[:r], lifted[-r:], lifted[:, :r], lifted[:, -r:] = np.nan, np.nan, np.nan, np.nan
    return Dem(lifted, dem.cell_size, dem.origin, dem.counts, dem.filled, dem.info | {"foot_radius_m": radius_m})


def _nanmedian5(a: np.ndarray) -> np.ndarray:
    from numpy.lib.stride_tricks import sliding_window_view

    padded = np.pad(a, 2, mode="edge")
    out = np.empty_like(a)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows give NaN, as they should
        for r0 in range(0, a.shape[0], 256):  # row blocks bound the (rows, W, 25) temporary
            win = sliding_window_view(padded[r0:r0 + 256 + 4], (5, 5)).reshape(-1, a.shape[1], 25)
            out[r0:r0 + 256] = np.nanmedian(win, axis=-1)
    return out


# -- the pipeline -----------------------------------------------------------------------------------
def dem_from_frames(frames: Iterable[DepthFrame], params: DemParams | None = None) -> Dem:
    params = params or DemParams()
    fused = temporal_fuse(frames, params.max_frames)
    if not fused:
        raise LogError("no depth frames to build a DEM from: was the session scanned (--scan-frames > 0)?")
    clouds = [back_project(frame, params) for frame, _ in fused]
    n_raw = sum(len(c) for c in clouds)
    points = np.concatenate([drop_outliers(c, params) for c in clouds])
    heights, counts = fuse(points, params)
    measured = np.isfinite(heights)
    heights = remove_spikes(heights, params)
    spikes = int(np.sum(measured & np.isnan(heights)))
    heights, filled = fill_small_holes(heights, params)
    x0, y0, _, _ = params.grid()
    info = {"frames": sum(n for _, n in fused), "poses": len(fused), "points": int(n_raw),
            "outliers_removed": int(n_raw - len(points)), "spikes_removed": spikes,
            "measured_fraction": round(float(measured.mean()), 4), "filled_cells": int(filled.sum()),
            "hole_fraction": round(float(np.isnan(heights).mean()), 4), "params": params.model_dump(mode="json")}
    return Dem(heights, params.cell_size_m, (x0, y0), counts, filled, info)


def dem_from_log(path: str | Path, params: DemParams | None = None) -> Dem:
    """The DEM of a log's depth frames (`info["log"]`: the log's resolved path)."""
    return _dem_from_log(path, params or DemParams())


@cached_per_file(maxsize=2)
def _dem_from_log(path: str, params: DemParams) -> Dem:
    with Log.open(path) as log:
        dem = dem_from_frames(log.depth_frames(), params)
    dem.info["log"] = path
    return dem


# -- error against the ground truth (virtual rig) ---------------------------------------------------
GROUND_TRUTH_ATTACHMENT = "terrain_ground_truth.npz"


def terrain_dem(terrain: Terrain) -> Dem:
    """A simulated terrain as a DEM (its heights on its grid, centred on the world origin)."""
    hx, hy = terrain.half_extent
    return Dem(terrain.heights, terrain.cell_size, (-hx, -hy))


def ground_truth(log: Log) -> Terrain | None:
    """The simulated terrain the virtual rig attached to its log, or None (a real rig)."""
    if GROUND_TRUTH_ATTACHMENT not in log.attachment_names():
        return None
    with np.load(io.BytesIO(log.attachment(GROUND_TRUTH_ATTACHMENT))) as d:
        return Terrain(str(d["name"]), np.asarray(d["heights"], dtype=np.float64), float(d["cell_size"]))


def dem_error(dem: Dem, truth: Terrain, probed_xy: np.ndarray | None = None, foot_radius: float = FOOT_RADIUS,
              icp_max_distance_m: float = 0.005) -> dict:
    """RMSE of the DEM against the ground truth after aligning the two with point-to-plane ICP (open3d),
    as the paper aligned its reconstruction with the production model; and the DEM's coverage of the
    probed area (every cell within a foot radius of the probe targets' bounding box)."""
    import open3d as o3d

    X, Y = np.meshgrid(*dem.axes())
    valid = np.isfinite(dem.heights)
    hx, hy = truth.half_extent
    inside = (np.abs(X) <= hx - 2 * truth.cell_size) & (np.abs(Y) <= hy - 2 * truth.cell_size)
    src = np.stack([X[valid & inside], Y[valid & inside], dem.heights[valid & inside]], axis=-1)
    if len(src) < 100:
        raise LogError("the DEM and the ground truth hardly overlap: check the DEM extent")
    tx, ty = truth.axes()
    TX, TY = np.meshgrid(tx, ty)
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
        np.stack([TX.ravel(), TY.ravel(), truth.heights.ravel()], axis=-1)))
    target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * truth.cell_size, max_nn=30))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    reg = o3d.pipelines.registration.registration_icp(
        source, target, icp_max_distance_m, np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane())
    # open3d's ICP sums in parallel: its last bits follow the thread count (a Dask worker runs one thread), so
    # the transform is rounded to 1e-9 (nm, nrad) and a campaign's DEM report equals the one of the log alone
    T = np.asarray(reg.transformation).round(9)
    # A shift beyond the correspondence distance is no alignment: a patch too small or too flat leaves ICP's
    # point-to-plane system unconstrained in the plane (seen: 28 km on a 3 cm square). Compare unaligned then.
    unconstrained = not np.isfinite(T).all() or float(np.linalg.norm(T[:3, 3])) > icp_max_distance_m
    if unconstrained:
        T = np.eye(4)
    aligned = src @ T[:3, :3].T + T[:3, 3]
    residual = aligned[:, 2] - truth.height_at(aligned[:, 0], aligned[:, 1])
    raw = src[:, 2] - truth.height_at(src[:, 0], src[:, 1])
    out = {"rmse_m": _rms(residual), "rmse_unaligned_m": _rms(raw),
           "p95_abs_error_m": float(np.nanpercentile(np.abs(residual), 95)),
           "icp": {"fitness": float(reg.fitness), "translation_mm": (T[:3, 3] * 1e3).round(3).tolist(),
                   "aligned": not unconstrained,
                   "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1))))},
           "coverage": float(np.mean(valid[inside])), "cells_compared": len(src)}
    if probed_xy is not None and len(probed_xy):
        lo, hi = np.min(probed_xy, axis=0) - foot_radius, np.max(probed_xy, axis=0) + foot_radius
        area = (lo[0] <= X) & (hi[0] >= X) & (lo[1] <= Y) & (hi[1] >= Y)
        measured = dem.counts > 0 if dem.counts is not None else valid
        in_area = np.isin(np.flatnonzero((valid & inside).ravel()), np.flatnonzero(area.ravel()))
        out |= {"coverage_probed": float(np.mean(valid[area])), "measured_probed": float(np.mean(measured[area])),
                "rmse_probed_m": _rms(residual[in_area])}
    return out


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.square(r))))


def probe_targets(log: Log) -> np.ndarray:
    """(n, 2) x, y of every probed foothold in the log (from the probe events)."""
    if "/probe/events" not in log.topics:
        return np.empty((0, 2))
    seen: dict[int, tuple[float, float]] = {}
    for ev in log.events():
        seen.setdefault(ev.probe_id, (ev.target_x, ev.target_y))
    return np.array(list(seen.values()), dtype=float).reshape(-1, 2)


def dem_report(path: str | Path, out: str | Path, params: DemParams | None = None, png: bool = False,
               force: bool = False) -> dict:
    """`footprobe dem`: the DEM saved, with its error against the ground truth when the log carries one."""
    from contract.output import check_output, npz_path

    out = npz_path(out)
    figure = out.with_suffix(".png")
    for target in [out] + ([figure] if png else []):
        check_output(target, [path], force)  # before the work, not after it
    Log.open(path).close()
    dem = dem_from_log(path, params)
    with Log.open(path) as log:
        truth, targets = ground_truth(log), probe_targets(log)
    report: dict[str, object] = {"dem": {k: v for k, v in dem.info.items() if k != "params"} | {
        "shape": list(dem.shape), "cell_size_m": dem.cell_size, "origin": list(dem.origin)}}
    if truth is not None:
        report["error"] = dem_error(dem, truth, targets if len(targets) else None)
        dem.info["error"] = report["error"]
    report["output"] = str(dem.save(out, [path], force))
    if png:
        report["png"] = str(dem_figure(dem, figure, targets, force))
    return report


def dem_figure(dem: Dem, png: Path, targets: np.ndarray | None = None, force: bool = False) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys = dem.axes()
    fig, ax = plt.subplots(figsize=(5.5, 4.5), dpi=110)
    im = ax.imshow(dem.heights * 1e3, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="terrain")
    fig.colorbar(im, ax=ax, label="height (mm); white: hole")
    if targets is not None and len(targets):
        ax.plot(targets[:, 0], targets[:, 1], "k+", ms=5, label="probe targets")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    return save_figure(fig, png, force=force)
