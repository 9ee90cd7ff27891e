"""Where a ball touches a heightfield: the contact set of a sphere on the triangulated terrain surface.

One home for the geometry of the foot on the ground, used by the simulator (its contacts, `rig.sim.world`) and
by the analysis (the contact set a foothold offers). The surface is the heightfield's triangle mesh
(`contract.terrain.grid_triangles`: two triangles per cell). A contact is a *local minimum* of the distance
from the ball's centre to that surface: the closest point inside a triangle, or on an edge or a vertex when
every triangle around it agrees. One contact on a slope, two in a valley or against an edge, more in a pit.

Why not MuJoCo's own sphere-heightfield collision: it collides the ball with every cell's prism on its own,
and a prism next to the one under the ball offers its top edge as a contact whose normal tilts towards the
ball's centre. On flat ground that gives 2-11 contacts tilted by up to 5.6 deg (measured, MuJoCo 4.1,
4 mm cells): the friction the foot meets then varies by ±0.03 from cell to cell. The union of the prisms
has no such edges; this module finds the contacts of the union.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

# closest-point regions of a triangle (a, b, c), in Ericson's order (Real-Time Collision Detection, 5.1.5)
_VA, _VB, _VC, _EAB, _EAC, _EBC, _FACE = range(7)
_VERTEX, _EDGE, _TRIANGLE = 0, 1, 2


@dataclass(frozen=True)
class Contacts:
    """A ball's contacts: per contact the point on the surface, the unit normal from it to the ball's centre,
    and the gap (distance to the centre minus the radius: negative when the ball presses in), closest first."""

    points: np.ndarray  # (k, 3), m
    normals: np.ndarray  # (k, 3)
    gaps: np.ndarray  # (k,), m

    def __len__(self) -> int:
        return len(self.gaps)


_NONE = Contacts(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


class Surface:
    """A heightfield's triangle surface, ready for contact queries at any ball position.

    `heights` (ny, nx) in m, rows along +y, columns along +x; vertex (i, j) sits at x = x0 + j cell,
    y = y0 + i cell (a `Terrain` centred on the origin has x0 = -half extent). The triangles are those of
    `contract.terrain.grid_triangles`."""

    def __init__(self, heights: np.ndarray, cell: float, x0: float, y0: float, radius: float,
                 max_reach: float = 0.005) -> None:
        self.h = np.ascontiguousarray(heights, dtype=float)
        if self.h.ndim != 2 or min(self.h.shape) < 2:
            raise ValueError(f"a contact surface needs a 2-D grid of at least 2 x 2 heights, got {self.h.shape}")
        if not np.isfinite(self.h).all():
            raise ValueError("a contact surface needs finite heights everywhere (fill the DEM's holes first)")
        self.cell, self.x0, self.y0, self.radius = float(cell), float(x0), float(y0), float(radius)
        self.max_reach = float(max_reach)
        # cells around the centre whose triangles can come within max_reach of the ball
        self._window = int(np.ceil((radius + max_reach) / cell)) + 1
        # the highest vertex within that window of each cell: a ball higher than it by the radius and the
        # reach touches nothing, and most queries (the foot in the air) end there
        self._top = ndimage.maximum_filter(self.h, size=2 * self._window + 1, mode="nearest")
        _compile()


    def contacts(self, centre: np.ndarray, reach: float = 0.0) -> Contacts:
        """The contacts of a ball at `centre` (3,) whose gap is at most `reach` (m, at most `max_reach`)."""
        if reach > self.max_reach:
            raise ValueError(f"reach {reach} m is beyond this surface's max_reach {self.max_reach} m")
        x, y, z = (float(v) for v in centre)
        ny, nx = self.h.shape
        j, i = int(round((x - self.x0) / self.cell)), int(round((y - self.y0) / self.cell))
        if not (0 <= i < ny and 0 <= j < nx) or z - self.radius - reach > self._top[i, j]:
            return _NONE
        w = self._window
        pts, gaps, n = _contacts(self.h, self.cell, self.x0, self.y0, self.radius, x, y, z, reach,
                                 max(0, i - w), min(ny - 1, i + w), max(0, j - w), min(nx - 1, j + w))
        if n == 0:
            return _NONE
        pts, gaps = pts[:n], gaps[:n]
        normals = (np.array([x, y, z]) - pts) / (gaps + self.radius)[:, None]
        return Contacts(pts, normals, gaps)


    def place_planes(self, centre: np.ndarray, reach: float, pos: np.ndarray, quat: np.ndarray,
                     parked: np.ndarray) -> int:
        """For the simulator, in place: row k of `pos` (k, 3) and `quat` (k, 4, w x y z) become the plane
        tangent at the k-th closest contact, +z along its normal; rows beyond the contacts are parked at
        `parked`. One compiled call per physics step (the Python around `contacts` cost as much as the query)."""
        x, y, z = centre[0], centre[1], centre[2]
        ny, nx = self.h.shape
        j, i = int(round((x - self.x0) / self.cell)), int(round((y - self.y0) / self.cell))
        if not (0 <= i < ny and 0 <= j < nx) or z - self.radius - reach > self._top[i, j]:
            _park(pos, quat, parked, 0)
            return 0
        w = self._window
        return _place(self.h, self.cell, self.x0, self.y0, self.radius, x, y, z, reach, max(0, i - w),
                      min(ny - 1, i + w), max(0, j - w), min(nx - 1, j + w), pos, quat, parked)


_compiled = False


def _compile() -> None:
    """Compile (or load from numba's cache) the kernels now, once per process: a twin process that met its
    first contact on the wall clock would stall for the compile (1-3 s) and its F/T stream with it."""
    global _compiled
    if not _compiled:
        pos, quat = np.zeros((1, 3)), np.zeros((1, 4))
        _place(np.zeros((2, 2)), 1.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.0, 0, 1, 0, 1, pos, quat, np.zeros(3))
        _compiled = True


@numba.njit(cache=True)
def _park(pos: np.ndarray, quat: np.ndarray, parked: np.ndarray, first: int) -> None:
    for k in range(first, pos.shape[0]):
        pos[k, 0], pos[k, 1], pos[k, 2] = parked[0], parked[1], parked[2]
        quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3] = 1.0, 0.0, 0.0, 0.0


@numba.njit(cache=True)
def _place(h: np.ndarray, cell: float, x0: float, y0: float, radius: float, px: float, py: float, pz: float,
           reach: float, i0: int, i1: int, j0: int, j1: int, pos: np.ndarray, quat: np.ndarray,
           parked: np.ndarray) -> int:
    pts, gaps, n = _contacts(h, cell, x0, y0, radius, px, py, pz, reach, i0, i1, j0, j1)
    n = min(n, pos.shape[0])
    for k in range(n):
        d = gaps[k] + radius
        nx_, ny_, nz_ = (px - pts[k, 0]) / d, (py - pts[k, 1]) / d, (pz - pts[k, 2]) / d
        pos[k, 0], pos[k, 1], pos[k, 2] = pts[k, 0], pts[k, 1], pts[k, 2]
        # the shortest rotation of +z onto the normal: (1 + n_z, -n_y, n_x, 0), normalised
        w = 1.0 + nz_
        if w < 1e-9:
            quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3] = 0.0, 1.0, 0.0, 0.0
        else:
            s = 1.0 / np.sqrt(w * w + ny_ * ny_ + nx_ * nx_)
            quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3] = w * s, -ny_ * s, nx_ * s, 0.0
    _park(pos, quat, parked, n)
    return n


# Compiled: the simulator asks once per physics step while the foot is near the ground, ~50-300 triangles
# each time; as numpy array operations the same query took 340 us, ten times MuJoCo's whole step.
@numba.njit(cache=True)
def _closest(px: float, py: float, pz: float, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple:
    """The closest point on triangle (a, b, c) to p, and its region (Ericson 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    d1 = abx * (px - a[0]) + aby * (py - a[1]) + abz * (pz - a[2])
    d2 = acx * (px - a[0]) + acy * (py - a[1]) + acz * (pz - a[2])
    if d1 <= 0 and d2 <= 0:
        return a[0], a[1], a[2], _VA
    d3 = abx * (px - b[0]) + aby * (py - b[1]) + abz * (pz - b[2])
    d4 = acx * (px - b[0]) + acy * (py - b[1]) + acz * (pz - b[2])
    if d3 >= 0 and d4 <= d3:
        return b[0], b[1], b[2], _VB
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        t = d1 / (d1 - d3)
        return a[0] + t * abx, a[1] + t * aby, a[2] + t * abz, _EAB
    d5 = abx * (px - c[0]) + aby * (py - c[1]) + abz * (pz - c[2])
    d6 = acx * (px - c[0]) + acy * (py - c[1]) + acz * (pz - c[2])
    if d6 >= 0 and d5 <= d6:
        return c[0], c[1], c[2], _VC
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        t = d2 / (d2 - d6)
        return a[0] + t * acx, a[1] + t * acy, a[2] + t * acz, _EAC
    va = d3 * d6 - d5 * d4
    if va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + t * (c[0] - b[0]), b[1] + t * (c[1] - b[1]), b[2] + t * (c[2] - b[2]), _EBC
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w, _FACE


@numba.njit(cache=True)
def _sharing(kind: int, u: int, v: int, ny: int, nx: int) -> int:
    """How many triangles of the grid share a vertex (u: its id) or an edge (u, v: its two vertex ids,
    u < v): a feature is a local minimum of the distance only if all of them find it closest."""
    if kind == _VERTEX:
        r, c = u // nx, u % nx
        n = 0
        if r < ny - 1 and c < nx - 1:
            n += 1  # the first triangle of cell (r, c)
        if c > 0 and r < ny - 1:
            n += 2  # both triangles of cell (r, c - 1)
        if r > 0 and c < nx - 1:
            n += 2  # both of cell (r - 1, c)
        if r > 0 and c > 0:
            n += 1  # the second triangle of cell (r - 1, c - 1)
        return n
    ru, cu, rv, cv = u // nx, u % nx, v // nx, v % nx
    if ru == rv:  # along x: the cells above and below
        return (1 if ru < ny - 1 else 0) + (1 if ru > 0 else 0)
    if cu == cv:  # along y: the cells left and right
        return (1 if cu < nx - 1 else 0) + (1 if cu > 0 else 0)
    return 2  # a cell's diagonal


@numba.njit(cache=True)
def _contacts(h: np.ndarray, cell: float, x0: float, y0: float, radius: float, px: float, py: float, pz: float,
              reach: float, i0: int, i1: int, j0: int, j1: int) -> tuple[np.ndarray, np.ndarray, int]:
    ny, nx = h.shape
    m = 2 * (i1 - i0) * (j1 - j0)
    kind = np.empty(m, np.int64)
    ku = np.empty(m, np.int64)
    kv = np.empty(m, np.int64)
    pts = np.empty((m, 3))
    gaps = np.empty(m)
    tri = np.empty((3, 3))
    n = 0
    far2 = (radius + reach) ** 2
    for r in range(i0, i1):
        dy = max(0.0, abs(y0 + (r + 0.5) * cell - py) - 0.5 * cell)
        for c in range(j0, j1):
            # the cell is out of reach if even its highest corner, at its nearest point, is further than
            # the radius and the reach from the centre
            dx = max(0.0, abs(x0 + (c + 0.5) * cell - px) - 0.5 * cell)
            dz = max(0.0, pz - max(max(h[r, c], h[r, c + 1]), max(h[r + 1, c], h[r + 1, c + 1])))
            if dx * dx + dy * dy + dz * dz > far2:
                continue
            for second in range(2):
                # grid_triangles: (r,c) (r,c+1) (r+1,c), then (r,c+1) (r+1,c+1) (r+1,c)
                rows = (r, r, r + 1) if second == 0 else (r, r + 1, r + 1)
                cols = (c, c + 1, c) if second == 0 else (c + 1, c + 1, c)
                for k in range(3):
                    tri[k, 0] = x0 + cols[k] * cell
                    tri[k, 1] = y0 + rows[k] * cell
                    tri[k, 2] = h[rows[k], cols[k]]
                qx, qy, qz, region = _closest(px, py, pz, tri[0], tri[1], tri[2])
                gap = np.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2) - radius
                if gap > reach:
                    continue
                ids = (rows[0] * nx + cols[0], rows[1] * nx + cols[1], rows[2] * nx + cols[2])
                if region <= _VC:
                    kind[n], ku[n], kv[n] = _VERTEX, ids[region], 0
                elif region < _FACE:
                    e0, e1 = (0, 1) if region == _EAB else ((0, 2) if region == _EAC else (1, 2))
                    kind[n], ku[n], kv[n] = _EDGE, min(ids[e0], ids[e1]), max(ids[e0], ids[e1])
                else:
                    kind[n], ku[n], kv[n] = _TRIANGLE, r * nx + c, second
                pts[n, 0], pts[n, 1], pts[n, 2] = qx, qy, qz
                gaps[n] = gap
                n += 1
    # group the triangles by the feature their closest point is on (sorted keys, runs of equal ones)
    nv = ny * nx
    key = (kind[:n] * nv + ku[:n]) * nv + kv[:n]
    order = np.argsort(key)
    keep = np.zeros(n, np.bool_)
    a = 0
    while a < n:
        b = a
        while b + 1 < n and key[order[b + 1]] == key[order[a]]:
            b += 1
        first = order[a]
        need = 1 if kind[first] == _TRIANGLE else _sharing(kind[first], ku[first], kv[first], ny, nx)
        keep[first] = b - a + 1 >= need
        a = b + 1
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(gaps[idx])]
    return pts[idx], gaps[idx], len(idx)


def capacity_one_contact(normal: np.ndarray, mu: float, theta: np.ndarray) -> np.ndarray:
    """The largest |F_T|/F_z the foot can apply in each direction `theta` (rad, world) at one contact with
    unit `normal` (pointing from the ground to the ball) and Coulomb friction `mu`, under a vertical load.

    The foot pushes the ground with (m cos θ, m sin θ, -1) F_z; the ground's reaction R = F_z (-m cos θ,
    -m sin θ, 1) must lie in the friction cone about the normal: |R|² <= (1 + μ²) (R·n)², with R·n > 0.
    That is a quadratic in m; its larger root is the capacity (0 if even the vertical load slides: the
    contact is steeper than the friction angle)."""
    theta = np.asarray(theta, dtype=float)
    n = np.asarray(normal, dtype=float)
    k = 1.0 + mu * mu
    # R·n / F_z = b m + c, with b = -(n_x cos θ + n_y sin θ), c = n_z
    b = -(n[0] * np.cos(theta) + n[1] * np.sin(theta))
    c = n[2]
    # m² + 1 <= k (b m + c)²  <=>  (1 - k b²) m² - 2 k b c m + (1 - k c²) <= 0
    qa, qb, qc = 1.0 - k * b * b, -2.0 * k * b * c, 1.0 - k * c * c
    if not c > 0:
        return np.zeros_like(theta)
    held_vertically = qc <= 0  # m = 0 is inside the cone
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = np.sqrt(np.maximum(qb * qb - 4 * qa * qc, 0.0))
        root = np.where(qa > 0, (-qb + disc) / (2 * qa), np.inf)  # qa <= 0: no upper bound in this direction
    return np.where(held_vertically, np.maximum(root, 0.0), 0.0)


def sweep_label(capacity: np.ndarray, ramp_per_s: float, rotation_hz: float, start_rad: float, max_mu: float,
                period_s: float = 1e-3) -> tuple[float, bool]:
    """What the probe's tangential ramp reads against a contact of `capacity` (per direction, on an even grid
    over [0, 2π)): |F_T|/F_z grows at `ramp_per_s` while its direction turns at `rotation_hz` from
    `start_rad`, and the foot slips the first time the ramp exceeds the capacity where it points. Returns
    (μ_F, held): the ramp's value then, or `max_mu` and True if it never does."""
    cap = np.asarray(capacity, dtype=float)
    t = np.arange(1, int(np.ceil(max_mu / ramp_per_s / period_s)) + 1) * period_s
    m = np.minimum(max_mu, ramp_per_s * t)
    phi = np.mod(start_rad + 2 * np.pi * rotation_hz * t, 2 * np.pi)
    grid = np.linspace(0.0, 2 * np.pi, len(cap) + 1)
    c = np.interp(phi, grid, np.append(cap, cap[0]))
    over = np.flatnonzero(m > c)
    return (float(m[over[0]]), False) if len(over) else (float(max_mu), True)
