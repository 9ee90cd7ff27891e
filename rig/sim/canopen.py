"""Emulated CiA 402 drives: CANopen slaves (on the bus of `rig.sim.canbus`), driving the MuJoCo joints.

Each node answers like a real drive: NMT, heartbeat, expedited SDO on its object dictionary, RPDOs
latched on SYNC, TPDOs after every SYNC, EMCY on faults. A node here is its protocol configuration (the
object dictionary, its PDOs' communication and mapping, NMT, heartbeats); the bus's cyclic exchange runs every
node's PDOs at once on the drive bank's arrays (`rig.sim.canbus.DriveNetwork`). The motor model: current = torque /
(k_t * gear), clipped to the current limit; torque fades to zero above the velocity limit; the encoder
reads the motor side, quantised to its counts, and the gear's backlash puts the motor up to ±b/2
away from the link, on the flank the torque pushes against. That last effect is why the paper
tracks the foot with a camera instead of trusting the joint kinematics.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from rig.drives import canopen as co
from rig.drives import pdo
from rig.drives.base import Cell
from rig.drives.config import DrivesConfig, JointDrive
from rig.sim import motor
from rig.sim.motor import DriveBank

log = logging.getLogger(__name__)

DEVICE_TYPE = 0x00020192  # CiA 402 servo drive
_STATES = tuple(co.State)  # by value


@dataclass
class FaultInjection:
    """Faults the tests switch on: frames dropped or corrupted on the way out, a drive fault."""

    drop_probability: float = 0.0
    corrupt_probability: float = 0.0
    fault_node: int | None = None  # raise a drive fault on this node at the next SYNC
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))


# The mapping another vendor's drives might power up with: other objects in other PDOs, the TPDOs event-driven
# with no event timer (silent until configured). The master's start-up must remap them to work at all.
ALTERNATE_RPDOS = ((0x60400010, 0x607A0020), (0x60710010, 0x60600008))
ALTERNATE_TPDOS = ((0x60410010, 0x60640020), (0x606C0020, 0x60770010), (0x60610008, 0x60780010))
SUPPORTED_MODES = 1 << 7 | 1 << 8 | 1 << 9  # 0x6502: CSP, CSV, CST (CiA 402 bit = mode - 1)
VENDOR_ID, PRODUCT_CODE, REVISION = 0x00F00DBE, 0x00000402, 0x00010000
_TPDO_SOURCE = {0x6041: 0, 0x6061: 1, 0x6077: 2, 0x6078: 3, 0x6064: 4, 0x606C: 5, 0x603F: 6}  # tpdo_values()


# an object of the PDO areas: (struct format, read, write; None where read-only)
PdoObject = tuple[str, Callable[[], float], Callable[[int], int | None] | None]


@dataclass
class PdoChannel:
    """One PDO's communication (0x1400/0x1800 + n) and mapping (0x1600/0x1A00 + n) objects, CiA 301 semantics."""

    receive: bool
    cob_id: int  # bit 31: not valid
    transmission: int
    entries: list[int]  # sub-indices 1-8
    count: int  # sub-index 0
    event_timer_ms: int = 0
    inhibit_100us: int = 0
    layout: pdo.Layout | None = None
    picks: tuple[int, ...] = ()  # TPDO: positions of the mapped objects in tpdo_values()
    syncs: int = 0
    next_event_t: float = 0.0

    @property
    def valid(self) -> bool:
        return not self.cob_id & pdo.COB_INVALID

    @property
    def synchronous(self) -> bool:
        return self.transmission <= 240

    def compile(self) -> None:
        self.layout = pdo.layout(self.entries[:self.count], self.receive) if self.count else None
        if self.layout is not None and not self.receive:
            self.picks = tuple(_TPDO_SOURCE[i] for i in self.layout.objects)


def default_channels(node_id: int, mapping: str, receive: bool) -> list[PdoChannel]:
    footprobe = pdo.DEFAULT_RPDOS if receive else pdo.DEFAULT_TPDOS
    alternate = ALTERNATE_RPDOS if receive else ALTERNATE_TPDOS
    maps = footprobe if mapping == "footprobe" else alternate
    transmission = 1 if mapping == "footprobe" else 255
    out = []
    for n, base in enumerate(pdo.RPDO_BASES if receive else pdo.TPDO_BASES):
        entries = list(maps[n]) if n < len(maps) else []
        cob = base + node_id if entries else (base + node_id) | pdo.COB_INVALID
        ch = PdoChannel(receive, cob | pdo.COB_NO_RTR, transmission, entries + [0] * (8 - len(entries)), len(entries))
        ch.compile()
        out.append(ch)
    return out


def _rpdo_time(v: float) -> float | None:
    return None if v != v else float(v)  # NaN: none received yet


class EmulatedDrive:
    """One emulated node: its CANopen protocol (NMT, SDO and object dictionary, PDO channels, heartbeats, EMCY)
    here, its CiA 402 state and motor model in its column of a `DriveBank`, which runs every drive at once (and
    `DriveNetwork` every node's RPDOs and TPDOs)."""

    # the model's values, in the bank
    state = Cell("bank", "i", motor.STATE, _STATES.__getitem__)
    controlword = Cell("bank", "i", motor.CONTROLWORD, int)
    mode = Cell("bank", "i", motor.MODE, int)
    error_code = Cell("bank", "i", motor.ERROR_CODE, int)
    qd = Cell("bank", "f", motor.QD, float)
    torque = Cell("bank", "f", motor.TORQUE, float)  # applied, N m
    current = Cell("bank", "f", motor.CURRENT, float)
    target_torque = Cell("bank", "f", motor.TARGET_TORQUE, float)  # N m, joint side
    target_position = Cell("bank", "f", motor.TARGET_POSITION, float)  # rad
    torque_offset = Cell("bank", "f", motor.TORQUE_OFFSET, float)
    last_rpdo_t = Cell("bank", "f", motor.LAST_RPDO_T, _rpdo_time)

    def __init__(self, cfg: JointDrive, watchdog_s: float, heartbeat_s: float, mapping: str = "footprobe",
                 bank: DriveBank | None = None, column: int = 0) -> None:
        """`bank`, `column`: where the model's values live (default: a bank of this drive alone)."""
        self.bank = bank if bank is not None else DriveBank([cfg])
        self.column = column
        self.cfg = cfg
        self.node_id = cfg.node_id
        self.watchdog_s = watchdog_s
        self.heartbeat_s = heartbeat_s
        self.mapping = mapping
        self.nmt = co.NmtState.BOOTUP
        self.next_heartbeat_t = 0.0
        self.counts_per_rad = cfg.counts_per_rad
        self.rated_torque = cfg.rated_torque
        self._rated_current = cfg.rated_current
        self.reset_communication()

    def reset_communication(self) -> None:
        """Power-on values of the communication objects: PDOs, cycle period, heartbeat consumer."""
        self.rpdo = default_channels(self.node_id, self.mapping, receive=True)
        self.tpdo = default_channels(self.node_id, self.mapping, receive=False)
        self.rx_cobs: dict[int, int] = {}
        self._index_pdos()
        self.cycle_period_us = 0
        self.interpolation = (1, -3)  # 0x60C2: 1 x 10^-3 s
        self.consumer = 0  # 0x1016:1: producer node << 16 | time in ms; 0 = off
        self.last_consumed_t: float | None = None

    def _index_pdos(self) -> None:
        """What the per-frame paths look up: RPDO by COB-ID; the TPDO lists are rebuilt when next needed."""
        self.rx_cobs = {ch.cob_id & 0x7FF: n for n, ch in enumerate(self.rpdo) if ch.valid and ch.layout}
        self._sync_tpdos: list[tuple[PdoChannel, int, Callable[..., bytes], tuple[int, ...]]] | None = None
        self._timed_tpdos: list[PdoChannel] | None = None

    def synchronous_tpdos(self) -> list[tuple[PdoChannel, int, Callable[..., bytes], tuple[int, ...]]]:
        """The valid, mapped, SYNC-triggered TPDOs with what sending one needs (`DriveNetwork` sends them); rebuilt
        after any PDO write."""
        if self._sync_tpdos is None:
            self._sync_tpdos = [(ch, ch.cob_id & 0x7FF, ch.layout.codec.pack, ch.picks)
                                for ch in self.tpdo if ch.valid and ch.layout and ch.synchronous]
        return self._sync_tpdos

    # -- the model's quantities (the motor model itself runs over the whole bank: DriveBank.torques) --
    def encoder_position(self) -> float:
        return self.bank.encoder_position(self.column)

    # -- protocol ---------------------------------------------------------------------------
    def statusword(self) -> int:
        return self.tpdo_values()[0]

    def tpdo_values(self) -> tuple[int, int, int, int, int, int]:
        """What TPDO1 and TPDO2 carry: statusword, mode, torque and current (per mille of rated),
        position and velocity (encoder counts) - quantised exactly as on the wire."""
        return self.bank.tpdo_values(self.column)

    def timed_tpdos(self, now: float) -> list[can.Message]:
        """Event-driven TPDOs (types 254/255) on their event timer (0x1800+n:5)."""
        if self._timed_tpdos is None:  # rebuilt after any PDO write, as the SYNC list is (this runs every step)
            self._timed_tpdos = [ch for ch in self.tpdo if ch.valid and ch.layout and not ch.synchronous]
        out = []
        for ch in self._timed_tpdos:
            if ch.event_timer_ms and now >= ch.next_event_t:
                ch.next_event_t = now + ch.event_timer_ms / 1000
                out.append(self._tpdo_frame(ch, (*self.tpdo_values(), self.error_code)))
        return out

    @staticmethod
    def _tpdo_frame(ch: PdoChannel, values: tuple) -> can.Message:
        data = ch.layout.codec.pack(*[values[i] for i in ch.picks])  # type: ignore[union-attr]  # only valid channels, which have a layout, send
        return can.Message(arbitration_id=ch.cob_id & 0x7FF, data=data, is_extended_id=False)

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

    def consume_heartbeat(self, node: int, now: float) -> None:
        if self.consumer and node == self.consumer >> 16 & 0x7F:
            self.last_consumed_t = now

    def _write_consumer(self, v: int) -> None:
        self.consumer, self.last_consumed_t = v, None  # CiA 301: monitoring starts with the next heartbeat

    def check_consumer(self, now: float) -> can.Message | None:
        """0x1016: the master's heartbeat, once seen, missing for the consumer time: fault if enabled."""
        limit_s = (self.consumer & 0xFFFF) / 1000
        if not limit_s or self.last_consumed_t is None or now - self.last_consumed_t <= limit_s:
            return None
        self.last_consumed_t = None  # monitoring restarts with the next heartbeat (CiA 301)
        log.warning("drive %d: the master's heartbeat is %.0f ms late", self.node_id, 1000 * limit_s)
        return self.fault(co.EMCY_WATCHDOG) if self.state == co.State.OPERATION_ENABLED else \
            co.emcy_frame(self.node_id, co.EMCY_HEARTBEAT, 0x11)

    def heartbeat(self, now: float) -> can.Message | None:
        if now < self.next_heartbeat_t:
            return None
        self.next_heartbeat_t = now + self.heartbeat_s
        return co.heartbeat_frame(self.node_id, self.nmt)

    def next_due(self) -> float:
        """The earliest time at which `check_consumer`, `heartbeat` or `timed_tpdos` can send anything (until an
        SDO, an NMT command or a consumed heartbeat changes their timing)."""
        due = self.next_heartbeat_t
        if self.consumer & 0xFFFF and self.last_consumed_t is not None:
            due = min(due, self.last_consumed_t + (self.consumer & 0xFFFF) / 1000 - 1e-9)  # checked early: > exact
        if self.nmt == co.NmtState.OPERATIONAL:
            for ch in self.tpdo:
                if ch.valid and ch.layout and not ch.synchronous and ch.event_timer_ms:
                    due = min(due, ch.next_event_t)
        return due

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
            self.reset_communication()
            return [co.heartbeat_frame(self.node_id, co.NmtState.BOOTUP)]
        else:
            raise co.CanProtocolError(f"unknown NMT command 0x{command:02X}")
        return []

    # -- object dictionary ------------------------------------------------------------------
    # an entry: (struct code, read, write); write returns an SDO abort code, or None when the value was taken
    def _objects(self) -> dict[tuple[int, int], tuple[str, Callable[[], float], Callable[[int], int | None] | None]]:
        cfg = self.cfg

        def setter(attr: str, scale: float | None = None) -> Callable[[int], None]:
            return lambda v: setattr(self, attr, v if scale is None else v * scale)

        def write_controlword(v: int) -> None:
            self.state = co.next_state(self.state, v, self.controlword)
            self.controlword = v

        per_mille = cfg.rated_torque / 1000
        return {
            (0x1000, 0): ("<I", lambda: DEVICE_TYPE, None),
            (0x1001, 0): ("<B", lambda: 0x01 if self.state == co.State.FAULT else 0, None),
            (0x1006, 0): ("<I", lambda: self.cycle_period_us, setter("cycle_period_us")),
            (0x1016, 0): ("<B", lambda: 1, None),
            (0x1016, 1): ("<I", lambda: self.consumer, self._write_consumer),
            (0x1017, 0): ("<H", lambda: round(self.heartbeat_s * 1000), setter("heartbeat_s", 1 / 1000)),
            (0x1018, 0): ("<B", lambda: 4, None),
            (0x1018, 1): ("<I", lambda: VENDOR_ID, None),
            (0x1018, 2): ("<I", lambda: PRODUCT_CODE, None),
            (0x1018, 3): ("<I", lambda: REVISION, None),
            (0x1018, 4): ("<I", lambda: 0x00010000 + self.node_id, None),  # serial number
            (0x603F, 0): ("<H", lambda: self.error_code, None),
            (0x6040, 0): ("<H", lambda: self.controlword, write_controlword),
            (0x6041, 0): ("<H", self.statusword, None),
            (0x6060, 0): ("<b", lambda: self.mode, setter("mode")),
            (0x6061, 0): ("<b", lambda: self.mode, None),
            (0x6064, 0): ("<i", lambda: round(self.encoder_position() * cfg.counts_per_rad), None),
            (0x606C, 0): ("<i", lambda: round(self.qd * cfg.counts_per_rad), None),
            (0x6071, 0): ("<h", lambda: round(self.target_torque / per_mille), setter("target_torque", per_mille)),
            (0x6075, 0): ("<I", lambda: round(cfg.rated_current * 1000), None),  # mA
            (0x6076, 0): ("<I", lambda: round(cfg.rated_torque * 1000), None),  # mN m
            (0x6077, 0): ("<h", lambda: round(self.torque / per_mille), None),
            (0x6078, 0): ("<h", lambda: round(1000 * self.current / cfg.rated_current), None),
            (0x607A, 0): ("<i", lambda: round(self.target_position * cfg.counts_per_rad),
                          setter("target_position", 1 / cfg.counts_per_rad)),
            (0x6091, 1): ("<I", lambda: round(cfg.gear_ratio), None),
            (0x60B1, 0): ("<i", lambda: 0, lambda v: None),  # velocity offset: taken, not modelled
            (0x60B2, 0): ("<h", lambda: round(self.torque_offset / per_mille), setter("torque_offset", per_mille)),
            (0x60C2, 0): ("<B", lambda: 2, None),
            (0x60C2, 1): ("<B", lambda: self.interpolation[0],
                          lambda v: setattr(self, "interpolation", (v, self.interpolation[1]))),
            (0x60C2, 2): ("<b", lambda: self.interpolation[1],
                          lambda v: setattr(self, "interpolation", (self.interpolation[0], v))),
            (0x6502, 0): ("<I", lambda: SUPPORTED_MODES, None),
        }

    def _pdo_object(self, index: int, sub: int) -> PdoObject | None:
        """0x1400-0x1403, 0x1600-0x1603, 0x1800-0x1803, 0x1A00-0x1A03."""
        area, number = index & 0xFFFC, index & 0x3
        if area not in (pdo.RPDO_COMM, pdo.RPDO_MAP, pdo.TPDO_COMM, pdo.TPDO_MAP):
            return None
        receive, mapping = area in (pdo.RPDO_COMM, pdo.RPDO_MAP), area in (pdo.RPDO_MAP, pdo.TPDO_MAP)
        ch = (self.rpdo if receive else self.tpdo)[number]
        if mapping:
            if sub == 0:
                return "<B", lambda: ch.count, lambda v: self._write_count(ch, v)
            if 1 <= sub <= 8:
                return "<I", lambda: ch.entries[sub - 1], lambda v: self._write_entry(ch, sub, v)
            return None
        if sub == 0:
            return "<B", lambda: 2 if receive else 5, None
        if sub == 1:
            return "<I", lambda: ch.cob_id, lambda v: self._write_cob_id(ch, v)
        if sub == 2:
            return "<B", lambda: ch.transmission, lambda v: self._write_transmission(ch, v)
        if not receive and sub in (3, 5):
            attr = "inhibit_100us" if sub == 3 else "event_timer_ms"
            return "<H", lambda: getattr(ch, attr), lambda v: setattr(ch, attr, v)
        return None

    def _write_cob_id(self, ch: PdoChannel, v: int) -> int | None:
        if v & 0x20000000:  # a 29-bit COB-ID: not on this bus
            return co.SDO_ABORT_VALUE_RANGE
        valid_now, valid_next = ch.valid, not v & pdo.COB_INVALID
        if valid_now and valid_next and (v & 0x7FF) != (ch.cob_id & 0x7FF):
            return co.SDO_ABORT_VALUE_RANGE  # CiA 301: change the id only while the PDO is not valid
        if valid_next and not ch.layout:
            return co.SDO_ABORT_STATE  # nothing mapped
        ch.cob_id = v
        if ch.receive:
            self._index_pdos()
        return None

    def _write_transmission(self, ch: PdoChannel, v: int) -> int | None:
        if 241 <= v <= 251 or (ch.receive and 252 <= v <= 253):
            return co.SDO_ABORT_VALUE_RANGE
        ch.transmission, ch.syncs = v, 0
        return None

    def _write_entry(self, ch: PdoChannel, sub: int, v: int) -> int | None:
        if ch.valid or ch.count:
            return co.SDO_ABORT_STATE  # CiA 301: invalidate the PDO, then set sub-index 0 to 0, first
        if v:
            try:
                pdo.layout([v], ch.receive)
            except pdo.MappingError:
                return co.SDO_ABORT_NOT_MAPPABLE
        ch.entries[sub - 1] = v
        return None

    def _write_count(self, ch: PdoChannel, v: int) -> int | None:
        if ch.valid:
            return co.SDO_ABORT_STATE
        if v > 8:
            return co.SDO_ABORT_VALUE_RANGE
        try:
            layout = pdo.layout(ch.entries[:v], ch.receive) if v else None
        except pdo.MappingError:
            return co.SDO_ABORT_MAPPING_LENGTH if sum(e & 0xFF for e in ch.entries[:v]) > 64 \
                else co.SDO_ABORT_NOT_MAPPABLE
        ch.count, ch.layout = v, layout
        ch.compile()
        return None

    def on_sdo(self, msg: can.Message) -> can.Message:
        req = co.decode_sdo_request(msg)
        entry = self._objects().get((req.index, req.subindex)) or self._pdo_object(req.index, req.subindex)
        if entry is None:
            return co.sdo_abort(self.node_id, req.index, req.subindex, co.SDO_ABORT_NO_OBJECT)
        fmt, get, put = entry
        if req.upload:
            return co.sdo_upload_response(self.node_id, req.index, req.subindex, struct.pack(fmt, int(get())))
        if put is None:
            return co.sdo_abort(self.node_id, req.index, req.subindex, co.SDO_ABORT_READ_ONLY)
        if len(req.data) != struct.calcsize(fmt):
            return co.sdo_abort(self.node_id, req.index, req.subindex, co.SDO_ABORT_LENGTH)
        code = put(struct.unpack(fmt, req.data)[0])
        if code is not None:
            return co.sdo_abort(self.node_id, req.index, req.subindex, code)
        self._sync_tpdos = self._timed_tpdos = None  # a PDO may have changed
        return co.sdo_download_response(self.node_id, req.index, req.subindex)


def emulated_drives(cfg: DrivesConfig, bank: DriveBank | None = None) -> dict[int, EmulatedDrive]:
    """Every node of `cfg`, their model values in `bank`'s columns in node order (default: a new bank)."""
    bank = bank if bank is not None else DriveBank(list(cfg.nodes))
    return {n.node_id: EmulatedDrive(n, cfg.watchdog_s, cfg.heartbeat_s, cfg.emulated_mapping, bank, k)
            for k, n in enumerate(cfg.nodes)}
