"""The compiled column decoder (logformat.columns) against protobuf's own parser: every numeric type, any values,
any encoding a protobuf writer may choose, and bytes it must not take."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from logformat.columns import Program
from logformat.series import scalar_descriptors, to_array

_T = descriptor_pb2.FieldDescriptorProto
SCALARS = {"d": _T.TYPE_DOUBLE, "f": _T.TYPE_FLOAT, "i64": _T.TYPE_INT64, "u64": _T.TYPE_UINT64,
           "i32": _T.TYPE_INT32, "u32": _T.TYPE_UINT32, "s32": _T.TYPE_SINT32, "s64": _T.TYPE_SINT64,
           "fx32": _T.TYPE_FIXED32, "sf32": _T.TYPE_SFIXED32, "fx64": _T.TYPE_FIXED64, "sf64": _T.TYPE_SFIXED64,
           "b": _T.TYPE_BOOL, "s": _T.TYPE_STRING, "by": _T.TYPE_BYTES}


def _classes() -> tuple[type, type]:
    """`Sample`: one field of every scalar type, a nested message with a nested one, a timestamp, repeated and
    string fields the series leave out; `Arrays`: a timestamp and a repeated field of every scalar type."""
    from google.protobuf import timestamp_pb2

    pool = descriptor_pool.DescriptorPool()
    pool.AddSerializedFile(timestamp_pb2.DESCRIPTOR.serialized_pb)
    f = descriptor_pb2.FileDescriptorProto(name="columns_test.proto", package="ct", syntax="proto3",
                                           dependency=["google/protobuf/timestamp.proto"])
    inner = f.message_type.add(name="Inner")
    inner.field.add(name="x", number=1, type=_T.TYPE_DOUBLE, label=_T.LABEL_OPTIONAL)
    inner.field.add(name="n", number=2, type=_T.TYPE_SINT32, label=_T.LABEL_OPTIONAL)
    mid = f.message_type.add(name="Mid")
    mid.field.add(name="inner", number=1, type=_T.TYPE_MESSAGE, type_name=".ct.Inner", label=_T.LABEL_OPTIONAL)
    mid.field.add(name="y", number=7, type=_T.TYPE_FLOAT, label=_T.LABEL_OPTIONAL)
    sample = _stamped_scalars(f, "Sample", _T.LABEL_OPTIONAL)
    sample.field.add(name="mid", number=40, type=_T.TYPE_MESSAGE, type_name=".ct.Mid", label=_T.LABEL_OPTIONAL)
    sample.field.add(name="skipped", number=41, type=_T.TYPE_DOUBLE, label=_T.LABEL_REPEATED)
    sample.field.add(name="far", number=900, type=_T.TYPE_UINT32, label=_T.LABEL_OPTIONAL)
    _stamped_scalars(f, "Arrays", _T.LABEL_REPEATED)
    pool.Add(f)
    return (message_factory.GetMessageClass(pool.FindMessageTypeByName("ct.Sample")),
            message_factory.GetMessageClass(pool.FindMessageTypeByName("ct.Arrays")))


def _stamped_scalars(f: Any, name: str, label: int) -> Any:
    """Message `name` in file `f`: a timestamp, then a field of every scalar type (numbers 2, 3, ...)."""
    message = f.message_type.add(name=name)
    message.field.add(name="timestamp", number=1, type=_T.TYPE_MESSAGE, type_name=".google.protobuf.Timestamp",
                      label=_T.LABEL_OPTIONAL)
    for k, (field, t) in enumerate(SCALARS.items()):
        message.field.add(name=field, number=2 + k, type=t, label=label)
    return message


Sample, Arrays = _classes()


def _values(rng: np.random.Generator) -> dict:
    """Values of every type, edge cases included: NaN, inf, -0.0, subnormals, float32's extremes, negative and
    largest integers, empty and non-ASCII text."""
    floats = [0.0, -0.0, 1.5, -2.25, math.inf, -math.inf, math.nan, 5e-324, 2.2250738585072014e-308,
              1.7976931348623157e308]
    f32 = [0.0, -0.0, 1.5, math.inf, math.nan, 1e-45, 3.4028234663852886e38, -1.1754943508222875e-38]
    pick = lambda xs: xs[int(rng.integers(len(xs)))]  # noqa: E731
    return {"d": pick([*floats, float(rng.normal())]), "f": pick([*f32, float(np.float32(rng.normal()))]),
            "i64": pick([0, -1, 2**63 - 1, -2**63, int(rng.integers(-2**40, 2**40))]),
            "u64": pick([0, 1, 2**64 - 1, 2**63, int(rng.integers(0, 2**62))]),
            "i32": pick([0, -1, 2**31 - 1, -2**31, 300]), "u32": pick([0, 2**32 - 1, 128, 70000]),
            "s32": pick([0, -1, 1, 2**31 - 1, -2**31]), "s64": pick([0, -1, 2**63 - 1, -2**63]),
            "fx32": pick([0, 2**32 - 1, 7]), "sf32": pick([0, -2**31, -5, 2**31 - 1]),
            "fx64": pick([0, 2**64 - 1, 9]), "sf64": pick([0, -2**63, -3]), "b": pick([False, True]),
            "s": pick(["", "ab", "Gelenk ü 関節"]), "by": pick([b"", b"\x00\xff", b"xyz"])}


def _chunk(payloads: list[bytes]) -> tuple[bytes, np.ndarray, np.ndarray]:
    """The payloads one after another with a few bytes between them, as in a chunk's records."""
    data, starts, ends = b"", [], []
    for p in payloads:
        data += b"\xee" * 3
        starts.append(len(data))
        data += p
        ends.append(len(data))
    return data, np.array(starts, np.int64), np.array(ends, np.int64)


def _expected(messages: list, desc: Any, rows: bool) -> dict[str, np.ndarray]:
    """The series' columns as the protobuf objects give them (`Log.series`'s reading)."""
    if rows:
        names = [fd.name for fd in desc.fields if fd.is_repeated]
        return {n: to_array([v for m in messages for v in getattr(m, n)], desc.fields_by_name[n]) for n in names}
    out = {}
    for name, fd in scalar_descriptors(desc):
        values = []
        for m in messages:
            for part in name.split("."):
                m = getattr(m, part)
            values.append(m)
        out[name] = to_array(values, fd)
    return out


def _check(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert list(got) == list(want)
    for name, column in want.items():
        assert got[name].dtype == column.dtype, name
        if column.dtype.kind == "f":
            assert np.array_equal(got[name], column, equal_nan=True), name
            assert np.array_equal(np.signbit(got[name]), np.signbit(column)), name  # -0.0 stays -0.0
        else:
            assert list(got[name]) == list(column), name


def _decode(payloads: list[bytes], desc: Any, rows: bool, stamped: bool = True) -> tuple | None:
    names = [fd.name for fd in desc.fields if fd.is_repeated] if rows else [n for n, _ in scalar_descriptors(desc)]
    program = Program.build(desc, names, rows, stamped)
    assert program is not None
    return program.decode([_chunk(payloads[:len(payloads) // 2]), _chunk(payloads[len(payloads) // 2:])], rows)


def test_every_scalar_type_and_value_as_protobuf_parses_it() -> None:
    rng = np.random.default_rng(3)
    messages = []
    for k in range(300):
        m = Sample(**_values(rng))
        m.timestamp.seconds, m.timestamp.nanos = int(rng.integers(0, 2**32)), int(rng.integers(0, 10**9))
        if k % 3:  # a nested message set; else left out (zeros)
            m.mid.inner.x, m.mid.inner.n, m.mid.y = float(rng.normal()), int(rng.integers(-99, 99)), 0.25
        m.skipped.extend(rng.normal(size=k % 4).tolist())
        m.far = k
        messages.append(m)
    decoded = _decode([m.SerializeToString() for m in messages], Sample.DESCRIPTOR, rows=False)
    assert decoded is not None
    columns, stamps, counts = decoded
    _check(columns, _expected(messages, Sample.DESCRIPTOR, rows=False))
    assert stamps.tolist() == [m.timestamp.seconds * 10**9 + m.timestamp.nanos for m in messages]
    assert counts.tolist() == [1] * len(messages)


def test_repeated_fields_as_rows_packed_or_not() -> None:
    rng = np.random.default_rng(4)
    messages = []
    for k in range(60):
        n = k % 4  # an empty message gives no row
        m = Arrays()
        m.timestamp.seconds, m.timestamp.nanos = k, 7 * k
        for _ in range(n):
            for name, v in _values(rng).items():
                getattr(m, name).append(v)
        messages.append(m)
    payloads = [m.SerializeToString() for m in messages]
    # a writer may leave repeated scalars unpacked: every field of every entry on its own, protobuf reads it alike
    payloads[5] = _unpacked(messages[5])
    assert Arrays.FromString(payloads[5]) == messages[5]
    decoded = _decode(payloads, Arrays.DESCRIPTOR, rows=True)
    assert decoded is not None
    columns, stamps, counts = decoded
    _check(columns, _expected(messages, Arrays.DESCRIPTOR, rows=True))
    assert counts.tolist() == [k % 4 for k in range(60)]
    assert stamps.tolist() == [k * 10**9 + 7 * k for k in range(60) for _ in range(k % 4)]


def _unpacked(m: Any) -> bytes:
    out = _tag(1, 2) + _varint(len(m.timestamp.SerializeToString())) + m.timestamp.SerializeToString()
    for fd in m.DESCRIPTOR.fields[1:]:
        for v in getattr(m, fd.name):
            single = Sample(**{fd.name: v}).SerializeToString()  # the field's bytes alone, at Sample's number
            assert single or v in (0, False, "", b"") or (isinstance(v, float) and v == 0)
            body = single[len(_tag(fd.number, 0)):] if single else _zero(fd.type)
            out += _tag(fd.number, _wire(fd.type)) + body
    return out


def _wire(t: int) -> int:
    return {_T.TYPE_DOUBLE: 1, _T.TYPE_FIXED64: 1, _T.TYPE_SFIXED64: 1, _T.TYPE_FLOAT: 5, _T.TYPE_FIXED32: 5,
            _T.TYPE_SFIXED32: 5, _T.TYPE_STRING: 2, _T.TYPE_BYTES: 2}.get(t, 0)


def _zero(t: int) -> bytes:
    return {1: b"\0" * 8, 5: b"\0" * 4, 2: b"\0"}.get(_wire(t), b"\0")


def _varint(n: int) -> bytes:
    out = b""
    while True:
        b, n = n & 0x7F, n >> 7
        out += bytes([b | (0x80 if n else 0)])
        if not n:
            return out


def _tag(number: int, wire: int) -> bytes:
    return _varint(number << 3 | wire)


def test_any_field_order_duplicates_unknown_fields_and_wrong_wire_types() -> None:
    """What a protobuf parser accepts from another writer: the last of a repeated singular field wins, a message
    given twice merges, unknown fields and fields of the wrong wire type are skipped."""
    d = struct.pack("<d", 2.5)
    payloads = [
        _tag(3, 1) + struct.pack("<d", 9.0),  # f as fixed64: the wrong wire type
        _tag(2, 1) + struct.pack("<d", 1.0) + _tag(2, 1) + d,  # d twice: the last
        _tag(40, 2) + _varint(11) + _tag(1, 2) + _varint(9) + _tag(1, 1) + d,  # mid.inner.x, then mid.inner.n
        _tag(999, 0) + _varint(5) + _tag(1000, 2) + _varint(2) + b"ab" + _tag(6, 0) + _varint(2**64 - 1),
        _tag(6, 0) + _varint(2**64 - 1),  # i32 = -1 as a 10-byte varint
        _tag(4, 0) + _varint(2**64 - 2),  # i64 = -2
        _tag(14, 0) + _varint(5),  # b: any non-zero varint is True
    ]
    n_part = _tag(2, 0) + _varint(7)  # mid.inner.n = -4 (zigzag)
    payloads[2] += _tag(40, 2) + _varint(2 + len(n_part)) + _tag(1, 2) + _varint(len(n_part)) + n_part
    messages = [Sample.FromString(p) for p in payloads]
    assert messages[2].mid.inner.x == 2.5 and messages[2].mid.inner.n == -4  # merged, as protobuf does
    decoded = _decode(payloads, Sample.DESCRIPTOR, rows=False, stamped=False)
    assert decoded is not None
    _check(decoded[0], _expected(messages, Sample.DESCRIPTOR, rows=False))


@pytest.mark.parametrize("payload", [
    _tag(2, 1) + b"\x00" * 7,  # a double cut short
    _tag(4, 0) + b"\xff" * 3,  # a varint cut short
    _tag(4, 0) + b"\xff" * 10 + b"\x01",  # a varint longer than 10 bytes
    _tag(40, 2) + _varint(50) + b"\x00",  # a nested message longer than what is left
    _tag(16, 2) + _varint(9) + b"ab",  # a string longer than what is left
    _tag(30, 3),  # a group
    b"\x80",  # a tag cut short
])
def test_bytes_it_does_not_take_leave_the_topic_to_protobuf(payload: bytes) -> None:
    assert _decode([Sample(d=1.0).SerializeToString(), payload], Sample.DESCRIPTOR, rows=False) is None


def test_arrays_of_different_lengths_leave_the_message_to_protobuf() -> None:
    m = Arrays()
    m.d.extend([1.0, 2.0])
    m.i32.append(3)
    assert _decode([m.SerializeToString()], Arrays.DESCRIPTOR, rows=True) is None


def test_a_log_reads_the_same_through_either_reader(sample_log: Path) -> None:
    """Every topic of a real session, all fields and a few with the stamp: the decoder's columns are protobuf's."""
    from logformat.reader import Log
    from logformat.series import STAMP, is_rows

    with Log.open(sample_log) as log:
        for topic in sorted(log.topics):
            cls = log._message_type(topic)
            rows = is_rows(cls.DESCRIPTOR)
            names = [fd.name for fd in cls.DESCRIPTOR.fields if fd.is_repeated] if rows else \
                [n for n, _ in scalar_descriptors(cls.DESCRIPTOR)]
            stamped = "timestamp" in cls.DESCRIPTOR.fields_by_name
            for fields in (None, [*names[:2], STAMP] if stamped else None):
                fast = log._decoded(topic, cls, names if fields is None else names[:2], rows,
                                    fields is not None)
                assert fast is not None, topic
                reference = _protobuf_series(log, topic, fields)
                assert list(fast) == list(reference), topic
                for name in reference:
                    a, b = fast[name], reference[name]
                    assert a.dtype == b.dtype, (topic, name)
                    assert (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else
                            list(a) == list(b)), (topic, name)


def _protobuf_series(log: Any, topic: str, fields: list[str] | None) -> dict[str, np.ndarray]:
    """`Log.series` read through protobuf's objects, as before the decoder."""
    from logformat.reader import Log

    assert isinstance(log, Log)
    log.column_decoder = False
    try:
        return dict(log.series(topic, fields))
    finally:
        log.column_decoder = True


def test_a_stamp_past_int64_nanoseconds_is_left_to_protobuf() -> None:
    m = Sample(d=1.0)
    m.timestamp.seconds = 2**40  # the year 36812: its ns do not fit an int64
    assert _decode([m.SerializeToString()], Sample.DESCRIPTOR, rows=False) is None
    m.timestamp.seconds = 2**32
    assert _decode([m.SerializeToString()], Sample.DESCRIPTOR, rows=False) is not None
