"""`footprobe calibrate-camera`: the depth camera's extrinsic from a scan and touched points (or a plane)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from footprobe.commands import command
from footprobe.options import add_force, add_json


def _calibrate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="the RIG.toml whose [depth] T_world_camera is calibrated")
    p.add_argument("--scan", required=True, help="a log with the camera's depth frames (footprobe scan)")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--touches", help="CSV with columns u, v, x, y, z: a pixel of the scan and the world point "
                                       "the tracked foot touched there; three or more rows")
    how.add_argument("--plane", action="store_true", help="fit the flat surface the scan sees: tilt and height "
                                                          "only (yaw, x and y stay the rig's)")
    p.add_argument("--plane-z", type=float, default=0.0, help="the surface's measured world height, m (default 0)")
    p.add_argument("--accept-far", action="store_true",
                   help="write a fit more than 20 deg or 200 mm from the rig's transform (the camera was moved)")
    p.add_argument("-o", "--output", required=True, help="the calibrated RIG.toml to write")
    add_force(p)
    add_json(p)


@command("calibrate-camera", "the depth camera's extrinsic from a scan and touched points (or a plane)",
         _calibrate_arguments)
def _cmd_calibrate_camera(args: argparse.Namespace) -> int:
    from footprobe.calibrate import calibrate_camera

    fit, prior, out = calibrate_camera(Path(args.rig), Path(args.scan), Path(args.output), force=args.force,
                                       touches=Path(args.touches) if args.touches else None, plane_z=args.plane_z,
                                       accept_far=args.accept_far)
    angle, shift = fit.change_from(prior)
    summary = {"method": fit.method, "rms_mm": round(fit.rms_m * 1e3, 3),
               "max_mm": round(float(fit.residuals_m.max()) * 1e3, 3), **fit.details,
               "change_deg": round(angle, 3), "change_mm": round(shift * 1e3, 2),
               "T_world_camera": fit.T_world_camera.round(6).tolist(), "rig": str(out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{fit.method}: residual rms {summary['rms_mm']} mm, max {summary['max_mm']} mm; "
              f"{angle:.2f} deg and {shift * 1e3:.1f} mm from the rig's transform -> {out}")
    return 0
