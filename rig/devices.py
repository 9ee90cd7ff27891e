"""What every device has: the base class, and the UDP receive side the Net F/T and NatNet clients share.

Like python-can's ``BusABC``: the control code sees one small interface per device kind (``Drives``,
``ForceTorqueSensor``, ``Tracker``, ``DepthCamera``, each a :class:`Device`); the config's ``kind`` of each
device picks the implementation, and ``rig.registry.make_devices`` builds them.
"""

from __future__ import annotations

import logging
import socket
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TypeVar

from contract.errors import NotConnectedError

log = logging.getLogger(__name__)
T = TypeVar("T")


class Device(ABC):
    """What every device has: a name for messages, connect() and disconnect(), and a connection state that the
    calls check before use."""

    name = "device"
    connected = False

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    def describe(self) -> str:
        """Where the device is, for messages: an address, a recording."""
        return self.name

    def identity(self) -> str:
        """What the connected device says it is (model, firmware, calibration): the bring-up check's column."""
        return self.describe()

    def check_connected(self) -> None:
        if not self.connected:
            raise NotConnectedError(f"{self.name} is not connected: call connect() first")


def drain_datagrams(sock: socket.socket, size: int) -> list[bytes]:
    """Every datagram waiting on a non-blocking UDP socket."""
    out = []
    while True:
        try:
            out.append(sock.recv(size))
        except BlockingIOError:
            return out


def source_address(host: str) -> str:
    """The local address this machine sends from to reach `host` (127.0.0.1 for a loopback one): a UDP socket's
    connect() asks the routing table and sends nothing. A socket bound there is reachable on that interface only,
    where binding 0.0.0.0 would listen on every one."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect((host, 9))
        except OSError as exc:
            raise OSError(f"no route to {host}: {exc.strerror or exc}") from None
        return str(s.getsockname()[0])


class UdpClient:
    """The receive side the Net F/T (RDT) and NatNet clients share: a non-blocking UDP socket, read to the end
    each tick; a datagram that does not decode is counted in `malformed` and logged, never fatal."""

    name = "UDP device"
    sock: socket.socket | None = None
    malformed = 0

    def _open_socket(self, bind: tuple[str, int], reuse_address: bool = False,
                     receive_buffer: int | None = None) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if reuse_address:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if receive_buffer:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        sock.bind(bind)
        sock.setblocking(False)
        self.sock = sock
        return sock

    def _close_socket(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _datagrams(self, size: int, decode: Callable[[bytes], T], error: type[Exception]) -> list[T]:
        out = []
        for data in drain_datagrams(self.sock, size):  # type: ignore[arg-type]  # connected: the socket is open
            try:
                out.append(decode(data))
            except error as exc:
                self.malformed += 1
                log.warning("%s: %s", self.name, exc)
        return out
