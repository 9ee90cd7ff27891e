"""The tracker interface: frames of labelled foot markers in the world frame.

Implementations: ``rig.tracker.natnet.NatNetClient`` (OptiTrack NatNet over UDP: hardware and the twin) and
``rig.sim.devices.SimTracker`` (the same marker model in-process). Both turn a :class:`MocapFrame` into a
:class:`MarkerObservation` here: the latest position of every marker id, which are visible, and the
acquisition time on the rig clock (arrival minus the configured latency).
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from rig.devices import Device
from rig.tracker.config import TrackerConfig


@dataclass(frozen=True)
class LabeledMarker:
    marker_id: int
    position: tuple[float, float, float]
    occluded: bool
    residual: float = 0.0


@dataclass(frozen=True)
class RigidBody:
    body_id: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # quaternion x, y, z, w
    error: float = 0.0  # mean marker error, m
    tracking_valid: bool = True


@dataclass(frozen=True)
class MocapFrame:
    frame_number: int
    timestamp: float  # s, tracker clock
    markers: tuple[LabeledMarker, ...]
    rigid_bodies: tuple[RigidBody, ...] = ()


@dataclass
class MarkerObservation:
    t_ns: int  # acquisition (mid-exposure) time on the rig clock
    frame_number: int
    positions: np.ndarray  # (n, 3) world, m; last known where occluded
    visible: np.ndarray  # (n,) bool


class Tracker(Device):
    """Keeps the latest position of every marker id; counts lost frames by their numbers."""

    name = "tracker"

    def __init__(self, cfg: TrackerConfig, n_markers: int = 3) -> None:
        self.cfg = cfg
        self.n_markers = n_markers
        self.positions = np.full((n_markers, 3), np.nan)
        self.visible = np.zeros(n_markers, dtype=bool)
        self.last_frame: int | None = None
        self.frames_lost = 0
        self.malformed = 0
        self._latency_ns = int(cfg.latency_s * 1e9)

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    @abstractmethod
    def receive(self, t_ns: int) -> list[MarkerObservation]:
        """Every frame that arrived since the last call, oldest first."""

    def _observe(self, frame: MocapFrame, t_ns: int) -> MarkerObservation:
        self._count(frame.frame_number)
        self.visible[:] = False
        for m in frame.markers:
            if 0 <= m.marker_id < self.n_markers and not m.occluded:
                self.positions[m.marker_id] = m.position
                self.visible[m.marker_id] = True
        return MarkerObservation(t_ns - self._latency_ns, frame.frame_number, self.positions.copy(),
                                 self.visible.copy())

    def _observe_arrays(self, frame_number: int, positions: np.ndarray, occluded: np.ndarray,
                        t_ns: int) -> MarkerObservation:
        """`_observe` of a frame given as arrays, marker ids 0 .. n - 1 (the simulated markers' frames)."""
        self._count(frame_number)
        n = min(len(positions), self.n_markers)
        self.visible[:] = False
        self.visible[:n] = ~occluded[:n]
        self.positions[self.visible] = positions[:n][self.visible[:n]]
        return MarkerObservation(t_ns - self._latency_ns, frame_number, self.positions.copy(), self.visible.copy())

    def _count(self, frame_number: int) -> None:
        """Frames lost: the numbers skipped since the last frame."""
        if self.last_frame is not None and frame_number > self.last_frame + 1:
            self.frames_lost += frame_number - self.last_frame - 1
        self.last_frame = frame_number
