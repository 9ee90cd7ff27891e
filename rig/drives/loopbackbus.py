"""python-can's `udp_multicast` bus kept on this machine: the twin's CAN between processes.

python-can's UdpMulticastBus binds its socket to every interface ("", port) and joins the group on the default
one, so drive frames sent to the group from the network would reach the twin and the prober. This bus is the same
wire format (python-can's own recv/send, msgpack frames) on a socket bound to the group address, joined on the
loopback interface only, sending from 127.0.0.1 with IP_MULTICAST_ALL off (only this socket's group is received).
IPv4: Linux's loopback carries no IPv6 multicast (lo has no MULTICAST flag), so a loopback group is 239.x.x.x.
Written here because python-can has no option for the interface (4.6).
"""

from __future__ import annotations

import contextlib
import ipaddress
import socket
import struct
from typing import Any

import can
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS, GeneralPurposeUdpMulticastBus, UdpMulticastBus

LOOPBACK = "127.0.0.1"
IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # Linux's; Python's socket module has no name for it


def check_loopback_group(group: str) -> str:
    """`group` if it is an IPv4 multicast address (what loopback carries); ValueError otherwise."""
    try:
        address = ipaddress.ip_address(group)
    except ValueError:
        raise ValueError(f"udp_multicast channel {group!r} is not an IP address: give a multicast group such as "
                         "239.74.163.1") from None
    if address.version != 4 or not address.is_multicast:
        raise ValueError(f"udp_multicast channel {group} on loopback must be an IPv4 multicast group (224.0.0.0/4, "
                         "e.g. 239.74.163.1): Linux's loopback carries no IPv6 multicast")
    return group


class _LoopbackGroup(GeneralPurposeUdpMulticastBus):
    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        if address_family != socket.AF_INET:
            raise OSError("a loopback group is IPv4")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # the twin and the prober share the group
            if hasattr(socket, "SO_REUSEPORT"):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", self.hop_limit))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            with contextlib.suppress(OSError):  # not Linux: binding to the group already limits what arrives
                sock.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.timestamp_nanosecond = True
            except OSError:
                self.timestamp_nanosecond = False
            sock.bind((self.group, self.port))  # the group's datagrams only, never unicast from anywhere
            request = socket.inet_aton(self.group) + socket.inet_aton(LOOPBACK)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, request)
            self._sender = self._send_socket()
            self.own_address = self._sender.getsockname()
            return sock
        except OSError:
            sock.close()
            raise

    def _send_socket(self) -> socket.socket:
        """Frames go out from a socket of their own (127.0.0.1, an ephemeral port): the kernel loops every
        datagram sent to the group back to this bus too, and python-can's recv hands those echoes on as frames
        received (a 3-drive master read 4 of its own frames a tick, a third of its CAN time). By that port they
        are told apart and dropped before they are decoded."""
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", self.hop_limit))
            out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
            out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)  # the others on this machine hear it
            out.bind((LOOPBACK, 0))
            return out
        except OSError:
            out.close()
            raise

    def send(self, data: bytes, timeout: float | None = None) -> None:
        """python-can's send (its timeout and errors), from the sending socket."""
        if timeout != self._last_send_timeout:
            self._last_send_timeout = timeout
            self._sender.settimeout(timeout)
        try:
            if self._sender.sendto(data, self._send_destination) < len(data):
                raise TimeoutError
        except TimeoutError:
            raise can.CanTimeoutError from None
        except OSError as error:
            raise can.CanOperationError("failed to send via socket") from error

    def recv(self, timeout: float | None = None) -> tuple[bytes, Any, float] | None:
        """The next datagram another sender sent to the group (our own echoes skipped), or None."""
        if timeout == 0.0 and self.timestamp_nanosecond:
            return self._next_waiting()
        while True:
            result = super().recv(timeout)
            if result is None or result[1] != self.own_address:
                return result
            timeout = 0.0  # an echo of our own: the next datagram, if one is waiting

    def _next_waiting(self) -> tuple[bytes, Any, float] | None:
        """recv(0): what python-can's recv does (the kernel's SO_TIMESTAMPNS stamp), without its select() per
        datagram: the control tick drains the socket once a period, a dozen datagrams."""
        sock, own = self._socket, self.own_address
        while True:
            try:
                data, ancillary, _, sender = sock.recvmsg(self.max_buffer, self.received_ancillary_buffer_size,
                                                          socket.MSG_DONTWAIT)
            except BlockingIOError:
                return None
            except OSError as exc:
                raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {exc}") from exc
            if sender == own:
                continue
            if len(ancillary) != 1 or ancillary[0][:2] != (socket.SOL_SOCKET, SO_TIMESTAMPNS):
                raise can.CanOperationError("received control message type that was not requested")
            seconds, nanoseconds = struct.unpack(self.received_timestamp_struct, ancillary[0][2])
            return data, sender, seconds + nanoseconds * 1.0e-9

    def shutdown(self) -> None:
        super().shutdown()
        self._sender.close()


class LoopbackMulticastBus(UdpMulticastBus):
    """UdpMulticastBus on the loopback interface only (see the module's docstring)."""

    def __init__(self, channel: str, port: int, hop_limit: int = 1) -> None:
        check_loopback_group(channel)
        can.BusABC.__init__(self, channel)
        self._multicast = _LoopbackGroup(channel, port, hop_limit)
        self._can_protocol = can.CanProtocol.CAN_FD
