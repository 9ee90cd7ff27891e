"""`footprobe calibrate-camera`: a scan log and touches (or a plane) in, a calibrated RIG.toml out.

Every input is read and checked before the output is opened; the rig's own file is never written over.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from contract.output import atomic_output, check_output
from contract.pinhole import depth_extrinsic
from logformat.reader import Log
from rig.camera.extrinsic import (
    CalibrationError,
    ExtrinsicFit,
    extrinsic_toml,
    fit_plane,
    fit_touches,
    median_depth,
    read_touches,
)
from rig.config import RigConfig

FAR_DEG, FAR_M = 20.0, 0.2  # a fit further from the rig's transform than this is refused unless `accept_far`


def calibrate_camera(rig: Path, scan: Path, output: Path, *, touches: Path | None = None, plane_z: float = 0.0,
                     force: bool = False, accept_far: bool = False) -> tuple[ExtrinsicFit, np.ndarray, Path]:
    """Fit, then write `output`: (the fit, the rig's prior transform, the path written). A fit that moves the
    camera more than FAR_DEG or FAR_M from the rig's transform is a bad scan or bad touches far more often than
    a moved camera: refused unless `accept_far`."""
    if not rig.is_file():
        raise CalibrationError(f"--rig {rig}: calibrate-camera writes the transform into a RIG.toml; give one")
    cfg = RigConfig.load(rig)
    prior = depth_extrinsic(cfg.depth.T_world_camera, cfg.depth.height_above_terrain_m)
    pixels_world = read_touches(touches) if touches is not None else None
    if not np.isfinite(plane_z):
        raise CalibrationError(f"--plane-z {plane_z}: not a finite height")
    depth, K = _scan(scan)
    inputs = [rig, scan, *([touches] if touches is not None else [])]
    check_output(output, inputs, force)
    fit = fit_touches(depth, K, *pixels_world) if pixels_world is not None else fit_plane(depth, K, prior, plane_z)
    angle, shift = fit.change_from(prior)
    if (angle > FAR_DEG or shift > FAR_M) and not accept_far:
        raise CalibrationError(f"the fit turns the camera {angle:.1f} deg and moves it {shift * 1e3:.0f} mm from "
                               f"the rig's transform (more than {FAR_DEG:g} deg or {FAR_M * 1e3:g} mm): check the "
                               "touches and the scan, or pass --accept-far if the camera was moved")
    text = extrinsic_toml(rig.read_text(), fit)
    RigConfig.model_validate(tomllib.loads(text))  # what is written loads
    with atomic_output(output, inputs, force) as tmp:
        tmp.write_text(text)
    return fit, prior, output


def _scan(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The scan's per-pixel median depth and the intrinsics it was recorded with (the device's)."""
    with Log.open(path) as log:
        frames = list(log.depth_frames())
    if not frames:
        raise CalibrationError(f"{path}: no depth frames")
    K = frames[-1].K
    if any(f.depth_m.shape != frames[0].depth_m.shape or not np.allclose(f.K, K) for f in frames):
        raise CalibrationError(f"{path}: the frames differ in size or intrinsics; record one camera's scan")
    return median_depth([f.depth_m for f in frames]), K
