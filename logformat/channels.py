"""A log's channels (`Channels`): one per topic, its message type held to one, and how a protobuf message or a batch
of rows (`logformat.rows`) becomes its records in Foxglove's MCAP writer. The recorder decides when; this, how."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable

import foxglove
import numpy as np
from google.protobuf.message import Message

from logformat.header import protobuf_channel
from logformat.rows import Rows
from logformat.topics import BY_NAME

Tap = Callable[[str, Message, int], None]  # (topic, message, log time): a live view


class _Channel:
    __slots__ = ("count", "has_timestamp", "log")

    def __init__(self, channel: foxglove.Channel, has_timestamp: bool) -> None:
        self.log = channel.base.log  # (data, log_time, sink_id): the Rust call itself, without a Python wrapper
        self.has_timestamp = has_timestamp
        self.count = 0


class Channels:
    """The channels of one log, made as their topics are first written, in the log's foxglove context."""

    def __init__(self) -> None:
        self.types: dict[str, type[Message]] = {t.name: t.message for t in BY_NAME.values()}
        self.taps: list[Tap] = []
        self._by_topic: dict[str, _Channel] = {}
        self._context: foxglove.Context | None = None

    def open(self, context: foxglove.Context) -> None:
        self._context = context

    def close(self) -> None:
        self._by_topic.clear()
        self._context = None

    def check_type(self, topic: str, message: Message) -> None:
        if not isinstance(message, Message):
            raise TypeError(f"{topic}: expected a protobuf message, got {type(message).__name__}")
        known = self.types.setdefault(topic, type(message))
        if known is not type(message):
            raise TypeError(f"topic {topic!r} carries {known.DESCRIPTOR.full_name}, "
                            f"not {message.DESCRIPTOR.full_name}")

    def written(self) -> Counter[str]:
        return Counter({topic: ch.count for topic, ch in list(self._by_topic.items())})

    def write_message(self, topic: str, message: Message, t_ns: int | None) -> None:
        ch = self._by_topic.get(topic) or self._register(topic, type(message))
        if ch.has_timestamp:
            if not message.HasField("timestamp"):
                if t_ns is None:
                    t_ns = time.time_ns()
                ts = message.timestamp  # type: ignore[attr-defined]  # HasField above: the message has one
                ts.seconds, ts.nanos = divmod(t_ns, 1_000_000_000)  # FromNanoseconds is Python, 3x slower
            elif t_ns is None:
                t_ns = message.timestamp.ToNanoseconds()  # type: ignore[attr-defined]  # as above
        if t_ns is None:
            t_ns = time.time_ns()  # e.g. foxglove.FrameTransforms: its items carry their own timestamps
        ch.count += 1
        ch.log(message.SerializeToString(), t_ns, None)
        for tap in self.taps:
            tap(topic, message, t_ns)

    def write_rows(self, rows: Rows, stamps: np.ndarray, logs: np.ndarray, floats: np.ndarray,
                   ints: np.ndarray) -> None:
        """A batch of `rows`' messages; ValueError (nothing written) for a value its field cannot carry."""
        layout = rows.layout
        data, offsets = layout.encode(stamps, floats, ints)
        ch = self._by_topic.get(rows.topic) or self._register(rows.topic, layout.cls)
        log_message = ch.log
        times = logs.tolist()
        for t_ns, a, b in zip(times, offsets, offsets[1:], strict=False):
            log_message(data[a:b], t_ns, None)
        ch.count += len(times)
        if self.taps:  # a live view: it takes messages
            for t_ns, a, b in zip(times, offsets, offsets[1:], strict=False):
                message = layout.cls.FromString(data[a:b])
                for tap in self.taps:
                    tap(rows.topic, message, t_ns)

    def _register(self, topic: str, cls: type[Message]) -> _Channel:
        if self._context is None:
            raise RuntimeError(f"{topic}: the log's channels are not open")
        channel = protobuf_channel(topic, cls, self._context)
        ch = self._by_topic[topic] = _Channel(channel, "timestamp" in cls.DESCRIPTOR.fields_by_name)
        return ch
