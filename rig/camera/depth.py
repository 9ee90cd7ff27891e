"""Kinect-like depth camera: the interface, the twin (MuJoCo rendering) and the Azure Kinect (open3d); the
RealSense is ``rig.camera.realsense``.

Frames are 16-bit depth in millimetres (0 = no return) with pinhole intrinsics K and the camera's
optical-frame pose in the world (z forward, x right, y down), logged as foxglove.RawImage 16UC1,
foxglove.CameraCalibration and a world -> depth_camera frame transform.

Kinect v1 noise (Nguyen, Izadi & Lovell 2012): axial σ_z = 1.2 mm + 1.9 mm (z - 0.4 m)², then the
disparity quantisation of the structured-light sensor, 1/8 px at baseline 7.5 cm and f = 580 px
(0.8 mm steps at 0.5 m, 3.1 mm at 1 m).
"""

from __future__ import annotations

import logging
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from contract import pinhole
from contract.pinhole import camera_pose, depth_extrinsic
from rig.config import DepthConfig, RigConfig

if TYPE_CHECKING:
    import mujoco

    from contract.terrain import Terrain
    from rig.sim.world import Simulation

__all__ = ["DepthCamera", "DepthObservation", "NoDepthCamera", "Open3DDepthCamera", "VirtualDepthCamera",
           "camera_pose", "intrinsics", "kinect_noise", "make_camera"]
from rig.devices import NotConnectedError

log = logging.getLogger(__name__)

BASELINE_M = 0.075
SUBPIXEL = 8.0
_MUJOCO_GL_FAILED = False  # once per process: MuJoCo cannot make a GL context here


@dataclass
class DepthObservation:
    t_ns: int
    depth_mm: np.ndarray  # (H, W) uint16, 0 = no return
    K: np.ndarray  # (3, 3)
    T_world_camera: np.ndarray  # (4, 4), optical frame
    device_t_ns: int | None = None  # the camera's own timestamp of the frame, where it gives one


def intrinsics(cfg: DepthConfig) -> np.ndarray:
    return pinhole.intrinsics(cfg.width, cfg.height, cfg.fx, cfg.fy)


def kinect_noise(z: np.ndarray, rng: np.random.Generator, fx: float = 580.0) -> np.ndarray:
    """Axial noise plus disparity quantisation; NaN (no return) stays NaN."""
    sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
    noisy = z + rng.normal(0.0, 1.0, z.shape) * sigma
    bf = BASELINE_M * fx
    with np.errstate(divide="ignore", invalid="ignore"):
        disparity = np.round(bf / noisy * SUBPIXEL) / SUBPIXEL
        return bf / disparity


def to_millimetres(z: np.ndarray) -> np.ndarray:
    mm = np.where(np.isfinite(z) & (z > 0), np.round(z * 1000.0), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


class DepthCamera(ABC):
    """One depth camera. ``grab`` returns the next frame."""

    def __init__(self, cfg: DepthConfig) -> None:
        self.cfg = cfg

    def connect(self) -> None:  # noqa: B027 - optional for cameras without a session
        pass

    def disconnect(self) -> None:  # noqa: B027
        pass

    @abstractmethod
    def grab(self, t_ns: int) -> DepthObservation: ...


class NoDepthCamera(DepthCamera):
    """For a rig without a depth camera (or a run that needs none): every grab returns nothing."""

    def grab(self, t_ns: int) -> None:
        return None


class VirtualDepthCamera(DepthCamera):
    """Renders the simulated terrain with MuJoCo (EGL, on the CPU here); falls back to open3d ray casting
    when no GL context can be made. Only geom group 0 (the terrain) is drawn: the leg is not scanned."""

    def __init__(self, cfg: DepthConfig, sim: Simulation, T_world_camera: np.ndarray, seed: int = 0) -> None:
        super().__init__(cfg)
        self.sim = sim
        self.T = T_world_camera
        self.K = intrinsics(cfg)
        self.rng = np.random.default_rng(seed + 2)
        self.backend = ""
        self._renderer = None
        self._raycaster = None
        self.drop_probability = 0.0  # fault injection: frames that never arrive

    def connect(self) -> None:
        global _MUJOCO_GL_FAILED
        if self.cfg.kind == "mujoco" and not _MUJOCO_GL_FAILED:
            try:
                self._renderer = _mujoco_renderer(self.sim, self.cfg)
                self.backend = f"mujoco ({os.environ.get('MUJOCO_GL', 'default GL')})"
                return
            except Exception as exc:  # any GL failure: no display, no EGL, no OSMesa
                # a second GL context attempt after a failed one aborts the process inside MuJoCo
                # (libc++ "__cxa_guard_acquire detected recursive initialization"): never try again
                _MUJOCO_GL_FAILED = True
                log.warning("MuJoCo offscreen rendering unavailable (%s); using open3d ray casting instead "
                            "(set MUJOCO_GL=egl on a machine without a display)", exc)
        self._raycaster = _Raycaster(self.sim.terrain, self.cfg, self.T)
        self.backend = "open3d RaycastingScene"

    def disconnect(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def true_depth(self) -> np.ndarray:
        """Noise-free depth in metres, NaN where no surface."""
        if self._renderer is not None:
            import mujoco

            opt = mujoco.MjvOption()
            opt.geomgroup[:] = 0
            opt.geomgroup[0] = 1  # the terrain only
            opt.sitegroup[:] = 0  # sites (the markers, the F/T) are drawn by group too
            self._renderer.update_scene(self.sim.data, camera="depth", scene_option=opt)
            z = self._renderer.render().astype(np.float64)
            m = self.sim.model
            z[z >= 0.999 * m.vis.map.zfar * m.stat.extent] = np.nan  # the far plane: nothing there
            return z
        if self._raycaster is None:
            raise NotConnectedError(f"depth camera ({self.cfg.kind}) is not connected: call connect() first")
        return self._raycaster.depth()

    def grab(self, t_ns: int) -> DepthObservation | None:
        if self.drop_probability and self.rng.random() < self.drop_probability:
            return None
        z = self.true_depth()
        if self.cfg.noise:
            z = kinect_noise(z, self.rng, self.cfg.fx)
        return DepthObservation(t_ns, to_millimetres(z), self.K, self.T)


def _mujoco_renderer(sim: Simulation, cfg: DepthConfig) -> mujoco.Renderer:
    import mujoco

    renderer = mujoco.Renderer(sim.model, cfg.height, cfg.width)
    renderer.enable_depth_rendering()
    return renderer


class _Raycaster:
    """open3d RaycastingScene on the terrain mesh: the same pinhole, without GL."""

    def __init__(self, terrain: Terrain, cfg: DepthConfig, T: np.ndarray) -> None:
        import open3d as o3d

        xs, ys = terrain.axes()
        X, Y = np.meshgrid(xs, ys)
        verts = np.stack([X.ravel(), Y.ravel(), terrain.heights.ravel()], axis=1)
        ny, nx = X.shape
        i = np.arange((ny - 1) * (nx - 1))
        r, c = np.divmod(i, nx - 1)
        a = r * nx + c
        tris = np.concatenate([np.stack([a, a + 1, a + nx], 1), np.stack([a + 1, a + nx + 1, a + nx], 1)])
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(verts.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(tris.astype(np.int32))
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(mesh)
        K = intrinsics(cfg)
        u, v = np.meshgrid(np.arange(cfg.width), np.arange(cfg.height))
        dirs_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
        dirs = dirs_cam @ T[:3, :3].T
        origins = np.broadcast_to(T[:3, 3], dirs.shape)
        self.rays = o3d.core.Tensor(np.concatenate([origins, dirs], -1).astype(np.float32))

    def depth(self) -> np.ndarray:
        t_hit = self.scene.cast_rays(self.rays)["t_hit"].numpy().astype(np.float64)
        t_hit[~np.isfinite(t_hit)] = np.nan
        return t_hit  # the rays have unit optical-z, so t is the depth along z


class Open3DDepthCamera(DepthCamera):
    """An Azure Kinect through open3d's sensor reader. open3d does not expose the device calibration, so its
    intrinsics are the config's (fx, fy, principal point at the image centre)."""

    def __init__(self, cfg: DepthConfig, T_world_camera: np.ndarray) -> None:
        super().__init__(cfg)
        self.T = T_world_camera
        self._sensor = None
        self.K = intrinsics(cfg)

    def connect(self) -> None:
        import open3d as o3d

        if self.cfg.kind != "azure_kinect":
            raise ValueError(f"depth device {self.cfg.kind!r} is not an Azure Kinect")
        self._sensor = o3d.io.AzureKinectSensor(o3d.io.AzureKinectSensorConfig())
        if not self._sensor.connect(0):
            self._sensor = None
            raise RuntimeError("no Azure Kinect found (open3d AzureKinectSensor.connect(0) failed)")

    def disconnect(self) -> None:
        self._sensor = None

    def grab(self, t_ns: int) -> DepthObservation:
        if self._sensor is None:
            raise NotConnectedError(f"depth camera ({self.cfg.kind}) is not connected: call connect() first")
        frame = None
        while frame is None:
            frame = self._sensor.capture_frame(True)
        return DepthObservation(t_ns, np.asarray(frame.depth).astype(np.uint16), self.K, self.T)


def make_camera(cfg: RigConfig, scene: Simulation | None) -> DepthCamera:
    """The configured depth camera, posed by its calibrated extrinsic."""
    pose = depth_extrinsic(cfg.depth.T_world_camera, cfg.depth.height_above_terrain_m)
    kind = cfg.depth.kind
    if kind == "none":
        return NoDepthCamera(cfg.depth)
    if kind == "realsense":
        from rig.camera.realsense import RealSenseCamera

        return RealSenseCamera(cfg.depth, pose)
    if kind == "azure_kinect":
        return Open3DDepthCamera(cfg.depth, pose)
    if scene is None:
        raise ValueError(f"depth.kind = {kind!r} renders a simulated scene, and none was given")
    return VirtualDepthCamera(cfg.depth, scene, pose, cfg.sim.seed)
