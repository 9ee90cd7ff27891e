"""The rig's CANopen master for its three CiA 402 drives, on any python-can bus.

Why not the `canopen` package as master: it is maintained and solid (the tests use it as the
independent client), but it receives through a background Notifier thread and walks the 402 state
machine with sleeping SDO round trips. The rig's control loop must be synchronous and deterministic
in lock-step simulated time: send RPDOs + SYNC, advance the clock, drain the answers. This master is
that cycle and nothing more (NMT, expedited SDO, PDOs, EMCY, heartbeat).
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from collections.abc import Callable

import can
import numba
import numpy as np
from can.interfaces.virtual import VirtualBus

from contract.errors import DriveError
from rig.drives import canopen as co
from rig.drives import pdo, startup
from rig.drives.base import CURRENT, MODE, POSITION, STATUSWORD, TORQUE, VELOCITY, Drives, FrameHook
from rig.drives.config import CanBusConfig, DrivesConfig, JointDrive
from rig.drives.loopbackbus import LoopbackMulticastBus

__all__ = ["DriveChain", "open_bus"]

log = logging.getLogger(__name__)


class _FrameQueue:
    """The part of queue.Queue that VirtualBus uses, on a deque: append/popleft are atomic under the GIL,
    so a non-blocking receive takes no lock at all (queue.Queue takes two per frame)."""

    def __init__(self) -> None:
        self._items: collections.deque[can.Message] = collections.deque()
        self._ready = threading.Condition(threading.Lock())
        self._waiting = 0

    def put(self, item: can.Message, block: bool = True, timeout: float | None = None) -> None:
        self._items.append(item)
        if self._waiting:
            with self._ready:
                self._ready.notify()

    def get(self, block: bool = True, timeout: float | None = None) -> can.Message:
        try:
            return self._items.popleft()
        except IndexError:
            if not block or timeout == 0:
                raise queue.Empty from None
        with self._ready:
            self._waiting += 1
            try:
                deadline = None if timeout is None else time.monotonic() + timeout
                while not self._items:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        raise queue.Empty
                    self._ready.wait(left)
            finally:
                self._waiting -= 1
        return self._items.popleft()


class FastVirtualBus(VirtualBus):
    """python-can's virtual bus with a cheaper per-frame copy and a lock-free receive queue.

    VirtualBus.send deep-copies every frame for every receiver (~40 us per frame here): with 13 frames per
    1 kHz tick that alone caps the lock-step twin below real time. A Message built from the same fields
    is the same copy at a tenth of the cost. It shares python-can's channel registry, so it talks to
    plain VirtualBus instances (the `canopen` package's, for example) on the same channel.
    """

    def __init__(self, channel: str, receive_own_messages: bool = False) -> None:
        super().__init__(channel=channel, receive_own_messages=receive_own_messages)
        from can.interfaces import virtual

        with virtual.channels_lock:  # swap our queue in for the stock one, in place
            index = next(i for i, q in enumerate(self.channel) if q is self.queue)
            # python-can types the channel's queues as queue.Queue; ours is a drop-in subclass of its interface
            self.queue = self.channel[index] = _FrameQueue()  # type: ignore[assignment,call-overload]  # see above

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # The control loop drains the bus with recv(0.0) ~15 times per tick; BusABC.recv's filter and timeout
        # loop around the queue costs more than the frame. Without filters, a poll is the deque's popleft.
        if timeout == 0.0 and not self._filters and not self._is_shutdown:
            try:
                return self.queue._items.popleft()  # type: ignore[attr-defined]  # our _FrameQueue's deque; python-can types the queue as queue.Queue
            except IndexError:
                return None
        return super().recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        channel = self.channel
        if len(channel) == 2 and not self.receive_own_messages and isinstance(channel[0], _FrameQueue) \
                and isinstance(channel[1], _FrameQueue):
            # one receiver, ours (the twin's drives, or the master): hand over the frame itself. footprobe's
            # senders build a fresh Message per frame and never change it after sending.
            msg.timestamp, msg.channel, msg.is_rx = stamp, self.channel_id, True
            (channel[1] if channel[0] is self.queue else channel[0]).put(msg)
            return
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(timestamp=stamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                               is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                               channel=self.channel_id, dlc=msg.dlc, data=bytearray(msg.data),
                               is_fd=msg.is_fd, is_rx=bus_queue is not self.queue, check=False)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                raise can.CanOperationError("Could not send message to one or more recipients") from None


def open_bus(cfg: CanBusConfig) -> can.BusABC:
    """A python-can bus from the config: virtual (in process), udp_multicast (across processes), socketcan."""
    kwargs: dict[str, object] = {"interface": cfg.interface, "channel": cfg.channel}
    if cfg.interface == "virtual":
        return FastVirtualBus(channel=cfg.channel, receive_own_messages=cfg.receive_own_messages)
    if cfg.interface == "socketcan":
        kwargs["bitrate"] = cfg.bitrate
    elif cfg.interface == "udp_multicast":
        kwargs["port"] = cfg.port
    try:
        if cfg.interface == "udp_multicast" and cfg.loopback:
            return LoopbackMulticastBus(cfg.channel, cfg.port)
        return can.Bus(**kwargs)  # type: ignore[arg-type]  # python-can takes interface-specific keywords
    except (OSError, can.CanError, ValueError) as exc:
        hint = " (create it: ip link add dev vcan0 type vcan && ip link set up vcan0)" \
            if cfg.interface == "socketcan" else ""
        raise DriveError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {exc}{hint}") from exc


# what a TPDO's mapped objects set in `rig.drives.base`'s arrays, as `_decode_tpdos` codes it
_TO_STATE, _TO_STATUS = 1, 2
FRAME_BYTES = 9  # a received TPDO in the tick's buffer: its slot (which TPDO of which drive), then its 8 bytes
MAX_BATCH = 64  # TPDOs decoded in one call at most (a tick's are 6; more wait for the next call)


DecodeTable = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _decode_table(tpdos: list[tuple[int, pdo.Layout, JointDrive]]) -> DecodeTable:
    """Per TPDO slot and mapped object: its byte offset and size, whether signed, the array it sets (0: none,
    `_TO_STATE`, `_TO_STATUS`), the row, and the scale v * mul / div (`Drives.state`'s units; status: as received)."""
    n = len(tpdos)
    if n > 255:
        raise ValueError(f"{n} TPDOs: the master decodes at most 255")  # a slot is a byte of the tick's buffer
    offset, size, signed, target, row = (np.zeros((n, 8), dtype=np.int64) for _ in range(5))
    mul, div = np.zeros((n, 8)), np.ones((n, 8))
    count = np.zeros(n, dtype=np.int64)
    for slot, (_, lay, node) in enumerate(tpdos):
        fields = {0x6041: (_TO_STATUS, STATUSWORD, 0.0, 1.0), 0x6061: (_TO_STATUS, MODE, 0.0, 1.0),
                  0x6064: (_TO_STATE, POSITION, 1.0, node.counts_per_rad),
                  0x606C: (_TO_STATE, VELOCITY, 1.0, node.counts_per_rad),
                  0x6077: (_TO_STATE, TORQUE, node.rated_torque, 1000.0),
                  0x6078: (_TO_STATE, CURRENT, node.rated_current, 1000.0)}
        at, e = 0, 0
        for value in lay.entries:
            index, _, bits = pdo.split(value)
            if index not in pdo.DUMMIES:
                code = pdo.TPDO_OBJECTS[index]
                offset[slot, e], size[slot, e], signed[slot, e] = at, bits // 8, code.islower()
                target[slot, e], row[slot, e], mul[slot, e], div[slot, e] = fields.get(index, (0, 0, 0.0, 1.0))
                e += 1
            at += bits // 8
        count[slot] = e
    return offset, size, signed, target, row, mul, div, count


@numba.njit(cache=True)
def _decode_tpdos(frames: np.ndarray, n: int, offset: np.ndarray, size: np.ndarray, signed: np.ndarray,
                  target: np.ndarray, row: np.ndarray, mul: np.ndarray, div: np.ndarray, count: np.ndarray,
                  columns: np.ndarray, last: np.ndarray, state: np.ndarray, status: np.ndarray,
                  feedback_ns: np.ndarray, answers: np.ndarray, t_ns: int) -> None:
    """The tick's `n` received TPDOs (`FRAME_BYTES` each in `frames`, in arrival order) into the drives' arrays:
    each object little-endian as its struct code reads it, scaled as v * mul / div (the master's Python did the
    same double operations); each drive's feedback time, and one more SYNC answered at its last TPDO. Compiled:
    decoding a TPDO object by object in Python took 3 us, six a tick."""
    for f in range(n):
        base = f * FRAME_BYTES
        slot = frames[base]
        k = columns[slot]
        for e in range(count[slot]):
            where = target[slot, e]
            if where == 0:
                continue
            at, width = base + 1 + offset[slot, e], size[slot, e]
            v = np.int64(0)
            for byte in range(width):
                v |= np.int64(frames[at + byte]) << (8 * byte)
            if signed[slot, e] and v >= np.int64(1) << (8 * width - 1):
                v -= np.int64(1) << (8 * width)
            if where == _TO_STATE:
                state[row[slot, e], k] = v * mul[slot, e] / div[slot, e]
            else:
                status[row[slot, e], k] = v
        feedback_ns[k] = t_ns
        if last[slot]:
            answers[k] += 1


# where each RPDO object's value sits in the tuple send_commands builds per drive
_RPDO_SLOTS = {0x6040: 0, 0x6060: 1, 0x6071: 2, 0x60B2: 3, 0x607A: 4, 0x60B1: 5}


class DriveChain(Drives):
    """The three leg drives on a CAN bus: RPDOs + SYNC out, TPDOs/EMCY/heartbeats in, once per tick.

    ``connect()`` opens the bus; ``configure(wait)`` runs the CiA 301/402 start-up of every node in
    PRE-OPERATIONAL (identity, supported modes, PDO mapping, timing, heartbeats: ``rig.drives.startup``),
    then starts them. The master produces its own heartbeat and watches the drives'."""

    name = "CANopen drives"

    def __init__(self, cfg: DrivesConfig, bus: can.BusABC | None = None, on_frame: FrameHook | None = None) -> None:
        super().__init__(cfg)
        self._own_bus = bus is None
        self.bus = bus
        self.on_frame = on_frame
        self.last_heartbeat: dict[int, tuple[int, int]] = {}  # node -> (NMT state, t_ns)
        self._rpdos = [pdo.layout(p, receive=True) for p in cfg.pdo.rpdo]
        tpdos = [pdo.layout(p, receive=False) for p in cfg.pdo.tpdo]
        self._last_tpdo = {base + n.node_id for n in self.nodes for base in pdo.TPDO_BASES[len(tpdos) - 1:len(tpdos)]}
        self._column = {n.node_id: k for k, n in enumerate(self.nodes)}
        slots = [(base + n.node_id, lay, n) for base, lay in zip(pdo.TPDO_BASES, tpdos, strict=False)
                 for n in self.nodes]
        self._tpdo_of = {cob: (slot, n.node_id, lay.size) for slot, (cob, lay, n) in enumerate(slots)}
        self._decode = _decode_table(slots)
        self._slot_column = np.array([self._column[n.node_id] for _, _, n in slots], dtype=np.int64)
        self._slot_last = np.array([cob in self._last_tpdo for cob, _, _ in slots], dtype=np.bool_)
        self._frames = bytearray(FRAME_BYTES * MAX_BATCH)  # the TPDOs received, decoded together (_flush)
        self._frames_view = np.frombuffer(self._frames, dtype=np.uint8)
        self._pending = 0
        self._flush_now(0, 0)  # the decoder compiled, or loaded from numba's cache, before any tick needs it
        # per drive: its torque and position scales, and per RPDO its COB-ID, packer, value slots, CSP only
        self._rpdo_plan = [(1000 / n.rated_torque, n.counts_per_rad,
                            [(base + n.node_id, lay.codec.pack, [_RPDO_SLOTS[i] for i in lay.objects],
                              set(lay.objects) <= {0x607A, 0x60B1})
                             for base, lay in zip(pdo.RPDO_BASES, self._rpdos, strict=False)])
                           for n in self.nodes]
        self._heartbeat_every = max(1, round(cfg.heartbeat_s / cfg.sync_period_s))
        self._timeout_ns = int(cfg.heartbeat_timeout_s * 1e9)
        self._ticks = 0
        self.started = False
        self._started_ns: int | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    def connect(self) -> None:
        if self.bus is None:
            for n in self.nodes:  # a bad EDS or mapping fails before the bus is touched
                startup.check_eds(n, self.cfg.pdo)
            self.bus = open_bus(self.cfg.bus)
        self.connected = True

    def heartbeat_seen(self, node_id: int) -> bool:
        return node_id in self.last_heartbeat

    def configure(self, wait: Callable[[], None]) -> None:
        """Start-up in PRE-OPERATIONAL, node by node, then NMT start; `wait` lets one control period pass."""
        self.check_connected()
        for n in self.nodes:
            startup.check_eds(n, self.cfg.pdo)
        # the master's heartbeat first: drives still watching a previous session's master see it back
        self.send(co.heartbeat_frame(self.cfg.master_node_id, co.NmtState.OPERATIONAL))
        self.send(co.nmt_frame(co.Nmt.PRE_OPERATIONAL, 0))
        bus = self.bus
        assert bus is not None  # connected
        ticks = max(1, round(self.cfg.sdo_timeout_s / self.cfg.sync_period_s))
        for n in self.nodes:
            sdo = startup.SdoClient(bus, n, wait, ticks, self._handle_quietly, self.on_frame)
            identity = startup.read_identity(sdo)
            startup.configure_pdos(sdo, self.cfg.pdo)
            startup.set_timing(sdo, self.cfg)
            self.identities[n.node_id] = identity
            log.info("drive %d (%s): %s", n.node_id, n.joint, identity.describe())
        self.send(co.nmt_frame(co.Nmt.START, 0))
        self.last_heartbeat.clear()
        self.started, self._started_ns = True, None

    def _handle_quietly(self, msg: can.Message) -> None:
        try:
            self._handle(msg, 0)
        except co.CanProtocolError as exc:
            self.protocol_errors += 1
            log.warning("CAN: %s", exc)

    def disconnect(self) -> None:
        self.connected = False
        self.started = False
        if self.bus is not None and self._own_bus:
            self.bus.shutdown()
            self.bus = None

    # -- cyclic exchange ----------------------------------------------------------------------
    def send_commands(self) -> None:
        """The RPDOs per node, then SYNC: the drives latch the targets and answer with TPDOs."""
        self.check_connected()
        i16, i32, message, send = co.i16, co.i32, can.Message, self._send
        positions, _, torques, _, offsets = self.command.tolist()
        controlwords, modes = self.command_words.tolist()
        for k, (per_mille, counts, rpdos) in enumerate(self._rpdo_plan):
            mode = modes[k]
            values = (controlwords[k] & 0xFFFF, mode, i16(torques[k] * per_mille), i16(offsets[k] * per_mille),
                      i32(positions[k] * counts), 0)
            csp = mode == co.Mode.CSP
            for cob, pack, slots, csp_only in rpdos:
                if csp or not csp_only:  # the position target only matters in CSP
                    send(message(arbitration_id=cob, is_extended_id=False, data=pack(*[values[i] for i in slots])))
        send(co.sync_frame())
        self._ticks += 1
        if self.started and self._ticks % self._heartbeat_every == 0:
            send(co.heartbeat_frame(self.cfg.master_node_id, co.NmtState.OPERATIONAL))

    def receive(self, t_ns: int) -> None:
        """Drain the bus: TPDOs, EMCY, heartbeats. Malformed frames are counted and skipped. The TPDOs are
        decoded together (`_decode_tpdos`), before any other frame is handled and at the end."""
        self.check_connected()
        recv, hook, tpdo_of = self.bus.recv, self.on_frame, self._tpdo_of  # type: ignore[union-attr]  # connected
        while (msg := recv(0.0)) is not None:
            if hook:
                hook(msg, False)
            try:
                tpdo = tpdo_of.get(msg.arbitration_id)
                if tpdo is not None:
                    self._take_tpdo(msg, *tpdo, t_ns)
                else:
                    self._flush(t_ns)
                    self._handle(msg, t_ns)
            except co.CanProtocolError as exc:
                self.protocol_errors += 1
                log.warning("CAN: %s", exc)
        self._flush(t_ns)
        if self.started:
            if self._started_ns is None:
                self._started_ns = t_ns
            self._watch_heartbeats(t_ns)

    def _watch_heartbeats(self, t_ns: int) -> None:
        """A drive whose heartbeat stops, or that left OPERATIONAL (a reset, a stop), is lost: an error."""
        settled = self._started_ns is not None and t_ns - self._started_ns > self._timeout_ns
        for node, (state, seen) in self.last_heartbeat.items():
            fb = self.feedback[node]
            late = t_ns - seen > self._timeout_ns
            left = settled and state != co.NmtState.OPERATIONAL  # one sent before the NMT start is no news
            if (late or left) and fb.error_code != co.EMCY_HEARTBEAT:
                why = f"no heartbeat for {(t_ns - seen) / 1e6:.0f} ms" if late else \
                    f"its heartbeat says NMT state 0x{state:02X}, not OPERATIONAL"
                log.error("drive %d (%s) lost: %s", node, fb.joint, why)
                self._record_error(node, co.EMCY_HEARTBEAT)

    def send(self, msg: can.Message) -> None:
        self.check_connected()
        self._send(msg)

    def _send(self, msg: can.Message) -> None:
        self.bus.send(msg)  # type: ignore[union-attr]  # connected: the bus is open
        if self.on_frame:
            self.on_frame(msg, True)

    def _handle(self, msg: can.Message, t_ns: int) -> None:
        tpdo = self._tpdo_of.get(msg.arbitration_id)
        if tpdo is not None:
            self._take_tpdo(msg, *tpdo, t_ns)
            self._flush(t_ns)
            return
        base, node = co.node_of(msg.arbitration_id)
        fb = self.feedback.get(node)
        if fb is None:
            return
        if base == co.EMCY_BASE:  # SYNC shares the base with node 0, which has no feedback
            code, _ = co.decode_emcy(msg)
            self._record_error(node, code)
            if code != co.EMCY_NO_ERROR:
                log.error("drive %d (%s): EMCY 0x%04X", node, fb.joint, code)
        elif base == co.HEARTBEAT_BASE:
            if len(msg.data) != 1:
                raise co.CanProtocolError(f"heartbeat of node {node} has {len(msg.data)} bytes")
            self.last_heartbeat[node] = (msg.data[0], t_ns)

    def _take_tpdo(self, msg: can.Message, slot: int, node: int, size: int, t_ns: int) -> None:
        """A TPDO into the tick's buffer, checked; decoded at the next `_flush`."""
        if msg.is_remote_frame or msg.is_error_frame or len(msg.data) != size:
            raise co.CanProtocolError(f"TPDO 0x{msg.arbitration_id:03X} of drive {node} has {len(msg.data)} bytes, "
                                      f"its mapping {size}")
        if self._pending == MAX_BATCH:
            self._flush(t_ns)
        at = FRAME_BYTES * self._pending
        self._frames[at] = slot
        self._frames[at + 1:at + 1 + size] = msg.data
        self._pending += 1

    def _flush(self, t_ns: int) -> None:
        if self._pending:
            n, self._pending = self._pending, 0
            self._flush_now(n, t_ns)

    def _flush_now(self, n: int, t_ns: int) -> None:
        _decode_tpdos(self._frames_view, n, *self._decode, self._slot_column, self._slot_last, self.state,
                      self.status, self.feedback_ns, self.answers, t_ns)
