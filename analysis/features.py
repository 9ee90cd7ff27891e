"""Foothold shape features F1, F2 and F3 (paper §II.A), per patch or densely over a whole DEM.

Conventions
-----------
- A DEM or patch is a 2-D array of heights in metres, row index = +y, column index = +x, on a square grid
  of ``cell_size_m`` (1 mm). A foothold patch is ``patch_cells`` = 40 cells across (the 4 cm foot).
- Every feature set is computed on the centred square sub-regions of ``scales_mm`` (10, 20, 30, 40 mm).
  All sub-regions share the patch centre, which for even sizes is the grid corner between the four
  central cells. In :func:`feature_maps`, the value at ``[i, j]`` belongs to the patch
  ``dem[i-20:i+20, j-20:j+20]``, i.e. the foothold centred on the corner before cell ``(i, j)``.
- A patch with any NaN (a hole in the DEM) gets NaN for every feature; so does every map cell whose
  patch is not fully inside the DEM.

F1 (5 per scale): standard deviation of the heights; the x and y slopes of the least-squares plane;
the min and max height relative to the centre height (the mean of the four central cells).

F2 (5 per scale) treats the heights *relative to the sub-region minimum*, g = h - min(h) >= 0, as a
mass distribution, so that the sum and the centre of gravity are defined for any terrain offset and
sign: Σg, the distance of the centre of gravity from the centre, the min and max eigenvalue of the
central second-moment ("inertia") tensor [[μ20, μ11], [μ11, μ02]], and the eccentricity. A perfectly
flat sub-region has no mass: its centre of gravity is taken as the centre and its moments as 0.
The eccentricity is the paper's ((μ20-μ02)² - 4μ11²)/(μ20+μ02)² by default; it is invariant to 90°
rotations but not to arbitrary ones. ``eccentricity="standard"`` gives ((μ20-μ02)² + 4μ11²)/(μ20+μ02)²
= ((λmax-λmin)/(λmax+λmin))², which is rotation invariant.

F3 (6 per scale) are the Tamura features, see :mod:`analysis.tamura`.

Both entry points compute F1 and F2 from the same window sums Σ h·u^p·v^q (u, v the cell offsets
from the centre), directly per patch in :func:`foothold_features` and with separable 1-D filters in
:func:`feature_maps`; they agree to ~1e-12 relative.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy import ndimage

FeatureSet = Literal["F1", "F2", "F3"]
F1_NAMES = ("std", "slope_x", "slope_y", "min_rel_centre", "max_rel_centre")
F2_NAMES = ("sum", "cog_distance", "eig_min", "eig_max", "eccentricity")
F3_NAMES = ("coarseness", "contrast", "directionality", "linelikeness", "regularity", "roughness")
SET_NAMES: dict[str, tuple[str, ...]] = {"F1": F1_NAMES, "F2": F2_NAMES, "F3": F3_NAMES}


class FeatureParams(BaseModel):
    """Everything the features depend on (one parameter object, as in a DEM filter chain)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    cell_size_m: float = Field(1e-3, gt=0)
    patch_cells: int = Field(40, gt=0, description="foothold patch edge, cells (4 cm at 1 mm)")
    scales_mm: tuple[int, ...] = (10, 20, 30, 40)
    eccentricity: Literal["paper", "standard"] = "paper"
    # Tamura's thresholds assume 8-bit grey levels: this height span maps onto 0..255.
    grey_full_scale_m: float = Field(0.02, gt=0)
    direction_threshold: float = Field(12.0, ge=0, description="Tamura's t, in grey levels")
    direction_bins: int = Field(16, ge=4)
    line_distance: int = Field(2, ge=1, description="co-occurrence distance for line-likeness, cells")

    @field_validator("scales_mm")
    @classmethod
    def _even_scales(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if not v or any(s <= 0 for s in v):
            raise ValueError("scales_mm must be positive")
        return tuple(sorted(v))

    def scale_cells(self) -> list[int]:
        cells = [round(s * 1e-3 / self.cell_size_m) for s in self.scales_mm]
        for s, c in zip(self.scales_mm, cells, strict=True):
            if c % 2 or c < 2 or c > self.patch_cells:
                raise ValueError(f"scale {s} mm is {c} cells: it must be an even number of cells "
                                 f"<= patch_cells ({self.patch_cells}) so all scales share the centre")
        return cells


def feature_names(sets: Sequence[FeatureSet] = ("F2",), params: FeatureParams | None = None) -> list[str]:
    params = params or FeatureParams()
    _check_sets(sets)
    return [f"{s}.{name}@{mm}mm" for s in sets for mm in params.scales_mm for name in SET_NAMES[s]]


def foothold_features(patches: np.ndarray, sets: Sequence[FeatureSet] = ("F2",),
                      params: FeatureParams | None = None) -> tuple[np.ndarray, list[str]]:
    """(N, 40, 40) height patches -> (N, F) features and their names."""
    params = params or FeatureParams()
    patches = np.asarray(patches, dtype=np.float64)
    if patches.ndim == 2:
        patches = patches[None]
    n = params.patch_cells
    if patches.ndim != 3 or patches.shape[1:] != (n, n):
        raise ValueError(f"patches must be (N, {n}, {n}), got {patches.shape}")
    # Every feature is offset invariant; centring each patch keeps Σh² - (Σh)²/n well conditioned.
    patches = patches - patches.mean(axis=(1, 2), keepdims=True)
    blocks = []
    for s in _check_sets(sets):
        for w in params.scale_cells():
            lo = (n - w) // 2
            sub = patches[:, lo:lo + w, lo:lo + w]
            if s == "F3":
                from analysis.tamura import tamura_features

                blocks.append(tamura_features(sub, params))
            else:
                sums = _patch_sums(sub, params.cell_size_m)
                blocks.append(_f1(sums) if s == "F1" else _f2(sums, params))
    X = np.concatenate(blocks, axis=1) if blocks else np.empty((len(patches), 0))
    X[np.isnan(patches).any(axis=(1, 2))] = np.nan  # a hole anywhere in the foothold: no features
    return X, feature_names(sets, params)


def feature_maps(dem: np.ndarray, sets: Sequence[FeatureSet] = ("F2",), params: FeatureParams | None = None,
                 stride: int = 1) -> tuple[np.ndarray, list[str]]:
    """Features of every cell's foothold: (F, H, W) maps (NaN where the patch is incomplete) and names.

    F1 and F2 use separable filters over the whole DEM (no loop over windows). F3 is nonlinear per
    window (histograms, argmax) and is computed per patch, in row blocks; ``stride`` > 1 computes
    every stride-th cell only (the others stay NaN), which is how to afford F3 on large DEMs.
    """
    params = params or FeatureParams()
    dem = np.asarray(dem, dtype=np.float64)
    if dem.ndim != 2:
        raise ValueError(f"dem must be 2-D, got shape {dem.shape}")
    sets = _check_sets(sets)
    moment_sets = [s for s in sets if s != "F3"]

    def scale_maps(w: int) -> dict[str, np.ndarray]:
        sums = _map_sums(dem, w, params)  # shared by F1 and F2
        return {s: np.moveaxis(_f1(sums) if s == "F1" else _f2(sums, params), -1, 0) for s in moment_sets}

    scales = params.scale_cells() if moment_sets else []
    # scipy.ndimage releases the GIL: the scales run in parallel on threads.
    with ThreadPoolExecutor(max_workers=max(1, min(len(scales), os.cpu_count() or 1))) as pool:
        per_scale = list(pool.map(scale_maps, scales))
    blocks = [_tamura_map(dem, params, stride) if s == "F3" else np.concatenate([m[s] for m in per_scale])
              for s in sets]
    maps = np.concatenate(blocks, axis=0)
    maps[:, ~_valid_centres(dem, params.patch_cells)] = np.nan
    if stride > 1:
        keep = np.zeros(dem.shape, dtype=bool)
        keep[::stride, ::stride] = True
        maps[:, ~keep] = np.nan
    return maps, feature_names(sets, params)


# -- window sums ------------------------------------------------------------------------------
@dataclass
class _Sums:
    """Σ over a w x w window of h·u^p·v^q (u = x offset, v = y offset from the centre, metres)."""

    n: int  # cells in the window
    c2: float  # Σ u² over the window (= Σ v²)
    h00: np.ndarray
    h10: np.ndarray
    h01: np.ndarray
    h20: np.ndarray
    h02: np.ndarray
    h11: np.ndarray
    hh: np.ndarray  # Σ h²
    hmin: np.ndarray
    hmax: np.ndarray
    centre: np.ndarray  # mean of the central 2 x 2 cells


def _offsets(w: int, cell: float) -> np.ndarray:
    return (np.arange(w) - (w - 1) / 2.0) * cell


def _patch_sums(sub: np.ndarray, cell: float) -> _Sums:
    w = sub.shape[-1]
    u = _offsets(w, cell)
    c = w // 2
    return _Sums(
        n=w * w, c2=float(w * np.sum(u * u)),
        h00=sub.sum(axis=(1, 2)),
        h10=np.einsum("nij,j->n", sub, u), h01=np.einsum("nij,i->n", sub, u),
        h20=np.einsum("nij,j->n", sub, u * u), h02=np.einsum("nij,i->n", sub, u * u),
        h11=np.einsum("nij,i,j->n", sub, u, u), hh=np.einsum("nij,nij->n", sub, sub),
        hmin=sub.min(axis=(1, 2)), hmax=sub.max(axis=(1, 2)),
        centre=sub[:, c - 1:c + 1, c - 1:c + 1].mean(axis=(1, 2)),
    )


def _map_sums(dem: np.ndarray, w: int, params: FeatureParams) -> _Sums:
    # Heights relative to one DEM-wide reference: every feature is offset invariant, and this keeps the
    # sums' cancellation small for DEMs far from z = 0. Holes are 0 here; _valid_centres masks them.
    holes = np.isnan(dem)
    ref = float(np.nanmedian(dem)) if not holes.all() else 0.0
    h = np.where(holes, 0.0, dem - ref)
    u = _offsets(w, params.cell_size_m)

    def corr(a: np.ndarray, k: np.ndarray, axis: int) -> np.ndarray:
        # Even-length kernels: output[i] = Σ_k k[k] a[i - w/2 + k], the window [i - w/2, i + w/2).
        return ndimage.correlate1d(a, k, axis=axis, mode="constant")

    def box(a: np.ndarray, axis: int) -> np.ndarray:
        # The same window summed with a running sum: O(1) per cell instead of O(w).
        return ndimage.uniform_filter1d(a, w, axis=axis, mode="constant") * w

    x0, x1, x2 = box(h, 1), corr(h, u, 1), corr(h, u * u, 1)
    lo_fill = np.where(holes, np.inf, h)
    hi_fill = np.where(holes, -np.inf, h)
    return _Sums(
        n=w * w, c2=float(w * np.sum(u * u)),
        h00=box(x0, 0), h10=box(x1, 0), h01=corr(x0, u, 0),
        h20=box(x2, 0), h02=corr(x0, u * u, 0), h11=corr(x1, u, 0),
        hh=box(box(h * h, 1), 0),
        hmin=ndimage.minimum_filter(lo_fill, size=w, mode="nearest"),
        hmax=ndimage.maximum_filter(hi_fill, size=w, mode="nearest"),
        centre=ndimage.uniform_filter(h, size=2, mode="constant"),
    )


def _valid_centres(dem: np.ndarray, patch: int) -> np.ndarray:
    """Cells whose whole patch lies inside the DEM and has no hole."""
    H, W = dem.shape
    valid = np.zeros((H, W), dtype=bool)
    half = patch // 2
    if patch <= H and patch <= W:
        valid[half:H - half + 1, half:W - half + 1] = True
    holes = np.isnan(dem).astype(np.float64)
    if holes.any():
        count = ndimage.correlate1d(ndimage.correlate1d(holes, np.ones(patch), axis=1, mode="constant"),
                                    np.ones(patch), axis=0, mode="constant")
        valid &= count < 0.5
    return valid


# -- F1 and F2 from the sums ------------------------------------------------------------------
def _f1(s: _Sums) -> np.ndarray:
    var = s.hh / s.n - (s.h00 / s.n) ** 2
    std = np.sqrt(np.maximum(var, 0.0))
    return np.stack([std, s.h10 / s.c2, s.h01 / s.c2, s.hmin - s.centre, s.hmax - s.centre], axis=-1)


def _f2(s: _Sums, params: FeatureParams) -> np.ndarray:
    # Moments of the mass g = h - min(h): the first and mixed moments of a constant vanish over the
    # centred window, so only the zeroth and the pure second moments change with the shift.
    g00 = s.h00 - s.hmin * s.n
    g20 = s.h20 - s.hmin * s.c2
    g02 = s.h02 - s.hmin * s.c2
    tiny = 1e-12 * s.n * params.cell_size_m
    massive = g00 > tiny
    inv = np.divide(1.0, g00, out=np.zeros_like(g00), where=massive)
    xc, yc = s.h10 * inv, s.h01 * inv
    mu20 = np.where(massive, g20 - s.h10 * xc, 0.0)
    mu02 = np.where(massive, g02 - s.h01 * yc, 0.0)
    mu11 = np.where(massive, s.h11 - s.h10 * yc, 0.0)
    half_trace = 0.5 * (mu20 + mu02)
    root = np.sqrt(0.25 * (mu20 - mu02) ** 2 + mu11 ** 2)
    sign = -1.0 if params.eccentricity == "paper" else 1.0
    trace2 = (mu20 + mu02) ** 2
    ecc = np.divide((mu20 - mu02) ** 2 + sign * 4.0 * mu11 ** 2, trace2, out=np.zeros_like(trace2),
                    where=trace2 > 0)
    return np.stack([np.where(massive, g00, 0.0), np.hypot(xc, yc), half_trace - root, half_trace + root, ecc],
                    axis=-1)


def _tamura_map(dem: np.ndarray, params: FeatureParams, stride: int) -> np.ndarray:
    from analysis.tamura import tamura_features

    n = params.patch_cells
    H, W = dem.shape
    nf = len(F3_NAMES) * len(params.scales_mm)
    out = np.full((nf, H, W), np.nan)
    if n > H or n > W:
        return out
    windows = sliding_window_view(dem, (n, n))  # [i0, j0] = patch with top-left (i0, j0)
    half = n // 2
    for i0 in range(0, windows.shape[0], stride):
        if (i0 + half) % stride:
            continue
        cols = np.arange(0, windows.shape[1])
        cols = cols[(cols + half) % stride == 0]
        row = windows[i0, cols]
        feats = []
        for w in params.scale_cells():
            lo = (n - w) // 2
            feats.append(tamura_features(row[:, lo:lo + w, lo:lo + w], params))
        out[:, i0 + half, cols + half] = np.concatenate(feats, axis=1).T
    return out


def _check_sets(sets: Sequence[str]) -> list[str]:
    sets = [sets] if isinstance(sets, str) else list(sets)
    unknown = [s for s in sets if s not in SET_NAMES]
    if unknown or not sets:
        raise ValueError(f"unknown feature set(s) {unknown}; choose from {', '.join(SET_NAMES)}")
    return sets
