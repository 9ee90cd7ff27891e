"""The twin's OptiTrack server: NatNet frames of the simulated markers to the multicast group or the connected
client, and the command port's handshake, as `rig.tracker.natnet.NatNetClient` reads Motive."""

from __future__ import annotations

import socket
import struct

import numpy as np

from rig.devices import source_address
from rig.sim.markers import MarkerModel
from rig.tracker.base import LabeledMarker, MocapFrame
from rig.tracker.config import TrackerConfig
from rig.tracker.natnet import NAT_CONNECT, NAT_KEEPALIVE, ServerInfo, encode_frame, encode_server_info, parse_version


class NatNetEmulator:
    """The twin's tracker: samples the marker sites through the marker model, sends NatNet frames of the configured
    version, to the multicast group or the client's port; with `server` set, answers NAT_CONNECT."""

    def __init__(self, cfg: TrackerConfig, seed: int = 0, model: MarkerModel | None = None) -> None:
        self.cfg = cfg
        self.model = model or MarkerModel(cfg, seed)  # the twin hands in its bench's, shared with sim mode
        self.version = parse_version(cfg.natnet_version)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if cfg.multicast_group:
            self.sock.bind((cfg.multicast_interface, 0))  # sent from the configured interface, not 0.0.0.0
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(cfg.multicast_interface))
            self.target = (cfg.multicast_group, cfg.port)
        else:
            self.target = (cfg.host, cfg.port)
            # bound before its first send, which would bind it to 0.0.0.0: frames go out from the host's own side
            self.sock.bind((source_address(cfg.host), 0))
        T = np.asarray(cfg.T_world_tracker, dtype=float)
        self._T_tracker_world = None if np.allclose(T, np.eye(4)) else np.linalg.inv(T)
        ids = cfg.marker_ids
        self._ids = None if ids is None else list(ids)
        self.command: socket.socket | None = None
        # unicast with a command port, as Motive streams: frames go to the socket that connected (NAT_CONNECT,
        # then its keep-alives), which is where OptiTrack's NatNetClient and `natnet` read them
        self.client: tuple[str, int] | None = None
        if cfg.server:
            self.command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self.command.bind((cfg.server, cfg.command_port))
            except OSError as exc:
                self.command.close()
                self.sock.close()
                raise OSError(f"NatNet command port {cfg.server}:{cfg.command_port} is taken "
                              f"({exc.strerror})") from None
            self.command.setblocking(False)

    def close(self) -> None:
        self.sock.close()
        if self.command is not None:
            self.command.close()

    def poll_requests(self) -> None:
        """Answer NAT_CONNECT with NAT_SERVERINFO (the version the twin streams); in unicast, stream to the
        socket that connected or last kept itself alive."""
        if self.command is None:
            return
        while True:
            try:
                data, addr = self.command.recvfrom(2048)
            except BlockingIOError:
                return
            msg_id = struct.unpack_from("<H", data)[0] if len(data) >= 4 else -1
            if msg_id == NAT_CONNECT:
                info = ServerInfo("footprobe twin", (1, 0, 0, 0), (*self.version, 0, 0), self.cfg.port,
                                  bool(self.cfg.multicast_group), self.cfg.multicast_group or "")
                self.command.sendto(encode_server_info(info), addr)
            if msg_id in (NAT_CONNECT, NAT_KEEPALIVE) and not self.cfg.multicast_group:
                self.client = addr

    def emit(self, t: float, markers: np.ndarray) -> None:
        if self._T_tracker_world is not None:  # the twin streams in the tracker's own frame, as Motive does
            markers = markers @ self._T_tracker_world[:3, :3].T + self._T_tracker_world[:3, 3]
        frame = self.model.frame_of(t, markers)
        if self._ids is not None:
            frame = MocapFrame(frame.frame_number, frame.timestamp, tuple(
                LabeledMarker(self._ids[m.marker_id], m.position, m.occluded, m.residual) for m in frame.markers))
        if self.client is not None and self.command is not None:
            self.command.sendto(encode_frame(frame, self.version), self.client)
        else:
            self.sock.sendto(encode_frame(frame, self.version), self.target)
