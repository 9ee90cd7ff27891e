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

from contract.probemaths import CONTROL_PERIOD_S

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
        self._reach_cells = int(np.ceil((radius + max_reach) / cell)) + 1
        # the highest vertex within that window of each cell: a ball higher than it by the radius and the
        # reach touches nothing, and most queries (the foot in the air) end there
        self._top = ndimage.maximum_filter(self.h, size=2 * self._reach_cells + 1, mode="nearest")
        self._geometry = np.array([self.cell, self.x0, self.y0, self.radius, self._reach_cells])
        compile_kernels()

    def _window(self, centre: np.ndarray, reach: float) -> tuple[int, int, int, int] | None:
        """The grid rows and columns (i0, i1, j0, j1) whose triangles a ball at `centre` may touch within
        `reach`; None when it touches nothing (off the grid, or above everything around it)."""
        if reach > self.max_reach:
            raise ValueError(f"reach {reach} m is beyond this surface's max_reach {self.max_reach} m")
        i0, i1, j0, j1 = _window(self.h, self._top, self._geometry, centre[0], centre[1], centre[2], reach)
        return None if i0 < 0 else (i0, i1, j0, j1)

    def contacts(self, centre: np.ndarray, reach: float = 0.0) -> Contacts:
        """The contacts of a ball at `centre` (3,) whose gap is at most `reach` (m, at most `max_reach`)."""
        centre = np.asarray(centre, dtype=float)
        window = self._window(centre, reach)
        if window is None:
            return _NONE
        i0, i1, j0, j1 = window
        pts, gaps, n = _contacts(self.h, self.cell, self.x0, self.y0, self.radius, centre[0], centre[1], centre[2],
                                 reach, i0, i1, j0, j1)
        if n == 0:
            return _NONE
        normals = (centre - pts) / (gaps + self.radius)[:, None]
        return Contacts(pts, normals, gaps)

    def place_planes(self, centre: np.ndarray, reach: float, pos: np.ndarray, quat: np.ndarray,
                     parked: np.ndarray) -> int:
        """For the simulator, in place: row k of `pos` (k, 3) and `quat` (k, 4, w x y z) become the plane
        tangent at the k-th closest contact, +z along its normal; rows beyond the contacts are parked at
        `parked`. One compiled call per physics step, the window found inside it: the Python around the query
        (the window, numba's dispatch of 17 arguments) cost as much as the query."""
        if reach > self.max_reach:
            raise ValueError(f"reach {reach} m is beyond this surface's max_reach {self.max_reach} m")
        return _place_near(self.h, self._top, self._geometry, centre, reach, pos, quat, parked)


_compiled = False


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the kernels now, once per process: a twin process that met its
    first contact on the wall clock would stall for the compile (1-3 s) and its F/T stream with it."""
    global _compiled
    if not _compiled:
        pos, quat, h = np.zeros((1, 3)), np.zeros((1, 4)), np.zeros((2, 2))
        _place_near(h, h, np.array([1.0, 0.0, 0.0, 0.5, 1.0]), np.full(3, 0.5), 0.0, pos, quat, np.zeros(3))
        _compiled = True


@numba.njit(cache=True)
def _park(pos: np.ndarray, quat: np.ndarray, parked: np.ndarray, first: int) -> None:
    for k in range(first, pos.shape[0]):
        pos[k, 0], pos[k, 1], pos[k, 2] = parked[0], parked[1], parked[2]
        quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3] = 1.0, 0.0, 0.0, 0.0


@numba.njit(cache=True)
def _place_near(h: np.ndarray, top: np.ndarray, geometry: np.ndarray, centre: np.ndarray, reach: float,
                pos: np.ndarray, quat: np.ndarray, parked: np.ndarray) -> int:
    """`Surface.place_planes`, its window found inside."""
    px, py, pz = centre[0], centre[1], centre[2]
    i0, i1, j0, j1 = _window(h, top, geometry, px, py, pz, reach)
    if i0 < 0:
        _park(pos, quat, parked, 0)
        return 0
    return _place(h, geometry[0], geometry[1], geometry[2], geometry[3], px, py, pz, reach, i0, i1, j0, j1, pos,
                  quat, parked)


@numba.njit(cache=True)
def _window(h: np.ndarray, top: np.ndarray, geometry: np.ndarray, px: float, py: float, pz: float,
            reach: float) -> tuple[int, int, int, int]:
    """`Surface._window`; (-1, -1, -1, -1) for none. `geometry`: cell, x0, y0, radius, reach in cells."""
    cell, x0, y0, radius, w = geometry[0], geometry[1], geometry[2], geometry[3], int(geometry[4])
    ny, nx = h.shape
    j, i = int(np.rint((px - x0) / cell)), int(np.rint((py - y0) / cell))  # half to even, as Python's round()
    if not (0 <= i < ny and 0 <= j < nx) or pz - radius - reach > top[i, j]:
        return -1, -1, -1, -1
    return max(0, i - w), min(ny - 1, i + w), max(0, j - w), min(nx - 1, j + w)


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
# each time; as numpy array operations the same query took 340 us, ten times MuJoCo's whole step. The vertices
# are scalars, not rows of an array: a view per vertex made the query twice as slow (5.0 against 2.5 us).
@numba.njit(cache=True)
def _closest(px: float, py: float, pz: float, a0: float, a1: float, a2: float, b0: float, b1: float, b2: float,
             c0: float, c1: float, c2: float) -> tuple[float, float, float, int]:
    """The closest point on triangle (a, b, c) to p, and its region (Ericson 5.1.5)."""
    abx, aby, abz = b0 - a0, b1 - a1, b2 - a2
    acx, acy, acz = c0 - a0, c1 - a1, c2 - a2
    d1 = abx * (px - a0) + aby * (py - a1) + abz * (pz - a2)
    d2 = acx * (px - a0) + acy * (py - a1) + acz * (pz - a2)
    if d1 <= 0 and d2 <= 0:
        return a0, a1, a2, _VA
    d3 = abx * (px - b0) + aby * (py - b1) + abz * (pz - b2)
    d4 = acx * (px - b0) + acy * (py - b1) + acz * (pz - b2)
    if d3 >= 0 and d4 <= d3:
        return b0, b1, b2, _VB
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        t = d1 / (d1 - d3)
        return a0 + t * abx, a1 + t * aby, a2 + t * abz, _EAB
    d5 = abx * (px - c0) + aby * (py - c1) + abz * (pz - c2)
    d6 = acx * (px - c0) + acy * (py - c1) + acz * (pz - c2)
    if d6 >= 0 and d5 <= d6:
        return c0, c1, c2, _VC
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        t = d2 / (d2 - d6)
        return a0 + t * acx, a1 + t * acy, a2 + t * acz, _EAC
    va = d3 * d6 - d5 * d4
    if va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b0 + t * (c0 - b0), b1 + t * (c1 - b1), b2 + t * (c2 - b2), _EBC
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    return a0 + abx * v + acx * w, a1 + aby * v + acy * w, a2 + abz * v + acz * w, _FACE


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
    n = 0
    far2 = (radius + reach) ** 2
    for r in range(i0, i1):
        dy = max(0.0, abs(y0 + (r + 0.5) * cell - py) - 0.5 * cell)
        ya, yb = y0 + r * cell, y0 + (r + 1) * cell
        for c in range(j0, j1):
            # the cell is out of reach if even its highest corner, at its nearest point, is further than
            # the radius and the reach from the centre
            dx = max(0.0, abs(x0 + (c + 0.5) * cell - px) - 0.5 * cell)
            h00, h01, h10, h11 = h[r, c], h[r, c + 1], h[r + 1, c], h[r + 1, c + 1]
            dz = max(0.0, pz - max(max(h00, h01), max(h10, h11)))
            if dx * dx + dy * dy + dz * dz > far2:
                continue
            xa, xb = x0 + c * cell, x0 + (c + 1) * cell
            for second in range(2):
                # grid_triangles: (r,c) (r,c+1) (r+1,c), then (r,c+1) (r+1,c+1) (r+1,c); vertex ids r nx + c
                if second == 0:
                    qx, qy, qz, region = _closest(px, py, pz, xa, ya, h00, xb, ya, h01, xa, yb, h10)
                    id0, id1, id2 = r * nx + c, r * nx + c + 1, (r + 1) * nx + c
                else:
                    qx, qy, qz, region = _closest(px, py, pz, xb, ya, h01, xb, yb, h11, xa, yb, h10)
                    id0, id1, id2 = r * nx + c + 1, (r + 1) * nx + c + 1, (r + 1) * nx + c
                gap = np.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2) - radius
                if gap > reach:
                    continue
                if region <= _VC:
                    kind[n], ku[n], kv[n] = _VERTEX, id0 if region == _VA else (id1 if region == _VB else id2), 0
                elif region < _FACE:
                    e0, e1 = (id0, id1) if region == _EAB else ((id0, id2) if region == _EAC else (id1, id2))
                    kind[n], ku[n], kv[n] = _EDGE, min(e0, e1), max(e0, e1)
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


def capacity_one_contact(normal: np.ndarray, mu: float | np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The largest |F_T|/F_z the foot can apply in each direction `theta` (rad, world) at one contact with
    unit `normal` (..., 3: pointing from the ground to the ball; leading axes broadcast against `theta`'s
    last) and Coulomb friction `mu`, under a vertical load.

    The foot pushes the ground with (m cos θ, m sin θ, -1) F_z; the ground's reaction R = F_z (-m cos θ,
    -m sin θ, 1) must lie in the friction cone about the normal: |R|² <= (1 + μ²) (R·n)², with R·n > 0.
    That is a quadratic in m; its larger root is the capacity. 0 where even the vertical load slides (the
    contact is steeper than the friction angle); inf where the foot pushes into a slope no friction limits."""
    n = np.asarray(normal, dtype=float)
    theta = np.asarray(theta, dtype=float)
    k = 1.0 + np.asarray(mu, dtype=float)[..., None] ** 2
    nx, ny, nz = n[..., 0, None], n[..., 1, None], n[..., 2, None]
    # R·n / F_z = b m + c, with b = -(n_x cos θ + n_y sin θ), c = n_z
    b = -(nx * np.cos(theta) + ny * np.sin(theta))
    c = nz
    # m² + 1 <= k (b m + c)²  <=>  (1 - k b²) m² - 2 k b c m + (1 - k c²) <= 0
    qa, qb, qc = 1.0 - k * b * b, -2.0 * k * b * c, 1.0 - k * c * c
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = np.sqrt(np.maximum(qb * qb - 4 * qa * qc, 0.0))
        root = np.where(qa > 0, (-qb + disc) / (2 * qa), np.inf)  # qa <= 0: no upper bound in this direction
    held = (c > 0) & (qc <= 0)  # m = 0, the vertical load alone, is inside the cone
    return np.where(held, np.maximum(root, 0.0), 0.0)


def capacity(normals: np.ndarray, mu: float | np.ndarray, theta: np.ndarray, samples: int = 64) -> np.ndarray:
    """What the contacts of each foothold bear per direction: (n, D) from `normals` (n, K, 3), NaN rows
    for fewer than K contacts, the friction `mu` (scalar or (n,)) and the directions `theta` (D,).

    One contact: :func:`capacity_one_contact`. Several: the ground can push with any sum of forces from their
    friction cones, so the reactions it can give, cut at F_z = 1, are the convex hull of the cones' sections
    (ellipses, each drawn with `samples` points); the capacity towards θ is how far that hull reaches
    opposite θ (the hull's radial function). 0 in every direction where the hull leaves out the vertical
    load itself: the foothold gives way under F_z alone. No contact at all: NaN."""
    normals = np.asarray(normals, dtype=float)
    theta = np.asarray(theta, dtype=float)
    mu_n = np.broadcast_to(np.asarray(mu, dtype=float), (len(normals),))
    count = np.isfinite(normals[..., 0]).sum(axis=1)
    out = np.full((len(normals), len(theta)), np.nan)
    one = count == 1
    if one.any():
        out[one] = capacity_one_contact(normals[one, 0], mu_n[one], theta)
    for i in np.flatnonzero(count > 1):
        out[i] = _hull_capacity(normals[i, : count[i]], float(mu_n[i]), theta, samples)
    return out


# the friction cones' sections on the plane z = 1: a cone's own axis for its circle's frame, unless it is nearly x
AXIS_NEARLY = 0.9
MIN_CONE_Z = 1e-3  # a cone reaching below the horizontal: its section runs off, far out; cut there
CAPACITY_CAP = 1e6  # a capacity beyond any ramp (an upright contact's): finite, so the turn count stays an integer


def _hull_capacity(normals: np.ndarray, mu: float, theta: np.ndarray, samples: int) -> np.ndarray:
    out = _hull_reach(np.ascontiguousarray(normals, dtype=float), float(mu), theta, samples)
    if np.isnan(out[0]):  # degenerate (identical contacts): the first one alone
        return capacity_one_contact(normals[0], mu, theta)
    return out


# The cones' sections and their convex hull compiled rather than scipy's Qhull: the forward model's fit calls
# this once per foothold and friction tried (10^5 times in a calibrated prediction), and Qhull's call with
# the sections' numpy set-up cost ~1 ms each, 90% of `footprobe predict`. In 2-D a hull is the monotone chain.
@numba.njit(cache=True)
def _hull_reach(normals: np.ndarray, mu: float, theta: np.ndarray, samples: int) -> np.ndarray:
    """:func:`_hull_capacity` for K contacts (K, 3): the reach of the cones' sections' hull opposite each θ;
    all NaN where the hull is degenerate (fewer than three corners), 0 where it leaves out the origin."""
    k, d = normals.shape[0], len(theta)
    beta = np.arctan(mu)
    cb, sb = np.cos(beta), np.sin(beta)
    pts = np.empty((k * samples, 2))
    for c in range(k):
        nx, ny, nz = normals[c, 0], normals[c, 1], normals[c, 2]
        if abs(nx) < AXIS_NEARLY:  # u = n x (1, 0, 0)
            ux, uy, uz = 0.0, nz, -ny
        else:  # u = n x (0, 1, 0)
            ux, uy, uz = -nz, 0.0, nx
        norm = np.sqrt(ux * ux + uy * uy + uz * uz)
        ux, uy, uz = ux / norm, uy / norm, uz / norm
        wx, wy, wz = ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux
        for s in range(samples):
            phi = 2 * np.pi * s / samples
            cp, sp = np.cos(phi), np.sin(phi)
            vx = cb * nx + sb * (cp * ux + sp * wx)
            vy = cb * ny + sb * (cp * uy + sp * wy)
            vz = max(cb * nz + sb * (cp * uz + sp * wz), MIN_CONE_Z)
            pts[c * samples + s, 0] = vx / vz
            pts[c * samples + s, 1] = vy / vz
    hull = _monotone_chain(pts)
    out = np.full(d, np.nan)
    m = len(hull)
    if m < 3:
        return out
    out[:] = np.inf
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    for e in range(m):  # counter-clockwise: the outward normal of edge p -> q is (dy, -dx)
        px, py = pts[hull[e], 0], pts[hull[e], 1]
        qx, qy = pts[hull[(e + 1) % m], 0], pts[hull[(e + 1) % m], 1]
        ax, ay = qy - py, px - qx
        norm = np.sqrt(ax * ax + ay * ay)
        ax, ay = ax / norm, ay / norm
        c0 = -(ax * px + ay * py)  # a.x + c0 <= 0 inside
        if c0 > 0:  # the origin, the vertical load, is outside
            out[:] = 0.0
            return out
        for j in range(d):
            dot = -(ax * cos_t[j] + ay * sin_t[j])  # the reaction opposes the push
            if dot > 0:
                out[j] = min(out[j], -c0 / dot)
    return out


@numba.njit(cache=True)
def _monotone_chain(pts: np.ndarray) -> np.ndarray:
    """The indices of the convex hull's corners of 2-D points, counter-clockwise (Andrew's monotone chain;
    collinear points left out)."""
    by_y = np.argsort(pts[:, 1], kind="mergesort")
    order = by_y[np.argsort(pts[by_y, 0], kind="mergesort")]  # by x, then y
    n = len(order)
    hull = np.empty(2 * n, dtype=np.int64)
    h = 0
    for r in range(n):  # the lower chain, left to right
        h = _push(pts, hull, h, 2, order[r])
    lower = h + 1
    for r in range(n - 2, -1, -1):  # the upper one, back
        h = _push(pts, hull, h, lower, order[r])
    return hull[: h - 1]


@numba.njit(cache=True)
def _push(pts: np.ndarray, hull: np.ndarray, h: int, floor: int, i: int) -> int:
    """Point i onto the chain hull[:h], after the corners it makes turn right or run straight on."""
    while h >= floor and _turn(pts, hull[h - 2], hull[h - 1], i) <= 0:
        h -= 1
    hull[h] = i
    return h + 1


@numba.njit(cache=True)
def _turn(pts: np.ndarray, a: int, b: int, c: int) -> float:
    """> 0 where a -> b -> c turns left."""
    bx, by, cx, cy = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1], pts[c, 0] - pts[a, 0], pts[c, 1] - pts[a, 1]
    return float(bx * cy - by * cx)


def sweep_directions(start_rad: float, rotation_hz: float, period_s: float = CONTROL_PERIOD_S) -> np.ndarray:
    """The directions of the tangential force over one turn of the probe's ramp, one per control tick from
    the ramp's first (t = period), as `rig.probe` turns it: D = 1 / (rotation_hz period) directions."""
    if rotation_hz <= 0:
        return np.array([start_rad])
    d = max(1, int(round(1.0 / (rotation_hz * period_s))))
    return start_rad + 2 * np.pi * np.arange(1, d + 1) / d


def sweep(capacity_at: np.ndarray, ramp_per_s: float, max_mu: float,
          period_s: float = CONTROL_PERIOD_S) -> tuple[np.ndarray, np.ndarray]:
    """What the probe's tangential ramp reads against footholds of capacity `capacity_at` (n, D), sampled at
    `sweep_directions`: |F_T|/F_z grows by ramp_per_s·period each tick while its direction steps through the D
    directions, and the foot slips the first time the ramp exceeds the capacity where it points.

    Returns (μ_F, held) per foothold: the ramp's value at that tick, or `max_mu` and True where it never
    exceeds it (0 where the vertical load alone slides; NaN where there is no capacity)."""
    cap = np.asarray(capacity_at, dtype=float)
    d = cap.shape[1]
    step = ramp_per_s * period_s
    # direction k points at ticks j = k + 1 + turn d; the first turn whose ramp exceeds its capacity
    k = np.arange(d)[None, :]
    with np.errstate(invalid="ignore", over="ignore"):
        turn = np.maximum(0.0, np.floor((np.minimum(cap, CAPACITY_CAP) / step - k - 1) / d) + 1)
        tick = np.where(np.isfinite(cap), k + 1 + turn * d, np.inf)
    first = tick.min(axis=1)
    held = ~(cap < max_mu).any(axis=1)
    mu_f = np.where(held, max_mu, np.minimum(max_mu, first * step))
    mu_f = np.where((cap <= 0).all(axis=1), 0.0, mu_f)
    known = ~np.isnan(cap).any(axis=1)  # inf is known: a direction no friction limits, where the foot never slips
    return np.where(known, mu_f, np.nan), held & known


def sweep_label(capacity_curve: np.ndarray, ramp_per_s: float, rotation_hz: float, start_rad: float, max_mu: float,
                period_s: float = CONTROL_PERIOD_S) -> tuple[float, bool]:
    """:func:`sweep` for one foothold whose capacity is given on an even grid over [0, 2π) (interpolated to the
    sweep's directions)."""
    cap = np.asarray(capacity_curve, dtype=float)
    grid = np.linspace(0.0, 2 * np.pi, len(cap) + 1)
    at = np.interp(np.mod(sweep_directions(start_rad, rotation_hz, period_s), 2 * np.pi), grid, np.append(cap, cap[0]))
    mu_f, held = sweep(at[None], ramp_per_s, max_mu, period_s)
    return float(mu_f[0]), bool(held[0])


@numba.njit(cache=True)
def _one_contact(nx: float, ny: float, nz: float, mu: float, cos_t: np.ndarray, sin_t: np.ndarray, step: float,
                 max_mu: float) -> float:
    """μ_F of the sweep (directions cos_t, sin_t) at one contact: `capacity_one_contact` and `sweep` fused (no
    (n, D) capacity array: a dense map has a million footholds of one contact)."""
    d = len(cos_t)
    k = 1.0 + mu * mu
    qc = 1.0 - k * nz * nz
    if not (nz > 0 and qc <= 0):
        return 0.0 if nz == nz else np.nan  # the vertical load alone slides (NaN normal: unknown)
    first = np.inf
    for j in range(d):
        b = -(nx * cos_t[j] + ny * sin_t[j])
        qa, qb = 1.0 - k * b * b, -2.0 * k * b * nz
        if qa <= 0:
            continue  # unbounded in this direction
        cap = (-qb + np.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa)
        if cap >= max_mu:
            continue
        turn = max(0.0, np.floor((cap / step - j - 1) / d) + 1)
        first = min(first, j + 1 + turn * d)
    return max_mu if first == np.inf else min(max_mu, first * step)


@numba.njit(cache=True)
def _sweep_capacity(cap: np.ndarray, step: float, max_mu: float) -> float:
    """:func:`sweep` for one foothold's capacity (D,), compiled."""
    d = len(cap)
    first, held, slides = np.inf, True, True
    for k in range(d):
        c = cap[k]
        if np.isnan(c):
            return np.nan
        held = held and not c < max_mu
        slides = slides and c <= 0
        if np.isfinite(c):
            turn = max(0.0, np.floor((min(c, CAPACITY_CAP) / step - k - 1) / d) + 1)
            first = min(first, k + 1 + turn * d)
    if slides:
        return 0.0
    return max_mu if held else min(max_mu, first * step)


@numba.njit(cache=True)
def _sweep_contacts(normals: np.ndarray, counts: np.ndarray, mu: np.ndarray, theta: np.ndarray, step: float,
                    max_mu: float, samples: int) -> np.ndarray:
    n, m = mu.shape
    out = np.full((n, m), np.nan)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    for i in range(n):
        if counts[i] == 0:
            continue
        for j in range(m):
            if counts[i] > 1:
                reach = _hull_reach(normals[i, : counts[i]], mu[i, j], theta, samples)
                if not np.isnan(reach[0]):
                    out[i, j] = _sweep_capacity(reach, step, max_mu)
                    continue
            # one contact, or several that make no hull (identical): the first one alone
            out[i, j] = _one_contact(normals[i, 0, 0], normals[i, 0, 1], normals[i, 0, 2], mu[i, j], cos_t, sin_t,
                                     step, max_mu)
    return out


def sweep_contacts(normals: np.ndarray, mu: float | np.ndarray, theta: np.ndarray, ramp_per_s: float,
                   max_mu: float, period_s: float = CONTROL_PERIOD_S, samples: int = 64) -> np.ndarray:
    """:func:`sweep` of :func:`capacity` fused and compiled, for footholds of any number of contacts (n, K, 3),
    NaN-padded, and any number of frictions each: `mu` (n, m), or what broadcasts to it ((n,) for one each,
    (1, m) for the same m for all: the forward model's fit tries a grid). Returns μ_F (n, m); NaN where a
    foothold has no contact."""
    normals = np.ascontiguousarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    mu = mu[:, None] if mu.ndim == 1 else mu
    # always a writable copy: a broadcast view of one row stays read-only, a type of its own to numba (compiled
    # at run time once more, after `python -m rig.kernels`)
    mu_nm = np.array(np.broadcast_to(mu, (len(normals), mu.shape[-1])), dtype=float, order="C")
    counts = np.isfinite(normals[..., 0]).sum(axis=1).astype(np.int64)
    return _sweep_contacts(normals, counts, mu_nm, np.asarray(theta, dtype=float), ramp_per_s * period_s,
                           float(max_mu), samples)
