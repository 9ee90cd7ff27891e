"""Simulated drives: the twin's CiA 402 drive model (motor, gear backlash, encoder counts, current and speed
limits, watchdog, state machine) driven in-process, without CAN frames.

Targets and feedback pass through the same quantisation as the PDOs (per mille of rated torque, encoder
counts), latched at the start of each tick as a SYNC would, so the control loop sees what it sees over
CANopen, minus the bus.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rig.config import DrivesConfig
from rig.drives import canopen as co
from rig.drives.base import Drives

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
        self._cycle = [(n.node_id, models[n.node_id], self.commands[n.node_id]) for n in self.nodes]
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
        i16, i32, csp = co.i16, co.i32, int(co.Mode.CSP)
        for i, (node, d, c) in enumerate(self._cycle):
            d.q, d.qd = q[i], qd[i]
            pm = 1000 / d.rated_torque
            d.latch(c.controlword, c.mode, i16(c.torque * pm), i16(c.torque_offset * pm))
            if c.mode == csp:
                d.target_position = i32(c.position * d.counts_per_rad) / d.counts_per_rad
            d.last_rpdo_t = now
            if bench.faults.can.fault_node == node:
                bench.faults.can.fault_node = None
                d.fault(co.EMCY_GENERIC)
            self._latched[node] = d.tpdo_values()

    def receive(self, t_ns: int) -> None:
        self.check_connected()
        for n in self.nodes:
            fb, d = self.feedback[n.node_id], self.bench.drive_models[n.node_id]
            if d.error_code != fb.error_code:
                self._record_error(n.node_id, d.error_code)  # what an EMCY (or its reset) reports
            values = self._latched.pop(n.node_id, None)
            if values is None:
                continue
            sw, mode, torque, current, pos, vel = values
            fb.statusword, fb.mode = sw, mode
            fb.torque, fb.current = torque * n.rated_torque / 1000, current * n.rated_current / 1000
            fb.position, fb.velocity = pos / n.counts_per_rad, vel / n.counts_per_rad
            fb.t_ns = t_ns
