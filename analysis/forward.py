"""The probe's forward model: from a foothold's geometry, a friction and the protocol, the μ_F the probe reads.

1. Where the ball rests (:func:`foothold_contacts`): lowered onto the DEM's triangle surface at the foothold
   until it touches, its contacts are the points within `tolerance` of touching (`contract.contact`): one
   on a slope, two in a valley or against an edge, more in a pit; each with its normal.
2. What the contacts bear per direction (`contract.contact.capacity`): the largest |F_T|/F_z Coulomb
   friction at those contacts balances under the vertical load.
3. The protocol's sweep (`contract.contact.sweep`): the first tick at which the growing, turning ramp
   exceeds the capacity in the direction it points.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from analysis.dem import Dem
from contract.contact import Contacts, Surface, capacity, sweep_contacts, sweep_directions
from contract.leg import FOOT_RADIUS
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol

MAX_CONTACTS = 4
# on a DEM from depth: its noise averaged over 6 mm blocks, a point within 1 mm shares the load (chosen on the
# bench's natural sessions, analysis.prediction.PredictParams says how)
DEM_CONTACT_CELL_M = 0.006
DEM_CONTACT_TOLERANCE_M = 1e-3
# The scales the contacts on a DEM may be read at, (block width, tolerance): which one fits a DEM depends on its
# noise and its relief, so `footprobe predict` chooses among them by cross-validation inside the training
# footholds (analysis.predictors.choose_contact_scale); the fixed default above is one of them.
CONTACT_SCALES: tuple[tuple[float, float], ...] = tuple(
    (cell, tolerance) for cell in (0.004, 0.006, 0.008) for tolerance in (5e-4, 1e-3, 2e-3))
DEM_SETTLE_FRICTION = 0.8  # a ball put down on a DEM slides under this friction until it rests (rubber on wood)
SIM_CONTACT_TOLERANCE_M = 2e-4  # the simulated ball presses ~0.1 mm in under F_zmax: within this it shares the load
SETTLE_STEP_M = 5e-4
# A settling slide longer than this goes on into the normal ramp and past its slip distance: slipped_normal.
# Chosen on the bench's sessions (forward_oracle MAE, natural A / B / blocks: 1 mm 0.038 / 0.028 / 0.096,
# 5 mm 0.037 / 0.028 / 0.047, 2 cm 0.066 / 0.038 / 0.070)
SETTLE_SLIP_M = 0.005
REST_ITERATIONS = 60  # Newton steps lowering the ball; one that has not touched by then never will (None)
REST_GAP_M = 1e-7  # touching: the closest contact's gap under this (a ten-thousandth of the DEM's noise)
MIN_REST_NZ = 0.05  # a contact steeper than 87 deg closes its gap slowly: step down as if it were this steep at most
_UP = np.zeros(1)  # any one direction: a contact set that bears some F_T bears F_z alone


def foothold_contacts(dem: Dem, xy: np.ndarray, radius: float = FOOT_RADIUS,
                      tolerance: float = DEM_CONTACT_TOLERANCE_M, cell_m: float = DEM_CONTACT_CELL_M,
                      settle_mu: float | np.ndarray = DEM_SETTLE_FRICTION,
                      max_contacts: int = MAX_CONTACTS) -> np.ndarray:
    """:func:`resting_contacts`, remembered for the last few DEMs and footholds by their contents: `footprobe
    explore --compare` runs every strategy on the same scan's DEM and lattice (a second each, of a session's
    seven at 20 probes)."""
    xy = np.ascontiguousarray(np.atleast_2d(np.asarray(xy, dtype=float)).reshape(-1, 2))
    settle = np.ascontiguousarray(np.broadcast_to(np.asarray(settle_mu, dtype=float), (len(xy),)))
    digest = hashlib.blake2b(digest_size=16)
    for part in (np.ascontiguousarray(dem.heights), xy, settle,
                 np.array([dem.cell_size, *dem.origin, radius, tolerance, cell_m, max_contacts, *dem.heights.shape])):
        digest.update(part.tobytes())
    key = digest.digest()
    if key not in _CONTACTS_SEEN:
        _CONTACTS_SEEN[key] = resting_contacts(dem, xy, radius, tolerance, cell_m, settle, max_contacts)
        while len(_CONTACTS_SEEN) > _CONTACTS_KEPT:
            _CONTACTS_SEEN.popitem(last=False)
    _CONTACTS_SEEN.move_to_end(key)
    return _CONTACTS_SEEN[key].copy()


_CONTACTS_KEPT = 8
_CONTACTS_SEEN: OrderedDict[bytes, np.ndarray] = OrderedDict()


def resting_contacts(dem: Dem, xy: np.ndarray, radius: float = FOOT_RADIUS,
                     tolerance: float = DEM_CONTACT_TOLERANCE_M, cell_m: float = DEM_CONTACT_CELL_M,
                     settle_mu: float | np.ndarray = DEM_SETTLE_FRICTION,
                     max_contacts: int = MAX_CONTACTS) -> np.ndarray:
    """The contact normals (n, max_contacts, 3) of a ball resting at each foothold (x, y) on the DEM's surface,
    closest first, NaN-padded; all NaN where a block the ball can touch (its radius and the settle's slide) is
    a hole in the DEM or off it.

    Where the contacts cannot bear the vertical load with friction `settle_mu` (a ball put down on a block's
    edge), the ball slides as the probe's settle lets it, downhill along its contacts' mean normal in 0.5 mm
    steps, until they can: the foothold is then where it came to rest. A ball that slides further than
    `SETTLE_SLIP_M` keeps its first contacts, which bear nothing: it slips in the normal ramp.

    The surface is the DEM averaged over `cell_m` blocks: a 4 cm ball does not feel finer relief, and a 1 mm
    DEM from depth carries noise whose local slopes are tens of degrees."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float)).reshape(-1, 2)
    out = no_contacts(len(xy), max_contacts)
    h, cell = dem.heights, dem.cell_size
    f = max(1, int(round(cell_m / cell)))
    coarse = f * cell
    w = (int(np.ceil((radius + SETTLE_SLIP_M) / coarse)) + 2) * f  # DEM cells each side, whole blocks
    size = 2 * w + f
    # the blocks the ball can touch: its radius, the settle's slide and one step past it, and the two blocks
    # whose triangles reach in; holes beyond them cannot change where it rests
    offsets = (np.arange(size // f) * f + 0.5 * (f - 1) - w) * cell
    touch = np.hypot(*np.meshgrid(offsets, offsets)) <= radius + SETTLE_SLIP_M + SETTLE_STEP_M + 2 * coarse
    settle = np.broadcast_to(np.asarray(settle_mu, dtype=float), (len(xy),))
    for n, (x, y) in enumerate(xy):
        j, i = int(round((x - dem.origin[0]) / cell)), int(round((y - dem.origin[1]) / cell))
        i0, j0 = i - w, j - w
        blocks = _blocks(h, i0, j0, size, f, touch)
        if blocks is None:
            continue
        x0 = dem.origin[0] + (j0 + 0.5 * (f - 1)) * cell
        y0 = dem.origin[1] + (i0 + 0.5 * (f - 1)) * cell
        surface = Surface(blocks, coarse, x0, y0, radius, max_reach=max(tolerance, 3 * coarse))
        found = _settled(surface, x, y, float(blocks.max()) + radius + 2 * coarse, tolerance, float(settle[n]))
        if found is not None and len(found):
            k = min(len(found), max_contacts)
            out[n, :k] = found.normals[:k]
    return out


def _blocks(h: np.ndarray, i0: int, j0: int, size: int, f: int, touch: np.ndarray) -> np.ndarray | None:
    """The DEM's (size, size) window at rows i0, columns j0 as the means of f x f blocks; None where a block the
    ball can touch (`touch`) has no height. A block partly in a hole is the mean of what it has; a block out of
    reach that is a hole, or off the DEM, takes the window's lowest height (any height not above the surface
    the ball rests on reads the same)."""
    rows, cols = slice(max(i0, 0), min(i0 + size, h.shape[0])), slice(max(j0, 0), min(j0 + size, h.shape[1]))
    patch = h[rows, cols]
    if patch.shape == (size, size) and np.isfinite(patch).all():
        return patch.reshape(size // f, f, size // f, f).mean(axis=(1, 3))
    window = np.full((size, size), np.nan)
    window[rows.start - i0:rows.stop - i0, cols.start - j0:cols.stop - j0] = patch
    cells = window.reshape(size // f, f, size // f, f)
    found = np.isfinite(cells).sum(axis=(1, 3))
    blocks = np.where(found > 0, np.where(np.isfinite(cells), cells, 0.0).sum(axis=(1, 3)) / np.maximum(found, 1),
                      np.nan)
    if not np.isfinite(blocks[touch]).all():
        return None
    return np.where(np.isfinite(blocks), blocks, blocks[touch].min())


def scaled_contacts(dem: Dem, xy: np.ndarray, scales: Sequence[tuple[float, float]] = CONTACT_SCALES,
                    radius: float = FOOT_RADIUS, settle_mu: float = DEM_SETTLE_FRICTION) -> np.ndarray:
    """:func:`foothold_contacts` at each (block width, tolerance) of `scales`: (n, scales, max_contacts, 3)."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float)).reshape(-1, 2)
    out = np.full((len(xy), len(scales), MAX_CONTACTS, 3), np.nan)
    for k, (cell, tolerance) in enumerate(scales):
        out[:, k] = foothold_contacts(dem, xy, radius, tolerance, cell, settle_mu)
    return out


def _settled(surface: Surface, x: float, y: float, z: float, tolerance: float, mu: float) -> Contacts | None:
    """The contacts where the ball comes to rest from (x, y), sliding while they cannot bear F_z alone."""
    travelled = 0.0
    first = None
    while True:
        centre = _rest(surface, x, y, z)
        if centre is None:
            return None
        found = surface.contacts(centre, reach=tolerance)
        first = found if first is None else first
        if travelled > SETTLE_SLIP_M:
            return first  # slid on into the normal ramp: its first contacts, which bear nothing
        if not len(found) or capacity(found.normals[None], mu, _UP)[0, 0] > 0:
            return found
        downhill = found.normals.sum(axis=0)[:2]
        norm = float(np.hypot(*downhill))
        if norm < 1e-9:
            return found
        x, y = x + SETTLE_STEP_M * downhill[0] / norm, y + SETTLE_STEP_M * downhill[1] / norm
        travelled += SETTLE_STEP_M


def _rest(surface: Surface, x: float, y: float, z: float) -> np.ndarray | None:
    """The ball's centre at (x, y) lowered from height z until it touches the surface (Newton steps on the
    closest contact's gap: lowering by dz closes it by dz n_z)."""
    centre = np.array([x, y, z])
    reach = surface.max_reach
    for _ in range(REST_ITERATIONS):
        found = surface.contacts(centre, reach=reach)
        if not len(found):
            centre[2] -= 0.5 * reach  # still above everything in reach: step down
            continue
        gap, nz = float(found.gaps[0]), float(found.normals[0, 2])
        if abs(gap) < REST_GAP_M:
            return centre
        centre[2] -= gap / max(nz, MIN_REST_NZ)
    return None


def forward_mu_f(normals: np.ndarray, mu: float | np.ndarray, protocol: ProbeProtocol,
                 period_s: float = CONTROL_PERIOD_S) -> np.ndarray:
    """μ_F the probe reads at footholds with these contacts (n, K, 3) and friction `mu` (scalar or (n,)):
    the sweep of `protocol` against their capacity. NaN where a foothold has no contact."""
    normals = np.asarray(normals, dtype=float)
    mu_n = np.broadcast_to(np.asarray(mu, dtype=float), (len(normals),))
    return forward_table(normals, mu_n[:, None], protocol, period_s)[:, 0]


def forward_table(normals: np.ndarray, mu: np.ndarray, protocol: ProbeProtocol,
                  period_s: float = CONTROL_PERIOD_S) -> np.ndarray:
    """:func:`forward_mu_f` for m frictions each: `mu` (n, m), or (1, m) for the same ones at every foothold
    (the forward model's fit tries a grid of them); (n, m) μ_F."""
    theta = sweep_directions(protocol.start_direction_rad, protocol.rotation_hz, period_s)
    return sweep_contacts(normals, mu, theta, protocol.tangential_ramp_per_s, protocol.max_mu, period_s)


def normal_map(foot: Dem) -> np.ndarray:
    """(ny, nx, 3): the contact normal of every cell's foothold from the foot surface (the ball's lowest point
    where it rests, `analysis.dem.foot_surface`), on the corners the feature maps use (as
    `analysis.footholds.slope_map`). One contact per foothold: where the ball rests on two or more (a
    crease of the foot surface), the differences across the crease give their mean. The dense map's
    approximation; probed footholds get their whole contact set (:func:`foothold_contacts`)."""
    h = foot.heights
    gy, gx = np.gradient(h, foot.cell_size)
    n = np.stack([-gx, -gy, np.ones_like(h)], axis=-1)
    corners = np.full((*h.shape, 3), np.nan)
    corners[1:, 1:] = 0.25 * (n[1:, 1:] + n[:-1, 1:] + n[1:, :-1] + n[:-1, :-1])
    return corners / np.linalg.norm(corners, axis=-1, keepdims=True)


def no_contacts(n: int, max_contacts: int = MAX_CONTACTS) -> np.ndarray:
    """Contact sets for n footholds whose contacts are not known (all NaN)."""
    return np.full((n, max_contacts, 3), np.nan)


def as_contacts(normals: np.ndarray, max_contacts: int = MAX_CONTACTS) -> np.ndarray:
    """(n, 3) single-contact normals as the (n, max_contacts, 3) NaN-padded contact sets the models take."""
    out = no_contacts(len(normals), max_contacts)
    out[:, 0] = normals
    return out
