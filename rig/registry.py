"""Which class serves each device kind: the config's ``kind`` picks it, as python-can's ``interface`` picks a bus.

Every device the rig, the simulated bench and the bring-up check use is built here, and nowhere else:

- drives: ``canopen`` (CiA 402 over python-can, ``rig.drives.master``), ``sim``;
- force/torque: ``netft`` (ATI RDT over UDP, ``rig.forcetorque.rdt``), ``sim``;
- tracker: ``natnet`` (OptiTrack NatNet over UDP, ``rig.tracker.natnet``), ``sim``;
- depth camera: ``mujoco``, ``raycast`` (``rig.sim.camera``), ``realsense``, ``azure_kinect``, ``none``.

The kinds are `rig.kinds`' names, which the configs' `kind` fields take: the tables below cover exactly those
(checked as this module loads). Each backend's module is imported only when its kind is chosen, so a simulated
rig never loads pyrealsense2 and a real one never loads the simulated camera's renderer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, get_args

import numpy as np

from contract.errors import DeviceError
from contract.leg import MARKERS
from contract.pinhole import depth_extrinsic
from rig.kinds import DepthKind, DrivesKind, ForceTorqueKind, TrackerKind

if TYPE_CHECKING:
    from rig.camera.base import DepthCamera
    from rig.camera.config import DepthConfig
    from rig.config import RigConfig
    from rig.drives.base import Drives
    from rig.drives.config import DrivesConfig
    from rig.forcetorque.base import ForceTorqueSensor
    from rig.forcetorque.config import ForceTorqueConfig
    from rig.sim.bench import SimBench
    from rig.sim.world import Simulation
    from rig.tracker.base import Tracker
    from rig.tracker.config import TrackerConfig


@dataclass
class Devices:
    drives: Drives
    forcetorque: ForceTorqueSensor
    tracker: Tracker
    camera: DepthCamera

    def all(self) -> tuple[Drives, ForceTorqueSensor, Tracker, DepthCamera]:
        return self.drives, self.forcetorque, self.tracker, self.camera


def _bench(kind: str, bench: SimBench | None) -> SimBench:
    if bench is None:
        raise DeviceError(f"a {kind} 'sim' device needs the in-process simulation (rig.sim.bench.SimBench)")
    return bench


def _sim_drives(cfg: DrivesConfig, bench: SimBench | None) -> Drives:
    from rig.sim.devices import SimDrives

    return SimDrives(cfg, _bench("drives", bench))


def _canopen_drives(cfg: DrivesConfig, bench: SimBench | None) -> Drives:
    from rig.drives.master import DriveChain

    return DriveChain(cfg)


def _sim_forcetorque(cfg: ForceTorqueConfig, bench: SimBench | None) -> ForceTorqueSensor:
    from rig.sim.devices import SimForceTorque

    return SimForceTorque(cfg, _bench("forcetorque", bench))


def _netft(cfg: ForceTorqueConfig, bench: SimBench | None) -> ForceTorqueSensor:
    from rig.forcetorque.rdt import NetFTClient

    return NetFTClient(cfg)


def _sim_tracker(cfg: TrackerConfig, bench: SimBench | None) -> Tracker:
    from rig.sim.devices import SimTracker

    return SimTracker(cfg, _bench("tracker", bench), n_markers=len(MARKERS))


def _natnet(cfg: TrackerConfig, bench: SimBench | None) -> Tracker:
    from rig.tracker.natnet import NatNetClient

    return NatNetClient(cfg, n_markers=len(MARKERS))


def _simulated_camera(cfg: RigConfig, scene: Simulation | None) -> DepthCamera:
    from rig.sim.camera import simulated_camera

    if scene is None:
        raise DeviceError(f"depth.kind = {cfg.depth.kind!r} renders a simulated scene, and none was given")
    return simulated_camera(cfg, scene)


def _realsense(cfg: RigConfig, scene: Simulation | None) -> DepthCamera:
    from rig.camera.realsense import RealSenseCamera

    return RealSenseCamera(cfg.depth, _pose(cfg.depth))


def _azure_kinect(cfg: RigConfig, scene: Simulation | None) -> DepthCamera:
    from rig.camera.azure_kinect import AzureKinectCamera

    return AzureKinectCamera(cfg.depth, _pose(cfg.depth))


def _no_camera(cfg: RigConfig, scene: Simulation | None) -> DepthCamera:
    from rig.camera.base import NoDepthCamera

    return NoDepthCamera(cfg.depth)


def _pose(cfg: DepthConfig) -> np.ndarray:
    return depth_extrinsic(cfg.T_world_camera, cfg.height_above_terrain_m)


# kind -> factory, per device; a device's factory takes its own config (a camera's the rig's: a simulated one
# draws its noise from the simulation's seed)
DRIVES: dict[str, Callable[[DrivesConfig, SimBench | None], Drives]] = {"sim": _sim_drives, "canopen": _canopen_drives}
FORCETORQUE: dict[str, Callable[[ForceTorqueConfig, SimBench | None], ForceTorqueSensor]] = {
    "sim": _sim_forcetorque, "netft": _netft}
TRACKERS: dict[str, Callable[[TrackerConfig, SimBench | None], Tracker]] = {"sim": _sim_tracker, "natnet": _natnet}
CAMERAS: dict[str, Callable[[RigConfig, Simulation | None], DepthCamera]] = {
    "mujoco": _simulated_camera, "raycast": _simulated_camera, "realsense": _realsense,
    "azure_kinect": _azure_kinect, "none": _no_camera}


def _covers(table: dict[str, Callable], kinds: object, device: str) -> None:
    """Every kind the configs take has its factory here, and no other (rig.kinds names them)."""
    if set(table) != set(get_args(kinds)):
        raise ImportError(f"rig.registry's {device} factories {sorted(table)} are not rig.kinds' {get_args(kinds)}")


_covers(DRIVES, DrivesKind, "drives")
_covers(FORCETORQUE, ForceTorqueKind, "forcetorque")
_covers(TRACKERS, TrackerKind, "tracker")
_covers(CAMERAS, DepthKind, "depth")


def _kind(table: dict[str, Callable], kind: str | None, device: str) -> Callable:
    if kind not in table:
        raise DeviceError(f"{device}.kind = {kind!r}: footprobe has {', '.join(sorted(table))}")
    return table[kind]


def make_drives(cfg: RigConfig, bench: SimBench | None = None) -> Drives:
    return _kind(DRIVES, cfg.drives.kind, "drives")(cfg.drives, bench)


def make_forcetorque(cfg: RigConfig, bench: SimBench | None = None) -> ForceTorqueSensor:
    return _kind(FORCETORQUE, cfg.forcetorque.kind, "forcetorque")(cfg.forcetorque, bench)


def make_tracker(cfg: RigConfig, bench: SimBench | None = None) -> Tracker:
    return _kind(TRACKERS, cfg.tracker.kind, "tracker")(cfg.tracker, bench)


def make_camera(cfg: RigConfig, scene: Simulation | None = None) -> DepthCamera:
    """The configured depth camera, posed by its calibrated extrinsic; `scene`: what a simulated one sees."""
    return _kind(CAMERAS, cfg.depth.kind, "depth")(cfg, scene)


def make_devices(cfg: RigConfig, bench: SimBench | None = None, scene: Simulation | None = None) -> Devices:
    """The devices the config names. `bench`: the in-process simulation behind ``sim`` devices; `scene`: the
    simulation a ``mujoco``/``raycast`` depth camera renders (default: the bench's own camera)."""
    camera = bench.camera if bench is not None and scene is None else make_camera(cfg, scene)
    return Devices(make_drives(cfg, bench), make_forcetorque(cfg, bench), make_tracker(cfg, bench), camera)
