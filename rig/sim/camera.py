"""The simulated depth camera: the terrain rendered by MuJoCo (EGL, on the CPU here) or ray cast by open3d,
with Kinect v1 noise.

Kinect v1 noise (Nguyen, Izadi & Lovell 2012): axial σ_z = 1.2 mm + 1.9 mm (z - 0.4 m)², then the
disparity quantisation of the structured-light sensor, 1/8 px at baseline 7.5 cm and f = 580 px
(0.8 mm steps at 0.5 m, 3.1 mm at 1 m).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from contract.errors import DeviceError
from contract.pinhole import depth_extrinsic, pixel_rays, to_millimetres
from contract.terrain import grid_triangles
from rig.camera.base import DepthCamera, DepthObservation, NoDepthCamera, intrinsics
from rig.camera.config import DepthConfig
from rig.config import RigConfig

if TYPE_CHECKING:
    import mujoco

    from contract.terrain import Terrain
    from rig.sim.world import Simulation

log = logging.getLogger(__name__)

BASELINE_M = 0.075
SUBPIXEL = 8.0
_MUJOCO_GL_FAILED = False  # once per process: MuJoCo cannot make a GL context here


def axial_sigma(z: np.ndarray) -> np.ndarray:
    """Kinect v1 axial noise (m) at depth z (m): 1.2 mm + 1.9 mm (z - 0.4 m)²."""
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def kinect_noise(z: np.ndarray, rng: np.random.Generator, fx: float = 580.0) -> np.ndarray:
    """Axial noise plus disparity quantisation; NaN (no return) stays NaN."""
    noisy = z + rng.normal(0.0, 1.0, z.shape) * axial_sigma(z)
    bf = BASELINE_M * fx
    with np.errstate(divide="ignore", invalid="ignore"):
        disparity = np.round(bf / noisy * SUBPIXEL) / SUBPIXEL
        return bf / disparity


CameraFactory = Callable[["RigConfig", "Simulation"], DepthCamera]


def simulated_camera(cfg: RigConfig, scene: Simulation) -> DepthCamera:
    """The configured depth camera when it sees a simulated scene: ``mujoco``, ``raycast`` or ``none``."""
    if cfg.depth.kind == "none":
        return NoDepthCamera(cfg.depth)
    if cfg.depth.kind not in ("mujoco", "raycast"):
        raise DeviceError(f"depth.kind = {cfg.depth.kind!r} is a real camera: it sees no simulated scene")
    pose = depth_extrinsic(cfg.depth.T_world_camera, cfg.depth.height_above_terrain_m)
    return VirtualDepthCamera(cfg.depth, scene, pose, cfg.sim.seed, gl=cfg.depth.kind == "mujoco")


class VirtualDepthCamera(DepthCamera):
    """Renders the simulated terrain with MuJoCo (EGL, on the CPU here); falls back to open3d ray casting
    when no GL context can be made. Only geom group 0 (the terrain) is drawn: the leg is not scanned."""

    name = "simulated depth camera"

    def __init__(self, cfg: DepthConfig, sim: Simulation, T_world_camera: np.ndarray, seed: int = 0,
                 gl: bool = True) -> None:
        super().__init__(cfg)
        self.gl = gl  # render with MuJoCo; False: ray cast with open3d (``kind = "raycast"``)
        self.sim = sim
        self.T = T_world_camera
        self.K = intrinsics(cfg)
        self.rng = np.random.default_rng(seed + 2)
        self.backend = ""
        self._renderer: mujoco.Renderer | None = None
        self._raycaster: _Raycaster | None = None
        self._seen: np.ndarray | None = None  # the noise-free depth: what it sees never moves (see true_depth)
        self.drop_probability = 0.0  # fault injection: frames that never arrive

    def connect(self) -> None:
        global _MUJOCO_GL_FAILED
        self.connected = True
        if self.gl and not _MUJOCO_GL_FAILED:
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
        self.connected = False
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def true_depth(self) -> np.ndarray:
        """Noise-free depth in metres, NaN where no surface. Rendered (or ray cast) once: the camera sees the
        terrain only, which no simulation step moves, from a fixed pose (a render took 37 ms of a scan's frame
        here; each frame's noise is its own)."""
        self.check_connected()
        if self._seen is None:
            self._seen = self._look()
            self._seen.flags.writeable = False
        return self._seen.copy()

    def _look(self) -> np.ndarray:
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
        assert self._raycaster is not None  # connect() made one or the other
        return self._raycaster.depth()

    def identity(self) -> str:
        K = self.K
        return f"{self.backend or 'not connected'}, fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} cx {K[0, 2]:.1f} cy {K[1, 2]:.1f}"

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
        tris = grid_triangles(*X.shape)
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(verts.astype(np.float32))  # type: ignore[call-overload]  # o3d's stub wants a dtype
        mesh.triangle.indices = o3d.core.Tensor(tris.astype(np.int32))  # type: ignore[call-overload]  # as above
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(mesh)
        K = intrinsics(cfg)
        u, v = np.meshgrid(np.arange(cfg.width), np.arange(cfg.height))
        dirs_cam = pixel_rays(K, u, v)
        dirs = dirs_cam @ T[:3, :3].T
        origins = np.broadcast_to(T[:3, 3], dirs.shape)
        self.rays = o3d.core.Tensor(np.concatenate([origins, dirs], -1).astype(np.float32))  # type: ignore[call-overload]  # as above

    def depth(self) -> np.ndarray:
        t_hit = self.scene.cast_rays(self.rays)["t_hit"].numpy().astype(np.float64)
        t_hit[~np.isfinite(t_hit)] = np.nan
        return t_hit  # the rays have unit optical-z, so t is the depth along z


