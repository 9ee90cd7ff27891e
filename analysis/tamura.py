"""Tamura texture features on height patches (feature set F3).

After Tamura, Mori & Yamawaki, "Textural features corresponding to visual perception" (1978): all six,
vectorised over a batch of patches. Heights are first mapped to grey levels, ``255 / grey_full_scale_m``
per metre, because Tamura's edge threshold t = 12 assumes 8-bit images; every other feature is offset
invariant, so no offset is applied.

Where the original leaves room, this implementation chooses:

- **Coarseness**: windows of 2^k cells, k >= 1, as long as the pair of windows (2^(k+1) cells) fits in the
  region; E_h and E_v are evaluated at the grid corners (the pair of windows is centred on the corner),
  S_best = 2^k of the largest max(E_h, E_v) (ties: the smaller k), averaged over the corners where at
  least k = 1 fits. Exactly invariant to 90° rotations.
- **Contrast**: σ / α4^(1/4), α4 = μ4/σ⁴ (n = 1/4 as Tamura recommends); 0 for a constant region.
- **Directionality**: Prewitt gradients on the region's interior, |ΔG| = (|ΔH| + |ΔV|)/2, edge direction
  θ = atan2(ΔV, ΔH) + π/2 mod π, a 16-bin histogram of the edge pixels (|ΔG| >= t). Peaks are the
  histogram's local maxima found by circular hill climbing that hold at least 1.5x the uniform share;
  each bin belongs to its nearest peak (the peak's window reaches halfway to the next). F_dir =
  1 - r n_p Σ (φ - φ_p)² H(φ) with r = 12/π², which makes a uniform histogram 0 and a single sharp peak 1;
  clipped to [0, 1]. No edge pixel or no significant peak: the histogram is treated as one peak at its
  maximum, i.e. F_dir ≈ 0.
- **Line-likeness**: direction co-occurrence of edge pixels at ``line_distance`` cells along the edge
  direction of the first pixel (both ways), F_lin = Σ cos((i - j) 2π/n) / count; 0 without pairs.
- **Regularity**: 1 - ¼ Σ σ_f / s_f over the four quadrants of the region, for f = coarseness, contrast,
  directionality, line-likeness, with s_f = the region's own coarseness and contrast (a scale-free
  coefficient of variation) and 1 for the two bounded features. Not clipped.
- **Roughness**: coarseness + contrast (in grey levels), as Tamura proposed.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class TamuraParams(Protocol):
    """What the Tamura features read of `analysis.features.FeatureParams`."""

    @property
    def grey_full_scale_m(self) -> float: ...
    @property
    def direction_threshold(self) -> float: ...
    @property
    def direction_bins(self) -> int: ...
    @property
    def line_distance(self) -> int: ...

_PEAK_SHARE = 1.5  # a direction peak holds at least this many times the uniform share 1/bins


def tamura_features(patches: np.ndarray, params: TamuraParams) -> np.ndarray:
    """(N, w, w) heights in metres -> (N, 6): coarseness, contrast, directionality, line-likeness,
    regularity, roughness."""
    g = np.asarray(patches, dtype=np.float64) * (255.0 / params.grey_full_scale_m)
    bad = np.asarray(np.isnan(g).any(axis=(1, 2)))
    g = np.where(bad[:, None, None], 0.0, g)
    crs, con, dirn, lin = _four(g, params)
    reg = _regularity(g, params, crs, con)
    out = np.stack([crs, con, dirn, lin, reg, crs + con], axis=1)
    out[bad] = np.nan
    return out


def _four(g: np.ndarray, params: TamuraParams) -> tuple[np.ndarray, ...]:
    dirn, lin = directionality_linelikeness(g, params)
    return coarseness(g), contrast(g), dirn, lin


def coarseness(g: np.ndarray) -> np.ndarray:
    n, w, _ = g.shape
    if w < 4:
        return np.full(n, 2.0)
    integral = np.zeros((n, w + 1, w + 1))
    integral[:, 1:, 1:] = g.cumsum(axis=1).cumsum(axis=2)

    def box(r0: np.ndarray, r1: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
        return integral[:, r1, c1] - integral[:, r0, c1] - integral[:, r1, c0] + integral[:, r0, c0]

    a, b = np.meshgrid(np.arange(2, w - 1), np.arange(2, w - 1), indexing="ij")
    best_e = np.full((n, *a.shape), -np.inf)
    best_s = np.full((n, *a.shape), 2.0)
    s = 2
    while 2 * s <= w:
        h = s // 2
        valid = (a - s >= 0) & (a + s <= w) & (b - s >= 0) & (b + s <= w)
        ac, bc = np.clip(a, s, w - s), np.clip(b, s, w - s)  # in range everywhere; masked below
        e_h = np.abs(box(ac - h, ac + h, bc, bc + s) - box(ac - h, ac + h, bc - s, bc))
        e_v = np.abs(box(ac, ac + s, bc - h, bc + h) - box(ac - s, ac, bc - h, bc + h))
        e = np.where(valid, np.maximum(e_h, e_v) / (s * s), -np.inf)
        better = e > best_e
        best_s = np.where(better, float(s), best_s)
        best_e = np.maximum(best_e, e)
        s *= 2
    return best_s.mean(axis=(1, 2))


def contrast(g: np.ndarray) -> np.ndarray:
    x = g - g.mean(axis=(1, 2), keepdims=True)
    x2 = x * x
    var = x2.mean(axis=(1, 2))
    m4 = (x2 * x2).mean(axis=(1, 2))
    root4 = np.sqrt(np.sqrt(m4))
    return np.divide(var, root4, out=np.zeros_like(var), where=root4 > 0)  # σ / (μ4/σ⁴)^(1/4)


def _edge_bins(g: np.ndarray, params: TamuraParams) -> np.ndarray:
    """Direction bin of every interior pixel, -1 where |ΔG| < t."""
    d_h = (g[:, :-2, 2:] + g[:, 1:-1, 2:] + g[:, 2:, 2:] - g[:, :-2, :-2] - g[:, 1:-1, :-2] - g[:, 2:, :-2]) / 3
    d_v = (g[:, 2:, :-2] + g[:, 2:, 1:-1] + g[:, 2:, 2:] - g[:, :-2, :-2] - g[:, :-2, 1:-1] - g[:, :-2, 2:]) / 3
    mag = 0.5 * (np.abs(d_h) + np.abs(d_v))
    theta = np.mod(np.arctan2(d_v, d_h) + np.pi / 2, np.pi)
    nb = params.direction_bins
    bins = np.floor(theta * (nb / np.pi)).astype(np.int64) % nb
    return np.where(mag >= params.direction_threshold, bins, -1)


def directionality_linelikeness(g: np.ndarray, params: TamuraParams) -> tuple[np.ndarray, np.ndarray]:
    n = g.shape[0]
    if g.shape[1] < 3:
        return np.zeros(n), np.zeros(n)
    bins = _edge_bins(g, params)
    return _directionality(bins, params.direction_bins), _linelikeness(bins, params)


def _directionality(bins: np.ndarray, nb: int) -> np.ndarray:
    n = bins.shape[0]
    flat = bins.reshape(n, -1)
    rows = np.broadcast_to(np.arange(n)[:, None], flat.shape)
    edge = flat >= 0
    hist = np.bincount(rows[edge] * nb + flat[edge], minlength=n * nb).reshape(n, nb).astype(np.float64)
    count = hist.sum(axis=1)
    H = hist / np.maximum(count, 1.0)[:, None]
    peaks = _significant_peaks(H, nb)
    none = ~peaks.any(axis=1)
    peaks[none, np.argmax(H[none], axis=1)] = True
    idx = np.arange(nb)
    diff = np.abs(idx[:, None] - idx[None, :])
    dist = np.minimum(diff, nb - diff) * (np.pi / nb)  # circular bin distance, rad
    d = np.where(peaks[:, None, :], dist[None], np.inf).min(axis=2)  # to the nearest peak, per bin
    spread = (d * d * H).sum(axis=1)
    f_dir = 1.0 - (12.0 / np.pi**2) * peaks.sum(axis=1) * spread
    return np.where(count > 0, np.clip(f_dir, 0.0, 1.0), 0.0)


def _significant_peaks(H: np.ndarray, nb: int) -> np.ndarray:
    idx = np.arange(nb)
    left, right = np.roll(H, 1, axis=1), np.roll(H, -1, axis=1)
    step = np.where((left > H) & (left >= right), -1, np.where(right > H, 1, 0))
    ptr = (idx[None, :] + step) % nb
    for _ in range(int(np.ceil(np.log2(nb))) + 1):  # pointer jumping to the top of each hill
        ptr = np.take_along_axis(ptr, ptr, axis=1)
    tops = ptr == idx[None, :]
    return tops & (_PEAK_SHARE / nb <= H)


def _linelikeness(bins: np.ndarray, params: TamuraParams) -> np.ndarray:
    n, m, _ = bins.shape
    nb, dist = params.direction_bins, params.line_distance
    padded = np.full((n, m + 2 * dist, m + 2 * dist), -1, dtype=np.int64)
    padded[:, dist:dist + m, dist:dist + m] = bins
    total = np.zeros(n)
    count = np.zeros(n)
    for i in range(nb):
        here = bins == i
        if not here.any():
            continue
        theta = (i + 0.5) * np.pi / nb
        dy, dx = round(dist * np.sin(theta)), round(dist * np.cos(theta))
        for sy, sx in ((dy, dx), (-dy, -dx)):
            other = padded[:, dist + sy:dist + sy + m, dist + sx:dist + sx + m]
            pair = here & (other >= 0)
            total += (np.cos((i - other) * (2 * np.pi / nb)) * pair).sum(axis=(1, 2))
            count += pair.sum(axis=(1, 2))
    return np.divide(total, count, out=np.zeros(n), where=count > 0)


def _regularity(g: np.ndarray, params: TamuraParams, crs: np.ndarray, con: np.ndarray) -> np.ndarray:
    n, w, _ = g.shape
    q = w // 2
    if q < 3:
        return np.ones(n)
    quads = np.concatenate([g[:, :q, :q], g[:, :q, q:2 * q], g[:, q:2 * q, :q], g[:, q:2 * q, q:2 * q]])
    parts = [f.reshape(4, n) for f in _four(quads, params)]
    sd = [p.std(axis=0) for p in parts]
    eps = 1e-12
    cv = sd[0] / np.maximum(crs, eps) + sd[1] / np.maximum(con, eps) + sd[2] + sd[3]
    return 1.0 - 0.25 * cv
