"""The in-process devices of ``sim`` mode: each reads and writes the simulated bench directly, no frames, no sockets.

- ``SimDrives``: the twin's CiA 402 drive model (motor, gear backlash, encoder counts, current and speed limits,
  watchdog, state machine) without CAN frames. Targets and feedback pass through the same quantisation as the
  PDOs (per mille of rated torque, encoder counts), latched at the start of each tick as a SYNC would, so the
  control loop sees what it sees over CANopen, minus the bus.
- ``SimForceTorque``: the gauge's records as the bench emits them (what RDT would carry).
- ``SimTracker``: the marker model's frames as the bench emits them (what NatNet would carry).
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from rig.drives import canopen as co
from rig.drives.base import ERROR_CODE, Drives
from rig.drives.config import DrivesConfig
from rig.forcetorque.base import ForceTorqueSensor, WrenchSample
from rig.forcetorque.config import ForceTorqueConfig
from rig.sim import motor
from rig.tracker.base import MarkerObservation, Tracker
from rig.tracker.config import TrackerConfig

if TYPE_CHECKING:
    from rig.sim.bench import SimBench


class SimDrives(Drives):
    name = "simulated drives"

    def __init__(self, cfg: DrivesConfig, bench: SimBench) -> None:
        super().__init__(cfg)
        self.bench = bench
        self._latched = False  # a SYNC's TPDO values wait in the bank for receive()

    def connect(self) -> None:
        bank = self.bench.drive_bank
        if [n.node_id for n in bank.nodes] != [n.node_id for n in self.nodes]:
            raise ValueError("the simulated drives and the bench's drive model have other nodes")
        for d in self.bench.drive_models.values():
            d.nmt = co.NmtState.OPERATIONAL
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False

    def send_commands(self) -> None:
        """RPDO1/RPDO2 content of every drive, then the SYNC: latch, and capture what the TPDOs would carry
        (`rig.sim.motor.DriveBank.sync`: the PDOs' quantisation, the CiA 402 latch, one call for all)."""
        self.check_connected()
        bench = self.bench
        sim, bank = bench.sim, bench.drive_bank
        bank.sync(self.command, self.command_words, float(sim.data.time), *sim.joint_views())
        node = bench.faults.can.fault_node
        if node is not None and node in bench.drive_models:
            bench.faults.can.fault_node = None
            d = bench.drive_models[node]
            d.fault(co.EMCY_GENERIC)
            bank.latched[:, d.column] = d.tpdo_values()
        self._latched = True

    def receive(self, t_ns: int) -> None:
        self.check_connected()
        bank = self.bench.drive_bank
        if not self._latched:
            errors = bank.i[motor.ERROR_CODE]
            changed = [k for k, (a, b) in enumerate(zip(errors.tolist(), self.status[ERROR_CODE].tolist(),
                                                        strict=True)) if a != b]
        else:
            self._latched = False
            mask = bank.feedback(self.state, self.status)
            changed = [k for k in range(len(self.nodes)) if mask >> k & 1] if mask else []
            self.feedback_ns[:] = t_ns
            self.answers += 1
        for k in changed:  # what an EMCY (or its reset) reports
            self._record_error(self.nodes[k].node_id, int(bank.i[motor.ERROR_CODE, k]))


class SimForceTorque(ForceTorqueSensor):
    """The sensor in-process: the bench hands it (rdt_sequence, ft_sequence, status, counts) records."""

    name = "simulated force/torque sensor"

    def __init__(self, cfg: ForceTorqueConfig, bench: SimBench) -> None:
        super().__init__(cfg)
        self.bench = bench
        self.records: deque[tuple[int, int, int, list[int]]] = deque()

    def connect(self) -> None:
        self.bench.ft_sink = self.records  # streaming starts, as RDT's start command does
        self.connected = True

    def disconnect(self) -> None:
        if self.bench.ft_sink is self.records:
            self.bench.ft_sink = None
        self.connected = False

    def receive(self, t_ns: int) -> list[WrenchSample]:
        self.check_connected()
        out = []
        records = self.records
        while records:
            out.append(self._sample(*records.popleft(), t_ns))
        return out


class SimTracker(Tracker):
    name = "simulated tracker"

    def __init__(self, cfg: TrackerConfig, bench: SimBench, n_markers: int = 3) -> None:
        super().__init__(cfg, n_markers)
        self.bench = bench
        self.frames: deque[tuple[int, np.ndarray, np.ndarray]] = deque()  # rig.sim.markers.MarkerModel.draw's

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
            out.append(self._observe_arrays(*self.frames.popleft(), t_ns))
        return out
