"""A topic's messages as columns (`TimeSeries`): the scalar fields of its messages, by dotted name, as numpy arrays
in log order, read from protobuf messages or from the rows the control tick logs.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from contract.errors import LogError

STAMP = "stamp_ns"  # a series column asked for by name: the message's own timestamp (the sample's time), int64 ns


class TimeSeries(Mapping[str, np.ndarray]):
    """Columns of one topic: ``t_ns`` (log time, int64 ns since epoch) plus every scalar field,
    nested fields flattened with dots (``pose.position.x``)."""

    def __init__(self, topic: str, columns: dict[str, np.ndarray]) -> None:
        self.topic = topic
        self._columns = columns

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self._columns[key]
        except KeyError:
            raise KeyError(f"{self.topic} has no column {key!r}; columns: {', '.join(self._columns)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._columns)

    def __len__(self) -> int:
        return len(self._columns)

    @property
    def t(self) -> np.ndarray:
        """Log time in seconds since the first sample."""
        t = self._columns["t_ns"]
        return (t - t[0]) * 1e-9 if len(t) else t.astype(float)

    def __repr__(self) -> str:
        n = len(self._columns["t_ns"])
        return f"TimeSeries({self.topic!r}, {n} rows, columns={list(self._columns)})"


def selected(topic: str, every: list[tuple[str, Any]], fields: Iterable[str] | None) -> list[tuple[str, Any]]:
    """The (name, field) pairs of `every` named in `fields` (all for None); a name not among them: LogError."""
    if fields is None:
        return every
    wanted = list(fields)
    unknown = sorted(set(wanted) - {name for name, _ in every})
    if unknown:
        raise LogError(f"{topic} has no field {', '.join(unknown)}")
    return [f for f in every if f[0] in wanted]


def is_rows(desc: Any) -> bool:
    """A message of parallel arrays: a timestamp, then only repeated scalar fields (DriveStates)."""
    rest = [fd for fd in desc.fields if fd.name != "timestamp"]
    return bool(rest) and all(fd.is_repeated and fd.type != FieldDescriptor.TYPE_MESSAGE for fd in rest)


def scalar_descriptors(desc: Any, prefix: str = "") -> list[tuple[str, FieldDescriptor]]:
    """(dotted name, field) of every scalar field, nested messages flattened; `desc` a protobuf Descriptor (the
    pure-Python or the upb one: the stubs type them apart)."""
    out: list[tuple[str, FieldDescriptor]] = []
    for fd in desc.fields:
        if fd.is_repeated or (prefix == "" and fd.name == "timestamp"):
            continue
        name = prefix + fd.name
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            if fd.message_type.full_name != "google.protobuf.Timestamp":
                out += scalar_descriptors(fd.message_type, name + ".")
        else:
            out.append((name, fd))
    return out


def get_path(msg: Message, path: tuple[str, ...]) -> object:
    for part in path:
        msg = getattr(msg, part)
    return msg


_FLOAT = {FieldDescriptor.TYPE_DOUBLE: np.float64, FieldDescriptor.TYPE_FLOAT: np.float32}
_INT = {
    FieldDescriptor.TYPE_INT32: np.int32, FieldDescriptor.TYPE_SINT32: np.int32,
    FieldDescriptor.TYPE_SFIXED32: np.int32, FieldDescriptor.TYPE_ENUM: np.int32,
    FieldDescriptor.TYPE_UINT32: np.uint32, FieldDescriptor.TYPE_FIXED32: np.uint32,
    FieldDescriptor.TYPE_INT64: np.int64, FieldDescriptor.TYPE_SINT64: np.int64,
    FieldDescriptor.TYPE_SFIXED64: np.int64, FieldDescriptor.TYPE_UINT64: np.uint64,
    FieldDescriptor.TYPE_FIXED64: np.uint64, FieldDescriptor.TYPE_BOOL: np.bool_,
}


def to_array(values: list, fd: FieldDescriptor) -> np.ndarray:
    dtype = _FLOAT.get(fd.type) or _INT.get(fd.type)
    if dtype is not None:
        return np.asarray(values, dtype=dtype)
    return np.asarray(values, dtype=object)  # strings and bytes
