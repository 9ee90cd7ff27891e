"""Marker tracking over OptiTrack NatNet (frame-of-data packets), client and twin emulator.

Decoded subset of NatNet 4.x "frame of data" (message id 7), little-endian:

    uint16 message id (7), uint16 payload size,
    int32 frame number,
    int32 marker set count, then per set: name (NUL-terminated), int32 n, n x float32[3]
    int32 legacy unlabeled marker count, n x float32[3]
    int32 rigid body count (must be 0 here), int32 skeleton count (0),
    int32 labeled marker count, then per marker: int32 id, float32[3] position, float32 size,
          int16 params (bit 0: occluded), float32 residual
    int32 force plate count (0), int32 device count (0),
    uint32 timecode, uint32 timecode sub, float64 timestamp (s), uint64 mid-exposure, uint64 data
    received, uint64 transmit (camera clock ticks), int16 params, int32 end-of-data tag (0)

Positions are metres in the tracker's frame, which footprobe takes as its world frame: set the tracker's
ground plane to the terrain's (Motive: "Set Ground Plane"). There is no transform in the config.
Rigid bodies, skeletons, force plates and devices are refused with a clear error rather than
guessed at: footprobe tracks labeled markers and fits the foot itself.
"""

from __future__ import annotations

import logging
import socket
import struct

import numpy as np

from rig.config import TrackerConfig
from rig.devices import UdpClient
from rig.tracker.base import LabeledMarker, MarkerObservation, MocapFrame, Tracker
from rig.tracker.sim import MarkerModel

__all__ = ["LabeledMarker", "MarkerObservation", "MocapFrame", "NatNetClient", "NatNetEmulator", "NatNetError",
           "decode_frame", "encode_frame"]

log = logging.getLogger(__name__)

NAT_FRAMEOFDATA = 7
PARAM_OCCLUDED = 0x01


class NatNetError(ValueError):
    """A datagram that is not a decodable NatNet frame of data."""


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, fmt: str) -> tuple:
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.data):
            left = len(self.data) - self.pos
            raise NatNetError(f"frame truncated at byte {self.pos} (needs {size} more, has {left})")
        out = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return out

    def count(self, what: str, limit: int = 10_000) -> int:
        (n,) = self.take("<i")
        if not 0 <= n <= limit:
            raise NatNetError(f"{what} count {n} out of range")
        return n

    def cstring(self) -> str:
        end = self.data.find(b"\0", self.pos, self.pos + 256)
        if end < 0:
            raise NatNetError("unterminated marker set name")
        s = self.data[self.pos:end].decode("utf-8", errors="replace")
        self.pos = end + 1
        return s


def decode_frame(data: bytes) -> MocapFrame:
    r = _Reader(data)
    msg_id, size = r.take("<HH")
    if msg_id != NAT_FRAMEOFDATA:
        raise NatNetError(f"NatNet message id {msg_id} is not a frame of data ({NAT_FRAMEOFDATA})")
    if size != len(data) - 4:
        raise NatNetError(f"NatNet payload size {size} but the datagram carries {len(data) - 4}")
    (frame,) = r.take("<i")
    for _ in range(r.count("marker set", 1000)):
        r.cstring()
        r.take(f"<{3 * r.count('marker set marker')}f")
    r.take(f"<{3 * r.count('unlabeled marker')}f")
    for what in ("rigid body", "skeleton"):
        if r.count(what):
            raise NatNetError(f"{what}s are not supported; stream labeled markers")
    markers = []
    for _ in range(r.count("labeled marker")):
        mid, x, y, z, _size, params, residual = r.take("<i4fhf")
        markers.append(LabeledMarker(mid, (x, y, z), bool(params & PARAM_OCCLUDED), residual))
    for what in ("force plate", "device"):
        if r.count(what):
            raise NatNetError(f"{what}s are not supported")
    _tc, _tcsub, timestamp, _mid, _recv, _tx, _params, end = r.take("<IIdQQQhi")
    if end != 0 or r.pos != len(data):
        raise NatNetError("frame of data does not end with its end-of-data tag")
    return MocapFrame(frame, timestamp, tuple(markers))


def encode_frame(frame: MocapFrame) -> bytes:
    body = struct.pack("<iii", frame.frame_number, 0, 0)  # frame, no marker sets, no unlabeled markers
    body += struct.pack("<iii", 0, 0, len(frame.markers))
    for m in frame.markers:
        body += struct.pack("<i4fhf", m.marker_id, *m.position, 0.008, PARAM_OCCLUDED if m.occluded else 0,
                            m.residual)
    body += struct.pack("<ii", 0, 0)
    ticks = int(frame.timestamp * 1e7)
    body += struct.pack("<IIdQQQhi", 0, 0, frame.timestamp, ticks, ticks, ticks, 0, 0)
    return struct.pack("<HH", NAT_FRAMEOFDATA, len(body)) + body


class NatNetClient(UdpClient, Tracker):
    """Listens for NatNet frames on the data port; keeps the latest position of every marker id."""

    name = "NatNet tracker"

    def describe(self) -> str:
        return f"tracker on port {self.cfg.port}"

    def connect(self) -> None:
        self._open_socket((self.cfg.host, self.cfg.port), reuse_address=True)
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False
        self._close_socket()

    def receive(self, t_ns: int) -> list[MarkerObservation]:
        self.check_connected()
        return [self._observe(frame, t_ns) for frame in self._datagrams(65536, decode_frame, NatNetError)]


class NatNetEmulator:
    """The twin's tracker: samples the marker sites through the marker model, sends NatNet frames."""

    def __init__(self, cfg: TrackerConfig, seed: int = 0, model: MarkerModel | None = None) -> None:
        self.cfg = cfg
        self.model = model or MarkerModel(cfg, seed)  # the twin hands in its bench's, shared with sim mode
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def close(self) -> None:
        self.sock.close()

    def emit(self, t: float, markers: np.ndarray) -> None:
        self.sock.sendto(encode_frame(self.model.frame_of(t, markers)), (self.cfg.host, self.cfg.port))
