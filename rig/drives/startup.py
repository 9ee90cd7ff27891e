"""CANopen start-up of a CiA 402 drive, as a master does it in PRE-OPERATIONAL before it starts the node.

Per node (CiA 301 §7.4, CiA 402 §6):
1. 0x1000 device type: profile 402, else refused. 0x1018 identity: vendor, product, revision, serial.
2. 0x6502 supported drive modes: CSP (bit 7) and CST (bit 9) are required.
3. PDOs over SDO, the standard sequence for each: COB-ID invalid (bit 31), transmission type 1 (every
   SYNC), mapping count 0, the entries, the count, COB-ID valid; then every value read back and compared.
   PDOs the mapping leaves unused are invalidated, so a vendor's extra default PDOs stay off the bus.
4. 0x1006 communication cycle period, 0x60C2 interpolation time period, 0x1017 heartbeat producer, 0x1016
   heartbeat consumer (the master's heartbeat: a drive that loses its master faults).
An optional EDS per node (read with the `canopen` package's importer) is checked first: every mapped
object must exist there with the mapped size.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import can

from contract.errors import DriveError
from rig.drives import canopen as co
from rig.drives import pdo
from rig.drives.config import DrivesConfig, JointDrive, PdoMapping

T = TypeVar("T")

if TYPE_CHECKING:
    import canopen

log = logging.getLogger(__name__)

CSP_BIT, CST_BIT = 7, 9  # 0x6502: bit (mode - 1)


@dataclass(frozen=True)
class DriveIdentity:
    node_id: int
    joint: str
    device_type: int
    vendor_id: int
    product_code: int
    revision: int
    serial: int
    supported_modes: int

    def describe(self) -> str:
        return (f"vendor 0x{self.vendor_id:08X} product 0x{self.product_code:08X} rev 0x{self.revision:08X} "
                f"serial {self.serial}")

    def as_dict(self) -> dict[str, object]:
        return {k: (f"0x{v:08X}" if isinstance(v, int) and k not in ("node_id", "serial") else v)
                for k, v in asdict(self).items()}


class SdoClient:
    """Expedited SDO to one node over the master's bus. While it waits for the answer it lets one control
    period pass (`wait`): the lock-step twin answers when the clock advances, real drives while it sleeps.
    Other frames that arrive meanwhile (heartbeats, boot-ups, EMCY) go to `other`."""

    def __init__(self, bus: can.BusABC, node: JointDrive, wait: Callable[[], None], timeout_ticks: int,
                 other: Callable[[can.Message], None], on_frame: Callable[[can.Message, bool], None] | None) -> None:
        self.bus, self.node, self.wait, self.timeout_ticks = bus, node, wait, timeout_ticks
        self.other, self.on_frame = other, on_frame

    def _exchange(self, request: can.Message, index: int, sub: int) -> bytes:
        self.bus.send(request)
        if self.on_frame:
            self.on_frame(request, True)
        answer_id = co.SDO_TX_BASE + self.node.node_id
        for _ in range(self.timeout_ticks):
            while (msg := self.bus.recv(0.0)) is not None:
                if self.on_frame:
                    self.on_frame(msg, False)
                if msg.arbitration_id == answer_id:
                    return co.decode_sdo_response(msg, index, sub)
                self.other(msg)
            self.wait()
        raise DriveError(f"drive {self.node.node_id} ({self.node.joint}): no answer to SDO 0x{index:04X}:{sub:02X} "
                         f"within {self.timeout_ticks} control periods: is it powered, on this bus, with this "
                         "node id?")

    def read(self, index: int, sub: int, fmt: str) -> int:
        data = self._exchange(co.sdo_upload_request(self.node.node_id, index, sub), index, sub)
        size = struct.calcsize(fmt)
        if len(data) < size:
            raise co.CanProtocolError(f"SDO 0x{index:04X}:{sub:02X} answered {len(data)} bytes, expected {size}")
        return int(struct.unpack_from(fmt, data)[0])

    def write(self, index: int, sub: int, fmt: str, value: int) -> None:
        self._exchange(co.sdo_download_request(self.node.node_id, index, sub, struct.pack(fmt, value)), index, sub)


def _step(node: JointDrive, what: str, action: Callable[[], T]) -> T:
    """One start-up step; an abort or a bad answer becomes one line naming the drive and the step."""
    try:
        return action()
    except co.CanProtocolError as exc:
        raise DriveError(f"drive {node.node_id} ({node.joint}): {what}: {exc}") from None


def read_identity(sdo: SdoClient) -> DriveIdentity:
    node = sdo.node
    device_type = _step(node, "reading the device type 0x1000", lambda: sdo.read(0x1000, 0, "<I"))
    if device_type & 0xFFFF != 402:
        raise DriveError(f"drive {node.node_id} ({node.joint}): device type 0x{device_type:08X} is profile "
                         f"{device_type & 0xFFFF}, not a CiA 402 drive")
    vendor = _step(node, "reading the vendor id 0x1018:01", lambda: sdo.read(0x1018, 1, "<I"))
    optional: list[int] = []
    for sub in (2, 3, 4):  # CiA 301: product, revision and serial are optional
        try:
            optional.append(sdo.read(0x1018, sub, "<I"))
        except co.SdoAbortError:
            optional.append(0)
    modes = _step(node, "reading the supported drive modes 0x6502", lambda: sdo.read(0x6502, 0, "<I"))
    missing = [name for name, bit in (("CSP", CSP_BIT), ("CST", CST_BIT)) if not modes >> bit & 1]
    if missing:
        raise DriveError(f"drive {node.node_id} ({node.joint}) does not support {' and '.join(missing)} "
                         f"(0x6502 = 0x{modes:08X}); footprobe drives the joints in CSP and CST")
    product, revision, serial = optional
    return DriveIdentity(node.node_id, node.joint, device_type, vendor, product, revision, serial, modes)


def configure_pdos(sdo: SdoClient, mapping: PdoMapping) -> None:
    for receive, pdos in ((True, mapping.rpdo), (False, mapping.tpdo)):
        comm, mapp = (pdo.RPDO_COMM, pdo.RPDO_MAP) if receive else (pdo.TPDO_COMM, pdo.TPDO_MAP)
        bases = pdo.RPDO_BASES if receive else pdo.TPDO_BASES
        for n, base in enumerate(bases):
            entries = list(pdos[n]) if n < len(pdos) else []
            _configure_pdo(sdo, f"{'RPDO' if receive else 'TPDO'}{n + 1}", comm + n, mapp + n, base, entries)


def _configure_pdo(sdo: SdoClient, name: str, comm: int, mapp: int, base: int, entries: list[int]) -> None:
    node = sdo.node
    cob = base + node.node_id
    try:
        sdo.read(comm, 1, "<I")
    except co.SdoAbortError as exc:
        if exc.code in (co.SDO_ABORT_NO_OBJECT, co.SDO_ABORT_NO_SUBINDEX) and not entries:
            return  # the drive has fewer PDOs than four, and this one is not needed
        raise DriveError(f"drive {node.node_id} ({node.joint}): {name} communication 0x{comm:04X}: {exc}") from None
    except co.CanProtocolError as exc:
        raise DriveError(f"drive {node.node_id} ({node.joint}): {name}: {exc}") from None
    steps: list[tuple[str, int, int, str, int]] = [
        ("invalidating", comm, 1, "<I", cob | pdo.COB_INVALID | pdo.COB_NO_RTR)]
    if entries:
        steps += [("setting the transmission type", comm, 2, "<B", 1), ("clearing the mapping", mapp, 0, "<B", 0)]
        steps += [(f"mapping entry {i + 1} = {pdo.describe_entry(e)}", mapp, i + 1, "<I", e)
                  for i, e in enumerate(entries)]
        steps += [("setting the mapping count", mapp, 0, "<B", len(entries)),
                  ("validating", comm, 1, "<I", cob | pdo.COB_NO_RTR)]
    for what, index, sub, fmt, value in steps:
        _step(node, f"{name} {what} (0x{index:04X}:{sub:02X})", partial(sdo.write, index, sub, fmt, value))
    for what, index, sub, fmt, value in steps[1:] if entries else steps:
        if what == "clearing the mapping":
            continue
        got = _step(node, f"{name} reading back 0x{index:04X}:{sub:02X}", partial(sdo.read, index, sub, fmt))
        mask = 0x800007FF if sub == 1 and index == comm else 0xFFFFFFFF  # drives may fix the RTR bit
        if got & mask != value & mask:
            raise DriveError(f"drive {node.node_id} ({node.joint}): {name} 0x{index:04X}:{sub:02X} reads back "
                             f"0x{got:X} after writing 0x{value:X} ({what})")


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2: (value, exponent) with value x 10^exponent s = the period, value <= 255."""
    for exponent in (-3, -4, -5, -6):
        value = period_s * 10 ** -exponent
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return round(value), exponent
    raise DriveError(f"the control period {period_s} s has no 0x60C2 interpolation period (value x 10^e, "
                     "value <= 255)")


def set_timing(sdo: SdoClient, cfg: DrivesConfig) -> None:
    node = sdo.node
    value, exponent = interpolation_period(cfg.sync_period_s)
    consumer = cfg.master_node_id << 16 | round(cfg.heartbeat_timeout_s * 1000)
    for what, index, sub, fmt, v in (
            ("communication cycle period", 0x1006, 0, "<I", round(cfg.sync_period_s * 1e6)),
            ("heartbeat producer time", 0x1017, 0, "<H", round(cfg.heartbeat_s * 1000)),
            ("heartbeat consumer", 0x1016, 1, "<I", consumer)):
        _step(node, f"setting the {what} 0x{index:04X}:{sub:02X}", partial(sdo.write, index, sub, fmt, v))
    try:  # optional in CiA 402 outside interpolated modes: CSP still follows the SYNC without it
        sdo.write(0x60C2, 1, "<B", value)
        sdo.write(0x60C2, 2, "<b", exponent)
    except co.SdoAbortError as exc:
        log.warning("drive %d (%s): interpolation time period 0x60C2 not set: %s", node.node_id, node.joint, exc)


def check_eds(node: JointDrive, mapping: PdoMapping) -> None:
    """Every mapped object exists in the node's EDS with the mapped size (dummies excepted)."""
    if node.eds is None:
        return
    od = _load_eds(node.eds, node.node_id)
    for kind, pdos in (("RPDO", mapping.rpdo), ("TPDO", mapping.tpdo)):
        for n, entries in enumerate(pdos):
            for value in entries:
                index, sub, bits = pdo.split(value)
                if index in pdo.DUMMIES:
                    continue
                where = f"drive {node.node_id} ({node.joint}): {kind}{n + 1} maps {pdo.describe_entry(value)}"
                var = _eds_variable(od, index, sub)
                if var is None:
                    raise DriveError(f"{where}, which {node.eds} does not have")
                if len(var) != bits:
                    raise DriveError(f"{where}, but {node.eds} gives it {len(var)} bits")


def _load_eds(path: Path, node_id: int) -> canopen.ObjectDictionary:
    import canopen  # the EDS/DCF importer; only needed when a node names an EDS

    try:
        return canopen.import_od(str(path), node_id)
    except FileNotFoundError:
        raise DriveError(f"no EDS file {path}") from None
    except Exception as exc:  # the importer raises bare KeyError/ValueError on a bad file
        raise DriveError(f"{path} is not a readable EDS file: {type(exc).__name__}: {exc}") from None


def _eds_variable(od: canopen.ObjectDictionary, index: int, sub: int) -> canopen.objectdictionary.ODVariable | None:
    import canopen

    try:
        obj = od[index]
    except KeyError:
        return None
    if isinstance(obj, canopen.objectdictionary.ODVariable):
        return obj if sub == 0 else None
    try:
        return obj[sub]
    except KeyError:
        return None
