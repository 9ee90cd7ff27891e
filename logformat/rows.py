"""Messages of the control tick logged as rows: values gathered per tick, encoded in batches by one compiled
kernel straight to protobuf's wire bytes.

Built as protobuf objects, the tick's messages (the wrench, the drives' state and command, the force command,
the markers, the tracked foot's pose) cost the control loop ~6 us each: upb's constructor and the recorder's
checks, in Python. A row costs an `append` of its values; every batch (`Recorder.rows`) the kernel writes the
bytes of all of them, and the recorder hands each to Foxglove's writer. The bytes are the ones upb writes for the
same message, field for field (tests/test_schemas.py compares them for every message logged this way), so a log
is the same whichever wrote it; the layout is read from the message's descriptor, so a schema change cannot
drift from it.

A layout takes a timestamp first (always written, as the recorder sets it), then scalar fields (double, bool,
uint32, int32: proto3 leaves out zeros, -0.0 is written) and repeated ones of a fixed count per message (packed,
never empty), messages of scalars (always written, as a builder that assigns their fields sets them: a
PoseInFrame's pose, its position and orientation; their columns are named pose.position.x and so on), and strings
only as constants of the topic (a frame id, the joint names).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numba
import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from contract.errors import RecorderError

# the kernel's operations: (kind, key byte, first column, count)
_CONST, _DOUBLE, _UINT32, _INT32, _BOOL, _PACKED_DOUBLES, _PACKED_UINT32, _PACKED_INT32, _BEGIN, _END = range(10)
_MAX_DEPTH = 4  # nested messages within a row's message
_SCALAR = {FieldDescriptor.TYPE_DOUBLE: _DOUBLE, FieldDescriptor.TYPE_UINT32: _UINT32,
           FieldDescriptor.TYPE_INT32: _INT32, FieldDescriptor.TYPE_BOOL: _BOOL}
_PACKED = {_DOUBLE: _PACKED_DOUBLES, _UINT32: _PACKED_UINT32, _INT32: _PACKED_INT32}
_WIRE = {_DOUBLE: 1, _UINT32: 0, _INT32: 0, _BOOL: 0}  # wire types of the scalars (fixed64, varint)


class RowLayout:
    """How rows of `cls` become messages: `constant` fields (the same in every message of a topic), `repeat`
    fields with that many entries each (an int: every repeated field that is not constant); every other field
    after the timestamp one value per row. A row is its
    float fields' values, then its integer (and bool) fields', each in field-number order."""

    def __init__(self, cls: type[Message], constant: Mapping[str, Any] | None = None,
                 repeat: Mapping[str, int] | int | None = None) -> None:
        fields: list[Any] = sorted(cls.DESCRIPTOR.fields, key=lambda f: f.number)  # upb: number order
        constant = dict(constant or {})
        if isinstance(repeat, int):  # every repeated field that is not a constant
            repeat = {f.name: repeat for f in fields if f.is_repeated and f.name not in constant}
        repeat = dict(repeat or {})
        self.cls = cls
        if fields[0].name != "timestamp" or fields[0].message_type.full_name != "google.protobuf.Timestamp":
            raise TypeError(f"{cls.DESCRIPTOR.full_name}: rows need a timestamp as the first field")
        unknown = (set(constant) | set(repeat)) - {f.name for f in fields}
        if unknown:
            raise ValueError(f"{cls.DESCRIPTOR.full_name} has no field {', '.join(sorted(unknown))}")
        self._op_list: list[tuple[int, int, int, int]] = []
        self._const_bytes = bytearray()
        self.floats: list[str] = []  # column names, in row order
        self.ints: list[str] = []
        for f in fields[1:]:
            if f.name in constant:  # upb's own bytes of the field alone: left out where it is the default
                data = cls(**{f.name: constant[f.name]}).SerializeToString()
                if data:
                    self._op_list.append((_CONST, 0, len(self._const_bytes), len(data)))
                    self._const_bytes += data
                continue
            self._add_field(cls.DESCRIPTOR.full_name, f, repeat.get(f.name), "", 0)
        ops, consts = self._op_list, self._const_bytes
        self._ops = np.array(ops, dtype=np.int64).reshape(-1, 4)
        self._consts = np.frombuffer(bytes(consts), dtype=np.uint8) if consts else np.zeros(1, np.uint8)
        self._row_bytes = 16 + len(consts) + sum(11 * c + 3 for _, _, _, c in ops)  # the most a row can take
        self.encode([], [], [])  # the kernel compiled (or loaded from numba's cache) now, not in a real-time loop

    def _add_field(self, owner: str, f: Any, count: int | None, prefix: str, depth: int) -> None:
        """The ops of field `f` (its columns named `prefix` + its name); a message field's own fields within it,
        the message always written (set, as a builder that assigns its fields sets it), its scalars as columns."""
        name = f"{prefix}{f.name}"
        if f.number > 15:
            raise TypeError(f"{owner}.{name}: rows take fields numbered below 16")
        if f.type == FieldDescriptor.TYPE_MESSAGE and not f.is_repeated and depth < _MAX_DEPTH:
            self._op_list.append((_BEGIN, f.number << 3 | 2, 0, 0))
            for sub in sorted(f.message_type.fields, key=lambda g: g.number):
                self._add_field(owner, sub, None, f"{name}.", depth + 1)
            self._op_list.append((_END, 0, 0, 0))
            return
        kind = _SCALAR.get(f.type)
        if kind is None:
            raise TypeError(f"{owner}.{name}: rows take double, bool, uint32 and int32 fields and messages of them "
                            "(strings only as constants)")
        names = self.floats if kind == _DOUBLE else self.ints
        if f.is_repeated:
            if not count or kind == _BOOL or depth:
                raise TypeError(f"{owner}.{name}: repeated; give its count in `repeat`")
            self._op_list.append((_PACKED[kind], f.number << 3 | 2, len(names), count))
            names += [f"{name}[{k}]" for k in range(count)]
        else:
            self._op_list.append((kind, f.number << 3 | _WIRE[kind], len(names), 1))
            names.append(name)

    def encode(self, stamps: Sequence[int] | np.ndarray, floats: Sequence[Sequence[float]] | np.ndarray,
               ints: Sequence[Sequence[int]] | np.ndarray) -> tuple[bytes, list[int]]:
        """The messages of these rows: one bytes object and the offsets of each message in it (n + 1)."""
        n = len(stamps)
        f = np.ascontiguousarray(floats, dtype=np.float64).reshape(n, len(self.floats))
        i = np.ascontiguousarray(ints, dtype=np.int64).reshape(n, len(self.ints))
        out = np.empty(n * self._row_bytes, dtype=np.uint8)
        offsets = np.empty(n + 1, dtype=np.int64)
        end = _encode(np.asarray(stamps, dtype=np.int64), f.view(np.uint64), i, self._ops, self._consts, out, offsets)
        if end < 0:
            raise ValueError(f"{self.cls.DESCRIPTOR.full_name}: row {-end - 1} has an integer outside its field's "
                             "range (uint32, int32, bool) or a negative timestamp")
        return out[:end].tobytes(), offsets.tolist()


@numba.njit(cache=True)
def _varint(out: np.ndarray, k: int, v: np.uint64) -> int:
    while v > 0x7F:
        out[k] = np.uint8((v & np.uint64(0x7F)) | np.uint64(0x80))
        v >>= np.uint64(7)
        k += 1
    out[k] = np.uint8(v)
    return k + 1


@numba.njit(cache=True)
def _double(out: np.ndarray, k: int, bits: np.uint64) -> int:
    """A double's 8 bytes, little-endian, from its bits."""
    for b in range(8):
        out[k + b] = np.uint8((bits >> np.uint64(8 * b)) & np.uint64(0xFF))
    return k + 8


@numba.njit(cache=True)
def _in_range(kind: int, v: int) -> bool:
    if kind in (_UINT32, _PACKED_UINT32):
        return 0 <= v <= 0xFFFFFFFF
    if kind in (_INT32, _PACKED_INT32):
        return -(2**31) <= v <= 2**31 - 1
    return v == 0 or v == 1  # bool


@numba.njit(cache=True)
def _encode(stamps: np.ndarray, f: np.ndarray, i: np.ndarray, ops: np.ndarray, consts: np.ndarray,
            out: np.ndarray, offsets: np.ndarray) -> int:
    """Every row's message into `out`, its start in `offsets`; the end, or -(row + 1) for a value out of range.
    `f`: the float columns' bits (uint64)."""
    k = 0
    scratch = np.empty(16, dtype=np.uint8)
    opened = np.empty(_MAX_DEPTH, dtype=np.int64)  # where each open nested message's key is
    depth = 0
    for r in range(len(stamps)):
        offsets[r] = k
        t = stamps[r]
        if t < 0:
            return -(r + 1)
        seconds, nanos = t // 1_000_000_000, t % 1_000_000_000
        m = 0  # the Timestamp's body, then field 1 around it
        if seconds:
            scratch[0] = 0x08
            m = _varint(scratch, 1, np.uint64(seconds))
        if nanos:
            scratch[m] = 0x10
            m = _varint(scratch, m + 1, np.uint64(nanos))
        out[k], out[k + 1] = 0x0A, m
        out[k + 2:k + 2 + m] = scratch[:m]
        k += 2 + m
        for op in range(len(ops)):
            kind, key, col, count = ops[op, 0], ops[op, 1], ops[op, 2], ops[op, 3]
            if kind == _BEGIN:  # its key and one byte for its length, which _END writes
                out[k] = key
                opened[depth] = k
                depth += 1
                k += 2
            elif kind == _END:
                depth -= 1
                k = _close_nested(out, opened[depth], k)
            elif kind == _CONST:
                out[k:k + count] = consts[col:col + count]
                k += count
            elif kind == _DOUBLE:
                bits = f[r, col]
                if bits != 0:  # proto3 leaves out +0.0 only
                    out[k] = key
                    k = _double(out, k + 1, bits)
            elif kind <= _BOOL:  # _UINT32, _INT32, _BOOL: a varint
                v = i[r, col]
                if not _in_range(kind, v):
                    return -(r + 1)
                if v != 0:
                    out[k] = key
                    k = _varint(out, k + 1, np.uint64(v))  # an int32 < 0: its 64-bit two's complement, as upb
            elif kind == _PACKED_DOUBLES:
                out[k] = key
                k = _varint(out, k + 1, np.uint64(8 * count))
                for c in range(count):
                    k = _double(out, k, f[r, col + c])
            else:  # _PACKED_UINT32, _PACKED_INT32
                m = 0
                body = np.empty(10 * count, dtype=np.uint8)
                for c in range(count):
                    v = i[r, col + c]
                    if not _in_range(kind, v):
                        return -(r + 1)
                    m = _varint(body, m, np.uint64(v))
                out[k] = key
                k = _varint(out, k + 1, np.uint64(m))
                out[k:k + m] = body[:m]
                k += m
    offsets[len(stamps)] = k
    return k


@numba.njit(cache=True)
def _close_nested(out: np.ndarray, start: int, end: int) -> int:
    """The length of the nested message whose key is at `start` and whose body ends at `end`, as a varint after
    the key: in its one reserved byte, or with the body moved up for a longer one. The new end."""
    body = end - start - 2
    size = 1
    while body >> (7 * size):
        size += 1
    if size > 1:
        for b in range(end - 1, start + 1, -1):  # from the top: the body moves up over itself
            out[b + size - 1] = out[b]
    _varint(out, start + 1, np.uint64(body))
    return end + size - 1


ROWS_PER_BATCH = 64  # rows a topic gathers before they are written: at 1 kHz a 64 ms lag, and ~70 us of writing


class RowSink(Protocol):
    """What rows are gathered for: `logformat.writer.Recorder`."""

    path: Path
    accepting: bool  # between open() and close()
    next_flush: float  # time.monotonic() by which every topic's rows are handed over (the crash bound)

    def hand_over(self, rows: Rows) -> None: ...

    def flush_due(self, now: float) -> None: ...


class Rows:
    """A topic logged as rows (`logformat.rows`): `append` copies one message's values into the topic's arrays,
    the recorder encodes and writes them in batches of ROWS_PER_BATCH, and all of them at least every
    `flush_interval_s` (the crash bound holds as for every other message) and before any other write to the
    topic."""

    __slots__ = ("_floats", "_ints", "_logs", "_recorder", "_stamps", "count", "layout", "topic")

    def __init__(self, recorder: RowSink, topic: str, layout: RowLayout) -> None:
        self.topic, self.layout, self._recorder = topic, layout, recorder
        self.count = 0  # rows gathered, not yet handed over
        self._stamps = np.zeros(ROWS_PER_BATCH, dtype=np.int64)
        self._logs = np.zeros(ROWS_PER_BATCH, dtype=np.int64)
        self._floats = np.zeros((ROWS_PER_BATCH, len(layout.floats)))
        self._ints = np.zeros((ROWS_PER_BATCH, len(layout.ints)), dtype=np.int64)

    def append(self, stamp_ns: int, floats: Sequence[float] | np.ndarray, ints: Sequence[int] | np.ndarray,
               log_ns: int | None = None) -> None:
        """One message: its timestamp, its float fields' and its integer fields' values (in the layout's order:
        a sequence or an array, copied now), its log time (default: the timestamp)."""
        rec = self._recorder
        if not rec.accepting:
            raise RecorderError(f"recorder for {rec.path} is not open")
        k = self.count
        self._stamps[k] = stamp_ns
        self._logs[k] = stamp_ns if log_ns is None else log_ns
        self._floats[k] = floats
        self._ints[k] = ints
        self.count = k + 1
        if k + 1 >= ROWS_PER_BATCH:
            rec.hand_over(self)
        elif (now := time.monotonic()) >= rec.next_flush:
            rec.flush_due(now)

    def extend(self, stamp_ns: int, floats: np.ndarray, ints: np.ndarray) -> None:
        """Messages of one stamp, a row each of `floats` and `ints` (arrays, copied now): a tracker frame's
        markers in one call."""
        rec = self._recorder
        if not rec.accepting:
            raise RecorderError(f"recorder for {rec.path} is not open")
        done = 0
        while done < len(floats):
            k = self.count
            m = min(len(floats) - done, ROWS_PER_BATCH - k)
            self._stamps[k:k + m] = self._logs[k:k + m] = stamp_ns
            self._floats[k:k + m] = floats[done:done + m]
            self._ints[k:k + m] = ints[done:done + m]
            self.count, done = k + m, done + m
            if k + m >= ROWS_PER_BATCH:
                rec.hand_over(self)
        if (now := time.monotonic()) >= rec.next_flush:
            rec.flush_due(now)

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The gathered rows (stamps, log times, floats, ints; copies), and the topic's arrays empty again."""
        n, self.count = self.count, 0
        return self._stamps[:n].copy(), self._logs[:n].copy(), self._floats[:n].copy(), self._ints[:n].copy()
