"""An Azure Kinect through open3d's sensor reader (``[depth] kind = "azure_kinect"``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from contract.errors import DeviceError
from rig.camera.base import DepthCamera, DepthObservation, intrinsics
from rig.camera.config import DepthConfig

if TYPE_CHECKING:
    import open3d as o3d


class AzureKinectCamera(DepthCamera):
    """An Azure Kinect through open3d's sensor reader. open3d does not expose the device calibration, so its
    intrinsics are the config's (fx, fy, principal point at the image centre)."""

    name = "Azure Kinect"

    def __init__(self, cfg: DepthConfig, T_world_camera: np.ndarray) -> None:
        super().__init__(cfg)
        self.T = T_world_camera
        self._sensor: o3d.io.AzureKinectSensor | None = None
        self.K = intrinsics(cfg)

    def connect(self) -> None:
        import open3d as o3d

        sensor = o3d.io.AzureKinectSensor(o3d.io.AzureKinectSensorConfig())
        if not sensor.connect(0):
            self._sensor = None
            raise DeviceError("no Azure Kinect found (open3d AzureKinectSensor.connect(0) failed)")
        self._sensor = sensor
        self.connected = True

    def disconnect(self) -> None:
        self._sensor, self.connected = None, False

    def identity(self) -> str:
        K = self.K
        return f"Azure Kinect (open3d), configured fx {K[0, 0]:.1f} fy {K[1, 1]:.1f}"

    def grab(self, t_ns: int) -> DepthObservation:
        self.check_connected()
        assert self._sensor is not None
        frame = None
        while frame is None:
            frame = self._sensor.capture_frame(True)
        return DepthObservation(t_ns, np.asarray(frame.depth).astype(np.uint16), self.K, self.T)


