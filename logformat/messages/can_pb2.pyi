import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CanFrame(_message.Message):
    __slots__ = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc", "data", "direction", "channel")
    class Direction(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        DIRECTION_UNSPECIFIED: _ClassVar[CanFrame.Direction]
        RX: _ClassVar[CanFrame.Direction]
        TX: _ClassVar[CanFrame.Direction]
    DIRECTION_UNSPECIFIED: CanFrame.Direction
    RX: CanFrame.Direction
    TX: CanFrame.Direction
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    ARBITRATION_ID_FIELD_NUMBER: _ClassVar[int]
    IS_EXTENDED_ID_FIELD_NUMBER: _ClassVar[int]
    IS_REMOTE_FRAME_FIELD_NUMBER: _ClassVar[int]
    IS_ERROR_FRAME_FIELD_NUMBER: _ClassVar[int]
    DLC_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    CHANNEL_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    arbitration_id: int
    is_extended_id: bool
    is_remote_frame: bool
    is_error_frame: bool
    dlc: int
    data: bytes
    direction: CanFrame.Direction
    channel: str
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., arbitration_id: _Optional[int] = ..., is_extended_id: _Optional[bool] = ..., is_remote_frame: _Optional[bool] = ..., is_error_frame: _Optional[bool] = ..., dlc: _Optional[int] = ..., data: _Optional[bytes] = ..., direction: _Optional[_Union[CanFrame.Direction, str]] = ..., channel: _Optional[str] = ...) -> None: ...

class CanFrameBatch(_message.Message):
    __slots__ = ("timestamp", "channel", "t_ns", "arbitration_id", "dlc", "data", "tx", "flags")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    CHANNEL_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    ARBITRATION_ID_FIELD_NUMBER: _ClassVar[int]
    DLC_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    TX_FIELD_NUMBER: _ClassVar[int]
    FLAGS_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    channel: str
    t_ns: _containers.RepeatedScalarFieldContainer[int]
    arbitration_id: _containers.RepeatedScalarFieldContainer[int]
    dlc: _containers.RepeatedScalarFieldContainer[int]
    data: _containers.RepeatedScalarFieldContainer[bytes]
    tx: _containers.RepeatedScalarFieldContainer[bool]
    flags: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., channel: _Optional[str] = ..., t_ns: _Optional[_Iterable[int]] = ..., arbitration_id: _Optional[_Iterable[int]] = ..., dlc: _Optional[_Iterable[int]] = ..., data: _Optional[_Iterable[bytes]] = ..., tx: _Optional[_Iterable[bool]] = ..., flags: _Optional[_Iterable[int]] = ...) -> None: ...
