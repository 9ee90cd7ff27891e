"""Terrain samples as heightfields: the built-ins of the paper's Fig. 4 and user files.

A terrain is a height grid in metres, rows along +y and columns along +x, centred on the world origin
(terrain coordinates = world x/y). Probe targets, DEMs and the ground truth all use this frame.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np


def grid_triangles(ny: int, nx: int) -> np.ndarray:
    """(2 (ny-1) (nx-1), 3) vertex indices of a heightfield's mesh, vertices in row-major (ny, nx) order: two
    triangles per cell, counter-clockwise seen from above."""
    i = (np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()
    return np.stack([i, i + 1, i + nx, i + 1, i + nx + 1, i + nx], axis=-1).reshape(-1, 3)


@dataclass(frozen=True)
class Terrain:
    name: str
    heights: np.ndarray  # (ny, nx), metres
    cell_size: float  # metres

    @property
    def shape(self) -> tuple[int, int]:
        ny, nx = self.heights.shape
        return ny, nx

    @property
    def half_extent(self) -> tuple[float, float]:
        """Half sizes in x and y from the first to the last cell centre."""
        ny, nx = self.heights.shape
        return 0.5 * (nx - 1) * self.cell_size, 0.5 * (ny - 1) * self.cell_size

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        hx, hy = self.half_extent
        ny, nx = self.heights.shape
        return np.linspace(-hx, hx, nx), np.linspace(-hy, hy, ny)

    def height_at(self, x: float | np.ndarray, y: float | np.ndarray) -> np.ndarray:
        """Bilinear height at world (x, y); NaN outside the sample."""
        from scipy.interpolate import RegularGridInterpolator

        xs, ys = self.axes()
        interp = RegularGridInterpolator((ys, xs), self.heights, bounds_error=False, fill_value=np.nan)
        yy, xx = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(x, dtype=float))
        return cast(np.ndarray, interp(np.stack([yy.ravel(), xx.ravel()], axis=-1)).reshape(yy.shape))

    def to_npz(self) -> bytes:
        buf = io.BytesIO()
        np.savez_compressed(buf, heights=self.heights, cell_size=self.cell_size, name=self.name)
        return buf.getvalue()


def collision_terrain(terrain: Terrain, cell: float) -> Terrain:
    """The terrain resampled for contact: the surface the simulated ball meets (`contract.contact`, at the
    config's `collision_cell_m`). At 1 mm a contact query tests 16 times the triangles of 4 mm, while a 4 cm
    ball cannot feel relief finer than a few mm. Depth rendering keeps the full-resolution surface."""
    if cell <= terrain.cell_size:
        return terrain
    hx, hy = terrain.half_extent
    nx, ny = int(round(2 * hx / cell)) + 1, int(round(2 * hy / cell)) + 1
    xs, ys = np.linspace(-hx, hx, nx), np.linspace(-hy, hy, ny)
    X, Y = np.meshgrid(xs, ys)
    return Terrain(terrain.name, terrain.height_at(X, Y), 2 * hx / (nx - 1))


def parse_terrain(spec: str, size_m: float = 0.3) -> tuple[str, float | None]:
    """The terrain's kind and its one argument (incline angle in degrees, block size in m), checked;
    a file terrain is read to check it. Cheap enough for a config validator."""
    if spec.endswith(".npz"):
        _from_file(Path(spec))
        return "file", None
    name, _, arg = spec.partition(":")
    if name in ("flat", "natural"):
        if arg:
            raise ValueError(f"terrain {name} takes no argument, got {spec!r}")
        return name, None
    if name == "incline":
        try:
            angle = float(arg)
        except ValueError:
            raise ValueError(f"incline needs an angle in degrees, e.g. incline:20 (got {spec!r})") from None
        if not 0 <= angle < 60:  # NaN fails this too
            raise ValueError(f"incline angle must be in [0, 60) degrees, got {angle}")
        return name, angle
    if name == "blocks":
        try:
            block = float(arg) * 1e-2 if arg else 0.10
        except ValueError:
            raise ValueError(f"blocks takes the block size in cm, e.g. blocks:10 (got {spec!r})") from None
        if not 0.02 <= block <= size_m:
            raise ValueError(f"block size must be in [2, {size_m * 100:g}] cm, got {block * 100:g}")
        return name, block
    raise ValueError(f"unknown terrain {spec!r}: flat, incline:<deg>, blocks, natural or FILE.npz")


def load_terrain(spec: str, size_m: float = 0.3, cell_size: float = 1e-3, seed: int = 0) -> Terrain:
    """flat, incline:<deg>, blocks[:<cm>], natural, or a .npz with `heights` (2-D, m) and `cell_size` (m)."""
    if spec.endswith(".npz"):
        return _from_file(Path(spec))
    name, parsed = parse_terrain(spec, size_m)
    arg = 0.0 if parsed is None else parsed  # flat and natural take none
    n = int(round(size_m / cell_size)) + 1
    c = (np.arange(n) - (n - 1) / 2) * cell_size
    X, Y = np.meshgrid(c, c)
    if name == "flat":
        h = np.zeros_like(X)
    elif name == "incline":
        h = np.tan(np.radians(arg)) * X  # rises along +x
    elif name == "blocks":
        h = _blocks(X, Y, np.random.default_rng(seed), arg)
    else:
        h = _natural(n, np.random.default_rng(seed), cell_size)
    return Terrain(spec, np.ascontiguousarray(h), cell_size)


def _from_file(path: Path) -> Terrain:
    from contract.npz import grid, read_npz, scalar

    data = read_npz(path, ("heights", "cell_size"), "terrain")
    heights, cell = grid(data, "heights", path, min_side=8), scalar(data, "cell_size", path)
    if not np.isfinite(heights).all():
        raise ValueError(f"{path}: heights contain NaN or inf; fill the holes first")
    if not 1e-4 <= cell <= 0.05:
        raise ValueError(f"{path}: cell_size {cell} m is implausible (0.1 mm .. 5 cm)")
    return Terrain(path.stem, heights, cell)


def _blocks(X: np.ndarray, Y: np.ndarray, rng: np.random.Generator, block: float = 0.10) -> np.ndarray:
    """Wooden blocks of Fig. 4b ("very simple geometry ... with different slope angles"): a grid of
    `block`-wide tiles, each flat, inclined (10-35°) or a ridge/groove, on a random 0-1 cm base. 10 cm by
    default: 2.5 foot diameters, so a block has footholds that touch no other block (at 6 cm most did)."""
    ix = np.floor((X - X.min()) / block).astype(int)
    iy = np.floor((Y - Y.min()) / block).astype(int)
    h = np.zeros_like(X)
    for bx in np.unique(ix):
        for by in np.unique(iy):
            m = (ix == bx) & (iy == by)
            cx, cy = X[m].mean(), Y[m].mean()
            u, v = X[m] - cx, Y[m] - cy
            kind = rng.choice(["flat", "slope", "slope", "ridge", "groove"])
            angle = np.radians(rng.uniform(10, 35))
            phi = rng.choice([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])
            w = np.cos(phi) * u + np.sin(phi) * v
            if kind == "flat":
                tile = np.zeros_like(u)
            elif kind == "slope":
                tile = np.tan(angle) * (w + block / 2)
            elif kind == "ridge":
                tile = np.tan(angle) * (block / 2 - np.abs(w))
            else:
                tile = np.tan(angle) * np.abs(w)
            h[m] = tile + rng.uniform(0.0, 0.01)
    return h


def _natural(n: int, rng: np.random.Generator, cell: float = 1e-3, beta: float = 3.5, relief: float = 0.08,
             finest_m: float = 0.04) -> np.ndarray:
    """Fractal (1/f^beta spectrum) relief scaled to `relief` = twice the foot diameter, as Fig. 4c.

    Nothing finer than `finest_m` (the foot's diameter): the paper's sample is SRTM elevation data shrunk
    to a table top, smooth at the foot's scale, where finer noise makes pits that wedge the 4 cm ball
    (with a 12 mm cut-off, 5% of the surface was steeper than 68°; now 48°, median 29°)."""
    k = np.fft.fftfreq(n)
    kr = np.hypot(*np.meshgrid(k, k))
    kr[0, 0] = 1.0
    spectrum = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) / kr ** (beta / 2)
    spectrum[0, 0] = 0.0
    spectrum[kr > cell / finest_m] = 0.0
    h = np.real(np.fft.ifft2(spectrum))
    h -= h.min()
    return cast(np.ndarray, h * (relief / h.max()))
