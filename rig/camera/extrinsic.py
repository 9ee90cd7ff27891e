"""The depth camera's extrinsic (its optical frame in the rig world), estimated from a scan.

Two ways, as a lab has them:

- **touches**: the tracked foot touches three or more points that the camera sees; each gives a pixel in the
  scan and a world point (the foot's lowest point, from the tracker). The scan's depth at the pixels gives the
  points in the camera frame, and the rigid fit (Umeyama, open3d's point-to-point estimation) maps them onto
  the world points. This fixes the whole transform.
- **plane**: a RANSAC plane fit (open3d) to the scan of a flat surface at a measured world height. This fixes
  the tilt and the height only; yaw and the horizontal position stay those of the prior transform.

The residuals are what a user should judge the result by: per touch, the distance between the world point and
the fitted camera point; for the plane, the inliers' distances to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from contract.pinhole import back_project, pixel_rays

MIN_TOUCHES = 3


class CalibrationError(ValueError):
    """Inputs that cannot give an extrinsic; the message says which and why."""


@dataclass
class ExtrinsicFit:
    method: str
    T_world_camera: np.ndarray  # (4, 4)
    residuals_m: np.ndarray  # per touch, or per plane inlier
    details: dict = field(default_factory=dict)

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m ** 2)))

    def change_from(self, prior: np.ndarray) -> tuple[float, float]:
        """(rotation angle in degrees, translation in metres) between the prior and this transform."""
        dR = prior[:3, :3].T @ self.T_world_camera[:3, :3]
        angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0)))
        return float(angle), float(np.linalg.norm(self.T_world_camera[:3, 3] - prior[:3, 3]))


def median_depth(frames: list[np.ndarray]) -> np.ndarray:
    """Per-pixel median over the scan's frames (metres, NaN where no frame saw anything): sensor noise down."""
    if not frames:
        raise CalibrationError("the scan has no depth frames")
    stack = np.stack(frames)
    out = np.full(stack.shape[1:], np.nan)
    seen = np.isfinite(stack).any(axis=0)
    out[seen] = np.nanmedian(stack[:, seen], axis=0)
    return out


def camera_points(depth_m: np.ndarray, K: np.ndarray, pixels: np.ndarray, window: int = 2) -> np.ndarray:
    """(N, 3) camera-frame points at `pixels` (u, v): the median depth of a (2w+1)² window, so one dropped or
    noisy pixel does not move a touch."""
    h, w = depth_m.shape
    out = np.empty((len(pixels), 3))
    for i, (u, v) in enumerate(pixels):
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            raise CalibrationError(f"touch {i + 1}: pixel ({u:g}, {v:g}) is outside the {w}x{h} scan")
        r, c = int(round(v)), int(round(u))
        patch = depth_m[max(r - window, 0):r + window + 1, max(c - window, 0):c + window + 1]
        if not np.isfinite(patch).any():
            raise CalibrationError(f"touch {i + 1}: the scan has no depth around pixel ({u:g}, {v:g})")
        z = float(np.nanmedian(patch))
        out[i] = z * pixel_rays(K, u, v)
    return out


TOUCH_NOISE_M = 0.5e-3  # a touch's world point: the tracker's noise on the ball's centre, and the touch itself
MIN_SPREAD_OVER_NOISE = 20  # the points' rms spread across their main line, in noise: 10 mm at 0.5 mm


def _spread(points: np.ndarray) -> float:
    """The rms distance of points from the line that fits them best (their second singular value, per point)."""
    centred = points - points.mean(axis=0)
    return float(np.linalg.svd(centred, compute_uv=False)[1] / np.sqrt(len(points)))


def fit_touches(depth_m: np.ndarray, K: np.ndarray, pixels: np.ndarray, world: np.ndarray) -> ExtrinsicFit:
    """The rigid transform camera -> world that best maps the touched pixels onto the touched world points."""
    import open3d as o3d

    pixels, world = np.asarray(pixels, float), np.asarray(world, float)
    if len(pixels) < MIN_TOUCHES or pixels.shape != (len(world), 2) or world.shape[1:] != (3,):
        raise CalibrationError(f"need at least {MIN_TOUCHES} touches, each a pixel (u, v) and a world point "
                               f"(x, y, z); got {len(pixels)}")
    if not (np.isfinite(pixels).all() and np.isfinite(world).all()):
        raise CalibrationError("a touch has a NaN or infinite coordinate")
    spread = _spread(world)
    if spread < MIN_SPREAD_OVER_NOISE * TOUCH_NOISE_M:
        raise CalibrationError(f"the touched points are (nearly) on one line: {spread * 1e3:.1f} mm across it, "
                               f"against {TOUCH_NOISE_M * 1e3:g} mm of tracking noise; the rotation about it is "
                               f"unknown: touch points that span an area (at least "
                               f"{MIN_SPREAD_OVER_NOISE * TOUCH_NOISE_M * 1e3:g} mm across)")
    cam = camera_points(depth_m, K, pixels)
    if _spread(cam) < MIN_SPREAD_OVER_NOISE * TOUCH_NOISE_M:
        raise CalibrationError(f"the touches' pixels see points only {_spread(cam) * 1e3:.1f} mm apart across "
                               "their line (one pixel, or pixels on one line): choose pixels that span the scan")
    source, target = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    source.points, target.points = o3d.utility.Vector3dVector(cam), o3d.utility.Vector3dVector(world)
    pairs = o3d.utility.Vector2iVector(np.stack([np.arange(len(cam))] * 2, axis=1).astype(np.int32))
    T = np.asarray(o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=False)
                   .compute_transformation(source, target, pairs))
    fitted = cam @ T[:3, :3].T + T[:3, 3]
    return ExtrinsicFit("touches", T, np.linalg.norm(fitted - world, axis=1), {"touches": len(world)})


def fit_plane(depth_m: np.ndarray, K: np.ndarray, prior: np.ndarray, plane_z: float = 0.0,
              distance_m: float = 0.004, seed: int = 0) -> ExtrinsicFit:
    """Tilt and height from the plane the scan sees, at world height `plane_z`; yaw and x, y from `prior`."""
    import open3d as o3d

    pts = back_project(depth_m, K, np.eye(4)).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 100:
        raise CalibrationError(f"the scan has {len(pts)} valid pixels; a plane fit needs a view of the surface")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    o3d.utility.random.seed(seed)  # RANSAC: the same scan gives the same transform
    (a, b, c, d), inliers = cloud.segment_plane(distance_m, 3, 1000)
    n = np.array([a, b, c]) / np.linalg.norm([a, b, c])
    d = d / np.linalg.norm([a, b, c])
    up_cam = n * np.sign(d)  # the plane's normal on the camera's side: the world's +z
    R = _align(prior[:3, :3] @ up_cam, np.array([0.0, 0.0, 1.0])) @ prior[:3, :3]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [prior[0, 3], prior[1, 3], plane_z + abs(d)]
    inlier = pts[np.asarray(inliers)]
    residuals = np.abs(inlier @ n + d)
    return ExtrinsicFit("plane", T, residuals, {"inlier_fraction": len(inlier) / len(pts), "plane_z": plane_z})


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector `a` onto unit vector `b` (Rodrigues)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-12:
        raise CalibrationError("the fitted plane faces away from the prior's camera; check the prior transform")
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def read_touches(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A CSV with a header naming u, v, x, y, z (any order, more columns allowed): pixels and world points."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    need = ("u", "v", "x", "y", "z")
    if not rows or any(k not in rows[0] for k in need):
        raise CalibrationError(f"{path}: needs a header with columns {', '.join(need)} and one row per touch")
    try:
        table = np.array([[float(r[k]) for k in need] for r in rows])
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: not a number ({exc})") from None
    return table[:, :2], table[:, 2:]


def extrinsic_toml(rig_text: str, fit: ExtrinsicFit) -> str:
    """The rig's TOML with `[depth] T_world_camera` set, the rest (and its comments) as it was."""
    import tomlkit

    doc = tomlkit.parse(rig_text)
    depth = doc.setdefault("depth", tomlkit.table())
    rows = tomlkit.array()
    rows.multiline(True)
    for row in np.round(fit.T_world_camera, 9).tolist():
        rows.append(row)
    depth["T_world_camera"] = rows
    depth["T_world_camera"].comment(f"footprobe calibrate-camera ({fit.method}): rms {fit.rms_m * 1e3:.2f} mm")
    return tomlkit.dumps(doc)
