"""The F/T sensor's config: the Net F/T box's address, its counts, rate, range and the gauge's noise (twin, sim).
"""

from __future__ import annotations

from pydantic import Field

from rig.configbase import DeviceConfig
from rig.kinds import ForceTorqueKind


class ForceTorqueConfig(DeviceConfig):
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
