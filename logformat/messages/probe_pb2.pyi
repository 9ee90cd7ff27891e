import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ProbePhase(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PHASE_UNSPECIFIED: _ClassVar[ProbePhase]
    SWING: _ClassVar[ProbePhase]
    APPROACH: _ClassVar[ProbePhase]
    NORMAL_RAMP: _ClassVar[ProbePhase]
    TANGENTIAL_RAMP: _ClassVar[ProbePhase]
    RETRACT: _ClassVar[ProbePhase]
    DONE: _ClassVar[ProbePhase]

class ProbeOutcome(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    OUTCOME_UNSPECIFIED: _ClassVar[ProbeOutcome]
    SLIPPED: _ClassVar[ProbeOutcome]
    HELD: _ClassVar[ProbeOutcome]
    SLIPPED_NORMAL: _ClassVar[ProbeOutcome]
    ABORTED: _ClassVar[ProbeOutcome]
PHASE_UNSPECIFIED: ProbePhase
SWING: ProbePhase
APPROACH: ProbePhase
NORMAL_RAMP: ProbePhase
TANGENTIAL_RAMP: ProbePhase
RETRACT: ProbePhase
DONE: ProbePhase
OUTCOME_UNSPECIFIED: ProbeOutcome
SLIPPED: ProbeOutcome
HELD: ProbeOutcome
SLIPPED_NORMAL: ProbeOutcome
ABORTED: ProbeOutcome

class ProbeEvent(_message.Message):
    __slots__ = ("timestamp", "kind", "probe_id", "foothold_id", "phase", "target_x", "target_y", "target_z", "fx", "fy", "fz", "mu_f", "slip_direction", "outcome", "held", "reason", "retract_force_max", "retract_force_bound", "slip_impact_force_max")
    class Kind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        KIND_UNSPECIFIED: _ClassVar[ProbeEvent.Kind]
        PROBE_START: _ClassVar[ProbeEvent.Kind]
        PHASE: _ClassVar[ProbeEvent.Kind]
        CONTACT: _ClassVar[ProbeEvent.Kind]
        SLIP: _ClassVar[ProbeEvent.Kind]
        RESULT: _ClassVar[ProbeEvent.Kind]
        ABORT: _ClassVar[ProbeEvent.Kind]
    KIND_UNSPECIFIED: ProbeEvent.Kind
    PROBE_START: ProbeEvent.Kind
    PHASE: ProbeEvent.Kind
    CONTACT: ProbeEvent.Kind
    SLIP: ProbeEvent.Kind
    RESULT: ProbeEvent.Kind
    ABORT: ProbeEvent.Kind
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    PROBE_ID_FIELD_NUMBER: _ClassVar[int]
    FOOTHOLD_ID_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    TARGET_X_FIELD_NUMBER: _ClassVar[int]
    TARGET_Y_FIELD_NUMBER: _ClassVar[int]
    TARGET_Z_FIELD_NUMBER: _ClassVar[int]
    FX_FIELD_NUMBER: _ClassVar[int]
    FY_FIELD_NUMBER: _ClassVar[int]
    FZ_FIELD_NUMBER: _ClassVar[int]
    MU_F_FIELD_NUMBER: _ClassVar[int]
    SLIP_DIRECTION_FIELD_NUMBER: _ClassVar[int]
    OUTCOME_FIELD_NUMBER: _ClassVar[int]
    HELD_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    RETRACT_FORCE_MAX_FIELD_NUMBER: _ClassVar[int]
    RETRACT_FORCE_BOUND_FIELD_NUMBER: _ClassVar[int]
    SLIP_IMPACT_FORCE_MAX_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    kind: ProbeEvent.Kind
    probe_id: int
    foothold_id: str
    phase: ProbePhase
    target_x: float
    target_y: float
    target_z: float
    fx: float
    fy: float
    fz: float
    mu_f: float
    slip_direction: float
    outcome: ProbeOutcome
    held: bool
    reason: str
    retract_force_max: float
    retract_force_bound: float
    slip_impact_force_max: float
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., kind: _Optional[_Union[ProbeEvent.Kind, str]] = ..., probe_id: _Optional[int] = ..., foothold_id: _Optional[str] = ..., phase: _Optional[_Union[ProbePhase, str]] = ..., target_x: _Optional[float] = ..., target_y: _Optional[float] = ..., target_z: _Optional[float] = ..., fx: _Optional[float] = ..., fy: _Optional[float] = ..., fz: _Optional[float] = ..., mu_f: _Optional[float] = ..., slip_direction: _Optional[float] = ..., outcome: _Optional[_Union[ProbeOutcome, str]] = ..., held: _Optional[bool] = ..., reason: _Optional[str] = ..., retract_force_max: _Optional[float] = ..., retract_force_bound: _Optional[float] = ..., slip_impact_force_max: _Optional[float] = ...) -> None: ...

class ForceCommand(_message.Message):
    __slots__ = ("timestamp", "frame_id", "probe_id", "fx", "fy", "fz")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    PROBE_ID_FIELD_NUMBER: _ClassVar[int]
    FX_FIELD_NUMBER: _ClassVar[int]
    FY_FIELD_NUMBER: _ClassVar[int]
    FZ_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    frame_id: str
    probe_id: int
    fx: float
    fy: float
    fz: float
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., frame_id: _Optional[str] = ..., probe_id: _Optional[int] = ..., fx: _Optional[float] = ..., fy: _Optional[float] = ..., fz: _Optional[float] = ...) -> None: ...
