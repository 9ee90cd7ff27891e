"""The rig's devices: one small interface per kind, several implementations behind each, chosen by config.

Like python-can's ``BusABC``: the control code sees ``Drives``, ``ForceTorqueSensor``, ``Tracker`` and
``DepthCamera``; the config's ``kind`` of each device picks the implementation, and :func:`make_devices`
builds them. ``Rig`` receives the devices, so a test or a new sensor hands it its own.

- drives: ``rig.drives.base.Drives``; ``canopen`` (CiA 402 over python-can), ``sim``;
- force/torque: ``rig.forcetorque.base.ForceTorqueSensor``; ``netft`` (ATI RDT over UDP), ``sim``;
- tracker: ``rig.tracker.base.Tracker``; ``natnet`` (OptiTrack NatNet over UDP), ``sim``;
- depth camera: ``rig.camera.depth.DepthCamera``; ``mujoco``, ``raycast``, ``realsense``, ``azure_kinect``, ``none``.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

from contract.errors import DeviceError, NotConnectedError

if TYPE_CHECKING:
    from rig.camera.depth import DepthCamera
    from rig.config import RigConfig
    from rig.drives.base import Drives
    from rig.forcetorque.base import ForceTorqueSensor
    from rig.sim.bench import SimBench
    from rig.tracker.base import Tracker

log = logging.getLogger(__name__)
T = TypeVar("T")


class Device:
    """What every device has: a name for messages and a connection that calls check before use."""

    name = "device"
    connected = False

    def check_connected(self) -> None:
        if not self.connected:
            raise NotConnectedError(f"{self.name} is not connected: call connect() first")


def drain_datagrams(sock: socket.socket, size: int) -> list[bytes]:
    """Every datagram waiting on a non-blocking UDP socket."""
    out = []
    while True:
        try:
            out.append(sock.recv(size))
        except BlockingIOError:
            return out


class UdpClient:
    """The receive side the Net F/T (RDT) and NatNet clients share: a non-blocking UDP socket, read to the end
    each tick; a datagram that does not decode is counted in `malformed` and logged, never fatal."""

    name = "UDP device"
    sock: socket.socket | None = None
    malformed = 0

    def _open_socket(self, bind: tuple[str, int], reuse_address: bool = False,
                     receive_buffer: int | None = None) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if reuse_address:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if receive_buffer:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        sock.bind(bind)
        sock.setblocking(False)
        self.sock = sock
        return sock

    def _close_socket(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _datagrams(self, size: int, decode: Callable[[bytes], T], error: type[Exception]) -> list[T]:
        out = []
        for data in drain_datagrams(self.sock, size):  # type: ignore[arg-type]
            try:
                out.append(decode(data))
            except error as exc:
                self.malformed += 1
                log.warning("%s: %s", self.name, exc)
        return out


@dataclass
class Devices:
    drives: Drives
    forcetorque: ForceTorqueSensor
    tracker: Tracker
    camera: DepthCamera

    def all(self) -> tuple:
        return self.drives, self.forcetorque, self.tracker, self.camera


def make_devices(cfg: RigConfig, bench: SimBench | None = None, scene: object | None = None) -> Devices:
    """The devices the config names. `bench`: the in-process simulation behind ``sim`` devices; `scene`: the
    simulation a ``mujoco``/``raycast`` depth camera renders (default: the bench's)."""
    camera = bench.camera if bench is not None and scene is None else _camera(cfg, scene)
    return Devices(_drives(cfg, bench), _forcetorque(cfg, bench), _tracker(cfg, bench), camera)


def _need_bench(kind: str, bench: SimBench | None) -> SimBench:
    if bench is None:
        raise DeviceError(f"a {kind} 'sim' device needs the in-process simulation (rig.sim.bench.SimBench)")
    return bench


def _drives(cfg: RigConfig, bench: SimBench | None) -> Drives:
    if cfg.drives.kind == "sim":
        from rig.drives.sim import SimDrives

        return SimDrives(cfg.drives, _need_bench("drives", bench))
    from rig.drives.master import DriveChain

    return DriveChain(cfg.drives)


def _forcetorque(cfg: RigConfig, bench: SimBench | None) -> ForceTorqueSensor:
    if cfg.forcetorque.kind == "sim":
        from rig.forcetorque.sim import SimForceTorque

        return SimForceTorque(cfg.forcetorque, _need_bench("forcetorque", bench))
    from rig.forcetorque.rdt import NetFTClient

    return NetFTClient(cfg.forcetorque)


def _tracker(cfg: RigConfig, bench: SimBench | None) -> Tracker:
    from contract.leg import MARKERS

    if cfg.tracker.kind == "sim":
        from rig.tracker.sim import SimTracker

        return SimTracker(cfg.tracker, _need_bench("tracker", bench), n_markers=len(MARKERS))
    from rig.tracker.natnet import NatNetClient

    return NatNetClient(cfg.tracker, n_markers=len(MARKERS))


def _camera(cfg: RigConfig, scene: object | None) -> DepthCamera:
    from rig.camera.depth import make_camera

    try:
        return make_camera(cfg, scene)  # type: ignore[arg-type]
    except ValueError as exc:
        raise DeviceError(str(exc)) from None
