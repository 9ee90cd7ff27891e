"""The simulated bench: the MuJoCo world, the drives' motor model and the sensor models, stepped on demand.

In ``sim`` mode the rig's devices (``SimDrives``, ``SimForceTorque``, ``SimTracker``) read and write this
bench directly: no frames, no sockets. The twin (``rig.twin.VirtualRig``) is the same bench with the
protocol emulators in front of it. Either way the imperfections are the same objects: sensor noise,
offset and saturation (``GaugeModel``), gear backlash, encoder counts and the drive watchdog
(``EmulatedDrive``), tracker noise and dropouts (``MarkerModel``); tracker latency is the tracker's own.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Self

import numpy as np

from contract.terrain import Terrain, load_terrain
from rig.camera.base import DepthCamera
from rig.config import RigConfig
from rig.sim.camera import CameraFactory, VirtualDepthCamera, simulated_camera
from rig.sim.canopen import EmulatedDrive, FaultInjection, emulated_drives
from rig.sim.gauge import GaugeModel
from rig.sim.markers import MarkerModel
from rig.sim.motor import DriveBank
from rig.sim.world import Simulation


@dataclass
class Faults:
    """Everything the tests can break on purpose."""

    can: FaultInjection = field(default_factory=FaultInjection)
    ft_drop_probability: float = 0.0
    ft_saturate: bool = False
    tracker_dropout: float | None = None
    depth_drop_probability: float = 0.0


class SimBench:
    """One simulated bench. ``step(dt)`` advances it; sensors emit at their rates into whoever listens."""

    def __init__(self, cfg: RigConfig, *, terrain: Terrain | None = None, faults: Faults | None = None,
                 epoch_ns: int | None = None, camera: CameraFactory = simulated_camera) -> None:
        """`camera` builds the depth camera that sees this bench's world (the rig's registry passes its own)."""
        self.config = cfg
        s = cfg.sim
        self.terrain = terrain or load_terrain(s.terrain, s.terrain_size_m, seed=s.seed)
        self.sim = Simulation(self.terrain, s, cfg.depth)
        self.faults = faults or Faults()
        self.drive_bank = DriveBank(list(cfg.drives.nodes))  # every drive's model values, as arrays
        self.drive_models: dict[int, EmulatedDrive] = emulated_drives(cfg.drives, self.drive_bank)
        self._order = [self.drive_models[n.node_id] for n in cfg.drives.nodes]
        self.gauge = GaugeModel(cfg.forcetorque, seed=s.seed)
        self.markers = MarkerModel(cfg.tracker, seed=s.seed)
        self.camera: DepthCamera = camera(cfg, self.sim)  # the config allows simulated kinds or none here
        self.epoch_ns = epoch_ns or time.time_ns()  # log time of simulated t = 0
        self.ft_sink: deque | None = None  # where F/T records go once a sensor streams
        self.tracker_sink: deque[tuple[int, np.ndarray, np.ndarray]] | None = None  # MarkerModel.draw's frames
        self._rdt_sequence = 0
        self._ft_sent = 0
        self._ft_period = 1.0 / cfg.forcetorque.rate_hz
        self._tracker_period = 1.0 / cfg.tracker.rate_hz
        self._ft_due = 0.0
        self._tracker_due = 0.0
        self._drop_rng = self.gauge.rng
        self.steps = 0
        self._substeps: dict[float, int] = {}  # physics steps per `step(dt)`, by dt

    # -- time -------------------------------------------------------------------------------
    def now_ns(self) -> int:
        return self.epoch_ns + int(round(self.sim.time * 1e9))

    def step(self, dt: float) -> None:
        """Advance the bench by `dt` (a whole number of physics steps)."""
        n = self._substeps.get(dt)
        if n is None:
            n = self._substeps[dt] = max(1, int(round(dt / self.sim.timestep)))
        self._apply_faults()
        for _ in range(n):
            self._substep()

    def _substep(self) -> None:
        sim = self.sim
        q, qd = sim.joint_views()
        self._exchange(float(sim.data.time), q, qd)
        sim.step(self.drive_bank.torques(q, qd))
        self.steps += 1
        self._emit_sensors(float(sim.data.time))

    def _held_substep(self) -> None:
        """A timestep of the wall clock before the drives are first enabled: devices answer and sensors stream,
        the leg rests on its stand (a real rig's leg is parked; the twin's disabled one would fall, and the
        enable would catch it mid-swing, just before the tare)."""
        sim = self.sim
        self._exchange(sim.time, sim.joint_positions(), np.zeros(len(self._order)))
        sim.hold()
        self._emit_sensors(sim.time)

    def answer(self) -> None:
        """The devices handle what reached them, the world held still (the drives' start-up SDOs)."""
        sim = self.sim
        self._exchange(sim.time, sim.joint_positions(), sim.joint_velocities())

    def _exchange(self, t: float, q: np.ndarray, qd: np.ndarray) -> None:
        """Before each physics step: the drives' watchdogs (the twin handles its bus traffic here too)."""
        for k in self.drive_bank.watchdog_expired(t, self.config.drives.watchdog_s):
            self._order[k].check_watchdog(t)

    def _apply_faults(self) -> None:
        f = self.faults
        self.gauge.force_saturation = f.ft_saturate
        self.markers.dropout_override = f.tracker_dropout
        if isinstance(self.camera, VirtualDepthCamera):
            self.camera.drop_probability = f.depth_drop_probability

    def _emit_sensors(self, t: float) -> None:
        while self._ft_due <= t + 1e-12:
            self._emit_wrench(self.sim.sensor_wrench())
            self._ft_due += self._ft_period
        if t + 1e-12 >= self._tracker_due:
            self._emit_markers(t, self.sim.marker_positions())
            self._tracker_due += self._tracker_period

    def _emit_wrench(self, wrench: np.ndarray) -> None:
        ft_sequence, status, counts = self.gauge.sample(wrench)
        if self.ft_sink is None:
            return
        self._rdt_sequence += 1
        p = self.faults.ft_drop_probability
        if p and self._drop_rng.random() < p:
            return
        self.ft_sink.append((self._rdt_sequence, ft_sequence, status, counts))
        self._ft_sent += 1

    def ft_delivery(self) -> tuple[int, int]:
        """(records numbered, records delivered) since the sensor started streaming: the difference was lost."""
        return self._rdt_sequence, self._ft_sent

    def _emit_markers(self, t: float, markers: np.ndarray) -> None:
        frame = self.markers.draw(markers)  # drawn with no tracker too: the noise is the same with or without one
        if self.tracker_sink is not None:
            self.tracker_sink.append(frame)

    def close(self) -> None:
        self.camera.disconnect()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
