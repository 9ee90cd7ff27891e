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

import can
from can.interfaces.virtual import VirtualBus

from rig.config import CanBusConfig, DrivesConfig
from rig.drives import canopen as co
from rig.drives.base import DriveError, Drives, FrameHook, JointCommand, JointFeedback

__all__ = ["DriveChain", "DriveError", "JointCommand", "JointFeedback", "open_bus"]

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
            self.queue = self.channel[index] = _FrameQueue()  # type: ignore[assignment]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # The control loop drains the bus with recv(0.0) ~15 times per tick; BusABC.recv's filter and timeout
        # loop around the queue costs more than the frame. Without filters, a poll is the deque's popleft.
        if timeout == 0.0 and not self._filters and not self._is_shutdown:
            try:
                return self.queue._items.popleft()  # type: ignore[attr-defined]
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
        return can.Bus(**kwargs)
    except (OSError, can.CanError, ValueError) as exc:
        hint = " (create it: ip link add dev vcan0 type vcan && ip link set up vcan0)" \
            if cfg.interface == "socketcan" else ""
        raise DriveError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {exc}{hint}") from exc


class DriveChain(Drives):
    """The three leg drives on a CAN bus: RPDOs + SYNC out, TPDOs/EMCY/heartbeats in, once per tick."""

    name = "CANopen drives"

    def __init__(self, cfg: DrivesConfig, bus: can.BusABC | None = None, on_frame: FrameHook | None = None) -> None:
        super().__init__(cfg)
        self._own_bus = bus is None
        self.bus = bus
        self.on_frame = on_frame
        self.last_heartbeat: dict[int, tuple[int, float]] = {}

    # -- lifecycle ----------------------------------------------------------------------------
    def connect(self) -> None:
        if self.bus is None:
            self.bus = open_bus(self.cfg.bus)
        self.connected = True
        self.send(co.nmt_frame(co.Nmt.START, 0))

    def disconnect(self) -> None:
        self.connected = False
        if self.bus is not None and self._own_bus:
            self.bus.shutdown()
            self.bus = None

    # -- cyclic exchange ----------------------------------------------------------------------
    def send_commands(self) -> None:
        """RPDO1 + RPDO2 per node, then SYNC: the drives latch the targets and answer with TPDOs."""
        for n in self.nodes:
            c = self.commands[n.node_id]
            rated = n.rated_torque
            self.send(co.encode_rpdo1(n.node_id, co.Rpdo1(c.controlword, c.mode, 1000 * c.torque / rated,
                                                          1000 * c.torque_offset / rated)))
            if c.mode == co.Mode.CSP:  # the position target only matters in CSP
                self.send(co.encode_rpdo2(n.node_id, c.position * n.counts_per_rad))
        self.send(co.sync_frame())

    def receive(self, t_ns: int) -> None:
        """Drain the bus: TPDOs, EMCY, heartbeats. Malformed frames are counted and skipped."""
        self.check_connected()
        while (msg := self.bus.recv(0.0)) is not None:  # type: ignore[union-attr]
            if self.on_frame:
                self.on_frame(msg, False)
            try:
                self._handle(msg, t_ns)
            except co.CanProtocolError as exc:
                self.protocol_errors += 1
                log.warning("CAN: %s", exc)

    def send(self, msg: can.Message) -> None:
        self.check_connected()
        self.bus.send(msg)  # type: ignore[union-attr]
        if self.on_frame:
            self.on_frame(msg, True)

    def _handle(self, msg: can.Message, t_ns: int) -> None:
        base, node = co.node_of(msg.arbitration_id)
        fb = self.feedback.get(node)
        if fb is None:
            return
        cfg = self._node_cfg[node]
        if base == co.TPDO1_BASE:
            p = co.decode_tpdo1(msg)
            fb.statusword, fb.mode = p.statusword, p.mode
            fb.torque, fb.current = p.torque * cfg.rated_torque / 1000, p.current * cfg.rated_current / 1000
            fb.t_ns = t_ns
        elif base == co.TPDO2_BASE:
            pos, vel = co.decode_tpdo2(msg)
            fb.position, fb.velocity = pos / cfg.counts_per_rad, vel / cfg.counts_per_rad
            fb.t_ns = t_ns
        elif base == co.EMCY_BASE:  # SYNC shares the base with node 0, which has no feedback
            code, _ = co.decode_emcy(msg)
            self._record_error(node, code)
            if code != co.EMCY_NO_ERROR:
                log.error("drive %d (%s): EMCY 0x%04X", node, cfg.joint, code)
        elif base == co.HEARTBEAT_BASE:
            if len(msg.data) != 1:
                raise co.CanProtocolError(f"heartbeat of node {node} has {len(msg.data)} bytes")
            self.last_heartbeat[node] = (msg.data[0], time.monotonic())
