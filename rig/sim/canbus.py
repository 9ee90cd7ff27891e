"""The twin's CAN bus: every emulated CiA 402 node of `rig.sim.canopen` on one python-can bus, as they would
share a real one (NMT, SYNC, PDOs, SDOs, heartbeats, EMCY), and a node's object dictionary for `canopen`."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING

import can
import numpy as np

from rig.drives import canopen as co
from rig.drives import pdo
from rig.drives.config import DrivesConfig
from rig.sim import motor
from rig.sim.canopen import EmulatedDrive, FaultInjection, emulated_drives

if TYPE_CHECKING:
    import canopen

log = logging.getLogger(__name__)

MAX_FRAMES_PER_STEP = 64  # ~10 control ticks of a 3-drive master: enough to catch up, few enough not to stall


class DriveNetwork:
    """All emulated nodes on one bus, as they would share a real CAN bus."""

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
        self.protocol_errors = 0
        self._booted = False

    def poll(self, now: float, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray) -> None:
        """Handle every frame waiting on the bus; answer SYNCs with the state at time `now`."""
        if not self._booted:  # power-on: boot-up messages
            self._booted = True
            for d in self.drives.values():
                self._send(co.heartbeat_frame(d.node_id, co.NmtState.BOOTUP))
                d.nmt = co.NmtState.PRE_OPERATIONAL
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
        for d in self.drives.values():
            watchdog = d.check_watchdog(now) if d.column in expired else None
            for out in (watchdog, d.check_consumer(now), d.heartbeat(now)):
                if out is not None:
                    self._send(out)
            if d.nmt == co.NmtState.OPERATIONAL:
                for out in d.timed_tpdos(now):
                    self._send(out)

    def _dispatch(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame or msg.is_extended_id:
            raise co.CanProtocolError(f"unexpected frame 0x{msg.arbitration_id:X} (error or extended id)")
        base, node = co.node_of(msg.arbitration_id)
        if msg.arbitration_id == co.NMT_ID:
            self._nmt(msg)
        elif msg.arbitration_id == co.SYNC_ID:
            self._sync()
        elif base == co.SDO_RX_BASE and node in self.drives:
            self._send(self.drives[node].on_sdo(msg))
        elif base == co.HEARTBEAT_BASE:
            for d in self.drives.values():
                d.consume_heartbeat(node, now)
        else:
            for d in self.drives.values():
                number = d.rx_cobs.get(msg.arbitration_id)
                if number is not None and d.nmt == co.NmtState.OPERATIONAL:  # PDOs only in OPERATIONAL
                    d.on_rpdo(number, msg, now)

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
