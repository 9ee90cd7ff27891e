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
import struct
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import zstandard
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import DecodeError, Message
from isal.isal_zlib import crc32
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Schema
from mcap.records import Message as McapMessage
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC
from mcap_protobuf.decoder import DecoderFactory

from contract.errors import LogError, TruncatedLogError
from contract.logformat.checksum import CRC_KEY, crc_matches
from contract.logformat.messages.probe_pb2 import ProbeEvent
from contract.logformat.topics import MESSAGE_TYPES
from contract.logformat.wellknown import depth_from_message, transform_matrix

MAGIC = MCAP0_MAGIC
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


class Log:
    """An indexed footprobe log. Use :meth:`open`; it fails clearly on truncated or foreign files."""

    def __init__(self, path: Path, stream: io.BufferedReader, summary: Summary) -> None:
        self.path = path
        self._stream = stream
        # validate_crcs: a chunk whose bytes changed on disk is an error, never different values
        self._reader = SeekingReader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()],
                                     record_size_limit=_RECORD_LIMIT)
        self.summary = summary
        self._decoders: dict[int, type[Message]] = {}
        self._span_cache: dict[int, tuple[int, int]] | None = None
        self._verified: set[int] = set()  # chunks whose CRC has been checked

    @property
    def _spans(self) -> dict[int, tuple[int, int]]:
        if self._span_cache is None:
            with self._damage_is_an_error():
                self._span_cache = _channel_time_spans(self._stream, self.summary, self._verified)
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
        except _DAMAGE as exc:
            what = str(exc) if isinstance(exc, _BadBytes) else f"{type(exc).__name__}: {exc}"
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
            summary = _read_summary(path, stream)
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
                _chunk_data(self._stream, chunk, self._verified)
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
                    return _attachment_data(self._stream, index.offset, index.length)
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
        chunks = []
        for chunk in self.summary.chunk_indexes:
            if cid in chunk.message_index_offsets:
                times = _index_times(self._stream, chunk, cid)
                if len(times):
                    chunks.append((int(times.min()), int(times.max()), chunk.chunk_start_offset, chunk))
        chunks.sort(key=lambda c: (c[0], c[2]))
        group: list[ChunkIndex] = []
        group_end = 0
        for first, last, _, chunk in chunks:
            if group and first < group_end:  # overlaps the group: merged with it
                group.append(chunk)
            else:
                yield from self._chunk_group_messages(group, cid)
                group = [chunk]
            group_end = max(group_end, last) if len(group) > 1 else last
        yield from self._chunk_group_messages(group, cid)

    def _chunk_group_messages(self, group: list[ChunkIndex], cid: int) -> Iterator[tuple[int, bytes]]:
        """The channel's messages of these chunks, sorted by (log time, chunk's place in the file, offset)."""
        entries: list[tuple[int, int, int, bytes, int, int]] = []
        for chunk in group:
            data = _chunk_data(self._stream, chunk, self._verified)
            index, sizes = _message_index(self._stream, chunk, cid, data)
            if len(group) == 1:
                order = np.lexsort((index[:, 1], index[:, 0]))
                for (t_ns, offset), size in zip(index[order].tolist(), sizes[order].tolist(), strict=True):
                    yield t_ns, data[offset + _MESSAGE_DATA: offset + _RECORD_HEAD + size]
                return
            entries += [(t_ns, chunk.chunk_start_offset, offset, data, offset + _MESSAGE_DATA,
                         offset + _RECORD_HEAD + size)
                        for (t_ns, offset), size in zip(index.tolist(), sizes.tolist(), strict=True)]
        entries.sort(key=lambda e: (e[0], e[1], e[2]))
        for t_ns, _, _, data, a, b in entries:
            yield t_ns, data[a:b]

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
        if _is_rows(cls.DESCRIPTOR):
            return self._row_series(topic, cls, fields, stamped)
        every = _selected(topic, _scalar_descriptors(cls.DESCRIPTOR), fields)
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
                column.append(_get_path(msg, path))
        columns = {"t_ns": np.asarray(times, dtype=np.int64)}
        if stamped:
            columns[STAMP] = np.asarray(stamps, dtype=np.int64)
        for (name, fd), column in zip(every, values, strict=True):
            columns[name] = _to_array(column, fd)
        return TimeSeries(topic, columns)

    def _row_series(self, topic: str, cls: type[Message], fields: Iterable[str] | None,
                    stamped: bool = False) -> TimeSeries:
        """`series` of a message of parallel arrays (DriveStates: one entry per joint): a row per entry, each
        at its message's log time, as the one-message-per-joint layout of older logs reads."""
        arrays: list[tuple[str, Any]] = [(fd.name, fd) for fd in cls.DESCRIPTOR.fields if fd.is_repeated]
        every = _selected(topic, arrays, fields)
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
            columns[name] = _to_array(column, fd)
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


def _read_summary(path: Path, stream: io.BufferedReader) -> Summary:
    size = os.fstat(stream.fileno()).st_size
    head = stream.read(8)
    if head != MAGIC:
        raise LogError(f"{path} is not an MCAP file (it starts with {head[:8]!r})")
    stream.seek(max(0, size - 8))
    if size < 16 or stream.read(8) != MAGIC:
        raise TruncatedLogError(
            f"{path} is truncated: it has no MCAP footer (the recorder did not close it, e.g. the process "
            f"was killed). Run `footprobe recover {path} -o FIXED.mcap` to save what is readable."
        )
    stream.seek(0)
    try:
        _check_summary_crc(path, stream, size)
        stream.seek(0)
        summary = SeekingReader(stream, record_size_limit=_RECORD_LIMIT).get_summary()
    except LogError:
        raise
    except _DAMAGE as exc:
        raise TruncatedLogError(
            f"{path} has a damaged index ({exc}). Run `footprobe recover {path} -o FIXED.mcap`."
        ) from exc
    if summary is None:
        raise TruncatedLogError(f"{path} has no summary section; run `footprobe recover {path} -o FIXED.mcap`.")
    return summary


# The byte layout the fast paths read, named after the MCAP specification (https://mcap.dev/spec). Every record
# is opcode (u8), record length (u64), then its fields; integers little-endian.
_U64 = struct.Struct("<Q")
_RECORD_HEAD = 1 + 8  # opcode, record length
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start, end, uncompressed size, crc
_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary start, summary offset start, summary crc
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, entries' byte length
# a Message record: head, channel id (u16) at 9, sequence (u32) at 11, log time (u64) at 15, publish time (u64)
# at 23, then the payload from 31 to the record's end
_MESSAGE_CHANNEL, _MESSAGE_LOG_TIME, _MESSAGE_DATA = 9, 15, 31
_RECORD_LIMIT = 1 << 31  # a damaged length field must not become a 4 GiB read
class _BadBytes(Exception):
    """A record that is not what its index says; the caller names the file and `recover`."""


# what mcap's reader, the decompressors, protobuf and numpy raise on bytes that are not what they should be
_DAMAGE = (_BadBytes, McapError, DecodeError, ValueError, EOFError, KeyError, IndexError, struct.error,
           zstandard.ZstdError, RuntimeError, OverflowError, MemoryError, TypeError)


def _check_summary_crc(path: Path, stream: io.BufferedReader, size: int) -> None:
    """The footer's CRC of the summary section (the index, the statistics), when the writer set one."""
    if size < 8 + _FOOTER.size + 8:
        raise LogError(f"{path} is too short to be an indexed log; run `footprobe recover {path} -o FIXED.mcap`")
    footer_at = size - 8 - _FOOTER.size
    stream.seek(footer_at)
    opcode, length, start, _, crc = _FOOTER.unpack(stream.read(_FOOTER.size))
    if opcode != Opcode.FOOTER or length != _FOOTER.size - _RECORD_HEAD or start > footer_at:
        raise LogError(f"{path} has a damaged footer; run `footprobe recover {path} -o FIXED.mcap`")
    if start == 0 or crc == 0:
        return
    stream.seek(start)
    covered = stream.read(footer_at + _FOOTER.size - 4 - start)
    if crc32(covered) != crc:
        raise LogError(f"{path} has a damaged index (summary CRC mismatch); run "
                       f"`footprobe recover {path} -o FIXED.mcap`")


def _attachment_data(stream: io.BufferedReader, offset: int, length: int) -> bytes:
    """An attachment's bytes, after its CRC (mcap's reader does not check it)."""
    if length > _RECORD_LIMIT:
        raise _BadBytes(f"the attachment at byte {offset} claims {length} bytes")
    stream.seek(offset)
    record = stream.read(length)
    (crc,) = struct.unpack_from("<I", record, len(record) - 4)
    if record[0] != Opcode.ATTACHMENT or (crc and crc32(record[_RECORD_HEAD:-4]) != crc):
        raise _BadBytes(f"the attachment at byte {offset} fails its CRC")
    at = _RECORD_HEAD + 16  # log time, create time
    for _ in range(2):  # name, media type
        (n,) = struct.unpack_from("<I", record, at)
        at += 4 + n
    (size,) = _U64.unpack_from(record, at)
    if at + 8 + size + 4 != len(record):
        raise _BadBytes(f"the attachment at byte {offset} does not match its index entry")
    return record[at + 8: at + 8 + size]


def _chunk_data(stream: io.BufferedReader, chunk: ChunkIndex, verified: set[int]) -> bytes:
    """The uncompressed records of one chunk, checked against its index entry and its CRC. Offsets in `verified`
    passed the CRC before: the same compressed bytes decompress to the same records, so it is not repeated
    (reading several topics of one log decompresses a chunk once per topic)."""
    stream.seek(chunk.chunk_start_offset)
    opcode, _, start, end, size, crc = _CHUNK_HEAD.unpack(stream.read(_CHUNK_HEAD.size))
    (n,) = struct.unpack("<I", stream.read(4))
    compression = stream.read(n).decode()
    (blob_size,) = _U64.unpack(stream.read(8))
    if (opcode, start, end, size, compression, blob_size) != (
            Opcode.CHUNK, chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size, chunk.compression,
            chunk.compressed_size):
        raise _BadBytes(f"the chunk at byte {chunk.chunk_start_offset} does not match its index entry")
    blob = stream.read(blob_size)
    if chunk.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(blob, max_output_size=size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(blob)
    elif chunk.compression == "":
        data = blob
    else:
        raise _BadBytes(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != size:
        raise _BadBytes(f"the chunk at byte {chunk.chunk_start_offset} does not have the size its index gives")
    if crc and chunk.chunk_start_offset not in verified:
        if crc32(data) != crc:
            raise _BadBytes(f"the chunk at byte {chunk.chunk_start_offset} fails its CRC")
        verified.add(chunk.chunk_start_offset)
    return data


def _index_times(stream: io.BufferedReader, chunk: ChunkIndex, cid: int) -> np.ndarray:
    """One channel's log times in a chunk, from its message index record alone (`_message_index` checks them
    against the chunk when it is read)."""
    stream.seek(chunk.message_index_offsets[cid])
    opcode, length, channel, n = _MESSAGE_INDEX_HEAD.unpack(stream.read(_MESSAGE_INDEX_HEAD.size))
    if opcode != Opcode.MESSAGE_INDEX or channel != cid or n % 16 or length != 2 + 4 + n:
        raise _BadBytes(f"the message index of channel {cid} at byte {chunk.message_index_offsets[cid]} is damaged")
    return np.frombuffer(stream.read(n), dtype="<u8").reshape(-1, 2)[:, 0]


def _message_index(stream: io.BufferedReader, chunk: ChunkIndex, cid: int, data: bytes) -> tuple[np.ndarray,
                                                                                              np.ndarray]:
    """One channel's (log_time, offset) entries in a chunk, and each message's record size, after checking that
    every entry points at a message record of that channel with that log time (the index has no CRC)."""
    stream.seek(chunk.message_index_offsets[cid])
    opcode, length, channel, n = _MESSAGE_INDEX_HEAD.unpack(stream.read(_MESSAGE_INDEX_HEAD.size))
    if opcode != Opcode.MESSAGE_INDEX or channel != cid or n % 16 or length != 2 + 4 + n:
        raise _BadBytes(f"the message index of channel {cid} at byte {chunk.message_index_offsets[cid]} is damaged")
    index = np.frombuffer(stream.read(n), dtype="<u8").reshape(-1, 2)
    raw = np.frombuffer(data, dtype=np.uint8)
    offsets = index[:, 1]
    if len(index) and (offsets.max() + _MESSAGE_DATA > len(raw)):
        raise _BadBytes(f"the message index of channel {cid} points outside its chunk")
    at = offsets.astype(np.int64)[:, None]
    field = lambda start, width: raw[at + np.arange(start, start + width)].copy().view(f"<u{width}")[:, 0]  # noqa: E731
    sizes = field(1, 8)
    ok = (raw[at[:, 0]] == Opcode.MESSAGE) & (field(_MESSAGE_CHANNEL, 2) == cid) & \
        (field(_MESSAGE_LOG_TIME, 8) == index[:, 0]) & (sizes >= _MESSAGE_DATA - _RECORD_HEAD) & \
        (offsets + _RECORD_HEAD + sizes <= len(raw))
    if not ok.all():
        raise _BadBytes(f"the message index of channel {cid} does not match its chunk's records")
    return index, sizes


def _channel_time_spans(stream: io.BufferedReader, summary: Summary, verified: set[int]) -> dict[int, tuple[int, int]]:
    """Per-channel first/last log time from the message index records, each checked against its chunk.

    Only the chunks that can hold a channel's extremes are read: a chunk's time range (from the summary, which
    has a CRC) bounds every entry in it, so once a chunk starts after the earliest time found, none later can
    beat it. On the demo's 131 MB log that is a few chunks per channel instead of all of them."""
    cache: dict[int, bytes] = {}

    def entries(chunk: ChunkIndex, cid: int) -> np.ndarray:
        if chunk.chunk_start_offset not in cache:
            cache[chunk.chunk_start_offset] = _chunk_data(stream, chunk, verified)
        index, _ = _message_index(stream, chunk, cid, cache[chunk.chunk_start_offset])
        return index[:, 0]

    spans: dict[int, tuple[int, int]] = {}
    for cid in summary.channels:
        holding = [c for c in summary.chunk_indexes if cid in c.message_index_offsets]
        lo = hi = None
        for chunk in sorted(holding, key=lambda c: c.message_start_time):
            if lo is not None and chunk.message_start_time > lo:
                break
            t = entries(chunk, cid)
            lo = int(t.min()) if len(t) and (lo is None or t.min() < lo) else lo
        for chunk in sorted(holding, key=lambda c: c.message_end_time, reverse=True):
            if hi is not None and chunk.message_end_time < hi:
                break
            t = entries(chunk, cid)
            hi = int(t.max()) if len(t) and (hi is None or t.max() > hi) else hi
        if lo is not None and hi is not None:
            spans[cid] = (lo, hi)
    return spans


def _selected(topic: str, every: list[tuple[str, Any]], fields: Iterable[str] | None) -> list[tuple[str, Any]]:
    """The (name, field) pairs of `every` named in `fields` (all for None); a name not among them: LogError."""
    if fields is None:
        return every
    wanted = list(fields)
    unknown = sorted(set(wanted) - {name for name, _ in every})
    if unknown:
        raise LogError(f"{topic} has no field {', '.join(unknown)}")
    return [f for f in every if f[0] in wanted]


def _is_rows(desc: Any) -> bool:
    """A message of parallel arrays: a timestamp, then only repeated scalar fields (DriveStates)."""
    rest = [fd for fd in desc.fields if fd.name != "timestamp"]
    return bool(rest) and all(fd.is_repeated and fd.type != FieldDescriptor.TYPE_MESSAGE for fd in rest)


def _scalar_descriptors(desc: Any, prefix: str = "") -> list[tuple[str, FieldDescriptor]]:
    """(dotted name, field) of every scalar field, nested messages flattened; `desc` a protobuf Descriptor (the
    pure-Python or the upb one: the stubs type them apart)."""
    out: list[tuple[str, FieldDescriptor]] = []
    for fd in desc.fields:
        if fd.is_repeated or (prefix == "" and fd.name == "timestamp"):
            continue
        name = prefix + fd.name
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            if fd.message_type.full_name != "google.protobuf.Timestamp":
                out += _scalar_descriptors(fd.message_type, name + ".")
        else:
            out.append((name, fd))
    return out


def _get_path(msg: Message, path: tuple[str, ...]) -> object:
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


def _to_array(values: list, fd: FieldDescriptor) -> np.ndarray:
    dtype = _FLOAT.get(fd.type) or _INT.get(fd.type)
    if dtype is not None:
        return np.asarray(values, dtype=dtype)
    return np.asarray(values, dtype=object)  # strings and bytes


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
