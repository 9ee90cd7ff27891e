"""The per-tick drive messages (DriveStates, DriveCommands) encoded straight to their wire bytes.

Built as protobuf objects, one such message costs the control loop ~6 us (upb's constructor takes each
repeated field as a Python list); the loop writes two a tick. Their layout is fixed for a session (the same
joints, every field a packed array of one entry per joint), so an encoder packs the doubles with one
`struct` call and keeps the rest (joint names and ids; the status words, which change a few times a session)
as bytes made once: ~1 us. The bytes are the ones upb writes for the same message, field for field
(tests/test_logformat.py compares them), so a log is the same whichever wrote it.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from contract.logformat.messages.drive_pb2 import DriveCommands, DriveStates

_DOUBLE, _STRING = FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_STRING
_VARINTS = (FieldDescriptor.TYPE_UINT32, FieldDescriptor.TYPE_INT32)
_LEN = 2  # wire type of length-delimited fields (packed arrays, strings, messages)
_CACHED_VARINT_ROWS = 64  # distinct (statusword, mode, error) combinations kept encoded


def varint(value: int) -> bytes:
    """Protobuf's base-128 varint; a negative value as its 64-bit two's complement (int32, int64)."""
    value &= (1 << 64) - 1
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _nanos_varint(v: int) -> bytes:
    """`varint` unrolled for 0 <= v < 2**35 (a timestamp's nanos): a third of its cost, once a tick."""
    if v < 0x4000:
        return bytes((v,)) if v < 0x80 else bytes((v & 0x7F | 0x80, v >> 7))
    if v < 0x200000:
        return bytes((v & 0x7F | 0x80, v >> 7 & 0x7F | 0x80, v >> 14))
    if v < 0x10000000:
        return bytes((v & 0x7F | 0x80, v >> 7 & 0x7F | 0x80, v >> 14 & 0x7F | 0x80, v >> 21))
    return bytes((v & 0x7F | 0x80, v >> 7 & 0x7F | 0x80, v >> 14 & 0x7F | 0x80, v >> 21 & 0x7F | 0x80, v >> 28))


def _key(number: int) -> bytes:
    return varint(number << 3 | _LEN)


def _delimited(number: int, payload: bytes) -> bytes:
    return _key(number) + varint(len(payload)) + payload


class TimestampField:
    """Field 1, a google.protobuf.Timestamp of `t_ns` (zero parts left out, as upb does); the seconds' bytes
    kept from the call before."""

    def __init__(self) -> None:
        self._seconds, self._seconds_bytes = -1, b""

    def __call__(self, t_ns: int) -> bytes:
        seconds, nanos = divmod(t_ns, 1_000_000_000)
        if seconds != self._seconds:
            self._seconds, self._seconds_bytes = seconds, b"\x08" + varint(seconds) if seconds else b""
        body = self._seconds_bytes + b"\x10" + _nanos_varint(nanos) if nanos else self._seconds_bytes
        return b"\x0a" + bytes((len(body),)) + body  # at most 17 bytes: a one-byte length


class ArraysEncoder:
    """Encodes messages of `cls` whose fields after the timestamp are repeated, one entry per joint: the
    constant fields (given here) once, the double fields per call in one `struct` pack, the integer fields
    through a small cache of their encoded rows."""

    def __init__(self, cls: type[Message], constant: dict[str, Sequence[int] | Sequence[str]], n: int) -> None:
        self.cls, self.n = cls, n
        fields: list[Any] = list(cls.DESCRIPTOR.fields)  # upb's FieldDescriptors (the stubs type them apart)
        if fields[0].name != "timestamp" or any(not f.is_repeated for f in fields[1:]):
            raise TypeError(f"{cls.DESCRIPTOR.full_name}: a timestamp, then repeated fields only")
        self.doubles = [f.name for f in fields[1:] if f.type == _DOUBLE]
        self.ints = [f.name for f in fields[1:] if f.type in _VARINTS and f.name not in constant]
        order = sorted(fields[1:], key=lambda f: f.number)
        # upb writes fields in number order: this layout needs the constant fields, then the doubles, then the
        # integers
        kinds = [0 if f.name in constant else 1 if f.type == _DOUBLE else 2 for f in order]
        if kinds != sorted(kinds) or any(f.type not in (_DOUBLE, _STRING, *_VARINTS) for f in order):
            raise TypeError(f"{cls.DESCRIPTOR.full_name}: constant fields, then doubles, then integers")
        head = b""
        for f in order[:len(constant)]:
            values: list[Any] = list(constant[f.name])
            if len(values) != n:
                raise ValueError(f"{f.name}: {len(values)} entries for {n} joints")
            if f.type == _STRING:
                head += b"".join(_delimited(f.number, str(v).encode()) for v in values)
            else:
                head += _delimited(f.number, b"".join(varint(int(v)) for v in values))
        self._head = head
        self._int_fields = [f for f in order if f.name in self.ints]
        double_fields = [f for f in order if f.name in self.doubles]
        # struct: each double field's key and length (constant bytes), then its n doubles, little-endian
        if len(double_fields) != 4:
            raise TypeError(f"{cls.DESCRIPTOR.full_name}: encode() takes four double fields")
        self._prefixes = [_key(f.number) + varint(8 * n) for f in double_fields]
        self._pack = struct.Struct("<" + "".join(f"{len(p)}s{n}d" for p in self._prefixes)).pack
        self._int_rows: dict[tuple[int, ...], bytes] = {}
        self._timestamp = TimestampField()

    def encode(self, t_ns: int, a: Sequence[float], b: Sequence[float], c: Sequence[float], d: Sequence[float],
               ints: tuple[int, ...]) -> bytes:
        """The message's bytes: `a`-`d` the double fields' n values each, in field order; `ints` the integer
        fields' values one field after another (n each)."""
        pa, pb, pc, pd = self._prefixes
        tail = self._int_rows.get(ints)
        if tail is None:
            tail = self._encode_ints(ints)
        return self._timestamp(t_ns) + self._head + self._pack(pa, *a, pb, *b, pc, *c, pd, *d) + tail

    def _encode_ints(self, ints: tuple[int, ...]) -> bytes:
        n = self.n
        if len(ints) != n * len(self._int_fields):
            raise ValueError(f"{self.cls.DESCRIPTOR.full_name}: {len(self._int_fields)} integer fields of "
                             f"{n} entries each, {len(ints)} values given")
        tail = b"".join(_delimited(f.number, b"".join(varint(int(v)) for v in ints[k * n:(k + 1) * n]))
                        for k, f in enumerate(self._int_fields))
        if len(self._int_rows) >= _CACHED_VARINT_ROWS:
            self._int_rows.clear()
        self._int_rows[ints] = tail
        return tail


def drive_states_encoder(node_ids: Sequence[int], joints: Sequence[str]) -> ArraysEncoder:
    """DriveStates of these joints: doubles position, velocity, torque, current; ints statusword, mode,
    error_code."""
    return ArraysEncoder(DriveStates, {"node_id": node_ids, "joint": joints}, len(joints))


def drive_commands_encoder(node_ids: Sequence[int], joints: Sequence[str]) -> ArraysEncoder:
    """DriveCommands of these joints: doubles target_position, target_velocity, target_torque, target_current;
    ints controlword, mode."""
    return ArraysEncoder(DriveCommands, {"node_id": node_ids, "joint": joints}, len(joints))
