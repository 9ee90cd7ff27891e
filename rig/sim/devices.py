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

from rig.drives import canopen as co
from rig.drives.base import Drives
from rig.drives.config import DrivesConfig
from rig.forcetorque.base import ForceTorqueSensor, WrenchSample
from rig.forcetorque.config import ForceTorqueConfig
from rig.tracker.base import MarkerObservation, MocapFrame, Tracker
from rig.tracker.config import TrackerConfig

_CSP = int(co.Mode.CSP)

if TYPE_CHECKING:
    from rig.sim.bench import SimBench


class SimDrives(Drives):
    name = "simulated drives"

    def __init__(self, cfg: DrivesConfig, bench: SimBench) -> None:
        super().__init__(cfg)
        self.bench = bench
        self._latched: dict[int, tuple[int, int, int, int, int, int]] = {}

    def connect(self) -> None:
        models = self.bench.drive_models
        # per drive, what the cycle needs, looked up once: it runs every tick
        self._cycle = [(n.node_id, models[n.node_id], self.commands[n.node_id], self.feedback[n.node_id],
                        1000 / models[n.node_id].rated_torque, n.rated_torque, n.rated_current, n.counts_per_rad)
                       for n in self.nodes]
        for d in models.values():
            d.nmt = co.NmtState.OPERATIONAL
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False

    def send_commands(self) -> None:
        """RPDO1/RPDO2 content per drive, then the SYNC: latch, and capture what the TPDOs would carry."""
        self.check_connected()
        bench = self.bench
        now = bench.sim.time
        q, qd = bench.sim.joint_positions().tolist(), bench.sim.joint_velocities().tolist()
        i16, i32, csp = co.i16, co.i32, _CSP
        latched = self._latched
        for i, (node, d, c, _, pm, _, _, _) in enumerate(self._cycle):
            d.q, d.qd = q[i], qd[i]
            d.latch(c.controlword, c.mode, i16(c.torque * pm), i16(c.torque_offset * pm))
            if c.mode == csp:
                d.target_position = i32(c.position * d.counts_per_rad) / d.counts_per_rad
            d.last_rpdo_t = now
            if bench.faults.can.fault_node == node:
                bench.faults.can.fault_node = None
                d.fault(co.EMCY_GENERIC)
            latched[node] = d.tpdo_values()

    def receive(self, t_ns: int) -> None:
        self.check_connected()
        latched = self._latched
        for node, d, _, fb, _, rated_torque, rated_current, counts_per_rad in self._cycle:
            if d.error_code != fb.error_code:
                self._record_error(node, d.error_code)  # what an EMCY (or its reset) reports
            values = latched.pop(node, None)
            if values is None:
                continue
            sw, fb.mode, torque, current, pos, vel = values
            fb.statusword = sw
            fb.torque, fb.current = torque * rated_torque / 1000, current * rated_current / 1000
            fb.position, fb.velocity = pos / counts_per_rad, vel / counts_per_rad
            fb.t_ns = t_ns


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
