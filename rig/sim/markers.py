"""The simulated markers, which the twin's NatNet emulator and the in-process tracker share: white noise per
coordinate, random occlusion per marker and frame."""

from __future__ import annotations

import numpy as np

from rig.tracker.base import LabeledMarker, MocapFrame
from rig.tracker.config import TrackerConfig


class MarkerModel:
    def __init__(self, cfg: TrackerConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(seed + 1)
        self.frame = 0
        self.dropout_override: float | None = None  # fault injection

    def draw(self, markers: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        """The next frame as arrays: its number, the markers' noisy positions (n, 3) and which are occluded."""
        self.frame += 1
        p_drop = self.cfg.dropout_probability if self.dropout_override is None else self.dropout_override
        noisy = markers + self.rng.normal(0.0, self.cfg.noise_m, markers.shape)
        return self.frame, noisy, self.rng.random(len(markers)) < p_drop

    def frame_of(self, t: float, markers: np.ndarray) -> MocapFrame:
        """The next frame as NatNet carries it (the twin's server)."""
        frame, noisy, occluded = self.draw(markers)
        return MocapFrame(frame, t, tuple(LabeledMarker(i, tuple(p), o) for i, (p, o)
                                          in enumerate(zip(noisy.tolist(), occluded.tolist(), strict=True))))
