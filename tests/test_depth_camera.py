"""Depth cameras as they are: a calibrated extrinsic (`footprobe calibrate-camera`) and the RealSense reader on a
recording made with pyrealsense2's software device."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from contract.errors import ConfigError
from contract.pinhole import back_project, camera_pose
from rig.camera.config import DepthConfig
from rig.camera.realsense import RealSenseCamera, RealSenseError
from rig.config import RigConfig
from rig.sim.bench import SimBench
from tests.conftest import realsense_recording, run_cli


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _tilted() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rot("z", 10) @ _rot("x", 6) @ _rot("y", -4) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.02, -0.015, 0.72]
    return T


def _rig_toml(path: Path, terrain: str, T: np.ndarray | None) -> Path:
    text = f'name = "tilted"  # the lab\'s comment\n[sim]\nterrain = "{terrain}"\n[depth]\n'
    if T is not None:
        text += "T_world_camera = [" + ", ".join(str([float(v) for v in row]) for row in T.round(12)) + "]\n"
    path.write_text(text)
    return path


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1))))


def test_the_simulated_camera_renders_from_its_configured_extrinsic(tmp_path: Path) -> None:
    T = _tilted()
    cfg = RigConfig.load(_rig_toml(tmp_path / "rig.toml", "blocks", T))
    cfg.depth.noise = False
    with SimBench(cfg) as bench:
        bench.camera.connect()
        np.testing.assert_allclose(bench.camera.T, T, atol=1e-9)
        z = bench.camera.true_depth()
    pts = back_project(z, bench.camera.K, T)
    ok = np.isfinite(z)
    err = pts[..., 2][ok] - bench.terrain.height_at(pts[..., 0][ok], pts[..., 1][ok])
    assert ok.mean() > 0.1 and np.median(np.abs(err)) < 2e-4  # the tilted view lies on the terrain


def test_a_bad_extrinsic_is_refused_at_load(tmp_path: Path) -> None:
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ConfigError, match="T_world_camera must be a rigid transform"):
        RigConfig.load(_rig_toml(tmp_path / "rig.toml", "flat", bad))
    (tmp_path / "bag.toml").write_text('mode = "hardware"\n[depth]\nkind = "realsense"\nbag = "missing.db3"\n')
    with pytest.raises(ConfigError, match=r"depth\.bag: no file"):
        RigConfig.load(tmp_path / "bag.toml")


def test_calibrate_camera_from_touches_recovers_the_extrinsic(tmp_path: Path) -> None:
    T = _tilted()
    truth = _rig_toml(tmp_path / "truth.toml", "blocks", T)
    run_cli("scan", "--rig", str(truth), "--frames", "20", "-o", str(tmp_path / "scan.mcap"), check=True)
    cfg = RigConfig.load(truth)
    cfg.depth.noise = False
    with SimBench(cfg) as bench:  # where the foot touches: the terrain at those pixels, measured by the tracker
        bench.camera.connect()
        world = back_project(bench.camera.true_depth(), bench.camera.K, T)
    pixels = [(u, v) for u in (220, 290, 360, 420) for v in (150, 230, 310, 380)]
    pixels = [(u, v) for u, v in pixels if np.isfinite(world[v, u]).all()]
    rng = np.random.default_rng(0)
    rows = [f"{u},{v},{','.join(f'{c:.5f}' for c in world[v, u] + rng.normal(0, 5e-4, 3))}" for u, v in pixels]
    touches = tmp_path / "touches.csv"
    touches.write_text("u,v,x,y,z\n" + "\n".join(rows) + "\n")
    prior = _rig_toml(tmp_path / "rig.toml", "blocks", None)
    before = prior.read_text()
    out = tmp_path / "calibrated.toml"
    proc = run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                   str(touches), "-o", str(out), "--json", check=True)
    print("calibrate-camera (touches):", proc.stdout)
    fitted = np.asarray(RigConfig.load(out).depth.T_world_camera)
    rot, shift = _angle_deg(fitted, T), float(np.linalg.norm(fitted[:3, 3] - T[:3, 3]))
    print(f"{len(pixels)} touches: {rot:.3f} deg, {shift * 1e3:.2f} mm from the truth")
    assert rot < 0.5 and shift < 0.006  # Kinect noise at 0.72 m is ~2 mm per pixel
    assert prior.read_text() == before and "the lab's comment" in out.read_text()
    again = run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                    str(touches), "-o", str(out))
    assert again.returncode == 2 and "exists" in again.stderr
    itself = run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                     str(touches), "-o", str(prior), "--force")
    assert itself.returncode == 2 and "is the input" in itself.stderr and prior.read_text() == before
    # ill-conditioned touches, judged against the tracker's noise (#28): on one line, or all at one pixel
    line = [(u, 230) for u in (220, 260, 300, 340, 380)]
    rows = [f"{u},{v},{','.join(f'{c:.5f}' for c in world[v, u] + rng.normal(0, 5e-4, 3))}" for u, v in line]
    touches.write_text("u,v,x,y,z\n" + "\n".join(rows) + "\n")
    on_a_line = run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                        str(touches), "-o", str(tmp_path / "line.toml"))
    assert on_a_line.returncode == 2 and "on one line" in on_a_line.stderr and not (tmp_path / "line.toml").exists()
    rows = [f"300,230,{','.join(f'{c:.5f}' for c in world[v, u])}" for u, v in pixels[:5]]
    touches.write_text("u,v,x,y,z\n" + "\n".join(rows) + "\n")
    one_pixel = run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                        str(touches), "-o", str(tmp_path / "pixel.toml"))
    assert one_pixel.returncode == 2 and "pixels" in one_pixel.stderr and not (tmp_path / "pixel.toml").exists()
    # a fit far from the rig's transform: a moved camera, or bad data; written only when asked
    rows = [f"{u},{v},{','.join(f'{c:.5f}' for c in world[v, u])}" for u, v in pixels]
    touches.write_text("u,v,x,y,z\n" + "\n".join(rows) + "\n")
    moved = T.copy()
    moved[0, 3] += 0.5
    far_prior = _rig_toml(tmp_path / "far.toml", "blocks", moved)
    far = run_cli("calibrate-camera", "--rig", str(far_prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                  str(touches), "-o", str(tmp_path / "far-out.toml"))
    assert far.returncode == 2 and "--accept-far" in far.stderr and not (tmp_path / "far-out.toml").exists()
    run_cli("calibrate-camera", "--rig", str(far_prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
            str(touches), "-o", str(tmp_path / "far-out.toml"), "--accept-far", check=True)
    touches.write_text("u,v,x,y,z\n300,200,0,0,0\n310,200,0.01,0,0\n")
    few = run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--touches",
                  str(touches), "-o", str(tmp_path / "few.toml"))
    assert few.returncode == 2 and "at least 3 touches" in few.stderr and not (tmp_path / "few.toml").exists()


def test_calibrate_camera_from_a_plane_recovers_tilt_and_height(tmp_path: Path) -> None:
    T = _tilted()
    truth = _rig_toml(tmp_path / "truth.toml", "flat", T)
    run_cli("scan", "--rig", str(truth), "--frames", "10", "-o", str(tmp_path / "scan.mcap"), check=True)
    prior = _rig_toml(tmp_path / "rig.toml", "flat", None)
    out = tmp_path / "calibrated.toml"
    run_cli("calibrate-camera", "--rig", str(prior), "--scan", str(tmp_path / "scan.mcap"), "--plane", "-o",
            str(out), check=True)
    fitted = np.asarray(RigConfig.load(out).depth.T_world_camera)
    up = lambda M: M[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # noqa: E731 - the world's up, seen from the camera
    tilt_err = np.degrees(np.arccos(np.clip(up(fitted) @ up(T), -1.0, 1.0)))
    print(f"plane: tilt {tilt_err:.3f} deg, height {(fitted[2, 3] - T[2, 3]) * 1e3:+.2f} mm from the truth")
    # the plane fixes the tilt and the height; yaw and x, y stay the prior's
    assert tilt_err < 0.3 and abs(fitted[2, 3] - T[2, 3]) < 0.003, (fitted, T)
    np.testing.assert_allclose(fitted[:2, 3], camera_pose(0.75)[:2, 3])  # x, y: the prior's




@pytest.mark.parametrize("units_m", [0.001, 0.00025])  # a D4xx's 1 mm, an L515's 0.25 mm
def test_the_realsense_reader_plays_a_recording_with_the_devices_calibration(tmp_path: Path, units_m: float) -> None:
    rng = np.random.default_rng(1)
    frames = [rng.integers(400, 4000, (48, 64)).astype(np.uint16) for _ in range(4)]
    for f in frames:
        f[0, :5] = 0  # no return
    bag = tmp_path / "scan.db3"
    realsense_recording(bag, frames, units_m, fx=61.5, fy=62.25, ppx=31.25, ppy=23.75, t0_ms=5000.0, period_ms=33.25)
    cfg = DepthConfig(kind="realsense", bag=bag, fx=580.0)  # the config's fx is the simulated camera's
    cam = RealSenseCamera(cfg, camera_pose(0.75))
    cam.connect()
    try:
        got = [cam.grab(1_000 + i) for i in range(len(frames))]
        with pytest.raises(RealSenseError, match=f"ended after {len(frames)} frames"):
            cam.grab(99)
    finally:
        cam.disconnect()
    np.testing.assert_allclose(got[0].K, [[61.5, 0, 31.25], [0, 62.25, 23.75], [0, 0, 1]], rtol=1e-6)
    assert cam.depth_scale_m == pytest.approx(units_m, rel=1e-6)
    for i, (obs, raw) in enumerate(zip(got, frames, strict=True)):
        expected = np.round(raw * (cam.depth_scale_m * 1e3)).astype(np.uint16)  # the float32 scale the device gives
        np.testing.assert_array_equal(obs.depth_mm, expected)
        assert obs.depth_mm.dtype == np.uint16 and (obs.depth_mm[0, :5] == 0).all()
        assert obs.device_t_ns == pytest.approx((5000.0 + i * 33.25) * 1e6, abs=1e3)
        assert obs.t_ns == 1_000 + i


def test_a_realsense_recording_that_is_not_one_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("pyrealsense2")
    bad = tmp_path / "bad.db3"
    bad.write_bytes(b"not a recording")
    cam = RealSenseCamera(DepthConfig(kind="realsense", bag=bad), camera_pose(0.75))
    with pytest.raises(RealSenseError, match="does not start"):
        cam.connect()
