"""A synthetic session with every stream of the log format: the foundation demo and the tests' source.

The signals are kinematic stand-ins (a pressing, sliding foot over a tilted plane), not physics;
the MuJoCo rig produces the real thing. ``--realtime`` paces the loop to the wall clock, which is
what the crash test needs: 1 kHz wrench + drive streams and 30 Hz depth, then SIGKILL.

    python -m rig.samplelog OUT.mcap --seconds 5 [--realtime]
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import numpy as np

from contract.leg import JOINTS
from contract.pinhole import camera_pose, intrinsics, pixel_rays, to_millimetres
from contract.urdf import CAMERA_FRAME, SENSOR_FRAME, WORLD_FRAME
from logformat import wellknown as wk
from logformat.header import RecorderConfig
from logformat.messages.can_pb2 import CanFrameBatch
from logformat.messages.drive_pb2 import DriveCommands, DriveStates
from logformat.messages.markers_pb2 import MarkerSample
from logformat.messages.probe_pb2 import ForceCommand, ProbeEvent, ProbePhase
from logformat.messages.session_pb2 import SessionInfo
from logformat.messages.wrench_pb2 import Wrench
from logformat.writer import Recorder
from rig.sim.camera import axial_sigma

WIDTH, HEIGHT, FOCAL = 640, 480, 580.0
K = intrinsics(WIDTH, HEIGHT, FOCAL, FOCAL)
CAMERA_HEIGHT_M = 0.8


def plane_depth(T_world_cam: np.ndarray, slope: float = 0.1, rng: np.random.Generator | None = None) -> np.ndarray:
    """Depth (mm, uint16) of the plane z = slope * x seen by the pinhole camera K at T_world_cam."""
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    rays = pixel_rays(K, u, v)
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = rays @ R.T  # world directions per unit camera depth
    # c_z + z d_z = slope (c_x + z d_x)  ->  z = (slope c_x - c_z) / (d_z - slope d_x)
    z = (slope * c[0] - c[2]) / (d[..., 2] - slope * d[..., 0])
    if rng is not None:
        z = z + rng.normal(0.0, axial_sigma(z))
    return to_millimetres(z)


def record_sample_session(path: str | Path, seconds: float = 3.0, rate_hz: float = 1000.0,
                          depth_hz: float = 30.0, realtime: bool = False, seed: int = 0,
                          config: RecorderConfig | None = None, progress: bool = False) -> Recorder:
    rng = np.random.default_rng(seed)
    T_cam = camera_pose(CAMERA_HEIGHT_M)
    depth_frame = plane_depth(T_cam, rng=rng)
    session = SessionInfo(rig_kind="synthetic", terrain="plane:slope=0.1", command="sample", seed=seed)
    rec = Recorder(path, config, session=session)
    with rec:
        t0_ns = time.time_ns()
        start = time.monotonic()
        n = int(seconds * rate_hz)
        depth_every = max(1, round(rate_hz / depth_hz))
        marker_every = max(1, round(rate_hz / 200.0))
        rec.write("/probe/events", ProbeEvent(kind=ProbeEvent.PROBE_START, probe_id=0, foothold_id="f0",
                                              phase=ProbePhase.SWING, target_x=0.1, target_y=0.2), t0_ns)
        for i in range(n):
            if realtime:
                _sleep_until(start + i / rate_hz)
                t_ns = time.time_ns()
            else:
                t_ns = t0_ns + int(i * 1e9 / rate_hz)
            _write_tick(rec, i, t_ns, i / rate_hz, rng)
            if i % marker_every == 0:
                _write_markers(rec, i // marker_every, t_ns, i / rate_hz, rng)
            if i % depth_every == 0:
                _write_depth(rec, t_ns, T_cam, depth_frame)
            if progress and i % int(rate_hz / 10) == 0:
                print(f"t_ns {t_ns} i {i}", flush=True)
    return rec


def _sleep_until(deadline: float) -> None:
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)


def _write_tick(rec: Recorder, i: int, t_ns: int, t: float, rng: np.random.Generator) -> None:
    fz = 25.0 * min(1.0, t / 1.0)
    ft = 0.5 * fz * max(0.0, t - 1.0)
    phi = 2.0 * np.pi * 0.25 * t
    noise = rng.normal(0.0, 0.05, 6)
    rec.write("/ft/wrench", Wrench(frame_id=SENSOR_FRAME, fx=ft * np.cos(phi) + noise[0],
                                   fy=ft * np.sin(phi) + noise[1], fz=fz + noise[2], tx=noise[3], ty=noise[4],
                                   tz=noise[5], rdt_sequence=i, ft_sequence=i), t_ns)
    rec.write("/probe/force_command", ForceCommand(frame_id=WORLD_FRAME, fx=ft * np.cos(phi), fy=ft * np.sin(phi),
                                                   fz=fz), t_ns)
    nodes = range(1, len(JOINTS) + 1)
    rec.write("/drives/state", DriveStates(
        node_id=nodes, joint=JOINTS, position=[0.3 * np.sin(2.0 * np.pi * 0.5 * t + n) for n in nodes],
        velocity=[0.1 * n for n in nodes], torque=[0.5 * n for n in nodes], current=[0.2 * n for n in nodes],
        statusword=[0x1237] * len(nodes), mode=[10] * len(nodes), error_code=[0] * len(nodes)), t_ns)
    rec.write("/drives/command", DriveCommands(
        node_id=nodes, joint=JOINTS, target_position=[0.0] * len(nodes), target_velocity=[0.0] * len(nodes),
        target_torque=[0.5 * n for n in nodes], target_current=[0.0] * len(nodes),
        controlword=[0x000F] * len(nodes), mode=[10] * len(nodes)), t_ns)
    batch = CanFrameBatch(channel="virtual", t_ns=[t_ns] * len(nodes), arbitration_id=[0x180 + n for n in nodes],
                          dlc=[8] * len(nodes), data=[bytes(8)] * len(nodes), tx=[False] * len(nodes),
                          flags=[0] * len(nodes))
    rec.write("/can/frames", batch, t_ns)


def _write_markers(rec: Recorder, frame: int, t_ns: int, t: float, rng: np.random.Generator) -> None:
    foot = np.array([0.1, 0.2, 0.02]) + np.array([0.001 * t, 0.0, 0.0])
    for marker in range(3):
        p = foot + 0.01 * np.array([np.cos(2 * np.pi * marker / 3), np.sin(2 * np.pi * marker / 3), 0.03])
        p = p + rng.normal(0.0, 0.0002, 3)
        rec.write("/tracker/markers", MarkerSample(frame_id=WORLD_FRAME, marker_id=marker, x=p[0], y=p[1], z=p[2],
                                                   visible=True, frame_number=frame), t_ns)
    rec.write("/foot/pose", wk.pose_in_frame(t_ns, WORLD_FRAME, foot), t_ns)


def _write_depth(rec: Recorder, t_ns: int, T_cam: np.ndarray, depth_mm: np.ndarray) -> None:
    rec.write("/tf", wk.frame_transforms(t_ns, [wk.frame_transform(t_ns, WORLD_FRAME, CAMERA_FRAME, T_cam)]), t_ns)
    rec.write("/depth/calibration", wk.camera_calibration(t_ns, K, WIDTH, HEIGHT, CAMERA_FRAME), t_ns)
    rec.write("/depth/image", wk.depth_image(t_ns, depth_mm, CAMERA_FRAME), t_ns)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("output")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--realtime", action="store_true")
    parser.add_argument("--progress", action="store_true", help="print the time of every 100th tick")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even when started with SIGINT ignored (`&`)
    rec = record_sample_session(args.output, args.seconds, args.rate, realtime=args.realtime,
                                progress=args.progress)
    print(f"wrote {rec.written.total()} messages to {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
