"""The drives' config: the CAN bus, each CiA 402 drive and its motor, the PDO mapping, the control period.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from contract.probemaths import CONTROL_PERIOD_S
from rig.configbase import ConfigModel, DeviceConfig
from rig.kinds import DrivesKind


class JointDrive(ConfigModel):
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


class CanBusConfig(ConfigModel):
    interface: Literal["virtual", "udp_multicast", "socketcan"] = "virtual"
    channel: str = Field("footprobe", description="virtual: any name; udp_multicast: group address; socketcan: can0")
    port: int = Field(43113, ge=1, le=65535, description="udp_multicast only: UDP port of the group")
    bitrate: int = Field(1_000_000, gt=0)
    receive_own_messages: bool = False
    loopback: bool = Field(True, description="udp_multicast only: keep the group on this machine's loopback (an "
                                             "IPv4 group), so no frame from the network reaches the drives; false: "
                                             "python-can's own socket, on every interface")



class PdoMapping(ConfigModel):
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


class DrivesConfig(DeviceConfig):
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
