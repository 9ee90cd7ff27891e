"""An Intel RealSense depth camera, live or from its recording, through Intel's own SDK (pyrealsense2).

The intrinsics (fx, fy, principal point), the image size and the depth scale are the device's: read from the
stream profile and the depth sensor at connect, never from the config. Frames are converted to millimetres
(a D4xx reports 1 mm units, an L515 0.25 mm) and keep the device's own timestamp beside the rig's.

A recording (`[depth] bag`) plays through the same pipeline: librealsense 2.57+ writes ROS 2 ``.db3`` files,
older versions ROS 1 ``.bag``. Playback is not paced (``set_real_time(False)``): every recorded frame is
delivered once, in order, however slowly the rig asks. open3d's reader is not used for RealSense: its
``RSBagReader`` reads ROS 1 bags only and aligns depth to a colour stream, which a depth-only rig has not.

Wheels (PyPI, December 2026): ``pyrealsense2`` 2.59 for Linux x86_64 (CPython 3.10-3.14), Windows amd64 and
some Linux aarch64 versions (3.9, 3.10, 3.12); macOS has only the community ``pyrealsense2-macosx``.
``open3d`` and ``open3d-cpu`` for Linux x86_64 are built with librealsense too (``RealSenseSensor``).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from contract.errors import DeviceError, NotConnectedError
from rig.camera.base import DepthCamera, DepthObservation
from rig.camera.config import DepthConfig

log = logging.getLogger(__name__)

FRAME_TIMEOUT_MS = 2000


class RealSenseError(DeviceError):
    """A RealSense camera or recording that cannot be used; the message says which and why."""


def _sdk() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise RealSenseError("the RealSense SDK is not installed: pip install pyrealsense2 (macOS: "
                             "pyrealsense2-macosx)") from None
    return rs


class RealSenseCamera(DepthCamera):
    """`kind = "realsense"`: the first connected camera, or the recording in `bag`."""

    name = "RealSense"

    def __init__(self, cfg: DepthConfig, T_world_camera: np.ndarray) -> None:
        super().__init__(cfg)
        self.T = T_world_camera
        self.K: np.ndarray | None = None
        self.depth_scale_m = 0.0
        self.device_name = ""
        self.frames = 0
        self._pipeline: Any = None

    def connect(self) -> None:
        rs = _sdk()
        config = rs.config()
        if self.cfg.bag is not None:
            config.enable_device_from_file(str(self.cfg.bag), repeat_playback=False)
        else:
            if not rs.context().query_devices().size():
                raise RealSenseError("no RealSense camera found (is it on a USB 3 port? rs-enumerate-devices "
                                     "lists what librealsense sees)")
            config.enable_stream(rs.stream.depth, self.cfg.width, self.cfg.height, rs.format.z16,
                                 int(round(self.cfg.rate_hz)))
        pipeline = rs.pipeline()
        try:
            if self.cfg.bag is not None:
                # at the reader's pace, set before the playback starts: set after pipeline.start(), frames
                # played in real time meanwhile were dropped (a loaded machine lost the first frames)
                config.resolve(rs.pipeline_wrapper(pipeline)).get_device().as_playback().set_real_time(False)
            profile = pipeline.start(config)
        except RuntimeError as exc:
            source = f"recording {self.cfg.bag}" if self.cfg.bag else "camera"
            raise RealSenseError(f"RealSense {source} does not start: {exc}") from None
        self._pipeline = pipeline
        device = profile.get_device()
        if self.cfg.bag is not None and device.as_playback().is_real_time():
            pipeline.stop()
            raise RealSenseError(f"RealSense recording {self.cfg.bag}: its playback would not leave real time")
        self._read_calibration(rs, profile, device)
        self.connected = True

    def _read_calibration(self, rs: Any, profile: Any, device: Any) -> None:
        stream = profile.get_stream(rs.stream.depth).as_video_stream_profile()
        i = stream.get_intrinsics()
        self.K = np.array([[i.fx, 0.0, i.ppx], [0.0, i.fy, i.ppy], [0.0, 0.0, 1.0]])
        if any(abs(c) > 1e-9 for c in i.coeffs):  # D4xx depth is undistorted; our back-projection is pinhole
            log.warning("RealSense depth stream has distortion %s (%s); footprobe back-projects it as a pinhole",
                        i.model, list(i.coeffs))
        self.depth_scale_m = float(device.first_depth_sensor().get_depth_scale())
        if device.supports(rs.camera_info.name) and device.supports(rs.camera_info.serial_number):
            name = f"{device.get_info(rs.camera_info.name)} serial {device.get_info(rs.camera_info.serial_number)}"
        else:  # a recording of a software device names neither
            name = "RealSense"
        if self.cfg.bag is not None:
            name += f" (recording {self.cfg.bag.name})"
        self.device_name = (f"{name} {i.width}x{i.height} fx {i.fx:.1f} fy {i.fy:.1f} "
                         f"scale {self.depth_scale_m * 1e3:g} mm")

    def disconnect(self) -> None:
        self.connected = False
        if self._pipeline is not None:
            self._pipeline.stop()
            self._pipeline = None

    def identity(self) -> str:
        return self.device_name or f"RealSense ({self.cfg.bag or 'live'})"

    def grab(self, t_ns: int) -> DepthObservation:
        if self._pipeline is None or self.K is None:
            raise NotConnectedError("RealSense camera is not connected: call connect() first")
        ok, frames = self._pipeline.try_wait_for_frames(FRAME_TIMEOUT_MS)
        if not ok:
            where = f"recording {self.cfg.bag} ended after {self.frames} frames" if self.cfg.bag else \
                f"no frame from the camera for {FRAME_TIMEOUT_MS} ms"
            raise RealSenseError(f"RealSense: {where}")
        depth = frames.get_depth_frame()
        self.frames += 1
        raw = np.asanyarray(depth.get_data())
        mm = raw.copy() if abs(self.depth_scale_m - 1e-3) < 1e-9 else to_mm(raw, self.depth_scale_m)
        return DepthObservation(t_ns, mm, self.K, self.T, device_t_ns=int(round(depth.get_timestamp() * 1e6)))


def to_mm(raw: np.ndarray, scale_m: float) -> np.ndarray:
    """Device units to millimetres, 0 (no return) kept, saturating at the uint16 range."""
    return np.clip(np.round(raw.astype(np.float64) * (scale_m * 1e3)), 0, 65535).astype(np.uint16)
