"""The depth camera interface: frames of 16-bit depth in millimetres (0 = no return) with pinhole intrinsics K
and the camera's optical-frame pose in the world (z forward, x right, y down), logged as foxglove.RawImage
16UC1, foxglove.CameraCalibration and a world -> depth_camera frame transform.

Implementations (``rig.registry`` builds them by ``[depth] kind``): ``rig.sim.camera`` (the simulated terrain,
rendered by MuJoCo or ray cast by open3d), ``rig.camera.realsense`` (Intel's SDK), ``rig.camera.azure_kinect``
(open3d's reader), and :class:`NoDepthCamera`.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from contract import pinhole
from rig.camera.config import DepthConfig
from rig.devices import Device


@dataclass
class DepthObservation:
    t_ns: int
    depth_mm: np.ndarray  # (H, W) uint16, 0 = no return
    K: np.ndarray  # (3, 3)
    T_world_camera: np.ndarray  # (4, 4), optical frame
    device_t_ns: int | None = None  # the camera's own timestamp of the frame, where it gives one


def intrinsics(cfg: DepthConfig) -> np.ndarray:
    return pinhole.intrinsics(cfg.width, cfg.height, cfg.fx, cfg.fy)


class DepthCamera(Device):
    """One depth camera. ``grab`` returns the next frame, or None where a frame was lost."""

    name = "depth camera"

    def __init__(self, cfg: DepthConfig) -> None:
        self.cfg = cfg

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    @abstractmethod
    def grab(self, t_ns: int) -> DepthObservation | None: ...


class NoDepthCamera(DepthCamera):
    """For a rig without a depth camera (or a run that needs none): it connects, and every grab returns
    nothing."""

    name = "no depth camera"

    def connect(self) -> None:
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False

    def grab(self, t_ns: int) -> None:
        self.check_connected()
        return None
