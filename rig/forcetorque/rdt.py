"""ATI Net F/T Raw Data Transfer (RDT) over UDP: codec and client (the twin's box is `rig.sim.netft`).

Protocol (Net F/T manual, big-endian, port 49152):
- request, 8 bytes: uint16 header 0x1234, uint16 command, uint32 sample count (0 = stream forever);
  commands 0x0000 stop, 0x0002 start real-time streaming, 0x0042 set software bias;
- record, 36 bytes: uint32 rdt_sequence, uint32 ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz (counts).

Counts are scaled by counts-per-force and counts-per-torque, the sensor's calibration: configured, or when
left unset read from its web server, ``GET /netftapi2.xml`` (elements ``cfgcpf`` and ``cfgcpt``; the twin serves
the same document on loopback). The status word is 0 when healthy; footprobe reads the gauge-saturation flag
from ``STATUS_SATURATED`` and treats any other nonzero status as an error. Those bit meanings are not yet checked
against ATI's Net F/T manual (its "system status code" table): the search tool found no copy of it. A lab
should compare them with the manual of its firmware.
"""

from __future__ import annotations

import contextlib
import http.client
import http.server
import logging
import struct
import time
import urllib.error
import urllib.request
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from rig.devices import UdpClient, source_address
from rig.forcetorque.base import ForceTorqueSensor, WrenchSample

__all__ = ["NetFTClient", "RdtError", "RdtRecord", "decode_record", "decode_request", "encode_record", "encode_request"]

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
    return RdtRecord(rdt, ft, status, tuple(counts))


CALIBRATION_PATH = "/netftapi2.xml"


def calibration_xml(counts_per_force: float, counts_per_torque: float) -> bytes:
    """The part of the Net F/T's netftapi2.xml footprobe reads (and the twin serves)."""
    return (f"<?xml version=\"1.0\"?><netft><cfgcpf>{counts_per_force:g}</cfgcpf><cfgcpt>{counts_per_torque:g}"
            "</cfgcpt><scfgfu>N</scfgfu><scfgtu>Nm</scfgtu></netft>").encode()


def parse_calibration(data: bytes) -> tuple[float, float]:
    try:
        root = ET.fromstring(data)
        cpf, cpt = float(root.findtext("cfgcpf", "nan")), float(root.findtext("cfgcpt", "nan"))
    except (ET.ParseError, ValueError) as exc:
        raise RdtError(f"the sensor's calibration XML does not parse: {exc}") from None
    if not (cpf > 0 and cpt > 0):  # NaN fails too: an element missing
        raise RdtError(f"the sensor's calibration XML has no positive cfgcpf/cfgcpt (got {cpf}, {cpt})")
    return cpf, cpt


MAX_CALIBRATION_BYTES = 1 << 16  # netftapi2.xml is a few kB


def read_calibration(host: str, port: int = 80, timeout_s: float = 2.0) -> tuple[float, float]:
    """(counts per force, counts per torque) from the sensor's web server. Bounded in size and in time, whatever
    answers there: another service, a short body, a flood or a drip is one RdtError."""
    url = f"http://{host}:{port}{CALIBRATION_PATH}"
    deadline = time.monotonic() + timeout_s
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as response:
            body = bytearray()
            while chunk := response.read1(4096):
                body += chunk
                if len(body) > MAX_CALIBRATION_BYTES:
                    raise RdtError(f"{url} sent more than {MAX_CALIBRATION_BYTES} bytes: not a Net F/T calibration")
                if time.monotonic() > deadline:
                    raise RdtError(f"{url} did not send its calibration within {timeout_s} s")
        try:
            return parse_calibration(bytes(body))
        except RdtError as exc:
            raise RdtError(f"{url}: {exc}") from None
    except (urllib.error.URLError, http.client.HTTPException, OSError) as exc:
        said = " ".join(str(exc).split())  # a peer's bytes, e.g. another service's banner: one line
        raise RdtError(f"cannot read the F/T calibration from {url} ({type(exc).__name__}: {said}): set "
                       "[forcetorque] counts_per_force and counts_per_torque, or check the sensor's address") from None


class NetFTClient(UdpClient, ForceTorqueSensor):
    """Streams records from a Net F/T (or its twin), with loss and reordering accounting."""

    name = "Net F/T"

    def describe(self) -> str:
        return f"F/T at {self.cfg.host}:{self.cfg.port}"

    def connect(self) -> None:
        if self.cfg.counts_per_force is None or self.cfg.counts_per_torque is None:
            cpf, cpt = read_calibration(self.cfg.host, self.cfg.http_port)
            self.set_calibration(self.cfg.counts_per_force or cpf, self.cfg.counts_per_torque or cpt)
            log.info("F/T calibration from the sensor: %g counts/N, %g counts/N m", cpf, cpt)
        sock = self._open_socket((source_address(self.cfg.host), 0), receive_buffer=1 << 22)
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
