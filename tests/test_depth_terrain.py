"""Depth camera twin (MuJoCo EGL and the open3d fallback), Kinect noise, terrains."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from contract.pinhole import camera_pose
from contract.terrain import load_terrain
from rig.camera.base import intrinsics
from rig.camera.config import DepthConfig
from rig.config import SimConfig
from rig.sim.camera import VirtualDepthCamera, kinect_noise
from rig.sim.world import Simulation


def back_project(z: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    return cam @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize("device", ["mujoco", "raycast"])
def test_rendered_depth_lies_on_the_terrain(device: str) -> None:
    terrain = load_terrain("blocks", seed=3)
    cfg = DepthConfig(kind=device)
    sim = Simulation(terrain, SimConfig(), cfg)
    cam = VirtualDepthCamera(cfg, sim, camera_pose(cfg.height_above_terrain_m), gl=device == "mujoco")
    cam.connect()
    try:
        assert cam.backend.startswith("mujoco" if device == "mujoco" else "open3d")
        z = cam.true_depth()
        pts = back_project(z, intrinsics(cfg), cam.T)
        ok = np.isfinite(z)
        err = pts[..., 2][ok] - terrain.height_at(pts[..., 0][ok], pts[..., 1][ok])
        assert 0.1 < ok.mean() < 0.3
        # blocks have vertical steps: rays there hit a wall the bilinear lookup blurs
        assert np.nanmedian(np.abs(err)) < 1e-4 and np.nanpercentile(np.abs(err), 95) < 2e-3
    finally:
        cam.disconnect()


def test_kinect_noise_matches_nguyen_2012() -> None:
    rng = np.random.default_rng(0)
    for z in (0.5, 0.75, 1.0):
        noisy = kinect_noise(np.full(200_000, z), rng)
        expected = 0.0012 + 0.0019 * (z - 0.4) ** 2
        step = z * z / (0.075 * 580 * 8)  # disparity quantisation step
        assert abs(np.mean(noisy) - z) < 2e-4
        assert np.std(noisy) == pytest.approx(np.sqrt(expected**2 + step**2 / 12), rel=0.15)
        assert len(np.unique(np.round(noisy, 7))) < 200  # quantised levels, not a continuum


def test_builtin_terrains() -> None:
    flat = load_terrain("flat")
    assert flat.shape == (301, 301) and np.ptp(flat.heights) == 0
    inc = load_terrain("incline:20")
    slope = np.gradient(inc.heights, inc.cell_size, axis=1)
    np.testing.assert_allclose(slope, np.tan(np.radians(20)), rtol=1e-9)
    nat = load_terrain("natural", seed=1)
    assert np.ptp(nat.heights) == pytest.approx(0.08)  # twice the 4 cm foot
    assert not np.array_equal(nat.heights, load_terrain("natural", seed=2).heights)
    blocks = load_terrain("blocks", seed=1)
    assert 0.01 < np.ptp(blocks.heights) < 0.08
    for bad in ("incline:abc", "incline:70", "moon"):
        with pytest.raises(ValueError):
            load_terrain(bad)


def test_terrain_files(tmp_path: Path) -> None:
    good = tmp_path / "dem.npz"
    h = np.random.default_rng(0).normal(0, 0.005, (50, 60))
    np.savez(good, heights=h, cell_size=0.002)
    t = load_terrain(str(good))
    assert t.shape == (50, 60) and t.cell_size == 0.002 and t.half_extent == pytest.approx((0.059, 0.049))
    sim = Simulation(t, SimConfig(), DepthConfig())
    assert sim.model.hfield("terrain_visual").nrow[0] == 50
    bad = tmp_path / "bad.npz"
    h[3, 3] = np.nan
    np.savez(bad, heights=h, cell_size=0.002)
    with pytest.raises(ValueError, match="NaN"):
        load_terrain(str(bad))
    np.savez(bad, elevation=h)
    with pytest.raises(ValueError, match="heights"):
        load_terrain(str(bad))
