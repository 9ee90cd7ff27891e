"""Typed read access to footprobe MCAP logs.

>>> log = Log.open("logs/session.mcap")
>>> wrench = log.series("/ft/wrench")          # dict-like: "t_ns", "fx", ..., "rdt_sequence"
>>> for frame in log.depth_frames():           # lazy: one decoded frame at a time
...     frame.depth_m, frame.K, frame.T_world_camera
>>> log.config()                               # the rig configuration the session ran with
"""

from __future__ import annotations

import bisect
import contextlib
import copy
import functools
import io
import json
import os
from collections.abc import Callable, Hashable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from google.protobuf.message import Message
from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Schema
from mcap.records import Message as McapMessage
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory

from contract.errors import LogError
from logformat.checksum import CRC_KEY, crc_matches
from logformat.columns import Program
from logformat.messages.probe_pb2 import ProbeEvent
from logformat.records import (
    DAMAGE,
    MESSAGE_DATA,
    RECORD_HEAD,
    RECORD_LIMIT,
    BadBytes,
    attachment_data,
    channel_time_spans,
    chunk_data,
    index_times,
    message_index,
    read_summary,
)
from logformat.series import STAMP, TimeSeries, get_path, is_rows, scalar_descriptors, selected, to_array
from logformat.topics import MESSAGE_TYPES
from logformat.wellknown import depth_from_message, transform_matrix

R = TypeVar("R")


def cached_per_file(maxsize: int) -> Callable[[Callable[..., R]], Callable[..., R]]:
    """Cache a function of a file's path (and hashable arguments) while the file is unchanged: keyed on the
    resolved path, its mtime and its size. Each call gets its own deep copy, so a caller may modify it. The
    demo, the replay and the campaign report ask for the same labels and DEMs several times."""
    def wrap(fn: Callable[..., R]) -> Callable[..., R]:
        @functools.lru_cache(maxsize=maxsize)
        def cached(key: tuple[str, int, int], *args: Hashable) -> R:
            return fn(key[0], *args)

        @functools.wraps(fn)
        def call(path: str | os.PathLike[str], *args: Hashable) -> R:
            p = Path(path)
            st = p.stat() if p.exists() else None
            key = (str(p.resolve()), st.st_mtime_ns, st.st_size) if st else (str(path), 0, 0)
            return copy.deepcopy(cached(key, *args))

        return call

    return wrap


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    schema: str
    count: int
    start_ns: int
    end_ns: int

    @property
    def rate_hz(self) -> float:
        span = (self.end_ns - self.start_ns) * 1e-9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass(frozen=True)
class DepthFrame:
    t_ns: int
    depth_m: np.ndarray  # (H, W) float32, NaN = no return
    K: np.ndarray  # (3, 3) intrinsics
    T_world_camera: np.ndarray  # (4, 4): camera (optical) frame -> world
    frame_id: str


class Log:
    """An indexed footprobe log. Use :meth:`open`; it fails clearly on truncated or foreign files."""

    # `series` through the compiled column decoder (logformat.columns); False: every topic through protobuf's
    # objects, the reference it is tested and benchmarked against
    column_decoder = True

    def __init__(self, path: Path, stream: io.BufferedReader, summary: Summary) -> None:
        self.path = path
        self._stream = stream
        # validate_crcs: a chunk whose bytes changed on disk is an error, never different values
        self._reader = SeekingReader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()],
                                     record_size_limit=RECORD_LIMIT)
        self.summary = summary
        self._decoders: dict[int, type[Message]] = {}
        self._span_cache: dict[int, tuple[int, int]] | None = None
        self._verified: set[int] = set()  # chunks whose CRC has been checked

    @property
    def _spans(self) -> dict[int, tuple[int, int]]:
        if self._span_cache is None:
            with self._damage_is_an_error():
                self._span_cache = channel_time_spans(self._stream, self.summary, self._verified)
        return self._span_cache

    @contextlib.contextmanager
    def _damage_is_an_error(self) -> Iterator[None]:
        """Whatever a damaged byte makes the parsers raise becomes the one LogError that names `recover`."""
        if self._stream.closed:  # not damage: the log was used after its `with` block (or close())
            raise LogError(f"{self.path} is closed: read it inside `with Log.open(...) as log:`")
        try:
            yield
        except LogError:
            raise
        except DAMAGE as exc:
            what = str(exc) if isinstance(exc, BadBytes) else f"{type(exc).__name__}: {exc}"
            raise LogError(f"{self.path} is damaged ({what}); try "
                           f"`footprobe recover {self.path} -o FIXED.mcap`") from exc

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Log:
        path = Path(path)
        try:
            stream = open(path, "rb")  # noqa: SIM115 - owned by the Log
        except OSError as exc:
            raise LogError(f"cannot open {path}: {exc.strerror}") from exc
        try:
            summary = read_summary(path, stream)
        except BaseException:
            stream.close()
            raise
        return cls(path, stream, summary)

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> Log:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- what is in it ---------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        stats = self.summary.statistics
        counts = stats.channel_message_counts if stats else {}
        spans = self._spans
        out = {}
        for cid, ch in sorted(self.summary.channels.items(), key=lambda kv: kv[1].topic):
            schema = self.summary.schemas.get(ch.schema_id)
            start, end = spans.get(cid, (0, 0))
            out[ch.topic] = TopicInfo(ch.topic, schema.name if schema else "", counts.get(cid, 0), start, end)
        return out

    @property
    def start_ns(self) -> int:
        return self.summary.statistics.message_start_time if self.summary.statistics else 0

    @property
    def end_ns(self) -> int:
        return self.summary.statistics.message_end_time if self.summary.statistics else 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def metadata(self) -> dict[str, dict[str, str]]:
        """Every metadata record by name, checked against its index entry and its CRC (footprobe's writers)."""
        with self._damage_is_an_error():
            records = list(zip(self.summary.metadata_indexes, self._reader.iter_metadata(), strict=True))
        signed = any(CRC_KEY in m.metadata for _, m in records)  # footprobe's writers sign every record
        out = {}
        for index, m in records:
            if m.name != index.name or not crc_matches(m.name, m.metadata) or (signed and CRC_KEY not in m.metadata):
                raise LogError(f"{self.path}: metadata record {index.name!r} is damaged; try "
                               f"`footprobe recover {self.path} -o FIXED.mcap`")
            out[m.name] = {k: v for k, v in m.metadata.items() if k != CRC_KEY}
        return out

    def verify(self) -> int:
        """Check every chunk against its index entry and its CRC (footprobe's readers check the chunks they read;
        this reads them all): the number of chunks. A LogError names the damage and `recover`."""
        with self._damage_is_an_error():
            for chunk in self.summary.chunk_indexes:
                chunk_data(self._stream, chunk, self._verified)
        return len(self.summary.chunk_indexes)

    def chunks_without_crc(self) -> int:
        """After `verify`: the chunks that carry no CRC (0, as rosbags' MCAP writer writes), whose bytes only their
        decompressed size checked. footprobe's writers set every CRC."""
        return sum(c.chunk_start_offset not in self._verified for c in self.summary.chunk_indexes)

    def attachment_names(self) -> list[str]:
        return [a.name for a in self.summary.attachment_indexes]

    def attachment(self, name: str) -> bytes:
        with self._damage_is_an_error():
            for index in self.summary.attachment_indexes:
                if index.name == name:
                    return attachment_data(self._stream, index.offset, index.length)
        raise LogError(f"{self.path} has no attachment {name!r}; it has: {self.attachment_names()}")

    def config(self) -> dict | None:
        """The rig configuration the log was recorded with (None for logs without one)."""
        if "rig_config.json" not in self.attachment_names():
            return None
        with self._damage_is_an_error():
            return json.loads(self.attachment("rig_config.json"))

    # -- messages --------------------------------------------------------------------------
    def messages(self, topics: str | Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log_time_ns, decoded message) in log-time order. The message's class is the topic's (a
        protobuf class built from the log's own schema where the topic is not footprobe's): Any to the checker."""
        wanted = [topics] if isinstance(topics, str) else (list(topics) if topics is not None else None)
        if wanted is not None:
            self._require_topics(wanted)
        with self._damage_is_an_error():
            if wanted is not None and len(wanted) == 1 and self.summary.chunk_indexes:
                cls = self._message_type(wanted[0])
                for t_ns, data in self._raw_messages(wanted[0]):
                    msg = cls()
                    msg.ParseFromString(data)
                    yield wanted[0], t_ns, msg
                return
            for schema, channel, record in self._reader.iter_messages(topics=wanted, log_time_order=True):
                yield channel.topic, record.log_time, self._decode(schema, channel, record)

    def raw_messages(self, topic: str) -> Iterator[tuple[int, bytes]]:
        """One topic's (log time, payload) in log-time order, not decoded (a ROS bag's CDR, say): its chunks
        checked as every read is."""
        self._require_topics([topic])
        if sum(ch.topic == topic for ch in self.summary.channels.values()) != 1:
            raise LogError(f"{self.path} has {topic} on more than one channel")
        with self._damage_is_an_error():
            yield from self._raw_messages(topic)

    def _raw_messages(self, topic: str) -> Iterator[tuple[int, bytes]]:
        """One channel's (log_time, payload) in log-time order (ties in file order), using the message indexes to
        skip other channels' records.

        mcap's Python reader parses every record of every chunk it opens, so reading one 1 kHz stream
        of a log with ten such streams costs as much as reading all of them; this reads only ours. Chunk by
        chunk, in the order of the channel's first time in each; chunks whose times for the channel overlap
        (legal MCAP: a writer that batches one topic while writing others) are merged as one.
        """
        (cid,) = [c for c, ch in self.summary.channels.items() if ch.topic == topic]
        for group in self._chunk_groups(cid):
            yield from self._chunk_group_messages(group, cid)

    def _chunk_groups(self, cid: int) -> list[list[ChunkIndex]]:
        """The chunks holding channel `cid`, in the order of the channel's first time in each; chunks whose times
        for it overlap in one group."""
        chunks = []
        for chunk in self.summary.chunk_indexes:
            if cid in chunk.message_index_offsets:
                times = index_times(self._stream, chunk, cid)
                if len(times):
                    chunks.append((int(times.min()), int(times.max()), chunk.chunk_start_offset, chunk))
        chunks.sort(key=lambda c: (c[0], c[2]))
        groups: list[list[ChunkIndex]] = []
        group_end = 0
        for first, last, _, chunk in chunks:
            if groups and first < group_end:  # overlaps the group: merged with it
                groups[-1].append(chunk)
            else:
                groups.append([chunk])
            group_end = max(group_end, last) if len(groups[-1]) > 1 else last
        return groups

    def _chunk_group_messages(self, group: list[ChunkIndex], cid: int) -> Iterator[tuple[int, bytes]]:
        """The channel's messages of these chunks, sorted by (log time, chunk's place in the file, offset)."""
        data, times, starts, ends = self._chunk_group_arrays(group, cid)
        for t_ns, a, b in zip(times.tolist(), starts.tolist(), ends.tolist(), strict=True):
            yield t_ns, data[a:b]

    def _chunk_group_arrays(self, group: list[ChunkIndex], cid: int) -> tuple[bytes, np.ndarray, np.ndarray,
                                                                              np.ndarray]:
        """The records of these chunks (one after another in file order) and the channel's messages in them:
        log times, payload starts and ends, sorted by (log time, place in the file)."""
        datas, times, starts, ends = [], [], [], []
        base = 0
        for chunk in sorted(group, key=lambda c: c.chunk_start_offset):
            data = chunk_data(self._stream, chunk, self._verified)
            index, sizes = message_index(self._stream, chunk, cid, data)
            offsets = index[:, 1].astype(np.int64) + base
            datas.append(data)
            times.append(index[:, 0].astype(np.int64))
            starts.append(offsets + MESSAGE_DATA)
            ends.append(offsets + RECORD_HEAD + sizes.astype(np.int64))
            base += len(data)
        t, a, b = np.concatenate(times), np.concatenate(starts), np.concatenate(ends)
        order = np.lexsort((a, t))
        return datas[0] if len(datas) == 1 else b"".join(datas), t[order], a[order], b[order]

    def _decoded(self, topic: str, cls: type[Message], names: list[str], rows: bool,
                 stamped: bool) -> TimeSeries | None:
        """`series` by the compiled decoder (`logformat.columns`); None where it does not take the topic or its
        bytes (protobuf's parser then reads them, and says what is wrong)."""
        if not self.column_decoder:
            return None
        program = Program.build(cls.DESCRIPTOR, names, rows, stamped)
        cids = [c for c, ch in self.summary.channels.items() if ch.topic == topic]
        if program is None or not self.summary.chunk_indexes or len(cids) != 1:
            return None
        times: list[np.ndarray] = []

        def chunks() -> Iterator[tuple[bytes, np.ndarray, np.ndarray]]:  # one in memory at a time
            with self._damage_is_an_error():
                for group in self._chunk_groups(cids[0]):
                    data, t, a, b = self._chunk_group_arrays(group, cids[0])
                    times.append(t)
                    yield data, a, b

        decoded = program.decode(chunks(), rows)
        if decoded is None:
            return None
        values, stamps, counts = decoded
        t_ns = np.concatenate(times) if times else np.zeros(0, np.int64)
        columns = {"t_ns": np.repeat(t_ns, counts) if rows else t_ns}
        if stamped:
            assert stamps is not None
            columns[STAMP] = stamps
        return TimeSeries(topic, columns | values)

    def series(self, topic: str, fields: Iterable[str] | None = None) -> TimeSeries:
        """All messages of one topic as numpy columns (all scalar fields, or only `fields`: much quicker on
        million-message topics, where reading each field is the cost)."""
        cls = self._message_type(topic)
        fields = None if fields is None else list(fields)
        stamped = fields is not None and STAMP in fields
        if stamped:
            fields = [f for f in fields or () if f != STAMP]
            if "timestamp" not in cls.DESCRIPTOR.fields_by_name:
                raise LogError(f"{topic} has no field timestamp")
        if is_rows(cls.DESCRIPTOR):
            return self._row_series(topic, cls, fields, stamped)
        every = selected(topic, scalar_descriptors(cls.DESCRIPTOR), fields)
        decoded = self._decoded(topic, cls, [name for name, _ in every], False, stamped)
        if decoded is not None:
            return decoded
        paths = [tuple(name.split(".")) for name, _ in every]
        flat = all(len(p) == 1 for p in paths)
        values: list[list] = [[] for _ in every]
        times: list[int] = []
        stamps: list[int] = []
        for _, t_ns, msg in self.messages(topic):
            times.append(t_ns)
            if stamped:
                ts = msg.timestamp
                stamps.append(ts.seconds * 1_000_000_000 + ts.nanos)
            if flat:
                for column, (name,) in zip(values, paths, strict=True):
                    column.append(getattr(msg, name))
                continue
            for column, path in zip(values, paths, strict=True):
                column.append(get_path(msg, path))
        columns = {"t_ns": np.asarray(times, dtype=np.int64)}
        if stamped:
            columns[STAMP] = np.asarray(stamps, dtype=np.int64)
        for (name, fd), column in zip(every, values, strict=True):
            columns[name] = to_array(column, fd)
        return TimeSeries(topic, columns)

    def _row_series(self, topic: str, cls: type[Message], fields: Iterable[str] | None,
                    stamped: bool = False) -> TimeSeries:
        """`series` of a message of parallel arrays (DriveStates: one entry per joint): a row per entry, each
        at its message's log time, as the one-message-per-joint layout of older logs reads."""
        arrays: list[tuple[str, Any]] = [(fd.name, fd) for fd in cls.DESCRIPTOR.fields if fd.is_repeated]
        every = selected(topic, arrays, fields)
        decoded = self._decoded(topic, cls, [name for name, _ in every], True, stamped)
        if decoded is not None:
            return decoded
        first, *others = [name for name, _ in arrays]
        values: list[list] = [[] for _ in every]
        times: list[int] = []
        stamps: list[int] = []
        for _, t_ns, msg in self.messages(topic):
            n = len(getattr(msg, first))
            if any(len(getattr(msg, name)) != n for name in others):
                raise LogError(f"{self.path}: a {topic} message at {t_ns} has arrays of different lengths")
            times += [t_ns] * n
            if stamped:
                stamps += [msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos] * n
            for column, (name, _) in zip(values, every, strict=True):
                column += getattr(msg, name)
        columns = {"t_ns": np.asarray(times, dtype=np.int64)}
        if stamped:
            columns[STAMP] = np.asarray(stamps, dtype=np.int64)
        for (name, fd), column in zip(every, values, strict=True):
            columns[name] = to_array(column, fd)
        return TimeSeries(topic, columns)

    def events(self, topic: str = "/probe/events") -> list[ProbeEvent]:
        if topic not in self.topics:
            return []
        return [m for _, _, m in self.messages(topic)]

    def depth_frames(self, image_topic: str = "/depth/image", calibration_topic: str = "/depth/calibration",
                     tf_topic: str = "/tf", world_frame: str = "world") -> Iterator[DepthFrame]:
        """Depth frames, each with the intrinsics and camera pose valid at its time (latest at or before)."""
        self._require_topics([image_topic, calibration_topic, tf_topic])
        calib_t, calibs = _timeline((t, m) for _, t, m in self.messages(calibration_topic))
        pose_t, poses = [], []
        for _, t, msg in self.messages(tf_topic):
            for tf in msg.transforms:
                if tf.parent_frame_id == world_frame:
                    pose_t.append(t)
                    poses.append((tf.child_frame_id, transform_matrix(tf)))
        for _, t, img in self.messages(image_topic):
            K = _latest(calib_t, calibs, t, f"{image_topic} at {t} has no calibration before it")
            T = _latest_for_frame(pose_t, poses, t, img.frame_id)
            yield DepthFrame(t, depth_from_message(img), np.asarray(K.K).reshape(3, 3), T, img.frame_id)

    def _require_topics(self, wanted: Iterable[str]) -> None:
        missing = [t for t in wanted if t not in self.topics]
        if missing:
            raise LogError(f"{self.path} has no topic {', '.join(missing)}; topics: {', '.join(self.topics)}")

    def _message_type(self, topic: str) -> type[Message]:
        self._require_topics([topic])
        schema = self.topics[topic].schema
        try:
            return MESSAGE_TYPES[schema]
        except KeyError:
            raise LogError(f"{topic}: schema {schema!r} is not a footprobe message") from None

    def _decode(self, schema: Schema | None, channel: Channel, msg: McapMessage) -> Message:
        cls = self._decoders.get(channel.id)
        if cls is None:
            if schema is None or schema.name not in MESSAGE_TYPES:
                name = schema.name if schema else "<none>"
                raise LogError(f"{channel.topic}: unknown schema {name!r}")
            cls = self._decoders[channel.id] = MESSAGE_TYPES[schema.name]
        out = cls()
        out.ParseFromString(msg.data)
        return out


def _timeline(items: Iterable[tuple[int, object]]) -> tuple[list[int], list]:
    pairs = list(items)
    return [t for t, _ in pairs], [m for _, m in pairs]


def _latest(times: list[int], values: list, t: int, error: str) -> Any:
    i = bisect.bisect_right(times, t) - 1
    if i < 0:
        raise LogError(error)
    return values[i]


def _latest_for_frame(times: list[int], poses: list[tuple[str, np.ndarray]], t: int, frame: str) -> np.ndarray:
    i = bisect.bisect_right(times, t) - 1
    while i >= 0:
        if poses[i][0] == frame:
            return poses[i][1]
        i -= 1
    raise LogError(f"no world -> {frame!r} transform at or before {t}")
