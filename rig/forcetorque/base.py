"""The force/torque sensor interface: wrench samples with their sequence numbers and status.

Implementations: ``rig.forcetorque.rdt.NetFTClient`` (ATI Net F/T over UDP: hardware and the twin) and
``rig.sim.devices.SimForceTorque`` (the same gauge model in-process). Both turn raw records (sequence
numbers, status word, counts) into :class:`WrenchSample` here, with the same loss accounting and bias.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from rig.devices import Device
from rig.forcetorque.config import ForceTorqueConfig

STATUS_SATURATED = 0x00020000  # the gauge-saturation flag of the RDT status word
STATUS_ERROR = 0x80000000


@dataclass
class WrenchSample:
    t_ns: int
    force: np.ndarray  # N, sensor frame, bias removed
    torque: np.ndarray  # N m
    status: int
    rdt_sequence: int
    ft_sequence: int

    @property
    def values(self) -> np.ndarray:
        """fx, fy, fz, tx, ty, tz: the one array force and torque are views of (`_sample` makes them so), or a
        copy of both."""
        six = self.force.base
        if six is not None and six.shape == (6,) and self.torque.base is six:
            return six
        return np.concatenate([self.force, self.torque])

    @property
    def saturated(self) -> bool:
        return bool(self.status & STATUS_SATURATED)


class ForceTorqueSensor(Device):
    """Streams wrench samples; counts lost and reordered records by their sequence numbers."""

    name = "force/torque sensor"

    def __init__(self, cfg: ForceTorqueConfig) -> None:
        self.cfg = cfg
        self.bias = np.zeros(6)
        self.last_rdt: int | None = None
        self.lost = 0
        self.out_of_order = 0
        self.malformed = 0
        self.received = 0
        self.latest: WrenchSample | None = None
        self.set_calibration(*cfg.gauge_counts)

    def identity(self) -> str:
        return f"{self.counts_per_force:g} counts/N, {self.counts_per_torque:g} counts/N m"

    def set_calibration(self, counts_per_force: float, counts_per_torque: float) -> None:
        self.counts_per_force, self.counts_per_torque = counts_per_force, counts_per_torque
        self._scale = np.array([1 / counts_per_force] * 3 + [1 / counts_per_torque] * 3)

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    @abstractmethod
    def receive(self, t_ns: int) -> list[WrenchSample]:
        """Every sample that arrived since the last call, in arrival order, stamped `t_ns`."""

    def _sample(self, rdt_sequence: int, ft_sequence: int, status: int, counts: tuple[int, ...] | list[int],
                t_ns: int) -> WrenchSample:
        if self.last_rdt is not None:
            gap = (rdt_sequence - self.last_rdt) & 0xFFFFFFFF
            if gap == 0 or gap > 0x7FFFFFFF:
                self.out_of_order += 1
            else:
                self.lost += gap - 1
                self.last_rdt = rdt_sequence
        else:
            self.last_rdt = rdt_sequence
        self.received += 1
        w = np.asarray(counts, dtype=np.float64) * self._scale - self.bias
        sample = WrenchSample(t_ns, w[:3], w[3:], status, rdt_sequence, ft_sequence)
        self.latest = sample
        return sample

    def tare(self, samples: list[WrenchSample]) -> None:
        """Software bias: subtract the mean of `samples` (taken unloaded) from every later sample."""
        if not samples:
            raise ValueError("tare needs at least one sample")
        self.bias = self.bias + np.mean([np.concatenate([s.force, s.torque]) for s in samples], axis=0)
