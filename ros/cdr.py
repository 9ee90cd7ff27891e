"""CDR, ROS 2's serialisation (little-endian XCDR1), for the few message types a bag carries in volume.

rosbags (ros.export says why rosbags) serialises and reads any message, but field by field in Python:
~9 us to build and serialise a WrenchStamped, ~8 us to read one back, which made an export and an import of the
demo's 1.7 M-message log 9x and 14x the time footprobe's own reader takes. mcap-ros2-support-fast is quicker but
GPL-3.0. So, for WrenchStamped, JointState, PoseStamped, TransformStamped, TFMessage, footprobe's ForceCommand and
mocap4r2's Markers (everything else still goes through rosbags):

- writing by template: rosbags serialises one message of the topic's shape (its frame, joint names, marker count)
  with a sentinel in every numeric slot; where the sentinels land is where each later message's values go
  (struct.pack_into on a copy). CDR's layout rules stay rosbags'; the tests compare the bytes with rosbags'.
- reading by cursor: each field read at CDR's alignment (relative to the payload, after the 4-byte encapsulation
  header). A payload in any other encapsulation (big-endian) is rosbags' to read; the tests compare the values
  with rosbags'.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import Any

CDR_LE = b"\x00\x01"  # the encapsulation header's representation id: CDR, little-endian
_HEAD = struct.Struct("<iII")  # stamp sec, nanosec, frame_id length (with its NUL)
_U32, _I32 = struct.Struct("<I"), struct.Struct("<i")
_D3, _D6, _D7 = struct.Struct("<3d"), struct.Struct("<6d"), struct.Struct("<7d")


# -- writing ---------------------------------------------------------------------------------------------------
class Template:
    """The CDR bytes of one message shape, to be filled with values: `Template(serialize, build, "iI" + "d" * 6)`
    calls `build(*sentinels)` (one per struct code) and finds each sentinel in `serialize`'s bytes."""

    def __init__(self, serialize: Callable[[Any], bytes | memoryview], build: Callable[..., Any], codes: str) -> None:
        values = [_sentinel(code, k) for k, code in enumerate(codes)]
        data = bytes(serialize(build(*values)))
        if data[:2] != CDR_LE:
            raise ValueError("the template is not little-endian CDR")
        offsets = []
        for code, value in zip(codes, values, strict=True):
            pattern = struct.pack("<" + code, value)
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise ValueError(f"a sentinel of the template is not found once ({code} at {at})")
            offsets.append(at)
        # one struct for the whole message, the bytes between the slots as constant "Ns" fields, and a lambda
        # that packs them with the values in a single call (what rosbags does per field, field by field)
        fmt, args, pos = "<", [], 0
        consts: dict[str, bytes] = {}
        for k in sorted(range(len(codes)), key=offsets.__getitem__):
            if offsets[k] < pos:
                raise ValueError("the template's slots overlap")
            if offsets[k] > pos:
                consts[f"c{len(consts)}"] = data[pos: offsets[k]]
                fmt += f"{offsets[k] - pos}s"
                args.append(f"c{len(consts) - 1}")
            fmt += codes[k]
            args.append(f"v[{k}]")
            pos = offsets[k] + struct.calcsize("<" + codes[k])
        if pos < len(data):
            consts[f"c{len(consts)}"] = data[pos:]
            fmt += f"{len(data) - pos}s"
            args.append(f"c{len(consts) - 1}")
        packer = struct.Struct(fmt)
        # eval of a lambda made of our own names (c0, v[3], ...): no text from any file goes into it
        self.fill: Callable[[Sequence[Any]], bytes] = eval(
            f"lambda v: _pack({', '.join(args)})", {"_pack": packer.pack, **consts})
        if self.fill(values) != data:
            raise ValueError("the template does not reproduce its own bytes")
        self.data = data

    def __call__(self, values: Sequence[Any]) -> bytes:
        return self.fill(values)


def _sentinel(code: str, k: int) -> float | int:
    """A value for slot k that no other slot's bytes (nor a header's) repeat."""
    if code == "d":
        return (k + 1.5) * 1.2345678901234567e-300
    if code in "iI":
        return 0x5E7A0000 + k
    raise ValueError(f"no sentinel for struct code {code!r}")


def split_ns(t_ns: int) -> tuple[int, int]:
    """builtin_interfaces/Time's (sec, nanosec)."""
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


# -- reading ---------------------------------------------------------------------------------------------------
def _align(p: int, n: int) -> int:
    """p moved up to a multiple of n, counted from the payload's start (byte 4)."""
    return p + (-(p - 4)) % n


def _string(data: bytes, p: int) -> tuple[str, int]:
    p = _align(p, 4)
    (n,) = _U32.unpack_from(data, p)
    if n == 0 or p + 4 + n > len(data):
        raise ValueError(f"a string at byte {p} of {len(data)} claims {n} bytes")
    return data[p + 4: p + 3 + n].decode(), p + 4 + n


def _doubles(data: bytes, p: int) -> tuple[tuple[float, ...], int]:
    p = _align(p, 4)
    (n,) = _U32.unpack_from(data, p)
    p += 4
    if not n:
        return (), p
    p = _align(p, 8)
    if p + 8 * n > len(data):
        raise ValueError(f"a float64 sequence at byte {p} of {len(data)} claims {n} values")
    return struct.unpack_from(f"<{n}d", data, p), p + 8 * n


def header(data: bytes) -> tuple[int, str, int]:
    """(stamp ns, frame_id, the cursor after the header) of a std_msgs/Header-first message."""
    sec, nsec, n = _HEAD.unpack_from(data, 4)
    if n == 0 or 16 + n > len(data):
        raise ValueError(f"the header's frame_id claims {n} bytes of {len(data)}")
    return sec * 1_000_000_000 + nsec, data[16: 15 + n].decode(), 16 + n


def wrench_stamped(data: bytes) -> tuple[int, str, tuple[float, ...]]:
    """(stamp, frame, (fx, fy, fz, tx, ty, tz))."""
    t, frame, p = header(data)
    return t, frame, _D6.unpack_from(data, _align(p, 8))


def pose_stamped(data: bytes) -> tuple[int, str, tuple[float, ...]]:
    """(stamp, frame, (x, y, z, qx, qy, qz, qw))."""
    t, frame, p = header(data)
    return t, frame, _D7.unpack_from(data, _align(p, 8))


def transform_stamped(data: bytes) -> tuple[int, str, tuple[float, ...]]:
    """(stamp, parent frame, (x, y, z, qx, qy, qz, qw)); the child frame is not needed for a foot pose."""
    t, frame, p = header(data)
    _, p = _string(data, p)
    return t, frame, _D7.unpack_from(data, _align(p, 8))


def tf_message(data: bytes) -> list[tuple[int, str, str, tuple[float, ...]]]:
    """tf2_msgs/TFMessage: [(stamp, parent frame, child frame, (x, y, z, qx, qy, qz, qw))]."""
    p = 4
    (n,) = _U32.unpack_from(data, p)
    if n > len(data):
        raise ValueError(f"a TFMessage claims {n} transforms in {len(data)} bytes")
    p += 4
    out = []
    for _ in range(n):
        p = _align(p, 4)
        sec, nsec = struct.unpack_from("<iI", data, p)
        parent, p = _string(data, p + 8)
        child, p = _string(data, p)
        p = _align(p, 8)
        out.append((sec * 1_000_000_000 + nsec, parent, child, _D7.unpack_from(data, p)))
        p += 56
    return out


def joint_state(data: bytes) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(stamp, names, position, velocity, effort)."""
    t, _, p = header(data)
    p = _align(p, 4)
    (n,) = _U32.unpack_from(data, p)
    if n > len(data):
        raise ValueError(f"a JointState claims {n} names in {len(data)} bytes")
    p += 4
    names = []
    for _ in range(n):
        name, p = _string(data, p)
        names.append(name)
    position, p = _doubles(data, p)
    velocity, p = _doubles(data, p)
    effort, p = _doubles(data, p)
    return t, names, position, velocity, effort


class JointStateReader:
    """joint_state, quicker on a stream of one shape (a driver's: the same frame, names and array lengths): a
    message whose bytes from the frame_id to the first array equal the last shape's, and whose length does, is read
    with one unpack of its arrays; any other with the cursor, which makes its shape the one to match."""

    def __init__(self) -> None:
        self.prefix = b""  # bytes 12 .. the position count: frame_id and names
        self.length = -1
        self.arrays: struct.Struct | None = None  # from the position count to the end: counts, padding, values
        self.names: list[str] = []
        self.counts = (0, 0, 0)

    def __call__(self, data: bytes) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...],
                                             tuple[float, ...]]:
        if self.arrays is not None and len(data) == self.length and data[12: 12 + len(self.prefix)] == self.prefix:
            v = self.arrays.unpack_from(data, 12 + len(self.prefix))
            a, b, _ = self.counts
            if (v[0], v[a + 1], v[a + b + 2]) == self.counts:
                sec, nsec = struct.unpack_from("<iI", data, 4)
                return (sec * 1_000_000_000 + nsec, self.names, v[1: a + 1], v[a + 2: a + b + 2],
                        v[a + b + 3:])
        out = joint_state(data)
        self._learn(data, out[1], (len(out[2]), len(out[3]), len(out[4])))
        return out

    def _learn(self, data: bytes, names: list[str], counts: tuple[int, int, int]) -> None:
        """The shape of `data` (decoded by the cursor just now): its walk again, as a struct format."""
        _, _, p = header(data)
        p = _align(p, 4) + 4
        for _ in names:
            _, p = _string(data, p)
        start = end = _align(p, 4)
        fmt = "<"
        for n in counts:
            at = _align(end, 4)
            fmt += "x" * (at - end) + "I"
            end = at + 4
            if n:
                at = _align(end, 8)
                fmt += "x" * (at - end) + f"{n}d"
                end = at + 8 * n
        if end != len(data):
            self.arrays = None  # trailing bytes: not a shape to match
            return
        self.prefix, self.length, self.arrays = data[12:start], len(data), struct.Struct(fmt)
        self.names, self.counts = names, counts


def force_command(data: bytes) -> tuple[int, str, int, tuple[float, ...]]:
    """(stamp, frame, probe_id, (fx, fy, fz))."""
    t, frame, p = header(data)
    p = _align(p, 4)
    (probe_id,) = _U32.unpack_from(data, p)
    return t, frame, probe_id, _D3.unpack_from(data, _align(p + 4, 8))


def markers(data: bytes) -> tuple[int, str, int, list[tuple[int, str, tuple[float, ...]]]]:
    """(stamp, frame, frame_number, [(marker_index, marker_name, (x, y, z))])."""
    t, frame, p = header(data)
    p = _align(p, 4)
    frame_number, n = struct.unpack_from("<II", data, p)
    if n > len(data):
        raise ValueError(f"a Markers claims {n} markers in {len(data)} bytes")
    p += 8
    out = []
    for _ in range(n):
        p += 1  # id_type (int8)
        p = _align(p, 4)
        (index,) = _I32.unpack_from(data, p)
        name, p = _string(data, p + 4)
        p = _align(p, 8)
        out.append((index, name, _D3.unpack_from(data, p)))
        p += 24
    return t, frame, frame_number, out
