"""The depth camera's geometry, for the rig (scan, targeting, calibration) and the analysis (DEM) alike: where it
looks from, its pinhole intrinsics, pixel rays, depth back to points, and the units of a depth image (16-bit
millimetres, 0 = no return). numpy only."""

from __future__ import annotations

from typing import cast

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


def pixel_rays(K: np.ndarray, u: np.ndarray | float, v: np.ndarray | float) -> np.ndarray:
    """(..., 3) camera-frame rays through pixels (u, v), scaled to unit optical z: depth z is the point z * ray."""
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def back_project(depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """(H, W, 3) world points of a depth image in metres (NaN in, NaN out)."""
    z = np.asarray(depth_m, dtype=np.float64)
    v, u = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    camera = pixel_rays(K, u, v) * z[..., None]
    return cast(np.ndarray, camera @ T_world_camera[:3, :3].T + T_world_camera[:3, 3])


def depth_metres(mm: np.ndarray, dtype: type[np.floating] = np.float32) -> np.ndarray:
    """16-bit millimetres as metres, NaN where 0 (no return). float32 is what a logged frame reads back as."""
    out = np.asarray(mm).astype(dtype) * dtype(1e-3)
    out[np.asarray(mm) == 0] = np.nan
    return cast(np.ndarray, out)


MAX_DEPTH_MM = 65535  # what 16UC1 holds


def to_millimetres(z: np.ndarray) -> np.ndarray:
    """Depth in metres as 16-bit millimetres, 0 where there is no return: NaN and ±inf (REP 118's "no return"), <= 0,
    and beyond what 16UC1 holds (65.535 m, far past any depth camera's range: a garbage value, not a distance)."""
    z = np.asarray(z, dtype=np.float64)  # float64: 3e38 m in mm does not overflow
    with np.errstate(invalid="ignore"):
        mm = np.round(z * 1000.0)
        ok = np.isfinite(mm) & (mm > 0) & (mm <= MAX_DEPTH_MM)
    return np.where(ok, mm, 0.0).astype(np.uint16)
