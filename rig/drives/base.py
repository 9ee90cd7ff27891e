"""The drives interface: the three CiA 402 joint drives as the control code sees them.

Implementations: ``rig.drives.master.DriveChain`` (CANopen over any python-can bus: hardware and the twin)
and ``rig.sim.devices.SimDrives`` (the same drive model in-process, no frames). One cycle per control tick:
``send_commands()`` hands this tick's targets to the drives, the clock advances, ``receive(t_ns)`` reads
their feedback. Everything else (the CiA 402 walk, fault checks, arrays of feedback) is shared here.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from contract.errors import DriveError
from rig.devices import Device
from rig.drives import canopen as co
from rig.drives.config import DrivesConfig, JointDrive

if TYPE_CHECKING:
    import can

    from rig.drives.startup import DriveIdentity

_CST = int(co.Mode.CST)
FrameHook = Callable[["can.Message", bool], None]  # (raw frame, sent) -> log it; drives without a bus never call it


@dataclass
class JointFeedback:
    node_id: int
    joint: str
    position: float = float("nan")  # rad, joint side, from the motor encoder
    velocity: float = 0.0
    torque: float = 0.0  # N m
    current: float = 0.0  # A
    statusword: int = 0
    mode: int = 0
    error_code: int = 0
    t_ns: int = 0

    @property
    def state(self) -> co.State:
        return co.state_from_statusword(self.statusword)


@dataclass
class JointCommand:
    controlword: int = co.CW_DISABLE_VOLTAGE
    mode: int = int(co.Mode.CST)
    torque: float = 0.0  # N m
    position: float = 0.0  # rad
    torque_offset: float = 0.0


class Drives(Device):
    """The leg's drives: enable/disable, targets, feedback, faults."""

    name = "drives"

    def __init__(self, cfg: DrivesConfig) -> None:
        self.cfg = cfg
        self.nodes: list[JointDrive] = list(cfg.nodes)
        self._node_cfg = {n.node_id: n for n in self.nodes}
        self.feedback = {n.node_id: JointFeedback(n.node_id, n.joint) for n in self.nodes}
        self.commands = {n.node_id: JointCommand() for n in self.nodes}
        # the same objects in node order: what the tick reads and sets
        self.ordered_feedback = [self.feedback[n.node_id] for n in self.nodes]
        self.ordered_commands = [self.commands[n.node_id] for n in self.nodes]
        self.emcy: list[tuple[int, int]] = []  # (node, error code) in the order they arrived
        self.protocol_errors = 0
        self.on_frame: FrameHook | None = None
        self.identities: dict[int, DriveIdentity] = {}  # node -> what it said at start-up

    def configure(self, wait: Callable[[], None]) -> None:
        """Bring every drive to where it takes commands, without enabling it; `wait` lets a period pass."""

    def node_identity(self, node_id: int) -> str:
        """What drive `node_id` said it is at start-up (vendor, product, revision, serial), or "-"."""
        ident = self.identities.get(node_id)
        return ident.describe() if ident else "-"

    def heartbeat_seen(self, node_id: int) -> bool:
        """Whether drive `node_id` is heard producing its heartbeat (drives without one: always)."""
        return True

    # -- the cycle ----------------------------------------------------------------------------
    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    @abstractmethod
    def send_commands(self) -> None:
        """Hand this tick's targets to every drive (they latch them together)."""

    @abstractmethod
    def receive(self, t_ns: int) -> None:
        """Read every drive's feedback that arrived; stamp it `t_ns`."""

    def _record_error(self, node: int, code: int) -> None:
        self.feedback[node].error_code = code
        self.emcy.append((node, code))

    # -- commands -------------------------------------------------------------------------------
    def set_torques(self, torques: np.ndarray) -> None:
        for c, tau in zip(self.ordered_commands, np.asarray(torques, dtype=float).tolist(), strict=True):
            c.mode, c.torque, c.torque_offset = _CST, tau, 0.0

    def set_positions(self, positions: np.ndarray, torque_offsets: np.ndarray | None = None) -> None:
        offsets = np.zeros(len(self.nodes)) if torque_offsets is None else torque_offsets
        for n, q, off in zip(self.nodes, positions, offsets, strict=True):
            c = self.commands[n.node_id]
            c.mode, c.position, c.torque_offset = int(co.Mode.CSP), float(q), float(off)

    def request_enable(self) -> bool:
        """Advance each drive one step along shutdown -> switch on -> enable; True once all are enabled."""
        done = True
        for n in self.nodes:
            fb, c = self.feedback[n.node_id], self.commands[n.node_id]
            try:
                state = fb.state
            except co.CanProtocolError:
                state = co.State.NOT_READY_TO_SWITCH_ON
            if state == co.State.FAULT or fb.error_code != co.EMCY_NO_ERROR:
                raise DriveError(f"drive {n.node_id} ({n.joint}) is in FAULT (EMCY 0x{fb.error_code:04X}); "
                                 "reset it with fault_reset()")
            c.controlword = {co.State.SWITCH_ON_DISABLED: co.CW_SHUTDOWN,
                             co.State.READY_TO_SWITCH_ON: co.CW_SWITCH_ON,
                             co.State.SWITCHED_ON: co.CW_ENABLE_OPERATION,
                             co.State.OPERATION_ENABLED: co.CW_ENABLE_OPERATION}.get(state, co.CW_SHUTDOWN)
            done &= state == co.State.OPERATION_ENABLED
        return done

    def disable(self) -> None:
        for c in self.commands.values():
            c.controlword, c.torque, c.torque_offset = co.CW_DISABLE_VOLTAGE, 0.0, 0.0
            c.mode = int(co.Mode.CST)

    def fault_reset(self) -> None:
        for c in self.commands.values():
            c.controlword = co.CW_FAULT_RESET

    # -- feedback -------------------------------------------------------------------------------
    def faulted(self) -> list[int]:
        """Nodes in FAULT, by their statusword or by an error report not yet followed by an error reset."""
        out = []
        for n in self.nodes:
            fb = self.feedback[n.node_id]
            try:
                in_fault = fb.state in (co.State.FAULT, co.State.FAULT_REACTION_ACTIVE)
            except co.CanProtocolError:
                in_fault = False
            if in_fault or fb.error_code != co.EMCY_NO_ERROR:
                out.append(n.node_id)
        return out

    def all_disabled(self) -> bool:
        try:
            return all(fb.state != co.State.OPERATION_ENABLED for fb in self.feedback.values())
        except co.CanProtocolError:
            return False

    def all_enabled(self) -> bool:
        try:
            return all(fb.state == co.State.OPERATION_ENABLED for fb in self.feedback.values())
        except co.CanProtocolError:
            return False

    def positions(self) -> np.ndarray:
        return np.array([f.position for f in self.ordered_feedback])

    def velocities(self) -> np.ndarray:
        return np.array([f.velocity for f in self.ordered_feedback])

    def torques(self) -> np.ndarray:
        return np.array([f.torque for f in self.ordered_feedback])

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """positions(), velocities() and torques() in one array's rows (each contiguous): once a tick."""
        fbs = self.ordered_feedback
        q, qd, tau = np.array([[f.position for f in fbs], [f.velocity for f in fbs], [f.torque for f in fbs]])
        return q, qd, tau
