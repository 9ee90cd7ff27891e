"""The simulated Mini45's gauge, which the twin's Net F/T emulator and the in-process sensor share.

The gauge model adds white noise and a fixed offset, saturates per axis at the sensor's range and quantises
to counts, as the real sensor's DSP hands its records to the Net F/T box. One compiled call per sample.
"""

from __future__ import annotations

import numba
import numpy as np

from rig.forcetorque.base import STATUS_SATURATED
from rig.forcetorque.config import ForceTorqueConfig

NOISE_BLOCK = 4096  # samples of noise drawn at once: per-sample numpy calls on 6 values cost more than the step


class GaugeModel:
    """Noise, offset, saturation and quantisation of one simulated F/T sensor."""

    def __init__(self, cfg: ForceTorqueConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.ft_sequence = 0
        self.force_saturation = False  # fault injection
        self.device_bias = np.zeros(6)  # what the box's bias command took (RDT set-bias)
        self.last_raw = np.zeros(6)  # the latest sample before bias and quantisation
        self._sigma = np.array([cfg.noise_force] * 3 + [cfg.noise_torque] * 3)
        self._noise = np.zeros((0, 6))
        self._next = 0  # the noise block's next row
        self._offset = np.array([*cfg.offset_force, 0.0, 0.0, 0.0])
        self._limits = np.array([cfg.range_force] * 3 + [cfg.range_torque] * 3)
        cpf, cpt = cfg.gauge_counts
        self._scale = np.array([cpf] * 3 + [cpt] * 3)
        self._counts = np.zeros(6, dtype=np.int64)

    def sample(self, wrench: np.ndarray) -> tuple[int, int, list[int]]:
        """(ft_sequence, status, counts) of one sensor sample of `wrench` (force, then torque: the site frame)."""
        self.ft_sequence += 1
        if self._next == len(self._noise):
            self._noise = self.rng.normal(size=(NOISE_BLOCK, 6)) * self._sigma
            self._next = 0
        saturated = _gauge(wrench, self._noise[self._next], self._offset, self.device_bias, self._limits,
                           self._scale, self.force_saturation, self.last_raw, self._counts)
        self._next += 1
        if saturated < 0:
            raise ValueError(f"the simulated F/T sensor read a non-finite wrench {wrench.tolist()}")
        return self.ft_sequence, STATUS_SATURATED if saturated else 0, self._counts.tolist()


@numba.njit(cache=True)
def _gauge(wrench: np.ndarray, noise: np.ndarray, offset: np.ndarray, bias: np.ndarray, limits: np.ndarray,
           scale: np.ndarray, saturated: bool, raw: np.ndarray, counts: np.ndarray) -> int:
    """One sample's counts (Python's round: half to even) and whether an axis saturated (1) or not (0); -1 for a
    non-finite value."""
    for a in range(6):
        v = wrench[a] + noise[a] + offset[a]
        if not np.isfinite(v):
            return -1
        raw[a] = v
        v -= bias[a]
        lim = limits[a]
        if v > lim or v < -lim:
            saturated, v = True, max(-lim, min(lim, v))
        counts[a] = np.rint(v * scale[a])
    return 1 if saturated else 0
