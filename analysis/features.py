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

from analysis.tamura import tamura_features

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
    mass: Literal["above_min", "raw"] = Field(
        "above_min", description="F2's mass: the heights above each sub-region's minimum (offset invariant), "
                                 "or the raw heights above the data's level 0 (the paper's μpq of h itself)")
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
    # Centring each patch keeps Σh² - (Σh)²/n well conditioned; every feature but the raw mass is offset
    # invariant, and that one is told where the data's 0 went (`datum`).
    offset = patches.mean(axis=(1, 2), keepdims=True)
    patches = patches - offset
    blocks = []
    for s in _check_sets(sets):
        for w in params.scale_cells():
            lo = (n - w) // 2
            sub = patches[:, lo:lo + w, lo:lo + w]
            if s == "F3":
                blocks.append(tamura_features(sub, params))
            else:
                sums = _patch_sums(sub, params.cell_size_m, -offset[:, 0, 0])
                blocks.append(np.stack(_f1(sums) if s == "F1" else _f2(sums, params), axis=-1))
    X = np.concatenate(blocks, axis=1) if blocks else np.empty((len(patches), 0))
    X[np.isnan(patches).any(axis=(1, 2))] = np.nan  # a hole anywhere in the foothold: no features
    return X, feature_names(sets, params)


def feature_maps(dem: np.ndarray, sets: Sequence[FeatureSet] = ("F2",), params: FeatureParams | None = None,
                 stride: int = 1) -> tuple[np.ndarray, list[str]]:
    """Features of every cell's foothold: (F, H, W) maps (NaN where the patch is incomplete) and names.

    F1 and F2 use running window sums over the whole DEM (no loop over windows, O(1) per cell whatever
    the scale). F3 is nonlinear per window (histograms, argmax) and is computed per patch, in row blocks;
    ``stride`` > 1 computes every stride-th cell only (the others stay NaN), which is how to afford F3 on
    large DEMs.
    """
    params = params or FeatureParams()
    dem = np.asarray(dem, dtype=np.float64)
    if dem.ndim != 2:
        raise ValueError(f"dem must be 2-D, got shape {dem.shape}")
    checked = _check_sets(sets)
    names = feature_names(checked, params)
    maps = np.empty((len(names), *dem.shape))
    valid = _valid_centres(dem, params.patch_cells)
    if stride > 1:
        keep = np.zeros(dem.shape, dtype=bool)
        keep[::stride, ::stride] = True
        valid &= keep
    offsets = np.cumsum([0] + [len(SET_NAMES[s]) * len(params.scales_mm) for s in checked])
    start = dict(zip(checked, offsets[:-1], strict=True))
    moment_sets = [s for s in checked if s != "F3"]
    if moment_sets:
        h, ref = _relative_heights(dem)
        _moment_maps(h, -ref, params, moment_sets, {s: maps[start[s]:] for s in moment_sets}, valid)
    if "F3" in checked:
        block = maps[start["F3"]: start["F3"] + len(F3_NAMES) * len(params.scales_mm)]
        block[...] = _tamura_map(dem, params, stride)
        for out in block:
            _mask(out, valid)
    return maps, names


def _moment_maps(h: np.ndarray, datum: float, params: FeatureParams, sets: Sequence[str],
                 out: dict[str, np.ndarray], valid: np.ndarray, tile: int = 256) -> None:
    """F1/F2 maps written into `out[set]` (its first len(set) x scales planes), in strips of `tile` rows.

    A strip and its halo of half a patch fit in the cache, and its temporaries are reused from strip to
    strip: the whole-DEM version was twice as slow, and three times on its first call (page faults on
    ~60 fresh 8 MB temporaries). Strips run on threads (numpy and scipy.ndimage release the GIL)."""
    H = h.shape[0]
    halo = params.patch_cells // 2

    def fill(r0: int) -> None:
        r1 = min(H, r0 + tile)
        lo, hi = max(0, r0 - halo), min(H, r1 + halo)
        slab = h[lo:hi]
        rows = slice(r0 - lo, r1 - lo)
        for n, w in enumerate(params.scale_cells()):
            sums = _map_sums(slab, w, params, datum)  # shared by F1 and F2
            for s in sets:
                k = len(SET_NAMES[s])
                values = _f1(sums) if s == "F1" else _f2(sums, params)
                for plane, value in zip(out[s][n * k:(n + 1) * k], values, strict=True):
                    target = plane[r0:r1]
                    np.copyto(target, value[rows])
                    _mask(target, valid[r0:r1])

    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        list(pool.map(fill, range(0, H, tile)))


def _mask(out: np.ndarray, valid: np.ndarray) -> None:
    np.copyto(out, np.nan, where=~valid)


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
    datum: np.ndarray | float = 0.0  # where the data's height 0 lies in the heights summed (they are shifted)


def _offsets(w: int, cell: float) -> np.ndarray:
    return (np.arange(w) - (w - 1) / 2.0) * cell


def _patch_sums(sub: np.ndarray, cell: float, datum: np.ndarray | float = 0.0) -> _Sums:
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
        centre=sub[:, c - 1:c + 1, c - 1:c + 1].mean(axis=(1, 2)), datum=datum,
    )


def _relative_heights(dem: np.ndarray) -> tuple[np.ndarray, float]:
    # Heights relative to one DEM-wide reference (returned): it keeps the sums' cancellation small for
    # DEMs far from z = 0. Holes are 0 here; _valid_centres masks them.
    holes = np.isnan(dem)
    ref = float(np.nanmedian(dem)) if not holes.all() else 0.0
    return np.where(holes, 0.0, dem - ref), ref


def _window_moments(a: np.ndarray, w: int, axis: int, cell: float,
                    orders: tuple[int, ...]) -> list[np.ndarray]:
    """Σ_k a[i - w/2 + k]·u_k^p along `axis` for each p in `orders`, u_k the offset of cell k from the
    window centre (metres), from running sums: O(1) per cell instead of correlating an O(w) kernel.

    The window of output i is [i - w/2, i + w/2) (scipy's even-size convention, zeros outside), centred
    on i - 0.5. With m the cell index, Σ a·(m - c)^p expands into window sums of a·m^q, which cancels
    ~(n/w)^p of the digits: harmless at p = 1, but at p = 2 it cost the paper's eccentricity of
    near-isotropic 10 mm patches 6e-8 relative, so p = 2 is summed block-wise (`_second_moment`)."""
    n = a.shape[axis]
    shape = [1, 1]
    shape[axis] = n
    m = (np.arange(n, dtype=np.float64) - n // 2).reshape(shape)
    c = m - 0.5

    def box(x: np.ndarray) -> np.ndarray:
        return ndimage.uniform_filter1d(x, w, axis=axis, mode="constant") * w

    out = {}
    s0 = box(a)
    out[0] = s0
    if max(orders) >= 1:
        out[1] = (box(a * m) - c * s0) * cell
    if max(orders) >= 2:
        out[2] = _second_moment(a, w, axis) * (cell * cell)
    return [out[p] for p in orders]


def _second_moment(a: np.ndarray, w: int, axis: int) -> np.ndarray:
    """Σ_k a[i - w/2 + k]·(k - (w-1)/2)² (in cells²) from prefix sums restarted every w cells: a window
    spans the tail of one block and the head of the next, each summed in its block's own index (< w),
    so the expansion cancels at most ~(1.5 w / w)² of the digits whatever the axis length."""
    x = np.moveaxis(a, axis, -1)
    rows, n = x.shape
    h = w // 2
    nb = -(-(n + w) // w) + 1
    padded = np.zeros((rows, nb * w))
    padded[:, h:h + n] = x  # window of output i = padded[i : i + w]
    ell = np.arange(w, dtype=np.float64)
    blocks = padded.reshape(rows, nb, w)
    i = np.arange(n)
    r = i % w
    start = i - r  # flat index of block b's first cell
    d1 = r + (w - 1) / 2.0  # the window centre in block b's index
    d2 = d1 - w  # ... and in block b+1's
    has_head = r > 0
    prev = np.where(has_head, i - 1, 0)
    head = np.where(has_head, i + w - 1, 0)
    tail, lead = [], []
    for q in range(3):
        cum = np.cumsum(blocks * ell**q if q else blocks, axis=-1).reshape(rows, -1)
        tail.append(np.take(cum, start + w - 1, axis=-1) - np.where(has_head, np.take(cum, prev, axis=-1), 0.0))
        lead.append(np.where(has_head, np.take(cum, head, axis=-1), 0.0))
    total = tail[2] - 2.0 * d1 * tail[1] + d1 * d1 * tail[0] + lead[2] - 2.0 * d2 * lead[1] + d2 * d2 * lead[0]
    return np.moveaxis(total, -1, axis)


def _map_sums(h: np.ndarray, w: int, params: FeatureParams, datum: float = 0.0) -> _Sums:
    u = _offsets(w, params.cell_size_m)
    cell = params.cell_size_m
    x0, x1, x2 = _window_moments(h, w, 1, cell, (0, 1, 2))
    h00, h01, h02 = _window_moments(x0, w, 0, cell, (0, 1, 2))
    h10, h11 = _window_moments(x1, w, 0, cell, (0, 1))
    # Holes are 0 in h: any window touching one lies in a masked patch, so the filters need no fill.
    return _Sums(
        n=w * w, c2=float(w * np.sum(u * u)),
        h00=h00, h10=h10, h01=h01,
        h20=_window_moments(x2, w, 0, cell, (0,))[0], h02=h02, h11=h11,
        hh=_window_moments(_window_moments(h * h, w, 1, cell, (0,))[0], w, 0, cell, (0,))[0],
        hmin=ndimage.minimum_filter(h, size=w, mode="nearest"),
        hmax=ndimage.maximum_filter(h, size=w, mode="nearest"),
        centre=ndimage.uniform_filter(h, size=2, mode="constant"), datum=datum,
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
def _f1(s: _Sums) -> list[np.ndarray]:
    var = s.hh / s.n - (s.h00 / s.n) ** 2
    std = np.sqrt(np.maximum(var, 0.0))
    return [std, s.h10 / s.c2, s.h01 / s.c2, s.hmin - s.centre, s.hmax - s.centre]


def _f2(s: _Sums, params: FeatureParams) -> list[np.ndarray]:
    # Moments of the mass g = h - base, base = min(h) or the data's 0: the first and mixed moments of a
    # constant vanish over the centred window, so only the zeroth and the pure second moments change.
    base = s.hmin if params.mass == "above_min" else s.datum
    g00 = s.h00 - base * s.n
    g20 = s.h20 - base * s.c2
    g02 = s.h02 - base * s.c2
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
    return [np.where(massive, g00, 0.0), np.hypot(xc, yc), half_trace - root, half_trace + root, ecc]


def _tamura_map(dem: np.ndarray, params: FeatureParams, stride: int) -> np.ndarray:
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


def _check_sets(sets: Sequence[str]) -> list[FeatureSet]:
    sets = [sets] if isinstance(sets, str) else list(sets)
    unknown = [s for s in sets if s not in SET_NAMES]
    if unknown or not sets:
        raise ValueError(f"unknown feature set(s) {unknown}; choose from {', '.join(SET_NAMES)}")
    return sets  # type: ignore[return-value]  # each was checked to be a FeatureSet just above
