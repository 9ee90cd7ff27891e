"""Marker tracking over OptiTrack NatNet: the frame-of-data bitstream of NatNet 3.x and 4.x, the command
port's connect handshake, multicast and unicast; codec and client (the twin's server is `rig.sim.natnet`).

Message header: uint16 message id, uint16 payload size. NAT_CONNECT (0) on the server's command port
(Motive: 1510) is answered by NAT_SERVERINFO (1): char[256] application name, uint8[4] application version,
uint8[4] NatNet version, then uint64 high-resolution clock frequency, uint16 data port, uint8 multicast,
uint8[4] multicast group. The NatNet version chooses the bitstream of NAT_FRAMEOFDATA (7), little-endian:

    int32 frame number
    marker sets:     int32 n, [4.1+: int32 bytes]; per set: name (NUL-terminated), int32 m, m x float32[3]
    legacy markers:  int32 n, [4.1+: int32 bytes], n x float32[3]
    rigid bodies:    int32 n, [4.1+: int32 bytes]; per body: int32 id, float32[3] position, float32[4]
                     quaternion (x, y, z, w), float32 mean marker error, int16 params (bit 0: tracking valid)
    skeletons:       int32 n, [4.1+: int32 bytes]; per skeleton: int32 id, int32 k, k rigid bodies as above
    assets (4.1+):   int32 n, int32 bytes; per asset: int32 id, int32 k, k x (int32 id, float32[3],
                     float32[4], float32 error, int16 params), int32 m, m x (int32 id, float32[3], float32 size,
                     int16 params, float32 residual)
    labeled markers: int32 n, [4.1+: int32 bytes]; per marker: int32 id (model << 16 | marker), float32[3],
                     float32 size, int16 params (bit 0: occluded), float32 residual
    force plates:    int32 n, [4.1+: int32 bytes]; per plate: int32 id, int32 channels, per channel: int32 f,
                     f x float32
    devices:         int32 n, [4.1+: int32 bytes]; the same layout as force plates
    suffix:          uint32 timecode, uint32 timecode sub, float64 timestamp (s), uint64 mid-exposure, uint64
                     data received, uint64 transmit (camera clock ticks), [4.0+: uint32 precision seconds,
                     uint32 precision fraction], int16 params, int32 end-of-data tag (0)

(NatNet SDK 4.1, NatNetTypes.h and its PacketClient sample.) Rigid bodies, skeletons and assets are parsed;
marker sets, legacy markers, force plates and devices are skipped by their layout. footprobe fits the foot from
labeled markers itself; `TrackerConfig.marker_ids` names which ones, and `T_world_tracker` maps Motive's frame
(Y up by default) into the rig's world.
"""

from __future__ import annotations

import logging
import socket
import struct
from dataclasses import dataclass

import numpy as np

from rig.devices import UdpClient, source_address
from rig.tracker.base import LabeledMarker, MarkerObservation, MocapFrame, RigidBody, Tracker
from rig.tracker.config import TrackerConfig

__all__ = ["NatNetClient", "NatNetError", "ServerInfo", "decode_frame", "decode_server_info", "encode_frame",
           "parse_version"]

log = logging.getLogger(__name__)

NAT_CONNECT, NAT_SERVERINFO, NAT_FRAMEOFDATA = 0, 1, 7
PARAM_OCCLUDED = 0x01
Version = tuple[int, int]
_BODY = struct.Struct("<i3f4ffh")  # id, position, quaternion, mean error, params


class NatNetError(ValueError):
    """A datagram that is not a decodable NatNet message."""


def parse_version(text: str) -> Version:
    try:
        major, minor = (int(p) for p in text.split(".")[:2])
    except ValueError:
        raise NatNetError(f"NatNet version {text!r} is not MAJOR.MINOR") from None
    if major not in (3, 4):
        raise NatNetError(f"NatNet {major}.{minor} is not supported (3.x and 4.x are)")
    return major, minor


class _Reader:
    def __init__(self, data: bytes, version: Version) -> None:
        self.data, self.pos, self.sized = data, 0, version >= (4, 1)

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

    def section(self, what: str, limit: int = 10_000) -> int:
        """A section's count, and in 4.1+ its byte size, which must fit the datagram."""
        n = self.count(what, limit)
        if self.sized:
            (size,) = self.take("<i")
            if not 0 <= size <= len(self.data) - self.pos:
                raise NatNetError(f"{what} section of {size} bytes exceeds the datagram")
        return n

    def cstring(self) -> str:
        end = self.data.find(b"\0", self.pos, self.pos + 256)
        if end < 0:
            raise NatNetError("unterminated marker set name")
        s = self.data[self.pos:end].decode("utf-8", errors="replace")
        self.pos = end + 1
        return s

    def body(self) -> RigidBody:
        rid, x, y, z, qx, qy, qz, qw, error, params = self.take(_BODY.format)
        return RigidBody(rid, (x, y, z), (qx, qy, qz, qw), error, bool(params & 0x01))

    def channels(self, what: str) -> None:
        for _ in range(self.section(what)):
            self.take("<i")
            for _ in range(self.count(f"{what} channel", 1000)):
                self.take(f"<{self.count(f'{what} channel frame', 100_000)}f")


def decode_frame(data: bytes, version: Version = (4, 1)) -> MocapFrame:
    """A NAT_FRAMEOFDATA datagram in the bitstream of `version`."""
    r = _Reader(data, version)
    msg_id, size = r.take("<HH")
    if msg_id != NAT_FRAMEOFDATA:
        raise NatNetError(f"NatNet message id {msg_id} is not a frame of data ({NAT_FRAMEOFDATA})")
    if size != len(data) - 4:
        raise NatNetError(f"NatNet payload size {size} but the datagram carries {len(data) - 4}")
    (frame,) = r.take("<i")
    for _ in range(r.section("marker set", 1000)):
        r.cstring()
        r.take(f"<{3 * r.count('marker set marker')}f")
    r.take(f"<{3 * r.section('legacy marker')}f")
    bodies = [r.body() for _ in range(r.section("rigid body"))]
    for _ in range(r.section("skeleton", 1000)):
        r.take("<i")
        bodies += [r.body() for _ in range(r.count("skeleton bone", 1000))]
    if version >= (4, 1):
        for _ in range(r.section("asset", 1000)):
            r.take("<i")
            bodies += [r.body() for _ in range(r.count("asset rigid body", 1000))]
            r.take("<" + "i3ffhf" * r.count("asset marker"))
    markers = []
    for _ in range(r.section("labeled marker")):
        mid, x, y, z, _size, params, residual = r.take("<i4fhf")
        markers.append(LabeledMarker(mid, (x, y, z), bool(params & PARAM_OCCLUDED), residual))
    r.channels("force plate")
    r.channels("device")
    _tc, _tcsub, timestamp, _mid, _recv, _tx = r.take("<IIdQQQ")
    if version >= (4, 0):
        r.take("<II")  # precision timestamp
    r.take("<h")
    if len(data) - r.pos == 4:
        (end,) = r.take("<i")
        if end != 0:
            raise NatNetError(f"frame of data ends with tag {end}, not 0")
    if r.pos != len(data):
        raise NatNetError(f"{len(data) - r.pos} bytes after the frame of data (a NatNet version other than "
                          f"{version[0]}.{version[1]}?)")
    return MocapFrame(frame, timestamp, tuple(markers), tuple(bodies))


def encode_frame(frame: MocapFrame, version: Version = (4, 1)) -> bytes:
    """The twin's frames: labeled markers and rigid bodies, in the bitstream of `version`."""
    sized = version >= (4, 1)

    def section(n: int, payload: bytes) -> bytes:
        return struct.pack("<i", n) + (struct.pack("<i", len(payload)) if sized else b"") + payload

    bodies = b"".join(_BODY.pack(b.body_id, *b.position, *b.orientation, b.error, int(b.tracking_valid))
                      for b in frame.rigid_bodies)
    labeled = b"".join(struct.pack("<i4fhf", m.marker_id, *m.position, 0.008, PARAM_OCCLUDED if m.occluded else 0,
                                   m.residual) for m in frame.markers)
    body = struct.pack("<i", frame.frame_number) + section(0, b"") + section(0, b"")
    body += section(len(frame.rigid_bodies), bodies) + section(0, b"")
    body += section(0, b"") if sized else b""
    body += section(len(frame.markers), labeled) + section(0, b"") + section(0, b"")
    ticks = int(frame.timestamp * 1e7)
    body += struct.pack("<IIdQQQ", 0, 0, frame.timestamp, ticks, ticks, ticks)
    body += struct.pack("<II", 0, 0) if version >= (4, 0) else b""
    body += struct.pack("<hi", 0, 0)
    return struct.pack("<HH", NAT_FRAMEOFDATA, len(body)) + body


@dataclass(frozen=True)
class ServerInfo:
    application: str
    application_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    data_port: int = 0
    multicast: bool = False
    multicast_group: str = ""


_SERVERINFO = struct.Struct("<256s4B4BQHB4B")


def encode_server_info(info: ServerInfo) -> bytes:
    group = socket.inet_aton(info.multicast_group or "0.0.0.0")
    body = _SERVERINFO.pack(info.application.encode()[:255], *info.application_version, *info.natnet_version,
                            10_000_000, info.data_port, int(info.multicast), *group)
    return struct.pack("<HH", NAT_SERVERINFO, len(body)) + body


def decode_server_info(data: bytes) -> ServerInfo:
    if len(data) < 4 + 264:
        raise NatNetError(f"NAT_SERVERINFO of {len(data)} bytes, needs at least 268")
    msg_id, _size = struct.unpack_from("<HH", data)
    if msg_id != NAT_SERVERINFO:
        raise NatNetError(f"NatNet message id {msg_id} answered the connect, not NAT_SERVERINFO ({NAT_SERVERINFO})")
    name = data[4:260].split(b"\0", 1)[0].decode("utf-8", errors="replace")
    app, nn = tuple(data[260:264]), tuple(data[264:268])
    if len(data) >= 4 + _SERVERINFO.size:  # the connection info (NatNet 3.0+)
        *_, port, multicast, g0, g1, g2, g3 = _SERVERINFO.unpack_from(data, 4)
        return ServerInfo(name, app, nn, port, bool(multicast), f"{g0}.{g1}.{g2}.{g3}")  # type: ignore[arg-type]  # as below
    return ServerInfo(name, app, nn)  # type: ignore[arg-type]  # 4 bytes each: tuple() cannot say so


def connect_request(version: Version = (4, 1)) -> bytes:
    """NAT_CONNECT: the client's name field ("Ping"), then the NatNet version it speaks."""
    body = b"Ping".ljust(265, b"\0") + bytes([version[0], version[1], 0, 0]) + b"\0"
    return struct.pack("<HH", NAT_CONNECT, len(body)) + body


NAT_KEEPALIVE = 10


class NatNetClient(UdpClient, Tracker):
    """Receives NatNet frames on the data port (unicast, or the multicast group joined); with `server` set, connects
    on its command port first and decodes the bitstream of the version the server answers with. Markers are
    mapped to footprobe's by `marker_ids` and into the world by `T_world_tracker`."""

    name = "NatNet tracker"

    def __init__(self, cfg: TrackerConfig, n_markers: int = 3) -> None:
        super().__init__(cfg, n_markers)
        self.version: Version | None = None
        self.server_info: ServerInfo | None = None
        self.command: socket.socket | None = None
        self._backlog: list[bytes] = []
        self._next_keepalive_ns = 0
        T = np.asarray(cfg.T_world_tracker, dtype=float)
        self._R, self._t = T[:3, :3], T[:3, 3]
        self._identity = bool(np.allclose(T, np.eye(4)))
        ids = cfg.marker_ids if cfg.marker_ids is not None else list(range(n_markers))
        self._index = {mid: i for i, mid in enumerate(ids)}

    def identity(self) -> str:
        info = self.server_info
        if info is not None and self.version is not None:
            return f"{info.application}, NatNet {self.version[0]}.{self.version[1]}"
        return f"NatNet {self.cfg.natnet_version} (configured)"

    def describe(self) -> str:
        where = f"group {self.cfg.multicast_group}:{self.cfg.port}" if self.cfg.multicast_group else \
            f"port {self.cfg.port}"
        if self.cfg.server and self.version is None:
            return f"tracker on {where} (no NAT_SERVERINFO from {self.cfg.server}:{self.cfg.command_port})"
        return f"tracker on {where}"

    def connect(self) -> None:
        cfg = self.cfg
        if cfg.multicast_group:
            sock = self._open_socket(("", cfg.port), reuse_address=True, receive_buffer=1 << 20)
            membership = socket.inet_aton(cfg.multicast_group) + socket.inet_aton(cfg.multicast_interface)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        else:
            self._open_socket((cfg.host, cfg.port), reuse_address=True, receive_buffer=1 << 20)
        if cfg.server:
            self.command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.command.bind((source_address(cfg.server), 0))
            self.command.setblocking(False)
            self.command.sendto(connect_request(parse_version(cfg.natnet_version)), (cfg.server, cfg.command_port))
        else:
            self.version = parse_version(cfg.natnet_version)
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False
        self._close_socket()
        if self.command is not None:
            self.command.close()
            self.command = None

    def receive(self, t_ns: int) -> list[MarkerObservation]:
        self.check_connected()
        raw = self._drain()
        if self.version is None:  # frames before the server said its version: kept, decoded once it has
            self._backlog = (self._backlog + raw)[-200:]
            return []
        if self._backlog:
            raw, self._backlog = self._backlog + raw, []
        if self.command is not None and not self.cfg.multicast_group and t_ns >= self._next_keepalive_ns:
            self._next_keepalive_ns = t_ns + 1_000_000_000  # unicast: Motive keeps streaming to live clients
            self.command.sendto(struct.pack("<HH", NAT_KEEPALIVE, 0), (self.cfg.server, self.cfg.command_port))
        out = []
        for data in raw:
            try:
                out.append(self._observe(self._to_world(decode_frame(data, self.version)), t_ns))
            except NatNetError as exc:
                self.malformed += 1
                log.warning("%s: %s", self.name, exc)
        return out

    def _drain(self) -> list[bytes]:
        from rig.devices import drain_datagrams

        frames = drain_datagrams(self.sock, 65536)  # type: ignore[arg-type]  # connected: the socket is open
        if self.command is None:
            return frames
        for data in drain_datagrams(self.command, 65536):
            msg_id = struct.unpack_from("<H", data)[0] if len(data) >= 2 else -1
            if msg_id == NAT_SERVERINFO:
                try:
                    self._server_info(decode_server_info(data))
                except NatNetError as exc:
                    self.malformed += 1
                    log.warning("%s: %s", self.name, exc)
            elif msg_id == NAT_FRAMEOFDATA:
                frames.append(data)  # unicast servers may answer on the command socket
        return frames

    def _server_info(self, info: ServerInfo) -> None:
        self.server_info = info
        self.version = parse_version(f"{info.natnet_version[0]}.{info.natnet_version[1]}")
        log.info("NatNet server %s %s, NatNet %d.%d", info.application, ".".join(map(str, info.application_version)),
                 *self.version)

    def _to_world(self, frame: MocapFrame) -> MocapFrame:
        markers = []
        for m in frame.markers:
            index = self._index.get(m.marker_id)
            if index is None:
                continue  # another model's marker
            p = m.position if self._identity else tuple((self._R @ np.asarray(m.position) + self._t).tolist())
            markers.append(LabeledMarker(index, p, m.occluded, m.residual))
        return MocapFrame(frame.frame_number, frame.timestamp, tuple(markers), frame.rigid_bodies)
