"""The MCAP records a log is read from, each checked before it is used: the summary and its CRC, chunks (CRC and
decompression), message indexes and attachments, read by byte offset where `mcap`'s reader would decode more than
asked. A record that is not what its index says is damage (`DAMAGE`): the reader names the file and `recover`.
"""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path

import numpy as np
import zstandard
from google.protobuf.message import DecodeError
from isal.isal_zlib import crc32
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import ChunkIndex
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC

from contract.errors import LogError, TruncatedLogError

MAGIC = MCAP0_MAGIC


def read_summary(path: Path, stream: io.BufferedReader) -> Summary:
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
        summary = SeekingReader(stream, record_size_limit=RECORD_LIMIT).get_summary()
    except LogError:
        raise
    except DAMAGE as exc:
        raise TruncatedLogError(
            f"{path} has a damaged index ({exc}). Run `footprobe recover {path} -o FIXED.mcap`."
        ) from exc
    if summary is None:
        raise TruncatedLogError(f"{path} has no summary section; run `footprobe recover {path} -o FIXED.mcap`.")
    return summary


# The byte layout the fast paths read, named after the MCAP specification (https://mcap.dev/spec). Every record
# is opcode (u8), record length (u64), then its fields; integers little-endian.
_U64 = struct.Struct("<Q")
RECORD_HEAD = 1 + 8  # opcode, record length
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start, end, uncompressed size, crc
_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary start, summary offset start, summary crc
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, entries' byte length
# a Message record: head, channel id (u16) at 9, sequence (u32) at 11, log time (u64) at 15, publish time (u64)
# at 23, then the payload from 31 to the record's end
_MESSAGE_CHANNEL, _MESSAGE_LOG_TIME, MESSAGE_DATA = 9, 15, 31
RECORD_LIMIT = 1 << 31  # a damaged length field must not become a 4 GiB read
class BadBytes(Exception):
    """A record that is not what its index says; the caller names the file and `recover`."""


# what mcap's reader, the decompressors, protobuf and numpy raise on bytes that are not what they should be
DAMAGE = (BadBytes, McapError, DecodeError, ValueError, EOFError, KeyError, IndexError, struct.error,
           zstandard.ZstdError, RuntimeError, OverflowError, MemoryError, TypeError)


def _check_summary_crc(path: Path, stream: io.BufferedReader, size: int) -> None:
    """The footer's CRC of the summary section (the index, the statistics), when the writer set one."""
    if size < 8 + _FOOTER.size + 8:
        raise LogError(f"{path} is too short to be an indexed log; run `footprobe recover {path} -o FIXED.mcap`")
    footer_at = size - 8 - _FOOTER.size
    stream.seek(footer_at)
    opcode, length, start, _, crc = _FOOTER.unpack(stream.read(_FOOTER.size))
    if opcode != Opcode.FOOTER or length != _FOOTER.size - RECORD_HEAD or start > footer_at:
        raise LogError(f"{path} has a damaged footer; run `footprobe recover {path} -o FIXED.mcap`")
    if start == 0 or crc == 0:
        return
    stream.seek(start)
    covered = stream.read(footer_at + _FOOTER.size - 4 - start)
    if crc32(covered) != crc:
        raise LogError(f"{path} has a damaged index (summary CRC mismatch); run "
                       f"`footprobe recover {path} -o FIXED.mcap`")


def attachment_data(stream: io.BufferedReader, offset: int, length: int) -> bytes:
    """An attachment's bytes, after its CRC (mcap's reader does not check it)."""
    if length > RECORD_LIMIT:
        raise BadBytes(f"the attachment at byte {offset} claims {length} bytes")
    stream.seek(offset)
    record = stream.read(length)
    (crc,) = struct.unpack_from("<I", record, len(record) - 4)
    if record[0] != Opcode.ATTACHMENT or (crc and crc32(record[RECORD_HEAD:-4]) != crc):
        raise BadBytes(f"the attachment at byte {offset} fails its CRC")
    at = RECORD_HEAD + 16  # log time, create time
    for _ in range(2):  # name, media type
        (n,) = struct.unpack_from("<I", record, at)
        at += 4 + n
    (size,) = _U64.unpack_from(record, at)
    if at + 8 + size + 4 != len(record):
        raise BadBytes(f"the attachment at byte {offset} does not match its index entry")
    return record[at + 8: at + 8 + size]


def chunk_data(stream: io.BufferedReader, chunk: ChunkIndex, verified: set[int]) -> bytes:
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
        raise BadBytes(f"the chunk at byte {chunk.chunk_start_offset} does not match its index entry")
    blob = stream.read(blob_size)
    if chunk.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(blob, max_output_size=size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(blob)
    elif chunk.compression == "":
        data = blob
    else:
        raise BadBytes(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != size:
        raise BadBytes(f"the chunk at byte {chunk.chunk_start_offset} does not have the size its index gives")
    if crc and chunk.chunk_start_offset not in verified:
        if crc32(data) != crc:
            raise BadBytes(f"the chunk at byte {chunk.chunk_start_offset} fails its CRC")
        verified.add(chunk.chunk_start_offset)
    return data


def index_times(stream: io.BufferedReader, chunk: ChunkIndex, cid: int) -> np.ndarray:
    """One channel's log times in a chunk, from its message index record alone (`message_index` checks them
    against the chunk when it is read)."""
    stream.seek(chunk.message_index_offsets[cid])
    opcode, length, channel, n = _MESSAGE_INDEX_HEAD.unpack(stream.read(_MESSAGE_INDEX_HEAD.size))
    if opcode != Opcode.MESSAGE_INDEX or channel != cid or n % 16 or length != 2 + 4 + n:
        raise BadBytes(f"the message index of channel {cid} at byte {chunk.message_index_offsets[cid]} is damaged")
    return np.frombuffer(stream.read(n), dtype="<u8").reshape(-1, 2)[:, 0]


def message_index(stream: io.BufferedReader, chunk: ChunkIndex, cid: int, data: bytes) -> tuple[np.ndarray,
                                                                                              np.ndarray]:
    """One channel's (log_time, offset) entries in a chunk, and each message's record size, after checking that
    every entry points at a message record of that channel with that log time (the index has no CRC)."""
    stream.seek(chunk.message_index_offsets[cid])
    opcode, length, channel, n = _MESSAGE_INDEX_HEAD.unpack(stream.read(_MESSAGE_INDEX_HEAD.size))
    if opcode != Opcode.MESSAGE_INDEX or channel != cid or n % 16 or length != 2 + 4 + n:
        raise BadBytes(f"the message index of channel {cid} at byte {chunk.message_index_offsets[cid]} is damaged")
    index = np.frombuffer(stream.read(n), dtype="<u8").reshape(-1, 2)
    raw = np.frombuffer(data, dtype=np.uint8)
    offsets = index[:, 1]
    if len(index) and (offsets.max() + MESSAGE_DATA > len(raw)):
        raise BadBytes(f"the message index of channel {cid} points outside its chunk")
    at = offsets.astype(np.int64)[:, None]
    field = lambda start, width: raw[at + np.arange(start, start + width)].copy().view(f"<u{width}")[:, 0]  # noqa: E731
    sizes = field(1, 8)
    ok = (raw[at[:, 0]] == Opcode.MESSAGE) & (field(_MESSAGE_CHANNEL, 2) == cid) & \
        (field(_MESSAGE_LOG_TIME, 8) == index[:, 0]) & (sizes >= MESSAGE_DATA - RECORD_HEAD) & \
        (offsets + RECORD_HEAD + sizes <= len(raw))
    if not ok.all():
        raise BadBytes(f"the message index of channel {cid} does not match its chunk's records")
    return index, sizes


def channel_time_spans(stream: io.BufferedReader, summary: Summary, verified: set[int]) -> dict[int, tuple[int, int]]:
    """Per-channel first/last log time from the message index records, each checked against its chunk.

    Only the chunks that can hold a channel's extremes are read: a chunk's time range (from the summary, which
    has a CRC) bounds every entry in it, so once a chunk starts after the earliest time found, none later can
    beat it. On the demo's 131 MB log that is a few chunks per channel instead of all of them."""
    cache: dict[int, bytes] = {}

    def entries(chunk: ChunkIndex, cid: int) -> np.ndarray:
        if chunk.chunk_start_offset not in cache:
            cache[chunk.chunk_start_offset] = chunk_data(stream, chunk, verified)
        index, _ = message_index(stream, chunk, cid, cache[chunk.chunk_start_offset])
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
