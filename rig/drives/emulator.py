"""Emulated CiA 402 drives: CANopen slaves on a python-can bus, driving the MuJoCo joints.

Each node answers like a real drive: NMT, heartbeat, expedited SDO on its object dictionary, RPDOs
latched on SYNC, TPDOs after every SYNC, EMCY on faults. The motor model: current = torque /
(k_t * gear), clipped to the current limit; torque fades to zero above the velocity limit; the encoder
reads the motor side, quantised to its counts, and the gear's backlash puts the motor up to ±b/2
away from the link, on the flank the torque pushes against. That last effect is why the paper
tracks the foot with a camera instead of trusting the joint kinematics.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can
import numpy as np

from rig.config import DrivesConfig, JointDrive
from rig.drives import canopen as co

log = logging.getLogger(__name__)

DEVICE_TYPE = 0x00020192  # CiA 402 servo drive
_ENABLED, _CSP, _CST = co.State.OPERATION_ENABLED, int(co.Mode.CSP), int(co.Mode.CST)


@dataclass
class FaultInjection:
    """Faults the tests switch on: frames dropped or corrupted on the way out, a drive fault."""

    drop_probability: float = 0.0
    corrupt_probability: float = 0.0
    fault_node: int | None = None  # raise a drive fault on this node at the next SYNC
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))


class EmulatedDrive:
    def __init__(self, cfg: JointDrive, watchdog_s: float, heartbeat_s: float) -> None:
        self.cfg = cfg
        self.node_id = cfg.node_id
        self.watchdog_s = watchdog_s
        self.heartbeat_s = heartbeat_s
        self.nmt = co.NmtState.BOOTUP
        self.state = co.State.SWITCH_ON_DISABLED
        self.controlword = 0
        self.mode = int(co.Mode.NONE)
        self.pending: dict[str, object] = {}
        self.target_torque = 0.0  # N m, joint side
        self.target_position = 0.0  # rad
        self.torque_offset = 0.0
        self.error_code = 0
        self.last_rpdo_t: float | None = None
        self.next_heartbeat_t = 0.0
        self.q = 0.0
        self.qd = 0.0
        self.torque = 0.0  # applied, N m
        self.current = 0.0
        self._gap = 0.0  # motor - link angle inside the backlash, rad
        # the model's constants, read once: this runs every physics step
        self.counts_per_rad = cfg.counts_per_rad
        self.rated_torque = cfg.rated_torque
        self._k = cfg.torque_constant * cfg.gear_ratio
        self._half_backlash = cfg.backlash / 2.0

    # -- motor model ------------------------------------------------------------------------
    def compute_torque(self, q: float, qd: float) -> float:
        self.q, self.qd = q, qd
        cfg = self.cfg
        if self.state != _ENABLED:
            demand = 0.0
        elif self.mode == _CSP:
            demand = cfg.position_gain * (self.target_position - self.encoder_position()) \
                - cfg.velocity_gain * qd + self.torque_offset
        elif self.mode == _CST:
            demand = self.target_torque + self.torque_offset
        else:
            demand = 0.0
        k, limit = self._k, cfg.max_current
        current = max(-limit, min(limit, demand / k))
        torque = current * k
        if abs(qd) > cfg.max_velocity and torque * qd > 0:
            torque *= max(0.0, 2.0 - abs(qd) / cfg.max_velocity)  # the drive's speed limiter
        self.current, self.torque = torque / k, torque
        b = self._half_backlash
        self._gap = b * math.tanh(torque / 0.05) if b > 0 else 0.0
        return torque

    def encoder_position(self) -> float:
        return round((self.q + self._gap) * self.counts_per_rad) / self.counts_per_rad

    # -- protocol ---------------------------------------------------------------------------
    def statusword(self, encoder: float | None = None) -> int:
        sw = co.statusword(self.state)
        if self.state == _ENABLED and self.mode == _CSP:
            position = self.encoder_position() if encoder is None else encoder
            if abs(self.target_position - position) < 0.01:
                sw |= co.SW_TARGET_REACHED
        return sw

    def tpdo_values(self) -> tuple[int, int, int, int, int, int]:
        """What TPDO1 and TPDO2 carry: statusword, mode, torque and current (per mille of rated),
        position and velocity (encoder counts) - quantised exactly as on the wire."""
        cpr, encoder = self.counts_per_rad, self.encoder_position()
        return (self.statusword(encoder), self.mode, co.i16(1000 * self.torque / self.rated_torque),
                co.i16(1000 * self.current / self.cfg.rated_current), co.i32(encoder * cpr), co.i32(self.qd * cpr))

    def tpdos(self) -> list[can.Message]:
        sw, mode, torque, current, pos, vel = self.tpdo_values()
        return [co.encode_tpdo1(self.node_id, co.Tpdo1(sw, mode, torque, current)),
                co.encode_tpdo2(self.node_id, pos, vel)]

    def on_rpdo1(self, msg: can.Message, now: float) -> None:
        self.pending["rpdo1"] = co.decode_rpdo1(msg)
        self.last_rpdo_t = now

    def on_rpdo2(self, msg: can.Message, now: float) -> None:
        self.pending["rpdo2"] = co.decode_rpdo2(msg)
        self.last_rpdo_t = now

    def on_sync(self) -> list[can.Message]:
        """Latch the RPDOs; returns an EMCY 0x0000 (error reset) when a fault was just cleared."""
        r1 = self.pending.pop("rpdo1", None)
        r2 = self.pending.pop("rpdo2", None)
        cleared = False
        if isinstance(r1, co.Rpdo1):
            cleared = self.latch(r1.controlword, r1.mode, r1.target_torque, r1.torque_offset)
        if isinstance(r2, tuple):
            self.target_position = r2[0] / self.counts_per_rad
        return [co.emcy_frame(self.node_id, co.EMCY_NO_ERROR, 0)] if cleared else []

    def latch(self, controlword: int, mode: int, torque_pm: int, offset_pm: int) -> bool:
        """What a SYNC does with a received RPDO1 (torques in per mille of rated); True if it cleared a fault."""
        was_fault = self.state == co.State.FAULT
        self.state = co.next_state(self.state, controlword, self.controlword)
        cleared = was_fault and self.state != co.State.FAULT
        if cleared:
            self.error_code = 0
        self.controlword, self.mode = controlword, mode
        rated = self.rated_torque
        self.target_torque, self.torque_offset = torque_pm * rated / 1000, offset_pm * rated / 1000
        return cleared

    def fault(self, code: int) -> can.Message:
        self.state = co.State.FAULT
        self.error_code = code
        self.torque = self.current = 0.0
        return co.emcy_frame(self.node_id, code)

    def check_watchdog(self, now: float) -> can.Message | None:
        if self.state != co.State.OPERATION_ENABLED or self.last_rpdo_t is None:
            return None
        if now - self.last_rpdo_t > self.watchdog_s:
            log.warning("drive %d: no RPDO for %.3f s: fault, torque off", self.node_id, now - self.last_rpdo_t)
            return self.fault(co.EMCY_WATCHDOG)
        return None

    def heartbeat(self, now: float) -> can.Message | None:
        if now < self.next_heartbeat_t:
            return None
        self.next_heartbeat_t = now + self.heartbeat_s
        return co.heartbeat_frame(self.node_id, self.nmt)

    def on_nmt(self, command: int) -> list[can.Message]:
        if command == co.Nmt.START:
            self.nmt = co.NmtState.OPERATIONAL
        elif command == co.Nmt.STOP:
            self.nmt = co.NmtState.STOPPED
        elif command == co.Nmt.PRE_OPERATIONAL:
            self.nmt = co.NmtState.PRE_OPERATIONAL
        elif command in (co.Nmt.RESET_NODE, co.Nmt.RESET_COMMUNICATION):
            self.nmt = co.NmtState.PRE_OPERATIONAL
            if command == co.Nmt.RESET_NODE:
                self.state, self.controlword, self.mode, self.error_code = co.State.SWITCH_ON_DISABLED, 0, 0, 0
            return [co.heartbeat_frame(self.node_id, co.NmtState.BOOTUP)]
        else:
            raise co.CanProtocolError(f"unknown NMT command 0x{command:02X}")
        return []

    # -- object dictionary ------------------------------------------------------------------
    def _objects(self) -> dict[tuple[int, int], tuple[str, Callable[[], float], Callable[[int], None] | None]]:
        cfg = self.cfg

        def setter(attr: str) -> Callable[[int], None]:
            return lambda v: setattr(self, attr, v)

        def write_controlword(v: int) -> None:
            self.state = co.next_state(self.state, v, self.controlword)
            self.controlword = v

        return {
            (0x1000, 0): ("<I", lambda: DEVICE_TYPE, None),
            (0x1001, 0): ("<B", lambda: 0x01 if self.state == co.State.FAULT else 0, None),
            (0x1017, 0): ("<H", lambda: int(self.heartbeat_s * 1000), lambda v: setattr(self, "heartbeat_s", v / 1000)),
            (0x1018, 1): ("<I", lambda: 0x00F00DBE, None),  # vendor id
            (0x603F, 0): ("<H", lambda: self.error_code, None),
            (0x6040, 0): ("<H", lambda: self.controlword, write_controlword),
            (0x6041, 0): ("<H", self.statusword, None),
            (0x6060, 0): ("<b", lambda: self.mode, setter("mode")),
            (0x6061, 0): ("<b", lambda: self.mode, None),
            (0x6064, 0): ("<i", lambda: round(self.encoder_position() * cfg.counts_per_rad), None),
            (0x606C, 0): ("<i", lambda: round(self.qd * cfg.counts_per_rad), None),
            (0x6071, 0): ("<h", lambda: round(1000 * self.target_torque / cfg.rated_torque),
                          lambda v: setattr(self, "target_torque", v * cfg.rated_torque / 1000)),
            (0x6075, 0): ("<I", lambda: round(cfg.rated_current * 1000), None),  # mA
            (0x6076, 0): ("<I", lambda: round(cfg.rated_torque * 1000), None),  # mN m
            (0x6077, 0): ("<h", lambda: round(1000 * self.torque / cfg.rated_torque), None),
            (0x607A, 0): ("<i", lambda: round(self.target_position * cfg.counts_per_rad),
                          lambda v: setattr(self, "target_position", v / cfg.counts_per_rad)),
            (0x6091, 1): ("<I", lambda: round(cfg.gear_ratio), None),
        }

    def on_sdo(self, msg: can.Message) -> can.Message:
        req = co.decode_sdo_request(msg)
        entry = self._objects().get((req.index, req.subindex))
        if entry is None:
            return co.sdo_abort(self.node_id, req.index, req.subindex, co.SDO_ABORT_NO_OBJECT)
        fmt, get, put = entry
        if req.upload:
            return co.sdo_upload_response(self.node_id, req.index, req.subindex, struct.pack(fmt, int(get())))
        if put is None:
            return co.sdo_abort(self.node_id, req.index, req.subindex, co.SDO_ABORT_READ_ONLY)
        if len(req.data) != struct.calcsize(fmt):
            return co.sdo_abort(self.node_id, req.index, req.subindex, co.SDO_ABORT_VALUE_RANGE)
        put(struct.unpack(fmt, req.data)[0])
        return co.sdo_download_response(self.node_id, req.index, req.subindex)


def emulated_drives(cfg: DrivesConfig) -> dict[int, EmulatedDrive]:
    return {n.node_id: EmulatedDrive(n, cfg.watchdog_s, cfg.heartbeat_s) for n in cfg.nodes}


class DriveNetwork:
    """All emulated nodes on one bus, as they would share a real CAN bus."""

    def __init__(self, bus: can.BusABC, cfg: DrivesConfig, faults: FaultInjection | None = None,
                 drives: dict[int, EmulatedDrive] | None = None) -> None:
        self.bus = bus
        self.cfg = cfg
        self.faults = faults or FaultInjection()
        self.drives = drives if drives is not None else emulated_drives(cfg)
        self.order = [n.node_id for n in cfg.nodes]
        self.protocol_errors = 0
        self._booted = False

    def poll(self, now: float, q: Sequence[float], qd: Sequence[float]) -> None:
        """Handle every frame waiting on the bus; answer SYNCs with the state at time `now`."""
        if not self._booted:  # power-on: boot-up messages
            self._booted = True
            for d in self.drives.values():
                self._send(co.heartbeat_frame(d.node_id, co.NmtState.BOOTUP))
                d.nmt = co.NmtState.PRE_OPERATIONAL
        for node, qi, qdi in zip(self.order, q, qd, strict=True):  # floats or arrays: both iterate
            self.drives[node].q, self.drives[node].qd = qi, qdi
        while (msg := self.bus.recv(0.0)) is not None:
            try:
                self._dispatch(msg, now)
            except co.CanProtocolError as exc:
                self.protocol_errors += 1
                log.warning("drive emulator: %s", exc)
        for d in self.drives.values():
            for out in (d.check_watchdog(now), d.heartbeat(now)):
                if out is not None:
                    self._send(out)

    def torques(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.array([self.drives[n].compute_torque(a, b) for n, a, b in zip(self.order, q.tolist(), qd.tolist(),
                                                                                  strict=True)])

    def _dispatch(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame or msg.is_extended_id:
            raise co.CanProtocolError(f"unexpected frame 0x{msg.arbitration_id:X} (error or extended id)")
        base, node = co.node_of(msg.arbitration_id)
        if msg.arbitration_id == co.NMT_ID:
            self._nmt(msg)
        elif msg.arbitration_id == co.SYNC_ID:
            self._sync()
        elif node in self.drives:
            d = self.drives[node]
            if base == co.SDO_RX_BASE:
                self._send(d.on_sdo(msg))
            elif d.nmt != co.NmtState.OPERATIONAL:
                return  # PDOs only in OPERATIONAL
            elif base == co.RPDO1_BASE:
                d.on_rpdo1(msg, now)
            elif base == co.RPDO2_BASE:
                d.on_rpdo2(msg, now)

    def _nmt(self, msg: can.Message) -> None:
        if len(msg.data) != 2:
            raise co.CanProtocolError(f"NMT frame has {len(msg.data)} bytes, expected 2")
        command, target = msg.data[0], msg.data[1]
        for d in self.drives.values():
            if target in (0, d.node_id):
                for out in d.on_nmt(command):
                    self._send(out)

    def _sync(self) -> None:
        injected = self.faults.fault_node
        for node in self.order:
            d = self.drives[node]
            if d.nmt != co.NmtState.OPERATIONAL:
                continue
            for out in d.on_sync():
                self._send(out)
            if injected == node:
                self.faults.fault_node = None
                self._send(d.fault(co.EMCY_GENERIC))
            for out in d.tpdos():
                self._send(out)

    def _send(self, msg: can.Message) -> None:
        f = self.faults
        if f.drop_probability and f.rng.random() < f.drop_probability:
            return
        if f.corrupt_probability and f.rng.random() < f.corrupt_probability and msg.data:
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data[:-1]), is_extended_id=False)
        self.bus.send(msg)
