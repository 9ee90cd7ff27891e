"""Rig configuration: one pydantic model per device, one explicit mode for the whole rig, loaded from TOML.

    cfg = RigConfig.load("virtual")        # the built-in virtual rig: mode "sim" (in-process, fast)
    cfg = RigConfig.load("twin")           # the wire-level twin: CANopen, RDT and NatNet emulated from MuJoCo
    cfg = RigConfig.load("myrig.toml")     # a real rig: mode = "hardware"

The mode decides what runs; each device's ``kind`` names its implementation and defaults from the mode:

| mode       | drives  | forcetorque | tracker | depth                                   |
|------------|---------|-------------|---------|-----------------------------------------|
| `hardware` | canopen | netft       | natnet  | realsense, azure_kinect or none         |
| `twin`     | canopen | netft       | natnet  | mujoco (default), raycast or none       |
| `sim`      | sim     | sim         | sim     | mujoco (default), raycast or none       |

A kind the mode cannot run (a simulated device in hardware mode, a protocol client in sim mode) or a
hardware address in sim mode is refused with one line naming the fields: a config never silently turns
into something else, and hardware mode never starts a simulation or rewrites an address.

Invalid files fail with field-level messages (``drives.nodes.0.gear_ratio: Input should be greater
than 0``), never with a traceback from deep inside a driver.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from contract.configfile import beside, load_toml
from contract.errors import ConfigError
from contract.probemaths import CONTROL_PERIOD_S

Mode = Literal["hardware", "twin", "sim"]
DrivesKind = Literal["canopen", "sim"]
ForceTorqueKind = Literal["netft", "sim"]
TrackerKind = Literal["natnet", "sim"]
DepthKind = Literal["mujoco", "raycast", "realsense", "azure_kinect", "none"]
SIMULATED_DEPTH = ("mujoco", "raycast")
REAL_DEPTH = ("realsense", "azure_kinect")
_LEGACY_KINDS = ("virtual", "real")  # before modes: each device was "real" or "virtual"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class _Device(_Model):
    @model_validator(mode="before")
    @classmethod
    def _legacy_kind(cls, data: object) -> object:
        if isinstance(data, dict) and data.get("kind") in _LEGACY_KINDS:
            raise ValueError(f"kind = {data['kind']!r} is gone: set the rig's mode (top-level mode = \"hardware\", "
                             "\"twin\" or \"sim\") and leave kind out, or name the implementation")
        return data


class JointDrive(_Model):
    """One CiA 402 drive and its motor, as the master and the emulator both see it."""

    joint: str
    node_id: int = Field(ge=1, le=127)
    gear_ratio: float = Field(100.0, gt=0)
    torque_constant: float = Field(0.05, gt=0, description="N m / A, motor side")
    rated_current: float = Field(4.0, gt=0, description="A; 0x6075, the unit of torque/current PDOs (per mille)")
    max_current: float = Field(10.0, gt=0, description="A; the drive clips its current here")
    max_velocity: float = Field(6.0, gt=0, description="rad/s, joint side; torque fades to 0 above it")
    encoder_counts: int = Field(16384, gt=0, description="counts per motor revolution")
    backlash: float = Field(0.004, ge=0, description="rad, joint side (0.23 deg)")
    position_gain: float = Field(120.0, ge=0, description="CSP stiffness, N m / rad")
    velocity_gain: float = Field(4.0, ge=0, description="CSP damping, N m s / rad")
    eds: Path | None = Field(None, description="the drive's EDS file: every mapped object is checked against it")

    @property
    def rated_torque(self) -> float:
        """Joint-side torque at rated current (the unit of 0x6071/0x6077 is 1/1000 of it)."""
        return self.rated_current * self.torque_constant * self.gear_ratio

    @property
    def counts_per_rad(self) -> float:
        return self.encoder_counts * self.gear_ratio / (2.0 * 3.141592653589793)


class CanBusConfig(_Model):
    interface: Literal["virtual", "udp_multicast", "socketcan"] = "virtual"
    channel: str = Field("footprobe", description="virtual: any name; udp_multicast: group address; socketcan: can0")
    port: int = Field(43113, ge=1, le=65535, description="udp_multicast only: UDP port of the group")
    bitrate: int = Field(1_000_000, gt=0)
    receive_own_messages: bool = False
    loopback: bool = Field(True, description="udp_multicast only: keep the group on this machine's loopback (an "
                                             "IPv4 group), so no frame from the network reaches the drives; false: "
                                             "python-can's own socket, on every interface")



class PdoMapping(_Model):
    """What each PDO carries, as CiA mapping entries (index << 16 | subindex << 8 | bits; TOML takes 0x60410010).
    RPDOs: the master sends them, the drive latches them on SYNC; TPDOs: the drive answers every SYNC."""

    rpdo: list[list[int]] = Field(default_factory=lambda: [list(p) for p in _pdo().DEFAULT_RPDOS], max_length=4)
    tpdo: list[list[int]] = Field(default_factory=lambda: [list(p) for p in _pdo().DEFAULT_TPDOS], max_length=4)

    @model_validator(mode="after")
    def _compiles(self) -> PdoMapping:
        pdo = _pdo()
        try:
            pdo.check_set(self.rpdo, receive=True)
            pdo.check_set(self.tpdo, receive=False)
        except pdo.MappingError as exc:
            raise ValueError(str(exc)) from None
        return self


def _pdo() -> Any:
    from rig.drives import pdo  # no import cycle: pdo imports nothing of footprobe's

    return pdo


class DrivesConfig(_Device):
    kind: DrivesKind | None = Field(None, description="canopen (hardware, twin) or sim; default: from the mode")
    bus: CanBusConfig = Field(default_factory=CanBusConfig)
    nodes: list[JointDrive] = Field(default_factory=lambda: [
        JointDrive(joint="hip_abduction", node_id=1),
        JointDrive(joint="hip_flexion", node_id=2),
        JointDrive(joint="knee", node_id=3),
    ])
    sync_period_s: float = Field(CONTROL_PERIOD_S, gt=0, description="control and SYNC period")
    watchdog_s: float = Field(0.05, gt=0, description="no RPDO for this long: the drive faults, torque off")
    heartbeat_s: float = Field(0.1, gt=0, description="heartbeat producer period, drives (0x1017) and master")
    heartbeat_timeout_s: float = Field(0.5, gt=0, description="a heartbeat missing this long: the node is lost "
                                                              "(the master's check, and each drive's 0x1016)")
    master_node_id: int = Field(127, ge=1, le=127, description="the node id of the master's own heartbeat")
    sdo_timeout_s: float = Field(0.5, gt=0, description="start-up: an SDO unanswered this long fails the drive")
    pdo: PdoMapping = Field(default_factory=PdoMapping)
    # twin only: the mapping the emulated drives power up with ("alternate": another vendor's defaults, which
    # the master's start-up must remap)
    emulated_mapping: Literal["footprobe", "alternate"] = "footprobe"

    @model_validator(mode="after")
    def _unique(self) -> DrivesConfig:
        ids = [n.node_id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"node ids must be unique, got {ids}")
        if len(self.nodes) != 3:
            raise ValueError("the leg has 3 joints: hip_abduction, hip_flexion, knee")
        if self.master_node_id in ids:
            raise ValueError(f"master_node_id {self.master_node_id} is a drive's node id")
        if self.heartbeat_timeout_s <= self.heartbeat_s:
            raise ValueError(f"heartbeat_timeout_s ({self.heartbeat_timeout_s}) must exceed heartbeat_s "
                             f"({self.heartbeat_s})")
        return self


class ForceTorqueConfig(_Device):
    kind: ForceTorqueKind | None = Field(None, description="netft (hardware, twin) or sim; default: from the mode")
    host: str = "127.0.0.1"
    port: int = Field(49152, ge=1, le=65535, description="Net F/T RDT port")
    counts_per_force: float | None = Field(None, gt=0, description="unset: read from the sensor's calibration "
                                                                     "(http://host/netftapi2.xml, cfgcpf)")
    counts_per_torque: float | None = Field(None, gt=0, description="unset: read from the sensor (cfgcpt)")
    http_port: int = Field(80, ge=1, le=65535, description="the sensor's web server (its calibration XML)")
    rate_hz: float = Field(1000.0, gt=0, le=7000.0)
    # twin and sim only: the sensor's imperfections (ATI Mini45: resolution ~1/16 N, range 290 N)
    noise_force: float = Field(0.06, ge=0, description="N, std")
    noise_torque: float = Field(0.002, ge=0, description="N m, std")
    offset_force: tuple[float, float, float] = (0.4, -0.3, 0.8)
    range_force: float = Field(290.0, gt=0, description="|F| per axis that saturates, N")
    range_torque: float = Field(10.0, gt=0, description="|T| per axis that saturates, N m")

    @property
    def gauge_counts(self) -> tuple[float, float]:
        """The simulated gauge's calibration (counts per N, per N m): the configured one, else the Mini45's 1e6."""
        return self.counts_per_force or 1_000_000.0, self.counts_per_torque or 1_000_000.0


class TrackerConfig(_Device):
    kind: TrackerKind | None = Field(None, description="natnet (hardware, twin) or sim; default: from the mode")
    protocol: Literal["natnet"] = "natnet"
    host: str = "127.0.0.1"
    port: int = Field(1511, ge=1, le=65535, description="NatNet data port the client listens on")
    rate_hz: float = Field(200.0, gt=0)
    latency_s: float = Field(0.004, ge=0)
    noise_m: float = Field(0.0002, ge=0)
    dropout_probability: float = Field(0.0, ge=0, le=1, description="per marker per frame (occlusion)")
    natnet_version: str = Field("4.1", pattern=r"^[34]\.\d+$", description="the bitstream without a server to ask "
                                "(and the one the twin streams)")
    server: str | None = Field(None, description="Motive's address: NAT_CONNECT on its command port, and the "
                                                 "bitstream of the version it answers")
    command_port: int = Field(1510, ge=1, le=65535)
    multicast_group: str | None = Field(None, description="join this group (Motive's default 239.255.42.99); "
                                                          "None: unicast to host:port")
    multicast_interface: str = Field("0.0.0.0", description="the local interface address the group is joined on")
    marker_ids: list[int] | None = Field(None, description="NatNet labeled-marker ids (model << 16 | marker) of "
                                                           "footprobe's foot markers, in order; default 0, 1, 2")
    T_world_tracker: list[list[float]] = Field(default_factory=lambda: [[1.0, 0, 0, 0], [0, 1.0, 0, 0],
                                                                        [0, 0, 1.0, 0], [0, 0, 0, 1.0]],
                                               description="4x4 rigid transform, tracker frame -> rig world")

    @model_validator(mode="after")
    def _rigid(self) -> TrackerConfig:
        check_rigid(self.T_world_tracker, "T_world_tracker")
        if self.marker_ids is not None and len(set(self.marker_ids)) != len(self.marker_ids):
            raise ValueError(f"marker_ids must be unique, got {self.marker_ids}")
        return self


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


class DepthConfig(_Device):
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


class SimConfig(_Model):
    # physical ranges, checked before anything starts: a 1e-9 s step never finishes a probe, a friction of 1e308
    # turns the contact solver's numbers into NaN
    timestep_s: float = Field(0.001, ge=1e-4, le=0.002, description="physics step (0.1 to 2 ms)")
    collision_cell_m: float = Field(0.004, ge=5e-4, le=0.02, description="terrain resolution for contact (rendering: "
                                                                         "full)")
    friction: float = Field(0.8, gt=0, le=5.0, description="Coulomb friction coefficient foot/terrain (rubber on "
                                                           "anything is below 2)")
    terrain: str = Field("flat", description="flat, incline:<deg>, blocks, natural or FILE.npz")
    terrain_size_m: float = Field(0.3, gt=0.05, le=1.0)
    seed: int = 0
    realtime: bool = False

    @model_validator(mode="after")
    def _terrain_is_known(self) -> SimConfig:
        from contract.terrain import parse_terrain

        try:  # a bad terrain fails with the config, before any output
            parse_terrain(self.terrain, self.terrain_size_m)
        except ValueError as exc:
            raise ValueError(f"terrain {self.terrain!r}: {exc}") from None
        return self


_PROTOCOL_KINDS = {"drives": "canopen", "forcetorque": "netft", "tracker": "natnet"}
_LOOPBACK = ("127.0.0.1", "localhost", "::1")


class RigConfig(_Model):
    name: str = "virtual"
    mode: Mode = Field("sim", description="hardware: real devices only; twin: MuJoCo behind the real protocols; "
                                          "sim: MuJoCo in-process, no wire")
    # factories, not shared instances: the validator below fills in each device's kind
    drives: DrivesConfig = Field(default_factory=DrivesConfig)
    forcetorque: ForceTorqueConfig = Field(default_factory=ForceTorqueConfig)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)
    depth: DepthConfig = Field(default_factory=DepthConfig)
    sim: SimConfig = Field(default_factory=SimConfig)

    @model_validator(mode="after")
    def _kinds_follow_the_mode(self) -> RigConfig:
        """Fill each device's kind from the mode; refuse what the mode cannot run, naming every field."""
        bad: list[str] = []
        for name, protocol in _PROTOCOL_KINDS.items():
            dev = getattr(self, name)
            want = "sim" if self.mode == "sim" else protocol
            if dev.kind is None:
                dev.kind = want
            elif dev.kind != want:
                bad.append(f"{name}.kind = {dev.kind!r} (mode {self.mode!r} needs {want!r})")
        allowed = (*REAL_DEPTH, "none") if self.mode == "hardware" else (*SIMULATED_DEPTH, "none")
        if self.depth.kind is None:
            self.depth.kind = "none" if self.mode == "hardware" else "mujoco"
        elif self.depth.kind not in allowed:
            bad.append(f"depth.kind = {self.depth.kind!r} (mode {self.mode!r} takes {' or '.join(allowed)})")
        if self.mode == "sim":
            bad += self._hardware_addresses()
        if bad:
            hint = "; a real rig needs mode = \"hardware\"" if self.mode == "sim" else ""
            raise ValueError(f"mode {self.mode!r} cannot run: " + "; ".join(bad) + hint)
        return self

    def _hardware_addresses(self) -> list[str]:
        out = []
        if self.drives.bus.interface == "socketcan":
            out.append(f"drives.bus.interface = 'socketcan' (channel {self.drives.bus.channel!r}) is a hardware bus")
        for name, field in (("forcetorque", "host"), ("tracker", "host"), ("tracker", "server")):
            host = getattr(getattr(self, name), field)
            if host is not None and host not in _LOOPBACK:
                out.append(f"{name}.{field} = {host!r} is a hardware address")
        return out

    @property
    def virtual(self) -> bool:
        """True when nothing here touches hardware (twin or sim)."""
        return self.mode != "hardware"

    def files(self) -> list[Path]:
        """The files this configuration reads when a session runs: a terrain .npz, a RealSense recording, the
        drives' EDS files. No session output may be one of them."""
        named = [Path(self.sim.terrain)] if self.sim.terrain.endswith(".npz") else []
        named += [self.depth.bag] if self.depth.bag is not None else []
        return named + [n.eds for n in self.drives.nodes if n.eds is not None]

    def with_mode(self, mode: Mode) -> RigConfig:
        """The same rig in another mode, each device's kind chosen afresh from it."""
        data = self.model_dump()
        data["mode"] = mode
        for name in ("drives", "forcetorque", "tracker", "depth"):
            data[name]["kind"] = None
        return RigConfig.model_validate(data)

    @classmethod
    def load(cls, source: str | Path) -> RigConfig:
        """'virtual' (built in, sim mode), 'twin' (built in, twin mode) or a TOML file."""
        if str(source) in ("virtual", "sim"):
            return cls()
        if str(source) == "twin":
            return cls(mode="twin")
        path = Path(source)

        def terrain_beside(data: dict) -> None:
            sim = data.get("sim")
            if isinstance(sim, dict) and isinstance(sim.get("terrain"), str):
                sim["terrain"] = beside(path, sim["terrain"], (".npz",))

        cfg = load_toml(cls, path, prepare=terrain_beside, missing=f"no rig config {path} (use 'virtual' for the "
                        "built-in simulated rig, 'twin' for the wire-level twin)")
        for n in cfg.drives.nodes:  # an EDS path is relative to the file that names it
            if n.eds is not None:
                n.eds = n.eds if n.eds.is_absolute() else path.parent / n.eds
                if not n.eds.is_file():
                    raise ConfigError(f"{path}: drives.nodes ({n.joint}).eds: no file {n.eds}")
        bag = cfg.depth.bag
        if bag is not None:
            cfg.depth.bag = bag if bag.is_absolute() else path.parent / bag
            if not cfg.depth.bag.is_file():
                raise ConfigError(f"{path}: depth.bag: no file {cfg.depth.bag}")
        return cfg
