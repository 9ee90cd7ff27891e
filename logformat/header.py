"""How a log is written (`RecorderConfig`) and what it opens with: the software that wrote it, the /session message,
and the schema of each channel."""

from __future__ import annotations

import platform
import socket
import uuid
from typing import Literal

import foxglove
from google.protobuf.message import Message
from mcap_protobuf.schema import build_file_descriptor_set
from pydantic import BaseModel, ConfigDict, Field

from contract.version import git_commit, software_version
from logformat.messages.session_pb2 import SessionInfo
from logformat.topics import SCHEMA_PACKAGE

PROFILE = "footprobe"  # the MCAP header's profile


class RecorderConfig(BaseModel):
    """How logs are written."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    chunk_size: int = Field(1 << 20, gt=0, le=1 << 20, description="max uncompressed chunk size, bytes")
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    # zstd's level 1, not its default 3: on a session's messages (~100 bytes, smooth signals) a row message costs
    # the loop 0.77x (2.0 against 2.6 us, bench/bench_recorder.py) for 1.00x the size there, 1.03x on blocks 3x3
    zstd_level: int = Field(1, ge=1, le=19, description="zstd compression level (1 fastest)")
    flush_interval_s: float = Field(
        0.5, gt=0.0, le=1.0, description="close the open chunk and flush to the OS at least this often"
    )
    queue_size: int = Field(200_000, gt=0, description="messages buffered before new ones are dropped")
    threaded: bool = Field(False, description="write from a bounded queue on a background thread (for many "
                                              "producer threads); the default writes on the caller's thread, the "
                                              "cheapest and, measured, the least late at 1 kHz as well")


def software_metadata() -> dict[str, str]:
    """The `footprobe.software` record: which footprobe, schemas, Python and machine wrote the log."""
    return {
        "version": software_version(),
        "git_commit": git_commit(),
        "schema_package": SCHEMA_PACKAGE,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "hostname": socket.gethostname(),
    }


def session_message(session: SessionInfo | None, now_ns: int) -> SessionInfo:
    """The log's /session message: `session` (or an empty one) with its id, software, host and time filled in."""
    session = session or SessionInfo()
    if not session.session_id:
        session.session_id = uuid.uuid4().hex
    session.software_version = session.software_version or software_version()
    session.git_commit = session.git_commit or git_commit()
    session.hostname = session.hostname or socket.gethostname()
    session.schema_version = SCHEMA_PACKAGE
    if not session.HasField("timestamp"):
        session.timestamp.FromNanoseconds(now_ns)
    return session


def protobuf_channel(topic: str, cls: type[Message], context: foxglove.Context) -> foxglove.Channel:
    """A foxglove channel for protobuf messages of `cls`, its schema the file descriptor set readers expect."""
    schema = foxglove.Schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf",
                             data=build_file_descriptor_set(message_class=cls).SerializeToString())
    return foxglove.Channel(topic, schema=schema, message_encoding="protobuf", context=context)
