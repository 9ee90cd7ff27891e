"""The tracker's config: the NatNet server, the markers' ids, the tracker's frame in the rig's world, its noise.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from rig.camera.config import check_rigid
from rig.configbase import DeviceConfig
from rig.kinds import TrackerKind


class TrackerConfig(DeviceConfig):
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
