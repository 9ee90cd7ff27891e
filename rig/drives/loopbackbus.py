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
import msgpack
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS, GeneralPurposeUdpMulticastBus, UdpMulticastBus

LOOPBACK = "127.0.0.1"
IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # Linux's; Python's socket module has no name for it
SO_ATTACH_FILTER = getattr(socket, "SO_ATTACH_FILTER", 26)  # Linux's


def drop_from_port(sock: socket.socket, port: int) -> bool:
    """Have the kernel drop every datagram from UDP source port `port` before it is queued on `sock`: a classic
    BPF filter (Linux), run on the UDP header (`ldh [0]`: the source port; equal: keep 0 bytes, else all).
    False where the system has none; the caller then drops them itself."""
    import ctypes

    program = (ctypes.c_uint64 * 4)(*(code | jt << 16 | jf << 24 | k << 32 for code, jt, jf, k in (
        (0x28, 0, 0, 0),  # ldh [0]
        (0x15, 0, 1, port),  # jeq #port, next, skip
        (0x06, 0, 0, 0),  # ret #0: drop
        (0x06, 0, 0, 0xFFFFFFFF))))  # ret #-1: the whole datagram
    fprog = struct.pack("HL", len(program), ctypes.addressof(program))  # struct sock_fprog {len; filter *}
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)
    except OSError:
        return False
    return True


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
            drop_from_port(sock, self.own_address[1])  # its own echoes, in the kernel (the port check stays)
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
    """UdpMulticastBus on the loopback interface only (see the module's docstring). The control tick's frames
    (a dozen sent and drained each period) take a shorter path through python-can's layers: the same bytes
    and checks, without a dict copy per frame and, on recv(0) with no filter set, without BusABC.recv's timing
    and filter loop (measured: 1.7 of python-can's 3.6 µs a frame received, 0.5 of 1.2 µs a frame sent)."""

    def __init__(self, channel: str, port: int, hop_limit: int = 1) -> None:
        check_loopback_group(channel)
        can.BusABC.__init__(self, channel)
        self._multicast = _LoopbackGroup(channel, port, hop_limit)
        self._can_protocol = can.CanProtocol.CAN_FD
        self._packer = msgpack.Packer(use_bin_type=True)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """python-can's udp_multicast frame (`utils.pack_message`'s bytes, key for key)."""
        self._multicast.send(self._packer.pack({
            "timestamp": msg.timestamp, "arbitration_id": msg.arbitration_id, "is_extended_id": msg.is_extended_id,
            "is_remote_frame": msg.is_remote_frame, "is_error_frame": msg.is_error_frame, "channel": msg.channel,
            "dlc": msg.dlc, "data": msg.data, "is_fd": msg.is_fd, "bitrate_switch": msg.bitrate_switch,
            "error_state_indicator": msg.error_state_indicator}), timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout != 0.0 or self._filters:
            return super().recv(timeout)
        result = self._multicast.recv(0.0)
        if result is None:
            return None
        data, _, timestamp = result
        try:  # python-can's utils.unpack_message, checked as its _recv_internal checks it
            fields = msgpack.unpackb(data, raw=False)
            fields["timestamp"] = timestamp
            return can.Message(check=True, **fields)
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
