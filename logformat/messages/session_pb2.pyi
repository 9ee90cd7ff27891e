import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SessionInfo(_message.Message):
    __slots__ = ("timestamp", "session_id", "software_version", "git_commit", "rig_kind", "terrain", "command", "hostname", "schema_version", "seed")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    SOFTWARE_VERSION_FIELD_NUMBER: _ClassVar[int]
    GIT_COMMIT_FIELD_NUMBER: _ClassVar[int]
    RIG_KIND_FIELD_NUMBER: _ClassVar[int]
    TERRAIN_FIELD_NUMBER: _ClassVar[int]
    COMMAND_FIELD_NUMBER: _ClassVar[int]
    HOSTNAME_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    session_id: str
    software_version: str
    git_commit: str
    rig_kind: str
    terrain: str
    command: str
    hostname: str
    schema_version: str
    seed: int
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., session_id: _Optional[str] = ..., software_version: _Optional[str] = ..., git_commit: _Optional[str] = ..., rig_kind: _Optional[str] = ..., terrain: _Optional[str] = ..., command: _Optional[str] = ..., hostname: _Optional[str] = ..., schema_version: _Optional[str] = ..., seed: _Optional[int] = ...) -> None: ...
