"""A topic's protobuf messages decoded straight to columns by one compiled pass over their wire bytes.

`Log.series` reads a topic's scalar fields as numpy columns. Parsing each of a million messages into a upb object
and reading its fields back one `getattr` at a time cost ~5 us a message in Python: 6 s of the demo's labels and 7 s
of its replay. protobuf has no columnar reader (upb parses into objects only), so this is a small wire-format
decoder over the numeric types, compiled with numba: the messages of one chunk in one call.

It decodes what protobuf's parsers accept, whoever wrote the bytes: fields in any order or repeated (the last
value wins, a nested message merges), left out (zero), unknown (skipped), with the wrong wire type (skipped, as
upb keeps them as unknown fields), repeated scalars packed or not. Anything else it does not take (a string
column, a group, nesting deeper than `MAX_DEPTH`, a field number over `MAX_FIELD`, bytes it cannot parse) makes
`Program.decode` return None, and the caller reads the topic through protobuf, which raises its usual error on
damaged bytes. tests/test_columns.py checks it against protobuf's own parser.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numba
import numpy as np
from google.protobuf.descriptor import FieldDescriptor

MAX_DEPTH = 8  # nested messages within a message
MAX_FIELD = 1023  # the largest field number in the lookup table
_TIMESTAMP = "google.protobuf.Timestamp"

# entry kinds
_LEAF, _NESTED, _REPEATED = 0, 1, 2
# value codes: how a scalar's bytes become its column value
(_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _UINT32, _SINT32, _SINT64, _FIXED32, _SFIXED32, _FIXED64, _SFIXED64,
 _BOOL, _STRING, _BYTES) = range(15)
_F = FieldDescriptor
_CODE = {_F.TYPE_DOUBLE: _DOUBLE, _F.TYPE_FLOAT: _FLOAT, _F.TYPE_INT64: _INT64, _F.TYPE_UINT64: _UINT64,
         _F.TYPE_INT32: _INT32, _F.TYPE_ENUM: _INT32, _F.TYPE_UINT32: _UINT32, _F.TYPE_SINT32: _SINT32,
         _F.TYPE_SINT64: _SINT64, _F.TYPE_FIXED32: _FIXED32, _F.TYPE_SFIXED32: _SFIXED32,
         _F.TYPE_FIXED64: _FIXED64, _F.TYPE_SFIXED64: _SFIXED64, _F.TYPE_BOOL: _BOOL, _F.TYPE_STRING: _STRING,
         _F.TYPE_BYTES: _BYTES}
_WIRE = {_DOUBLE: 1, _FIXED64: 1, _SFIXED64: 1, _FLOAT: 5, _FIXED32: 5, _SFIXED32: 5, _STRING: 2, _BYTES: 2}  # else 0
_TEXT = (_STRING, _BYTES)  # a row holds the value's start (ints) and length (floats) in its chunk
_IS_FLOAT = (_DOUBLE, _FLOAT)
_DTYPE = {_DOUBLE: np.float64, _FLOAT: np.float32, _INT64: np.int64, _UINT64: np.uint64, _INT32: np.int32,
          _UINT32: np.uint32, _SINT32: np.int32, _SINT64: np.int64, _FIXED32: np.uint32, _SFIXED32: np.int32,
          _FIXED64: np.uint64, _SFIXED64: np.int64, _BOOL: np.bool_}
# the kernel's result
OK, UNSUPPORTED = 0, 1
_MAX_STAMP_S = (2**63 - 1) // 1_000_000_000 - 1  # seconds whose ns, nanos added, still fit in an int64


class Program:
    """How the messages of one descriptor become columns: the scalar fields named in `names` (dotted, as
    `logformat.series.scalar_descriptors` names them), or with `rows` its repeated scalar fields, one row per
    entry; with `stamped` also the top-level timestamp as int64 ns. `build` gives None for what it does not
    take."""

    def __init__(self) -> None:
        self.nodes: list[dict[int, tuple[int, int, int, int]]] = []  # field number -> (kind, code, column, child)
        self.columns: list[tuple[str, int]] = []  # (name, value code), in column order
        self.stamp: tuple[int, int] | None = None  # the columns of the timestamp's seconds and nanos

    @classmethod
    def build(cls, desc: Any, names: Sequence[str], rows: bool, stamped: bool) -> Program | None:
        program = cls()
        top = program._node()
        for name in names:
            if not program._add(top, desc, name.split("."), name, rows):
                return None
        if stamped:
            ts = desc.fields_by_name["timestamp"]
            node = program._node()
            program.nodes[top][ts.number] = (_NESTED, 0, -1, node)
            program.stamp = (program._column(node, 1, "__seconds", _INT64, _LEAF),
                             program._column(node, 2, "__nanos", _INT32, _LEAF))
        if rows:  # every repeated field counts, so that arrays of different lengths are found
            for fd in desc.fields:
                if fd.is_repeated and fd.number not in program.nodes[top]:
                    if fd.type not in _CODE:
                        return None
                    program.nodes[top][fd.number] = (_REPEATED, _CODE[fd.type], -1, 0)
        if any(n > MAX_FIELD for node in program.nodes for n in node):
            return None
        return program

    def _node(self) -> int:
        self.nodes.append({})
        return len(self.nodes) - 1

    def _column(self, node: int, number: int, name: str, code: int, kind: int) -> int:
        self.columns.append((name, code))
        self.nodes[node][number] = (kind, code, len(self.columns) - 1, 0)
        return len(self.columns) - 1

    def _add(self, node: int, desc: Any, path: list[str], name: str, rows: bool) -> bool:
        fd = desc.fields_by_name[path[0]]
        if len(path) > 1:
            entry = self.nodes[node].get(fd.number)
            child = entry[3] if entry is not None else self._node()
            self.nodes[node][fd.number] = (_NESTED, 0, -1, child)
            return len(path) <= MAX_DEPTH and self._add(child, fd.message_type, path[1:], name, rows)
        if fd.type not in _CODE:
            return False  # groups
        self._column(node, fd.number, name, _CODE[fd.type], _REPEATED if rows else _LEAF)
        return True

    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lookup (node, field number) -> entry, and the entries (kind, code, column, child)."""
        entries = [e for node in self.nodes for e in node.values()]
        lookup = np.full((len(self.nodes), 1 + max((n for node in self.nodes for n in node), default=0)), -1,
                         np.int64)
        table = np.zeros((max(len(entries), 1), 4), np.int64)
        k = 0
        for i, node in enumerate(self.nodes):
            for number, entry in node.items():
                lookup[i, number], table[k] = k, entry
                k += 1
        wires = np.array([_WIRE.get(int(c), 0) for c in table[:, 1]], np.int64)
        return lookup, table, wires

    def decode(self, chunks: Iterable[tuple[bytes, np.ndarray, np.ndarray]], rows: bool
               ) -> tuple[dict[str, np.ndarray], np.ndarray | None, np.ndarray] | None:
        """Columns of the messages in `chunks` (each its bytes and the messages' start and end offsets, in log
        order): ({name: column}, the stamps in ns or None, each message's row count); None where the kernel
        meets what it does not take."""
        lookup, table, wires = self.tables()
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        text: dict[int, list[np.ndarray]] = {k: [] for k, (_, code) in enumerate(self.columns) if code in _TEXT}
        for raw, starts, ends in chunks:
            values, ints, counts, status = _decode(np.frombuffer(raw, np.uint8), starts, ends, lookup, table, wires,
                                                   len(self.columns), rows)
            if status != OK:
                return None
            for k, column in text.items():  # sliced from this chunk's bytes while they are here
                items = [raw[a:a + n] for a, n in zip(ints[:, k].tolist(), values[:, k].astype(np.int64).tolist(),
                                                      strict=True)]
                if self.columns[k][1] == _STRING:
                    try:
                        items = [b.decode() for b in items]  # type: ignore[misc]  # str from here on
                    except UnicodeDecodeError:
                        return None  # protobuf's parser refuses it
                column.append(np.array([*items, None], dtype=object)[:-1])
            parts.append((values, ints, counts))
        floats = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, len(self.columns)))
        ints = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, len(self.columns)), np.int64)
        counts = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0, np.int64)
        columns = {}
        for k, (name, code) in enumerate(self.columns):
            if code in _TEXT:
                columns[name] = np.concatenate(text[k]) if text[k] else np.zeros(0, object)
            elif code in _IS_FLOAT:
                columns[name] = floats[:, k].astype(_DTYPE[code])
            elif code in (_UINT64, _FIXED64):
                columns[name] = ints[:, k].view(np.uint64)
            else:
                columns[name] = ints[:, k].astype(_DTYPE[code])
        stamps = None
        if self.stamp is not None:
            seconds, nanos = columns.pop("__seconds").astype(np.int64), columns.pop("__nanos").astype(np.int64)
            if len(seconds) and np.abs(seconds).max() >= _MAX_STAMP_S:
                return None  # past int64 ns (the year 2262): protobuf's reading says so
            stamps = seconds * 1_000_000_000 + nanos
        return columns, stamps, counts


@numba.njit(cache=True)
def _varint(data: np.ndarray, pos: int, end: int) -> tuple[np.uint64, int]:
    """The varint at `pos` and the position after it; position -1 where it runs past `end` or 10 bytes."""
    value = np.uint64(0)
    shift = np.uint64(0)
    for _ in range(10):
        if pos >= end:
            return np.uint64(0), -1
        b = np.uint64(data[pos])
        pos += 1
        value |= (b & np.uint64(0x7F)) << shift
        if b < np.uint64(0x80):
            return value, pos
        shift += np.uint64(7)
    return np.uint64(0), -1


@numba.njit(cache=True)
def _fixed(data: np.ndarray, pos: int, width: int) -> np.uint64:
    value = np.uint64(0)
    for i in range(width):
        value |= np.uint64(data[pos + i]) << np.uint64(8 * i)
    return value


@numba.njit(cache=True)
def _ieee(raw: np.uint64, mantissa_bits: int, exponent_bits: int) -> float:
    """The IEEE 754 float with these bits (64 or 32 of them), exactly; a NaN's payload is not kept. (A bit cast
    would allocate an array a value in numba.)"""
    sign = -1.0 if (raw >> np.uint64(mantissa_bits + exponent_bits)) & np.uint64(1) else 1.0
    top = (1 << exponent_bits) - 1
    exponent = np.int64((raw >> np.uint64(mantissa_bits)) & np.uint64(top))
    mantissa = np.int64(raw & np.uint64((1 << mantissa_bits) - 1))
    bias = (1 << (exponent_bits - 1)) - 1 + mantissa_bits
    if exponent == top:
        return math.copysign(math.inf, sign) if mantissa == 0 else math.nan
    if exponent == 0:  # zero and the subnormals
        return math.copysign(math.ldexp(float(mantissa), int(1 - bias)), sign)
    return math.copysign(math.ldexp(float(mantissa + (1 << mantissa_bits)), int(exponent - bias)), sign)


@numba.njit(cache=True)
def _value(data: np.ndarray, pos: int, end: int, code: int) -> tuple[float, np.int64, int]:
    """The scalar of value code `code` at `pos`: (as float, as int64 bits, position after; -1: truncated)."""
    width = 8 if code in (_DOUBLE, _FIXED64, _SFIXED64) else 4 if code in (_FLOAT, _FIXED32, _SFIXED32) else 0
    if width:  # little-endian fixed width
        if pos + width > end:
            return 0.0, np.int64(0), -1
        raw = _fixed(data, pos, width)
        if code == _DOUBLE:
            return _ieee(raw, 52, 11), np.int64(0), pos + width
        if code == _FLOAT:
            return _ieee(raw, 23, 8), np.int64(0), pos + width
        if code == _SFIXED32:
            return 0.0, np.int64(np.int32(np.uint32(raw))), pos + width
        return 0.0, np.int64(raw), pos + width
    raw, pos = _varint(data, pos, end)
    if pos < 0:
        return 0.0, np.int64(0), -1
    if code in (_STRING, _BYTES):
        if raw > np.uint64(end - pos):
            return 0.0, np.int64(0), -1
        return float(raw), np.int64(pos), pos + int(raw)
    if code == _INT32:  # the low 32 bits, signed (a negative int32 is sign-extended to 10 bytes)
        return 0.0, np.int64(np.int32(np.uint32(raw & np.uint64(0xFFFFFFFF)))), pos
    if code == _UINT32:
        return 0.0, np.int64(raw & np.uint64(0xFFFFFFFF)), pos
    if code == _SINT32:
        n = raw & np.uint64(0xFFFFFFFF)
        return 0.0, np.int64(n >> np.uint64(1)) ^ -np.int64(n & np.uint64(1)), pos
    if code == _SINT64:
        return 0.0, np.int64(raw >> np.uint64(1)) ^ -np.int64(raw & np.uint64(1)), pos
    if code == _BOOL:
        return 0.0, np.int64(raw != np.uint64(0)), pos
    return 0.0, np.int64(raw), pos  # int64, uint64 (its bits)


@numba.njit(cache=True)
def _skip(data: np.ndarray, pos: int, end: int, wire: np.int64) -> int:
    """The position after a field of wire type `wire` whose value starts at `pos`; -1 where it cannot."""
    if wire == 0:
        _, pos = _varint(data, pos, end)
        return pos
    if wire == 1:
        return pos + 8 if pos + 8 <= end else -1
    if wire == 5:
        return pos + 4 if pos + 4 <= end else -1
    if wire == 2:
        n, pos = _varint(data, pos, end)
        if pos < 0 or n > np.uint64(end - pos):
            return -1
        return pos + int(n)
    return -1  # groups (3, 4): not taken


@numba.njit(cache=True)
def _message(data: np.ndarray, start: int, end: int, lookup: np.ndarray, table: np.ndarray, wires: np.ndarray,
             floats: np.ndarray, ints: np.ndarray, row: int, counts: np.ndarray, write: bool,
             node_stack: np.ndarray, end_stack: np.ndarray) -> bool:
    """One message's fields into row `row` of `floats` / `ints` (repeated ones from that row on, one row an entry,
    `counts` the entries per entry kind); False where its bytes are not taken. The stacks: the nested messages'
    nodes and ends (MAX_DEPTH + 1 each)."""
    node_stack[0] = 0
    depth = 0
    end_stack[0] = end
    pos = start
    while True:
        if pos == end_stack[depth]:
            if depth == 0:
                return True
            depth -= 1
            continue
        tag, pos = _varint(data, pos, end_stack[depth])
        if pos < 0:
            return False
        number = np.int64(tag >> np.uint64(3))
        wire = np.int64(tag & np.uint64(7))
        node = node_stack[depth]
        e = lookup[node, number] if number < lookup.shape[1] else -1
        if e >= 0:
            kind, code, column = table[e, 0], table[e, 1], table[e, 2]
            if kind == _NESTED and wire == 2:
                n, pos = _varint(data, pos, end_stack[depth])
                if pos < 0 or n > np.uint64(end_stack[depth] - pos) or depth == MAX_DEPTH:
                    return False
                depth += 1
                node_stack[depth] = table[e, 3]
                end_stack[depth] = pos + np.int64(n)
                continue
            if kind == _LEAF and wire == wires[e]:
                f, i, pos = _value(data, pos, end_stack[depth], code)
                if pos < 0:
                    return False
                if write:
                    floats[row, column] = f
                    ints[row, column] = i
                continue
            packed = wire == 2 and wires[e] != 2
            if kind == _REPEATED and (wire == wires[e] or packed):
                stop = end_stack[depth]
                if packed:
                    n, pos = _varint(data, pos, stop)
                    if pos < 0 or n > np.uint64(stop - pos):
                        return False
                    stop = pos + np.int64(n)
                while True:
                    f, i, pos = _value(data, pos, stop, code)
                    if pos < 0:
                        return False
                    if write and column >= 0:
                        floats[row + counts[e], column] = f
                        ints[row + counts[e], column] = i
                    counts[e] += 1
                    if not packed or pos == stop:
                        break
                continue
        pos = _skip(data, pos, end_stack[depth], wire)
        if pos < 0:
            return False


@numba.njit(cache=True)
def _decode(data: np.ndarray, starts: np.ndarray, ends: np.ndarray, lookup: np.ndarray, table: np.ndarray,
            wires: np.ndarray, n_columns: int, rows: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Every message's columns: (floats, int64 bits, rows per message, status). With `rows`, a first pass counts
    each message's entries (all repeated fields the same number, else UNSUPPORTED: protobuf's reader says how
    they differ), the second writes them."""
    n = len(starts)
    node_stack = np.zeros(MAX_DEPTH + 1, np.int64)
    end_stack = np.zeros(MAX_DEPTH + 1, np.int64)
    per = np.ones(n, np.int64)
    counts = np.zeros(len(table), np.int64)
    if rows:
        dummy_f = np.zeros((1, max(n_columns, 1)))
        dummy_i = np.zeros((1, max(n_columns, 1)), np.int64)
        for m in range(n):
            counts[:] = 0
            if not _message(data, starts[m], ends[m], lookup, table, wires, dummy_f, dummy_i, 0, counts, False,
                            node_stack, end_stack):
                return dummy_f[:0], dummy_i[:0], per, UNSUPPORTED
            k = -1
            for e in range(len(table)):
                if table[e, 0] == _REPEATED:
                    if k < 0:
                        k = counts[e]
                    elif counts[e] != k:
                        return dummy_f[:0], dummy_i[:0], per, UNSUPPORTED
            per[m] = max(k, 0)
    total = per.sum()
    floats = np.zeros((total, n_columns))
    ints = np.zeros((total, n_columns), np.int64)
    row = 0
    for m in range(n):
        if rows and per[m] == 0:
            continue  # no row of its own (its bytes were parsed in the first pass)
        counts[:] = 0
        if not _message(data, starts[m], ends[m], lookup, table, wires, floats, ints, row, counts, True, node_stack,
                        end_stack):
            return floats[:0], ints[:0], per, UNSUPPORTED
        if rows:  # the message's own fields (its stamp) on each of its rows
            for e in range(len(table)):
                if table[e, 0] == _LEAF:
                    c = table[e, 2]
                    for r in range(row + 1, row + per[m]):
                        floats[r, c] = floats[row, c]
                        ints[r, c] = ints[row, c]
        row += per[m]
    return floats, ints, per, OK


def compile_kernels() -> None:
    """The decoder compiled (or loaded from numba's cache) with the argument types `Program.decode` passes."""
    from google.protobuf import timestamp_pb2

    program = Program.build(timestamp_pb2.Timestamp.DESCRIPTOR, ["seconds"], False, False)
    assert program is not None
    for rows in (False, True):  # the chunk's bytes read-only, as `decode` views them: a type of its own to numba
        program.decode([(b"", np.zeros(0, np.int64), np.zeros(0, np.int64))], rows)
