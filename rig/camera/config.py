"""The depth camera's config: the kind, the image, its intrinsics and extrinsic (`check_rigid`), the noise model.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, model_validator

from rig.configbase import DeviceConfig
from rig.kinds import DepthKind


def check_rigid(T: list[list[float]], name: str) -> None:
    """A 4x4 rigid transform, or ValueError naming the field (plain Python: the config stays light)."""
    if len(T) != 4 or any(len(row) != 4 for row in T):
        raise ValueError(f"{name} must be 4x4")
    R = [row[:3] for row in T[:3]]
    ortho = all(abs(sum(R[k][i] * R[k][j] for k in range(3)) - (i == j)) < 1e-6 for i in range(3) for j in range(3))
    det = (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
           + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))
    if not ortho or det < 0 or T[3] != [0, 0, 0, 1]:
        raise ValueError(f"{name} must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")


class DepthConfig(DeviceConfig):
    kind: DepthKind | None = Field(None, description="mujoco, raycast, realsense, azure_kinect or none; "
                                                     "default: mujoco when simulated, none on hardware")
    # 4096 a side bounds a frame to 64 MiB of float32; the largest depth cameras give 1024 x 1024
    width: int = Field(640, gt=0, le=4096)
    height: int = Field(480, gt=0, le=4096)
    # a real camera's intrinsics and depth scale come from the device (or its recording), never from here
    fx: float = Field(580.0, gt=0, description="simulated camera; a RealSense reports its own")
    fy: float = Field(580.0, gt=0, description="simulated camera; a RealSense reports its own")
    rate_hz: float = Field(30.0, gt=0)
    noise: bool = True
    height_above_terrain_m: float = Field(0.75, gt=0.3, description="without T_world_camera: the camera looks "
                                                                     "straight down from this height")
    T_world_camera: list[list[float]] | None = Field(
        None, description="4x4 rigid transform of the camera's optical frame (z forward, x right, y down) in the "
                          "rig world, as `footprobe calibrate-camera` writes it")
    bag: Path | None = Field(None, description="realsense: play this recording (.bag or .db3, relative to the "
                                               "TOML) instead of the live camera")

    @model_validator(mode="after")
    def _extrinsic(self) -> DepthConfig:
        if self.T_world_camera is not None:
            check_rigid(self.T_world_camera, "T_world_camera")
        if self.bag is not None and self.kind not in (None, "realsense"):
            raise ValueError(f"bag is a RealSense recording; kind is {self.kind!r}")
        return self

    @property
    def present(self) -> bool:
        """Whether the rig has a depth camera (`kind = "none"`: DEMs come from elsewhere)."""
        return self.kind != "none"
