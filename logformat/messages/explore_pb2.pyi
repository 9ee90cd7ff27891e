import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ExploreChoice(_message.Message):
    __slots__ = ("timestamp", "index", "foothold_id", "strategy", "score", "target_x", "target_y", "target_z", "predicted_mu_f", "candidates", "decision_time_s", "model")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    FOOTHOLD_ID_FIELD_NUMBER: _ClassVar[int]
    STRATEGY_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    TARGET_X_FIELD_NUMBER: _ClassVar[int]
    TARGET_Y_FIELD_NUMBER: _ClassVar[int]
    TARGET_Z_FIELD_NUMBER: _ClassVar[int]
    PREDICTED_MU_F_FIELD_NUMBER: _ClassVar[int]
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    DECISION_TIME_S_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    index: int
    foothold_id: str
    strategy: str
    score: float
    target_x: float
    target_y: float
    target_z: float
    predicted_mu_f: float
    candidates: int
    decision_time_s: float
    model: str
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., index: _Optional[int] = ..., foothold_id: _Optional[str] = ..., strategy: _Optional[str] = ..., score: _Optional[float] = ..., target_x: _Optional[float] = ..., target_y: _Optional[float] = ..., target_z: _Optional[float] = ..., predicted_mu_f: _Optional[float] = ..., candidates: _Optional[int] = ..., decision_time_s: _Optional[float] = ..., model: _Optional[str] = ...) -> None: ...

class ExploreProgress(_message.Message):
    __slots__ = ("timestamp", "probes", "labelled", "mae", "mae_kind", "map_change", "mae_holdout", "interval_half_width", "interval_covers")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    PROBES_FIELD_NUMBER: _ClassVar[int]
    LABELLED_FIELD_NUMBER: _ClassVar[int]
    MAE_FIELD_NUMBER: _ClassVar[int]
    MAE_KIND_FIELD_NUMBER: _ClassVar[int]
    MAP_CHANGE_FIELD_NUMBER: _ClassVar[int]
    MAE_HOLDOUT_FIELD_NUMBER: _ClassVar[int]
    INTERVAL_HALF_WIDTH_FIELD_NUMBER: _ClassVar[int]
    INTERVAL_COVERS_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    probes: int
    labelled: int
    mae: float
    mae_kind: str
    map_change: float
    mae_holdout: float
    interval_half_width: float
    interval_covers: float
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., probes: _Optional[int] = ..., labelled: _Optional[int] = ..., mae: _Optional[float] = ..., mae_kind: _Optional[str] = ..., map_change: _Optional[float] = ..., mae_holdout: _Optional[float] = ..., interval_half_width: _Optional[float] = ..., interval_covers: _Optional[float] = ...) -> None: ...
