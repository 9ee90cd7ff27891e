import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class DriveState(_message.Message):
    __slots__ = ("timestamp", "node_id", "joint", "position", "velocity", "torque", "current", "statusword", "mode", "error_code")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TORQUE_FIELD_NUMBER: _ClassVar[int]
    CURRENT_FIELD_NUMBER: _ClassVar[int]
    STATUSWORD_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    ERROR_CODE_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    node_id: int
    joint: str
    position: float
    velocity: float
    torque: float
    current: float
    statusword: int
    mode: int
    error_code: int
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., node_id: _Optional[int] = ..., joint: _Optional[str] = ..., position: _Optional[float] = ..., velocity: _Optional[float] = ..., torque: _Optional[float] = ..., current: _Optional[float] = ..., statusword: _Optional[int] = ..., mode: _Optional[int] = ..., error_code: _Optional[int] = ...) -> None: ...

class DriveCommand(_message.Message):
    __slots__ = ("timestamp", "node_id", "joint", "target_position", "target_velocity", "target_torque", "target_current", "controlword", "mode")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    TARGET_POSITION_FIELD_NUMBER: _ClassVar[int]
    TARGET_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TARGET_TORQUE_FIELD_NUMBER: _ClassVar[int]
    TARGET_CURRENT_FIELD_NUMBER: _ClassVar[int]
    CONTROLWORD_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    node_id: int
    joint: str
    target_position: float
    target_velocity: float
    target_torque: float
    target_current: float
    controlword: int
    mode: int
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., node_id: _Optional[int] = ..., joint: _Optional[str] = ..., target_position: _Optional[float] = ..., target_velocity: _Optional[float] = ..., target_torque: _Optional[float] = ..., target_current: _Optional[float] = ..., controlword: _Optional[int] = ..., mode: _Optional[int] = ...) -> None: ...

class DriveStates(_message.Message):
    __slots__ = ("timestamp", "node_id", "joint", "position", "velocity", "torque", "current", "statusword", "mode", "error_code")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TORQUE_FIELD_NUMBER: _ClassVar[int]
    CURRENT_FIELD_NUMBER: _ClassVar[int]
    STATUSWORD_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    ERROR_CODE_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    node_id: _containers.RepeatedScalarFieldContainer[int]
    joint: _containers.RepeatedScalarFieldContainer[str]
    position: _containers.RepeatedScalarFieldContainer[float]
    velocity: _containers.RepeatedScalarFieldContainer[float]
    torque: _containers.RepeatedScalarFieldContainer[float]
    current: _containers.RepeatedScalarFieldContainer[float]
    statusword: _containers.RepeatedScalarFieldContainer[int]
    mode: _containers.RepeatedScalarFieldContainer[int]
    error_code: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., node_id: _Optional[_Iterable[int]] = ..., joint: _Optional[_Iterable[str]] = ..., position: _Optional[_Iterable[float]] = ..., velocity: _Optional[_Iterable[float]] = ..., torque: _Optional[_Iterable[float]] = ..., current: _Optional[_Iterable[float]] = ..., statusword: _Optional[_Iterable[int]] = ..., mode: _Optional[_Iterable[int]] = ..., error_code: _Optional[_Iterable[int]] = ...) -> None: ...

class DriveCommands(_message.Message):
    __slots__ = ("timestamp", "node_id", "joint", "target_position", "target_velocity", "target_torque", "target_current", "controlword", "mode")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    TARGET_POSITION_FIELD_NUMBER: _ClassVar[int]
    TARGET_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TARGET_TORQUE_FIELD_NUMBER: _ClassVar[int]
    TARGET_CURRENT_FIELD_NUMBER: _ClassVar[int]
    CONTROLWORD_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    node_id: _containers.RepeatedScalarFieldContainer[int]
    joint: _containers.RepeatedScalarFieldContainer[str]
    target_position: _containers.RepeatedScalarFieldContainer[float]
    target_velocity: _containers.RepeatedScalarFieldContainer[float]
    target_torque: _containers.RepeatedScalarFieldContainer[float]
    target_current: _containers.RepeatedScalarFieldContainer[float]
    controlword: _containers.RepeatedScalarFieldContainer[int]
    mode: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., node_id: _Optional[_Iterable[int]] = ..., joint: _Optional[_Iterable[str]] = ..., target_position: _Optional[_Iterable[float]] = ..., target_velocity: _Optional[_Iterable[float]] = ..., target_torque: _Optional[_Iterable[float]] = ..., target_current: _Optional[_Iterable[float]] = ..., controlword: _Optional[_Iterable[int]] = ..., mode: _Optional[_Iterable[int]] = ...) -> None: ...
