"""The depth camera's geometry, for the rig (scan, targeting) and the analysis (DEM) alike: where it looks
from, its pinhole intrinsics, and depth back to points. numpy only."""

from __future__ import annotations

import numpy as np


def camera_pose(height: float) -> np.ndarray:
    """(4, 4): the depth camera's optical frame (z forward, x right, y down) in the world: straight down from
    `height`."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = height
    return T


def depth_extrinsic(T_world_camera: list[list[float]] | None, height: float) -> np.ndarray:
    """(4, 4): the configured (calibrated) pose, or straight down from `height` when none is given."""
    return camera_pose(height) if T_world_camera is None else np.asarray(T_world_camera, dtype=float)


def intrinsics(width: int, height: int, fx: float, fy: float) -> np.ndarray:
    """(3, 3) pinhole matrix with the principal point at the image centre."""
    return np.array([[fx, 0.0, (width - 1) / 2], [0.0, fy, (height - 1) / 2], [0.0, 0.0, 1.0]])


def back_project(depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """(H, W, 3) world points of a depth image in metres (NaN in, NaN out)."""
    z = np.asarray(depth_m, dtype=np.float64)
    v, u = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    camera = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    return camera @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]
