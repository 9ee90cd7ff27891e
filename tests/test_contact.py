"""Where the ball touches the terrain (contract.contact), against a brute-force search of the surface, and the
labels it gives on the virtual rig whatever path the foot took."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from contract.contact import (
    Surface,
    capacity,
    capacity_one_contact,
    sweep,
    sweep_contacts,
    sweep_directions,
)
from contract.leg import FOOT_RADIUS, HOME
from contract.probemaths import ProbeProtocol
from contract.terrain import Terrain, grid_triangles
from rig.config import RigConfig, SimConfig
from rig.experiment import Foothold, probe_session
from rig.kinematics import LegKinematics
from rig.sim.world import Simulation

R = FOOT_RADIUS
CELL = 0.002
AXIS = (np.arange(41) - 20) * CELL  # ±4 cm


def _surface(h: np.ndarray) -> Surface:
    return Surface(h, CELL, AXIS[0], AXIS[0], R)


def _samples(h: np.ndarray, per_edge: int = 24) -> np.ndarray:
    """Points on every triangle of the surface, `per_edge` subdivisions a side (the brute force)."""
    ny, nx = h.shape
    X, Y = np.meshgrid(AXIS[:nx], AXIS[:ny])
    v = np.stack([X.ravel(), Y.ravel(), h.ravel()], axis=-1)[grid_triangles(ny, nx)]
    u, w = np.meshgrid(np.linspace(0, 1, per_edge + 1), np.linspace(0, 1, per_edge + 1))
    keep = u + w <= 1 + 1e-12
    u, w = u[keep], w[keep]
    return (v[:, None, 0] * (1 - u - w)[None, :, None] + v[:, None, 1] * u[None, :, None]
            + v[:, None, 2] * w[None, :, None]).reshape(-1, 3)


def _brute_force(h: np.ndarray, centre: np.ndarray, reach: float) -> tuple[float, np.ndarray]:
    """The smallest gap of the ball at `centre` over the sampled surface, and the sampled points within
    `reach` of touching (where a contact can be)."""
    pts = _samples(h)
    gap = np.linalg.norm(pts - centre, axis=1) - R
    return float(gap.min()), pts[gap <= reach]


def _pressed(h: np.ndarray, centre: np.ndarray, depth: float) -> np.ndarray:
    """The ball lowered from `centre` until it presses `depth` into the surface (Newton steps on the brute
    force's gap: lowering by dz closes the gap by dz times the contact normal's z)."""
    pts = _samples(h)
    for _ in range(20):
        d = np.linalg.norm(pts - centre, axis=1)
        k = int(np.argmin(d))
        gap, nz = d[k] - R, (centre[2] - pts[k, 2]) / d[k]
        if abs(gap + depth) < 1e-8:
            break
        centre = centre - np.array([0.0, 0.0, (gap + depth) / nz])
    return centre


X, Y = np.meshgrid(AXIS, AXIS)
TERRAINS = {
    "plane tilted 20 deg": (np.tan(np.radians(20)) * X, 1),
    "V-groove of 2 x 30 deg": (np.tan(np.radians(30)) * np.abs(X), 2),
    "block edge (the ball hangs over it)": (np.where(X < 0.0, 0.01, 0.0), 1),  # 1 cm high, 5 mm out
    "square pit 2 cm wide": (np.where((np.abs(X) < 0.01) & (np.abs(Y) < 0.01), -0.01, 0.0), 4),
}


@pytest.mark.parametrize("name", TERRAINS)
def test_the_contact_set_is_where_a_brute_force_search_finds_the_surface_closest(name: str) -> None:
    h, contacts = TERRAINS[name]
    centre = np.array([0.005 if name.startswith("block") else 0.0, 0.001 if name.startswith("block") else 0.0, 0.05])
    centre = _pressed(h, centre, 1e-4)
    found = _surface(h).contacts(centre, reach=2e-4)
    best, near = _brute_force(h, centre, 2e-4)
    assert len(found) == contacts, found
    assert found.gaps.min() == pytest.approx(best, abs=2e-6)  # the sampling is finer than this
    for p, n, g in zip(found.points, found.normals, found.gaps, strict=True):
        assert np.linalg.norm(centre - p) - R == pytest.approx(g, abs=1e-12)
        assert np.allclose(n, (centre - p) / np.linalg.norm(centre - p))
        assert np.isclose(np.interp(p[0], AXIS, h[20]), p[2]) or name == "square pit 2 cm wide"
        # a local minimum: no sampled point near it is closer
        close = near[np.linalg.norm(near - p, axis=1) < 3e-3]
        assert (np.linalg.norm(close - centre, axis=1) - R >= g - 2e-6).all()
    # every sampled point that touches lies next to a contact found
    pressed = near[np.linalg.norm(near - centre, axis=1) - R < 0]
    nearest = np.min(np.linalg.norm(pressed[:, None] - found.points[None], axis=-1), axis=1)
    assert nearest.max() < 0.004


def test_on_flat_ground_the_ball_meets_one_vertical_contact_wherever_it_stands() -> None:
    """MuJoCo's own sphere-heightfield collision adds tilted contacts on the edges of the neighbouring cells
    (up to 5.6 deg at 4 mm cells); the surface's contact set has exactly one, straight up."""
    surface = Surface(np.zeros((76, 76)), 0.004, -0.15, -0.15, R)
    rng = np.random.default_rng(1)
    for x, y in rng.uniform(-0.1, 0.1, size=(200, 2)):
        found = surface.contacts(np.array([x, y, R - 3e-4]), reach=5e-4)
        assert len(found) == 1
        assert np.allclose(found.normals[0], [0, 0, 1], atol=1e-12) and found.gaps[0] == pytest.approx(-3e-4)


def test_the_simulation_presses_the_ball_on_flat_ground_straight_down() -> None:
    """The simulator's contacts are the contact set's: on flat ground every one of them is vertical."""
    cfg = RigConfig(sim=SimConfig(terrain="flat"))
    sim = Simulation(Terrain("flat", np.zeros((301, 301)), 0.001), cfg.sim, cfg.depth)
    kin = LegKinematics()
    for x in (0.0, 0.0013, 0.002, 0.0031):
        sim.set_joint_positions(kin.inverse(np.array([x, 0.0011, R - 2e-4]), HOME))
        sim.step(np.zeros(3))
        normals = [sim.data.contact[i].frame[:3].copy() for i in range(sim.data.ncon)]
        assert len(normals) == 1 and np.allclose(normals[0], [0, 0, 1], atol=1e-9), normals


def test_labels_on_flat_ground_do_not_depend_on_a_scan_before_them(tmp_path: Path) -> None:
    """The drives are off while the camera scans and the leg comes to rest on the terrain. Tared there, the
    contact force went into the F/T's bias and every label read 0.87-0.94 instead of 0.80."""
    footholds = [Foothold("a", 0.02, -0.03), Foothold("b", -0.04, 0.05)]
    cfg = RigConfig(sim=SimConfig(terrain="flat", friction=0.8))
    labels = {}
    for scan in (0, 10):
        _, results = probe_session(cfg, footholds, tmp_path / f"scan{scan}.mcap", scan_frames=scan, progress=False)
        labels[scan] = np.array([r.mu_f for r in results])
        assert [r.outcome for r in results] == ["slipped", "slipped"]
    print("labels without / with a scan:", labels)
    assert np.abs(labels[0] - 0.8).max() <= 0.02
    assert np.abs(labels[10] - 0.8).max() <= 0.02


def _lp_capacity(normals: np.ndarray, mu: float, theta: float, edges: int = 256) -> float:
    """The brute force of the capacity: the largest m for which forces in the contacts' friction cones (each a
    pyramid of `edges` generators) sum to the reaction (-m cos θ, -m sin θ, 1), by HiGHS."""
    from scipy.optimize import linprog

    gens = []
    phi = np.linspace(0, 2 * np.pi, edges, endpoint=False)
    for n in normals:
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        gens.append(n[None] + mu * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w))
    G = np.concatenate(gens).T  # (3, generators)
    # the ramp starts from the vertical load alone: if the cones cannot bear that, nothing after it counts
    # (the feasible m form an interval, the ray's cut through a convex cone)
    alone = linprog(np.zeros(G.shape[1]), A_eq=G, b_eq=[0.0, 0.0, 1.0], bounds=(0, None), method="highs")
    if alone.status != 0:
        return 0.0
    # variables: the generators' weights, then m; maximise m
    A = np.hstack([G, np.array([[np.cos(theta)], [np.sin(theta)], [0.0]])])
    res = linprog(np.r_[np.zeros(G.shape[1]), -1.0], A_eq=A, b_eq=[0.0, 0.0, 1.0], bounds=(0, None), method="highs")
    if res.status == 3:
        return np.inf
    return float(res.x[-1]) if res.status == 0 else 0.0  # infeasible: not even the vertical load


@pytest.mark.parametrize("name", TERRAINS)
def test_the_capacity_is_what_a_linear_programme_over_the_friction_cones_finds(name: str) -> None:
    h, _ = TERRAINS[name]
    centre = np.array([0.005 if name.startswith("block") else 0.0, 0.001 if name.startswith("block") else 0.0, 0.05])
    found = _surface(h).contacts(_pressed(h, centre, 1e-4), reach=2e-4)
    theta = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for mu in (0.3, 0.8):
        got = capacity(found.normals[None], mu, theta)[0]
        want = np.array([_lp_capacity(found.normals, mu, t) for t in theta])
        finite = np.isfinite(want) & (want < 50)
        assert np.allclose(got[finite], want[finite], rtol=5e-3, atol=1e-4), (mu, got, want)
        assert (got[~finite] > 20).all()
        if len(found) == 1:  # one contact: the closed form, and the capacity's minimum is the planar formula's
            alpha = np.arccos(found.normals[0, 2])
            assert got.min() == pytest.approx(max(0.0, np.tan(np.arctan(mu) - alpha)), abs=2e-3)


def _qhull_capacity(normals: np.ndarray, mu: float, theta: np.ndarray, samples: int = 64) -> np.ndarray:
    """The several-contact capacity as footprobe computed it before its hull was compiled: scipy's Qhull of the
    cones' sections and the facets' equations (the reference the compiled monotone chain replaces)."""
    from scipy.spatial import ConvexHull

    beta, phi = np.arctan(mu), np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    pts = []
    for n in normals:
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cos(beta) * n + np.sin(beta) * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * np.cross(n, u))
        pts.append(v[:, :2] / np.maximum(v[:, 2], 1e-3)[:, None])
    hull = ConvexHull(np.concatenate(pts))
    a, c0 = hull.equations[:, :2], hull.equations[:, 2]
    if (c0 > 0).any():
        return np.zeros(len(theta))
    dots = a @ -np.stack([np.cos(theta), np.sin(theta)])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(dots > 0, -c0[:, None] / dots, np.inf).min(axis=0)


def _random_contact_sets(rng: np.random.Generator, n: int) -> np.ndarray:
    """n footholds of one to four contacts around an upright normal (NaN-padded), some far enough apart that
    the vertical load slides."""
    out = np.full((n, 4, 3), np.nan)
    for i in range(n):
        base = rng.normal([0, 0, 1], [0.3, 0.3, 0.05])
        for k in range(rng.integers(1, 5)):
            v = base + rng.normal(0, 0.4, 3) * [1, 1, 0.3]
            v[2] = abs(v[2]) + 0.05
            out[i, k] = v / np.linalg.norm(v)
    return out


def test_the_compiled_hull_gives_qhulls_capacity_and_the_fused_sweep_the_sweep_of_it() -> None:
    """The several-contact capacity against Qhull's, and `sweep_contacts` (any count, a grid of frictions)
    against `sweep` of `capacity`, footholds of one contact and of none among them."""
    p = ProbeProtocol()
    rng = np.random.default_rng(11)
    normals = _random_contact_sets(rng, 300)
    normals[:5] = np.nan  # no contact
    mu = rng.uniform(0.1, 1.5, len(normals))
    theta = sweep_directions(p.start_direction_rad, p.rotation_hz)
    got = capacity(normals, mu, theta)
    many = np.flatnonzero(np.isfinite(normals[:, 1, 0]))
    want = np.array([_qhull_capacity(normals[i][np.isfinite(normals[i, :, 0])], mu[i], theta) for i in many])
    assert np.array_equal(np.isinf(got[many]), np.isinf(want)) and (want == 0).all(axis=1).any()
    finite = np.isfinite(want)
    assert np.allclose(got[many][finite], want[finite], rtol=1e-12, atol=1e-13)
    swept, _ = sweep(got, p.tangential_ramp_per_s, p.max_mu)
    fused = sweep_contacts(normals, mu, theta, p.tangential_ramp_per_s, p.max_mu)
    assert fused.shape == (len(normals), 1) and np.array_equal(fused[:, 0], swept, equal_nan=True)
    assert np.isnan(fused[:5]).all() and (fused[5:] == 0).any() and (fused[5:] == p.max_mu).any()
    grid = np.array([0.2, 0.7, 1.3])
    table = sweep_contacts(normals, grid[None], theta, p.tangential_ramp_per_s, p.max_mu)
    for j, m in enumerate(grid):
        assert np.array_equal(table[:, j], sweep(capacity(normals, m, theta), p.tangential_ramp_per_s, p.max_mu)[0],
                              equal_nan=True)


def test_the_sweep_reads_the_first_tick_the_ramp_exceeds_the_capacity() -> None:
    """Against a brute-force tick loop, as rig.probe runs the ramp."""
    p = ProbeProtocol()
    rng = np.random.default_rng(2)
    theta = sweep_directions(p.start_direction_rad, p.rotation_hz)
    caps = rng.uniform(0.05, 1.5, size=(40, len(theta)))
    got, held = sweep(caps, p.tangential_ramp_per_s, p.max_mu)
    for c, g, hd in zip(caps, got, held, strict=True):
        t, want = 0.0, None
        for j in range(1, 100_000):
            t = j * 1e-3
            m = min(p.max_mu, p.tangential_ramp_per_s * t)
            if m > c[(j - 1) % len(theta)]:
                want = m
                break
            if m >= p.max_mu and t > p.max_mu / p.tangential_ramp_per_s + 1.0:
                break
        assert (want is None) == hd
        assert g == pytest.approx(p.max_mu if want is None else want, abs=1e-9)


def test_the_compiled_one_contact_sweep_is_the_sweep_of_the_closed_form() -> None:
    """`sweep_contacts` at one contact fuses `capacity_one_contact` and `sweep` (the dense map's): the same
    numbers."""
    p = ProbeProtocol()
    rng = np.random.default_rng(3)
    a, phi = rng.uniform(0, 0.9, 500), rng.uniform(0, 2 * np.pi, 500)
    normals = np.stack([np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), np.cos(a)], axis=-1)
    mu = rng.uniform(0.2, 1.5, 500)
    theta = sweep_directions(p.start_direction_rad, p.rotation_hz)
    want, _ = sweep(capacity_one_contact(normals, mu, theta), p.tangential_ramp_per_s, p.max_mu)
    got = sweep_contacts(normals[:, None], mu, theta, p.tangential_ramp_per_s, p.max_mu)[:, 0]
    assert np.array_equal(got, want) and (want == 0).any() and (want == p.max_mu).any()


def test_the_forward_model_fits_the_friction_that_made_the_labels() -> None:
    """An sklearn estimator: fitted on labels the forward model itself made with μ 0.6, it finds 0.6."""
    from sklearn.base import clone

    from analysis.footholds import Footholds
    from analysis.forward import as_contacts, forward_mu_f
    from analysis.predictors import ForwardModel

    rng = np.random.default_rng(0)
    a, phi = rng.uniform(0, 0.4, 60), rng.uniform(0, 2 * np.pi, 60)
    normals = as_contacts(np.stack([np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), np.cos(a)], axis=-1))
    p = ProbeProtocol()
    mu = forward_mu_f(normals, 0.6, p)
    fh = Footholds(np.zeros((60, 2)), np.zeros((60, 1)), mu, contacts=normals, protocol=p)
    model = clone(ForwardModel(protocol=p)).fit(fh.matrix(ForwardModel.inputs), fh.mu)
    assert model.friction_ == pytest.approx(0.6, abs=0.003)
    assert np.abs(model.predict(fh.matrix(ForwardModel.inputs)) - mu).max() < 0.005


def test_a_hole_the_ball_cannot_touch_leaves_its_contacts_and_one_it_can_touch_leaves_none() -> None:
    """A 1 mm DEM of rough ground with a step: holes (an occlusion's shadow) and the DEM's edge beyond the ball's
    reach give the contacts of the whole DEM exactly; a hole under the ball gives none (its fallback predicts)."""
    from analysis.dem import Dem
    from analysis.forward import foothold_contacts

    rng = np.random.default_rng(3)
    ax = (np.arange(301) - 150) * 1e-3  # ±15 cm
    xx, yy = np.meshgrid(ax, ax)
    heights = 0.004 * np.sin(40 * xx) * np.cos(30 * yy) + np.where(xx > 0.012, 0.006, 0.0)
    heights += rng.normal(0, 3e-4, heights.shape)
    whole = Dem(heights, 1e-3, (ax[0], ax[0]))
    xy = np.array([[0.0, 0.0], [0.05, -0.03], [-0.06, 0.04]])
    reference = foothold_contacts(whole, xy)
    assert np.isfinite(reference[:, 0]).all()

    holed = heights.copy()
    for x, y in xy:  # a 6 mm hole 38-44 mm from each foothold, and one 1 mm cell under each ball's rim
        j, i = 150 + int(round(x * 1e3)), 150 + int(round(y * 1e3))
        holed[i - 3:i + 3, j + 38:j + 44] = np.nan
        holed[i + 12, j] = np.nan
    got = foothold_contacts(Dem(holed, 1e-3, (ax[0], ax[0])), xy)
    np.testing.assert_allclose(got, reference, rtol=0, atol=2e-3)  # one block's mean lost one of 36 cells
    assert np.isfinite(got[:, 0]).all()

    # a DEM that ends 37 mm from a foothold: the ball rests as on the whole DEM
    cut = Dem(heights[:, :188], 1e-3, (ax[0], ax[0]))
    np.testing.assert_array_equal(foothold_contacts(cut, xy[:1]), reference[:1])

    under = heights.copy()
    under[148:156, 150:158] = np.nan  # an 8 mm hole under the first foothold
    got = foothold_contacts(Dem(under, 1e-3, (ax[0], ax[0])), xy)
    assert np.isnan(got[0]).all() and np.isfinite(got[1:, 0]).all()


def test_the_contacts_of_the_same_dem_and_footholds_are_remembered_and_of_another_are_not() -> None:
    """`explore --compare` asks for the contacts of one scan's DEM once per strategy: the same contents give the
    same contacts (a caller changing its copy changes nothing), one height more gives the DEM's own."""
    from analysis.dem import Dem
    from analysis.forward import foothold_contacts, resting_contacts

    ax = (np.arange(121) - 60) * 1e-3
    xx, yy = np.meshgrid(ax, ax)
    heights = 0.004 * np.sin(60 * xx) * np.cos(50 * yy)
    xy = np.array([[0.0, 0.0], [0.01, -0.012]])
    first = foothold_contacts(Dem(heights, 1e-3, (ax[0], ax[0])), xy)
    first[:] = 0.0
    again = foothold_contacts(Dem(heights.copy(), 1e-3, (ax[0], ax[0])), xy.copy())
    np.testing.assert_array_equal(again, resting_contacts(Dem(heights, 1e-3, (ax[0], ax[0])), xy))
    bumped = heights.copy()
    bumped[60, 60] += 0.003  # a pebble under the first foothold
    other = foothold_contacts(Dem(bumped, 1e-3, (ax[0], ax[0])), xy)
    np.testing.assert_array_equal(other, resting_contacts(Dem(bumped, 1e-3, (ax[0], ax[0])), xy))
    assert not np.array_equal(other[0], again[0])
