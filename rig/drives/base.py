"""The drives interface: the three CiA 402 joint drives as the control code sees them.

Implementations: ``rig.drives.master.DriveChain`` (CANopen over any python-can bus: hardware and the twin)
and ``rig.sim.devices.SimDrives`` (the same drive model in-process, no frames). One cycle per control tick:
``send_commands()`` hands this tick's targets to the drives, the clock advances, ``receive(t_ns)`` reads
their feedback. Everything else (the CiA 402 walk, fault checks, arrays of feedback) is shared here.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from contract.errors import DriveError
from rig.devices import Device
from rig.drives import canopen as co
from rig.drives.config import DrivesConfig, JointDrive

if TYPE_CHECKING:
    import can

    from rig.drives.startup import DriveIdentity

_CST, _CSP = int(co.Mode.CST), int(co.Mode.CSP)
# statusword bits of FAULT and FAULT REACTION ACTIVE (under 0x4F), of OPERATION ENABLED (under 0x6F): what
# co.state_from_statusword reads, without its error for a statusword of no state (which is neither)
_FAULT_BITS = (0x08, 0x0F)
_ENABLED_BITS = 0x27
FrameHook = Callable[["can.Message", bool], None]  # (raw frame, sent) -> log it; drives without a bus never call it


# Rows of the feedback and command arrays (`Drives.state`, `.status`, `.command`, `.command_words`): one column
# per drive in node order, one row per quantity, in the order /drives/state and /drives/command carry them, so
# that a row of the log is the array as it is (ros2_control's state and command interfaces, as plain values).
POSITION, VELOCITY, TORQUE, CURRENT = range(4)  # state, float: rad, rad/s, N m, A (joint side)
STATUSWORD, MODE, ERROR_CODE = range(3)  # status, int
TARGET_POSITION, TARGET_VELOCITY, TARGET_TORQUE, TARGET_CURRENT, TORQUE_OFFSET = range(5)  # command, float
CONTROLWORD, COMMAND_MODE = range(2)  # command_words, int
LOGGED_COMMANDS = 4  # /drives/command carries the first four command rows (footprobe sets no velocity or current)


class Cell:
    """An attribute of a one-drive view that is that drive's value in arrays of one column per drive: row `row`
    of the array `array` of the view's `holder` attribute, at the view's `column` (`JointFeedback` and
    `JointCommand` over `Drives`; the twin's `rig.sim.canopen.EmulatedDrive` over its drive bank)."""

    __slots__ = ("array", "cast", "holder", "row")

    def __init__(self, holder: str, array: str, row: int, cast: Callable[[Any], Any]) -> None:
        self.holder, self.array, self.row, self.cast = holder, array, row, cast

    def __get__(self, view: Any, owner: type) -> Any:
        return self.cast(getattr(getattr(view, self.holder), self.array)[self.row, view.column])

    def __set__(self, view: Any, value: float) -> None:
        getattr(getattr(view, self.holder), self.array)[self.row, view.column] = value


class _DriveView:
    __slots__ = ("column", "drives", "joint", "node_id")

    def __init__(self, drives: Drives, column: int) -> None:
        self.drives, self.column = drives, column
        node = drives.nodes[column]
        self.node_id, self.joint = node.node_id, node.joint


class JointFeedback(_DriveView):
    """One drive's feedback: its column of `Drives.state`, `.status` and `.feedback_ns`."""

    __slots__ = ()
    position = Cell("drives", "state", POSITION, float)  # rad, joint side, from the motor encoder; NaN until heard
    velocity = Cell("drives", "state", VELOCITY, float)
    torque = Cell("drives", "state", TORQUE, float)  # N m
    current = Cell("drives", "state", CURRENT, float)  # A
    statusword = Cell("drives", "status", STATUSWORD, int)
    mode = Cell("drives", "status", MODE, int)
    error_code = Cell("drives", "status", ERROR_CODE, int)

    @property
    def t_ns(self) -> int:
        return int(self.drives.feedback_ns[self.column])

    @t_ns.setter
    def t_ns(self, value: int) -> None:
        self.drives.feedback_ns[self.column] = value

    @property
    def state(self) -> co.State:
        return co.state_from_statusword(self.statusword)


class JointCommand(_DriveView):
    """One drive's targets: its column of `Drives.command` and `.command_words`."""

    __slots__ = ()
    controlword = Cell("drives", "command_words", CONTROLWORD, int)
    mode = Cell("drives", "command_words", COMMAND_MODE, int)
    torque = Cell("drives", "command", TARGET_TORQUE, float)  # N m
    position = Cell("drives", "command", TARGET_POSITION, float)  # rad
    torque_offset = Cell("drives", "command", TORQUE_OFFSET, float)


class Drives(Device):
    """The leg's drives: enable/disable, targets, feedback, faults."""

    name = "drives"

    def __init__(self, cfg: DrivesConfig) -> None:
        self.cfg = cfg
        self.nodes: list[JointDrive] = list(cfg.nodes)
        self._node_cfg = {n.node_id: n for n in self.nodes}
        n = len(self.nodes)
        self.state = np.zeros((4, n))  # POSITION .. CURRENT
        self.state[POSITION] = np.nan
        self.status = np.zeros((3, n), dtype=np.int64)  # STATUSWORD, MODE, ERROR_CODE
        self.feedback_ns = np.zeros(n, dtype=np.int64)  # when each drive's feedback was received; 0: never
        self.answers = np.zeros(n, dtype=np.int64)  # SYNCs each drive has answered (its TPDOs all received)
        self.command = np.zeros((5, n))  # TARGET_POSITION .. TORQUE_OFFSET
        self.command_words = np.zeros((2, n), dtype=np.int64)  # CONTROLWORD, COMMAND_MODE
        self.command_words[CONTROLWORD] = co.CW_DISABLE_VOLTAGE
        self.command_words[COMMAND_MODE] = _CST
        self.feedback = {node.node_id: JointFeedback(self, k) for k, node in enumerate(self.nodes)}
        self.commands = {node.node_id: JointCommand(self, k) for k, node in enumerate(self.nodes)}
        self.emcy: list[tuple[int, int]] = []  # (node, error code) in the order they arrived
        self.protocol_errors = 0
        self.sound(0)  # the check compiled (or loaded from numba's cache) now, not in a real-time loop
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
        c = self.command
        c[TARGET_TORQUE] = torques
        c[TORQUE_OFFSET] = 0.0
        self.command_words[COMMAND_MODE] = _CST

    def set_positions(self, positions: np.ndarray, torque_offsets: np.ndarray | None = None) -> None:
        c = self.command
        c[TARGET_POSITION] = positions
        c[TORQUE_OFFSET] = 0.0 if torque_offsets is None else torque_offsets
        self.command_words[COMMAND_MODE] = _CSP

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
        status = self.status.tolist()
        return [n.node_id for n, sw, error in zip(self.nodes, status[STATUSWORD], status[ERROR_CODE], strict=True)
                if sw & 0x4F in _FAULT_BITS or error != co.EMCY_NO_ERROR]

    def all_disabled(self) -> bool:
        try:
            return all(co.state_from_statusword(sw) != co.State.OPERATION_ENABLED
                       for sw in self.status[STATUSWORD].tolist())
        except co.CanProtocolError:
            return False

    def all_enabled(self) -> bool:
        return all(sw & 0x6F == _ENABLED_BITS for sw in self.status[STATUSWORD].tolist())

    def sound(self, oldest_ns: int) -> bool:
        """Every drive's feedback at or after `oldest_ns` and none faulted: the safety check of every tick, one
        compiled call (`stale` and `faulted` name the drives when it fails)."""
        return bool(_sound(self.feedback_ns, oldest_ns, self.status))

    def stale(self, oldest_ns: int) -> list[str]:
        """The joints whose drives' latest feedback is older than `oldest_ns` (or never came)."""
        return [n.joint for n, t in zip(self.nodes, self.feedback_ns.tolist(), strict=True) if t < oldest_ns]

    def positions(self) -> np.ndarray:
        return self.state[POSITION].copy()

    def velocities(self) -> np.ndarray:
        return self.state[VELOCITY].copy()

    def torques(self) -> np.ndarray:
        return self.state[TORQUE].copy()

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """positions(), velocities() and torques(), each its own array (a copy: the next receive overwrites)."""
        q, qd, tau = self.state[:3].copy()
        return q, qd, tau


@numba.njit(cache=True)
def _sound(feedback_ns: np.ndarray, oldest_ns: int, status: np.ndarray) -> bool:
    """`Drives.stale` and `Drives.faulted` both empty."""
    for k in range(len(feedback_ns)):
        masked = status[STATUSWORD, k] & 0x4F
        if feedback_ns[k] < oldest_ns or masked == _FAULT_BITS[0] or masked == _FAULT_BITS[1] \
                or status[ERROR_CODE, k] != co.EMCY_NO_ERROR:
            return False
    return True
