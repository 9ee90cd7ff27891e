"""ATI Net F/T Raw Data Transfer (RDT) over UDP: codec, client and the twin's emulator.

Protocol (Net F/T manual, big-endian, port 49152):
- request, 8 bytes: uint16 header 0x1234, uint16 command, uint32 sample count (0 = stream forever);
  commands 0x0000 stop, 0x0002 start real-time streaming, 0x0042 set software bias;
- record, 36 bytes: uint32 rdt_sequence, uint32 ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz (counts).

Counts are scaled by counts-per-force and counts-per-torque (the sensor's calibration; 1,000,000
unless configured). The status word is 0 when healthy; footprobe reads the gauge-saturation flag from
``STATUS_SATURATED`` (configurable per sensor, check your calibration's manual) and treats any other
nonzero status as an error.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
import time
from dataclasses import dataclass

import numpy as np

from rig.config import ForceTorqueConfig
from rig.devices import UdpClient
from rig.forcetorque.base import STATUS_ERROR, STATUS_SATURATED, ForceTorqueSensor, WrenchSample
from rig.forcetorque.sim import GaugeModel

__all__ = ["STATUS_ERROR", "STATUS_SATURATED", "NetFTClient", "NetFTEmulator", "RdtError", "RdtRecord",
           "WrenchSample", "decode_record", "decode_request", "encode_record", "encode_request"]

log = logging.getLogger(__name__)

HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
CMD_SET_BIAS = 0x0042
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")


class RdtError(ValueError):
    """A datagram that is not an RDT request or record."""


@dataclass(frozen=True)
class RdtRecord:
    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]


def encode_request(command: int, count: int = 0) -> bytes:
    return REQUEST.pack(HEADER, command, count)


def decode_request(data: bytes) -> tuple[int, int]:
    if len(data) != REQUEST.size:
        raise RdtError(f"RDT request must be {REQUEST.size} bytes, got {len(data)}")
    header, command, count = REQUEST.unpack(data)
    if header != HEADER:
        raise RdtError(f"RDT request header 0x{header:04X}, expected 0x{HEADER:04X}")
    if command not in (CMD_STOP, CMD_START_REALTIME, CMD_SET_BIAS):
        raise RdtError(f"unknown RDT command 0x{command:04X}")
    return command, count


def encode_record(rec: RdtRecord) -> bytes:
    return RECORD.pack(rec.rdt_sequence & 0xFFFFFFFF, rec.ft_sequence & 0xFFFFFFFF, rec.status & 0xFFFFFFFF,
                       *rec.counts)


def decode_record(data: bytes) -> RdtRecord:
    if len(data) != RECORD.size:
        raise RdtError(f"RDT record must be {RECORD.size} bytes, got {len(data)}")
    rdt, ft, status, *counts = RECORD.unpack(data)
    return RdtRecord(rdt, ft, status, tuple(counts))  # type: ignore[arg-type]


class NetFTClient(UdpClient, ForceTorqueSensor):
    """Streams records from a Net F/T (or its twin), with loss and reordering accounting."""

    name = "Net F/T"

    def describe(self) -> str:
        return f"F/T at {self.cfg.host}:{self.cfg.port}"

    def connect(self) -> None:
        local = "0.0.0.0" if self.cfg.host not in ("127.0.0.1", "localhost") else "127.0.0.1"
        sock = self._open_socket((local, 0), receive_buffer=1 << 22)
        sock.sendto(encode_request(CMD_START_REALTIME, 0), (self.cfg.host, self.cfg.port))
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False
        if self.sock is not None:
            with contextlib.suppress(OSError):  # the device may be gone already
                self.sock.sendto(encode_request(CMD_STOP, 0), (self.cfg.host, self.cfg.port))
        self._close_socket()

    def receive(self, t_ns: int) -> list[WrenchSample]:
        """Every record waiting in the socket, in arrival order."""
        self.check_connected()
        return [self._sample(rec.rdt_sequence, rec.ft_sequence, rec.status, rec.counts, t_ns)
                for rec in self._datagrams(64, decode_record, RdtError)]


class NetFTEmulator:
    """The twin's Net F/T: answers RDT requests on UDP and streams records of the simulated gauge."""

    def __init__(self, cfg: ForceTorqueConfig, seed: int = 0, gauge: GaugeModel | None = None) -> None:
        self.cfg = cfg
        self.gauge = gauge or GaugeModel(cfg, seed)  # the twin hands in its bench's, shared with sim mode
        self.rng = self.gauge.rng
        # no SO_REUSEADDR: on UDP it would let a second twin bind the same port and split the clients
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((cfg.host, cfg.port))
        except OSError as exc:
            self.sock.close()
            raise OSError(f"F/T port {cfg.host}:{cfg.port} is taken ({exc.strerror}): another twin or Net F/T "
                          "emulator is running there; stop it or choose [forcetorque] port") from None
        self.sock.setblocking(False)
        self.client: tuple[str, int] | None = None
        self.rdt_sequence = 0
        self.drop_probability = 0.0  # fault injection: UDP loss
        self.sent = 0

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def close(self) -> None:
        self.sock.close()

    def poll_requests(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(64)
            except BlockingIOError:
                return
            try:
                command, _ = decode_request(data)
            except RdtError as exc:
                log.warning("F/T emulator: %s", exc)
                continue
            if command == CMD_START_REALTIME:
                self.client = addr
            elif command == CMD_STOP and addr == self.client:
                self.client = None
            elif command == CMD_SET_BIAS:
                self.gauge.device_bias = list(self.gauge.last_raw)

    def emit(self, force: np.ndarray, torque: np.ndarray) -> None:
        """One sensor sample: noise, offset, saturation, quantisation to counts, sent if streaming."""
        ft_sequence, status, counts = self.gauge.sample(force, torque)
        if self.client is None:
            return
        self.rdt_sequence += 1
        if self.drop_probability and self.rng.random() < self.drop_probability:
            return
        record = RdtRecord(self.rdt_sequence, ft_sequence, status, tuple(counts))  # type: ignore[arg-type]
        self.sock.sendto(encode_record(record), self.client)
        self.sent += 1


def wait_for_stream(client: NetFTClient, timeout_s: float = 2.0) -> None:
    """Real-time mode: block until the first record arrives (the device is answering)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if client.receive(time.time_ns()):
            return
        time.sleep(0.002)
    raise TimeoutError(f"no RDT records from {client.cfg.host}:{client.cfg.port} within {timeout_s} s")
