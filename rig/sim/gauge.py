"""The simulated Mini45's gauge, which the twin's Net F/T emulator and the in-process sensor share.

The gauge model adds white noise and a fixed offset, saturates per axis at the sensor's range and quantises
to counts, as the real sensor's DSP hands its records to the Net F/T box.
"""

from __future__ import annotations

import numpy as np

from rig.forcetorque.base import STATUS_SATURATED
from rig.forcetorque.config import ForceTorqueConfig


class GaugeModel:
    """Noise, offset, saturation and quantisation of one simulated F/T sensor."""

    def __init__(self, cfg: ForceTorqueConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.ft_sequence = 0
        self.force_saturation = False  # fault injection
        self.device_bias = [0.0] * 6
        self.last_raw = [0.0] * 6
        self._noise_block: list[list[float]] = []
        self._offset = [*cfg.offset_force, 0.0, 0.0, 0.0]
        self._limits = [cfg.range_force] * 3 + [cfg.range_torque] * 3
        cpf, cpt = cfg.gauge_counts
        self._scale = [cpf] * 3 + [cpt] * 3

    def sample(self, force: np.ndarray, torque: np.ndarray) -> tuple[int, int, list[int]]:
        """(ft_sequence, status, counts) of one sensor sample."""
        self.ft_sequence += 1
        raw = [v + n + o for v, n, o in zip(force.tolist() + torque.tolist(), self._noise(), self._offset,
                                            strict=True)]
        self.last_raw = raw
        counts, saturated = [], self.force_saturation
        for v, b, lim, scale in zip(raw, self.device_bias, self._limits, self._scale, strict=True):
            v -= b
            if v > lim or v < -lim:
                saturated, v = True, max(-lim, min(lim, v))
            counts.append(round(v * scale))
        return self.ft_sequence, STATUS_SATURATED if saturated else 0, counts

    def _noise(self) -> list[float]:
        # drawn in blocks: per-sample numpy calls on 6 values cost more than the physics step
        if not self._noise_block:
            cfg = self.cfg
            block = self.rng.normal(size=(4096, 6)) * np.array([cfg.noise_force] * 3 + [cfg.noise_torque] * 3)
            self._noise_block = block.tolist()[::-1]
        return self._noise_block.pop()
