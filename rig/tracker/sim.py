"""The simulated marker tracker: the marker model the twin's NatNet emulator and the in-process tracker share
(white noise per coordinate, random occlusion per marker and frame), and the in-process tracker itself."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from rig.config import TrackerConfig
from rig.tracker.base import LabeledMarker, MarkerObservation, MocapFrame, Tracker

if TYPE_CHECKING:
    from rig.sim.bench import SimBench


class MarkerModel:
    def __init__(self, cfg: TrackerConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(seed + 1)
        self.frame = 0
        self.dropout_override: float | None = None  # fault injection

    def frame_of(self, t: float, markers: np.ndarray) -> MocapFrame:
        self.frame += 1
        p_drop = self.cfg.dropout_probability if self.dropout_override is None else self.dropout_override
        noisy = (markers + self.rng.normal(0.0, self.cfg.noise_m, markers.shape)).tolist()
        occluded = (self.rng.random(len(markers)) < p_drop).tolist()
        return MocapFrame(self.frame, t, tuple(LabeledMarker(i, tuple(p), o)
                                               for i, (p, o) in enumerate(zip(noisy, occluded, strict=True))))


class SimTracker(Tracker):
    name = "simulated tracker"

    def __init__(self, cfg: TrackerConfig, bench: SimBench, n_markers: int = 3) -> None:
        super().__init__(cfg, n_markers)
        self.bench = bench
        self.frames: deque[MocapFrame] = deque()

    def connect(self) -> None:
        self.bench.tracker_sink = self.frames
        self.connected = True

    def disconnect(self) -> None:
        if self.bench.tracker_sink is self.frames:
            self.bench.tracker_sink = None
        self.connected = False

    def receive(self, t_ns: int) -> list[MarkerObservation]:
        self.check_connected()
        out = []
        while self.frames:
            out.append(self._observe(self.frames.popleft(), t_ns))
        return out
