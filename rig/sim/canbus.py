"""The twin's CAN bus: every emulated CiA 402 node of `rig.sim.canopen` on one python-can bus, as they would
share a real one (NMT, SYNC, PDOs, SDOs, heartbeats, EMCY), and a node's object dictionary for `canopen`."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import can
import numpy as np

from rig.drives import canopen as co
from rig.drives import pdo
from rig.drives.config import DrivesConfig
from rig.sim import motor
from rig.sim.canopen import EmulatedDrive, FaultInjection, PdoChannel, emulated_drives

if TYPE_CHECKING:
    import canopen

log = logging.getLogger(__name__)

MAX_FRAMES_PER_STEP = 64  # ~10 control ticks of a 3-drive master: enough to catch up, few enough not to stall


class _Receiver(NamedTuple):
    """An RPDO's receiver: the drive, its column in the bank, the RPDO's number, size, decoder and type."""

    drive: EmulatedDrive
    column: int
    number: int
    size: int
    unpack: Callable[..., tuple[int, ...]]
    synchronous: bool


class _Cyclic:
    """What the cyclic exchange looks up, from every node's PDO configuration and NMT state: the RPDOs' receivers
    by COB-ID, their mapped objects as `motor.RPDO_SLOT` codes, the drives that answer a SYNC and their TPDOs.
    Built again after any NMT command or SDO exchange (which may change them); the per-tick path reads only this
    and the bank's arrays."""

    def __init__(self, drives: list[EmulatedDrive]) -> None:
        n = len(drives)
        self.receivers: dict[int, list[_Receiver]] = {}
        self.slots = np.full((n, len(pdo.RPDO_BASES), 8), -1, dtype=np.int64)
        self.counts = np.zeros((n, len(pdo.RPDO_BASES)), dtype=np.int64)
        self.answering = np.zeros(n, dtype=np.bool_)
        self.tpdos: list[tuple[int, list[tuple[PdoChannel, int, Callable[..., bytes], tuple[int, ...]]]]] = []
        for k, d in enumerate(drives):
            for number, ch in enumerate(d.rpdo):
                if ch.layout is not None:
                    objects = ch.layout.objects
                    self.slots[k, number, :len(objects)] = [motor.RPDO_SLOT.get(o, -1) for o in objects]
                    self.counts[k, number] = len(objects)
            if d.nmt != co.NmtState.OPERATIONAL:  # PDOs only in OPERATIONAL
                continue
            self.answering[k] = True
            self.tpdos.append((k, d.synchronous_tpdos()))
            for cob, number in d.rx_cobs.items():
                ch = d.rpdo[number]
                lay = ch.layout
                assert lay is not None  # rx_cobs holds mapped channels only
                self.receivers.setdefault(cob, []).append(
                    _Receiver(d, k, number, lay.size, lay.codec.unpack, ch.synchronous))


class DriveNetwork:
    """All emulated nodes on one bus, as they would share a real CAN bus.

    The cyclic exchange runs on the drive bank's arrays (`rig.sim.motor`): an RPDO's values go into `received`,
    a SYNC latches every drive's in one compiled call and reads their TPDOs' values from the bank. The nodes'
    protocol objects (`EmulatedDrive`) hold what configures that exchange (the object dictionary, the PDOs'
    communication and mapping, NMT, heartbeats) and answer SDOs."""

    def __init__(self, bus: can.BusABC, cfg: DrivesConfig, faults: FaultInjection | None = None,
                 drives: dict[int, EmulatedDrive] | None = None) -> None:
        self.bus = bus
        self.cfg = cfg
        self.faults = faults or FaultInjection()
        self.drives = drives if drives is not None else emulated_drives(cfg)
        self.order = [n.node_id for n in cfg.nodes]
        banks = {id(d.bank): d.bank for d in self.drives.values()}
        if len(banks) != 1 or [d.column for d in self.drives.values()] != list(range(len(self.drives))):
            raise ValueError("the network's drives must be the columns of one drive bank, in node order "
                             "(rig.sim.canopen.emulated_drives)")
        self._bank = next(iter(banks.values()))
        self._nodes = [self.drives[node] for node in self.order]
        n = len(self._nodes)
        self.received = np.zeros((n, len(pdo.RPDO_BASES), 8), dtype=np.int64)  # RPDO values since the last SYNC
        self.present = np.zeros((n, len(pdo.RPDO_BASES)), dtype=np.bool_)  # which RPDOs those are
        self.latched = np.zeros((6, n), dtype=np.int64)  # what the last SYNC's TPDOs carry (`motor.TPDO_*`)
        self._cleared = np.zeros(n, dtype=np.bool_)
        self._cyclic: _Cyclic | None = None
        self._next_check = -math.inf  # no node has a heartbeat, consumer or event timer due before this
        self.protocol_errors = 0
        self._booted = False

    def poll(self, now: float, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray) -> None:
        """Handle every frame waiting on the bus; answer SYNCs with the state at time `now`."""
        if not self._booted:  # power-on: boot-up messages
            self._booted = True
            for d in self._nodes:
                self._send(co.heartbeat_frame(d.node_id, co.NmtState.BOOTUP))
                d.nmt = co.NmtState.PRE_OPERATIONAL
            self._changed()
        self._bank.f[motor.Q], self._bank.f[motor.QD] = q, qd  # its columns are the nodes' order
        # Bounded: a twin starved of CPU would otherwise drain forever while the master keeps sending, answering
        # SYNCs with a frozen world while its sensors fall silent. The rest waits for the next physics step.
        for _ in range(MAX_FRAMES_PER_STEP):
            if (msg := self.bus.recv(0.0)) is None:
                break
            try:
                self._dispatch(msg, now)
            except co.CanProtocolError as exc:
                self.protocol_errors += 1
                log.warning("drive emulator: %s", exc)
        expired = self._bank.watchdog_expired(now, self.cfg.watchdog_s)
        if expired or now >= self._next_check:
            self._timed(now, expired)

    def _timed(self, now: float, expired: list[int]) -> None:
        """Node by node: a watchdog's fault, the heartbeat consumer's, the heartbeat and the event-timed TPDOs;
        then when the next of them is due (the polls before it skip this)."""
        due = math.inf
        for d in self._nodes:
            watchdog = d.check_watchdog(now) if d.column in expired else None
            for out in (watchdog, d.check_consumer(now), d.heartbeat(now)):
                if out is not None:
                    self._send(out)
            if d.nmt == co.NmtState.OPERATIONAL:
                for out in d.timed_tpdos(now):
                    self._send(out)
            due = min(due, d.next_due())
        self._next_check = due

    def _plan(self) -> _Cyclic:
        if self._cyclic is None:
            self._cyclic = _Cyclic(self._nodes)
        return self._cyclic

    def _changed(self) -> None:
        """A node's PDOs, NMT state or timing may have changed: rebuild what the cyclic exchange reads."""
        self._cyclic = None
        self._next_check = -math.inf

    def _dispatch(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame or msg.is_extended_id:
            raise co.CanProtocolError(f"unexpected frame 0x{msg.arbitration_id:X} (error or extended id)")
        cob = msg.arbitration_id
        base, node = co.node_of(cob)
        if cob == co.NMT_ID:
            self._nmt(msg)
        elif cob == co.SYNC_ID:
            self._sync()
        elif base == co.SDO_RX_BASE and node in self.drives:
            self._changed()  # a download may change a PDO, a consumer or the heartbeat's period
            self._send(self.drives[node].on_sdo(msg))
        elif base == co.HEARTBEAT_BASE:
            for d in self._nodes:
                d.consume_heartbeat(node, now)
            self._next_check = -math.inf  # a consumer's first heartbeat starts its clock
        else:
            for r in (self._cyclic or self._plan()).receivers.get(cob, ()):
                self._rpdo(r, msg, now)

    def _rpdo(self, r: _Receiver, msg: can.Message, now: float) -> None:
        """An RPDO's values into `received` (latched at the next SYNC; applied now if not synchronous)."""
        if len(msg.data) != r.size or msg.is_remote_frame:
            raise co.CanProtocolError(f"RPDO{r.number + 1} 0x{msg.arbitration_id:03X} of drive {r.drive.node_id} "
                                      f"has {len(msg.data)} bytes, its mapping {r.size}")
        values = r.unpack(msg.data)
        k = r.column
        self._bank.f[motor.LAST_RPDO_T, k] = now
        if r.synchronous:
            self.received[k, r.number, :len(values)] = values
            self.present[k, r.number] = True
            return
        received, present = np.zeros_like(self.received), np.zeros_like(self.present)  # this RPDO alone, now
        received[k, r.number, :len(values)], present[k, r.number] = values, True
        plan, b = self._plan(), self._bank
        motor.apply_received(b.f, b.i, b.c, b.per_mille, motor.NEXT_STATE, received, present, plan.slots,
                             plan.counts, k)

    def _nmt(self, msg: can.Message) -> None:
        if len(msg.data) != 2:
            raise co.CanProtocolError(f"NMT frame has {len(msg.data)} bytes, expected 2")
        self._changed()
        command, target = msg.data[0], msg.data[1]
        for d in self._nodes:
            if target in (0, d.node_id):
                for out in d.on_nmt(command):
                    self._send(out)

    def _sync(self) -> None:
        """Every OPERATIONAL drive latches what it received and answers with its TPDOs, node by node."""
        plan, b = self._cyclic or self._plan(), self._bank
        motor.sync_received(b.f, b.i, b.c, b.per_mille, motor.NEXT_STATE, motor.STATUSWORDS, self.received,
                            self.present, plan.slots, plan.counts, plan.answering, self.latched, self._cleared)
        injected, send = self.faults.fault_node, self._send
        columns, errors, cleared = self.latched.T.tolist(), b.i[motor.ERROR_CODE].tolist(), self._cleared.tolist()
        for k, tpdos in plan.tpdos:
            d = self._nodes[k]
            if cleared[k]:
                send(co.emcy_frame(d.node_id, co.EMCY_NO_ERROR, 0))
            if injected == d.node_id:
                self.faults.fault_node = None
                send(d.fault(co.EMCY_GENERIC))
                columns[k], errors[k] = list(b.tpdo_values(k)), d.error_code
            values = (*columns[k], errors[k])
            for ch, cob, pack, picks in tpdos:
                ch.syncs += 1
                if ch.transmission <= 1 or ch.syncs % ch.transmission == 0:
                    send(can.Message(arbitration_id=cob, data=pack(*[values[i] for i in picks]), is_extended_id=False))

    def _send(self, msg: can.Message) -> None:
        f = self.faults
        if f.drop_probability and f.rng.random() < f.drop_probability:
            return
        if f.corrupt_probability and f.rng.random() < f.corrupt_probability and msg.data:
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data[:-1]), is_extended_id=False)
        self.bus.send(msg)


_DATA_TYPES = {"b": 0x2, "h": 0x3, "i": 0x4, "B": 0x5, "H": 0x6, "I": 0x7}  # CiA 301 INTEGER8 ... UNSIGNED32


def object_dictionary(drive: EmulatedDrive) -> canopen.ObjectDictionary:
    """The emulated drive's object dictionary as a `canopen` ObjectDictionary: export it as the twin's EDS
    (``canopen.export_od(od, "drive.eds")``), or hand it to a `canopen` RemoteNode."""
    import canopen
    from canopen.objectdictionary import ODRecord, ODVariable

    entries = dict(drive._objects())
    for base in (pdo.RPDO_COMM, pdo.RPDO_MAP, pdo.TPDO_COMM, pdo.TPDO_MAP):
        for n in range(4):
            for sub in range(9):
                found = drive._pdo_object(base + n, sub)
                if found is not None:
                    entries[(base + n, sub)] = found
    od = canopen.ObjectDictionary()
    od.node_id = drive.node_id
    by_index: dict[int, list[tuple[int, tuple]]] = {}
    for (index, sub), entry in sorted(entries.items()):
        by_index.setdefault(index, []).append((sub, entry))
    mappable = set(pdo.RPDO_OBJECTS) | set(pdo.TPDO_OBJECTS)
    for index, subs in by_index.items():
        def variable(sub: int, entry: tuple, name: str, index: int = index) -> ODVariable:
            var = ODVariable(name, index, sub)
            var.data_type = _DATA_TYPES[entry[0][1]]
            var.access_type = "ro" if entry[2] is None else "rw"
            var.pdo_mappable = index in mappable
            var.default = int(entry[1]())
            return var

        if len(subs) == 1 and subs[0][0] == 0:
            od.add_object(variable(0, subs[0][1], f"object_{index:04X}"))
            continue
        record = ODRecord(f"object_{index:04X}", index)
        for sub, entry in subs:
            record.add_member(variable(sub, entry, f"sub{sub}"))
        od.add_object(record)
    return od
