"""`footprobe recover`: save what is readable from a log whose writer died (no footer, torn tail).

The file is read front to back as a stream, record by record (the index at the end is missing),
every chunk whose CRC checks out is kept, and an indexed copy is written. A torn last chunk is
dropped whole: its CRC cannot be checked.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO

from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from contract.errors import LogError
from logformat.checksum import crc_matches, with_crc
from logformat.records import MAGIC


@dataclass
class RecoveryReport:
    source: str
    output: str
    messages: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    metadata: int = 0
    attachments: int = 0
    file_size: int = 0
    readable_bytes: int = 0
    first_log_time_ns: int = 0
    last_log_time_ns: int = 0
    had_footer: bool = False
    stop_reason: str = ""
    per_topic: dict[str, int] = field(default_factory=dict)

    @property
    def dropped_bytes(self) -> int:
        return self.file_size - self.readable_bytes

    def as_dict(self) -> dict:
        return asdict(self) | {"dropped_bytes": self.dropped_bytes}


class _Copier:
    """Re-registers schemas and channels in the output and copies messages across."""

    def __init__(self, writer: Writer, report: RecoveryReport) -> None:
        self.writer = writer
        self.report = report
        self.schemas: dict[int, int] = {0: 0}
        self.channels: dict[int, int] = {}
        self.topics: dict[int, str] = {}

    def record(self, rec: object) -> None:
        if isinstance(rec, Schema):
            if rec.id not in self.schemas:
                self.schemas[rec.id] = self.writer.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in self.channels:
                self.channels[rec.id] = self.writer.register_channel(
                    rec.topic, rec.message_encoding, self.schemas.get(rec.schema_id, 0), dict(rec.metadata))
                self.topics[rec.id] = rec.topic
        elif isinstance(rec, McapMessage):
            self.message(rec)
        elif isinstance(rec, Metadata):
            if not crc_matches(rec.name, rec.metadata):
                self.report.stop_reason = self.report.stop_reason or f"metadata {rec.name!r} failed its CRC"
                return  # a damaged record is left out, not signed
            self.writer.add_metadata(rec.name, with_crc(rec.name, rec.metadata))  # the copy signs every record
            self.report.metadata += 1
        elif isinstance(rec, Attachment):
            self.writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
            self.report.attachments += 1

    def message(self, msg: McapMessage) -> None:
        channel = self.channels.get(msg.channel_id)
        if channel is None:
            return  # its channel record was lost; the message cannot be decoded
        self.writer.add_message(channel, msg.log_time, msg.data, msg.publish_time, msg.sequence)
        r = self.report
        r.messages += 1
        topic = self.topics[msg.channel_id]
        r.per_topic[topic] = r.per_topic.get(topic, 0) + 1
        r.first_log_time_ns = min(r.first_log_time_ns or msg.log_time, msg.log_time)
        r.last_log_time_ns = max(r.last_log_time_ns, msg.log_time)


def recover(source: str | os.PathLike[str], output: str | os.PathLike[str], force: bool = False) -> RecoveryReport:
    """An indexed copy of what is readable in `source`; the copy is written whole or not at all."""
    from contract.output import atomic_output, check_output

    source, output = Path(source), Path(output)
    check_output(output, [source], force)  # never its input, by inode; never an existing file unless forced
    try:
        src = open(source, "rb")  # noqa: SIM115
    except OSError as exc:
        raise LogError(f"cannot open {source}: {exc.strerror}") from exc
    with src:
        if src.read(8) != MAGIC:
            raise LogError(f"{source} is not an MCAP file; there is nothing to recover")
        src.seek(0)
        report = RecoveryReport(str(source), str(output), file_size=os.fstat(src.fileno()).st_size)
        with atomic_output(output, [source], force) as tmp, open(tmp, "wb") as dst:
            writer = Writer(dst, compression=CompressionType.ZSTD)
            writer.start(profile=_profile(src), library="footprobe recover")
            _copy(StreamReader(src, emit_chunks=True), src, _Copier(writer, report))
            writer.add_metadata("footprobe.recovered", with_crc("footprobe.recovered", {
                "source": str(source), "recovered_at_ns": str(time.time_ns()),
                "messages": str(report.messages), "dropped_bytes": str(report.dropped_bytes),
                "bad_chunks": str(report.bad_chunks), "stop_reason": report.stop_reason,
            }))
            writer.finish()
    return report


def _profile(src: IO[bytes]) -> str:
    """The source's own profile ("footprobe", "ros2", ...), from its Header record: tools that read the copy go by
    it (rosbags opens only a "ros2" MCAP). footprobe's where the header is unreadable."""
    try:
        head = next(iter(StreamReader(src).records), None)
    except Exception:  # a damaged header: the copy is footprobe's
        head = None
    finally:
        src.seek(0)
    return head.profile if isinstance(head, Header) else "footprobe"


def _copy(reader: StreamReader, src: IO[bytes], copier: _Copier) -> None:
    report = copier.report
    report.readable_bytes = 8
    try:
        for rec in reader.records:
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception as exc:  # torn or corrupt chunk: a recovery tool keeps going
                    report.bad_chunks += 1
                    report.stop_reason = f"bad chunk: {exc}"
                    continue
                report.chunks += 1
                for r in inner:
                    copier.record(r)
            else:
                copier.record(rec)
            report.readable_bytes = src.tell()
            if isinstance(rec, (DataEnd, Footer)):
                report.had_footer = report.had_footer or isinstance(rec, Footer)
                if isinstance(rec, DataEnd):
                    report.stop_reason = "end of data section"
                    report.readable_bytes = report.file_size
                    return
    except Exception as exc:  # the torn tail: anything past the last whole record is unreadable
        report.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not report.stop_reason:
        report.stop_reason = "end of file"
