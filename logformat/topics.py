"""The log format: every topic footprobe writes, with its schema, nominal rate and units.

This table is the one place that says which message goes on which topic; the recorder registers
schemas from it and the reader decodes with it. docs/log-format.md shows it as `markdown_table()` prints it
(pasted there; tests/test_schemas.py fails when the two differ).
"""

from __future__ import annotations

from dataclasses import dataclass

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message

from contract.probemaths import Outcome
from logformat.messages.can_pb2 import CanFrame, CanFrameBatch
from logformat.messages.drive_pb2 import DriveCommand, DriveCommands, DriveState, DriveStates
from logformat.messages.explore_pb2 import ExploreChoice, ExploreProgress
from logformat.messages.markers_pb2 import MarkerSample
from logformat.messages.probe_pb2 import ForceCommand, ProbeEvent, ProbeOutcome
from logformat.messages.session_pb2 import SessionInfo
from logformat.messages.wrench_pb2 import Wrench

SCHEMA_PACKAGE = "footprobe.v1"
# a session stopped on request before its last foothold (a campaign stopping): probes done and planned
STOPPED_METADATA = "footprobe.stopped"


@dataclass(frozen=True)
class Topic:
    name: str
    message: type[Message]
    rate: str
    units: str
    description: str

    @property
    def schema(self) -> str:
        return self.message.DESCRIPTOR.full_name


TOPICS: tuple[Topic, ...] = (
    Topic("/session", SessionInfo, "once", "-", "what produced the log"),
    Topic("/ft/wrench", Wrench, "1-7 kHz (sensor rate)", "N, N m", "shank F/T sensor, sensor frame"),
    Topic("/drives/state", DriveStates, "1 kHz (one per tick, every joint)", "rad, rad/s, N m, A",
          "TPDO feedback of each drive"),
    Topic("/drives/command", DriveCommands, "1 kHz (one per tick, every joint)", "rad, rad/s, N m, A",
          "RPDO targets sent"),
    Topic("/can/frames", CanFrameBatch, "1 kHz (one batch per tick)", "-",
          "raw CAN traffic, both directions (hardware and twin modes only: sim has no bus)"),
    Topic("/tracker/markers", MarkerSample, "200 Hz per marker", "m", "foot markers, world frame"),
    Topic("/probe/events", ProbeEvent, "per event", "N, m, rad", "phases, contact, slip, result, abort"),
    Topic("/explore/choices", ExploreChoice, "per probe (explore)", "m, s",
          "why each foothold was probed: strategy, score, candidates, decision time"),
    Topic("/explore/progress", ExploreProgress, "per probe (explore)", "-",
          "the learning curve: MAE of the predicted map after each refit, and the 90% interval's half-width (`auto`)"),
    Topic("/probe/force_command", ForceCommand, "1 kHz", "N", "desired foot force, world frame"),
    Topic("/foot/pose", PoseInFrame, "200 Hz", "m", "tracked foot centre (foxglove.PoseInFrame)"),
    Topic("/depth/image", RawImage, "30 Hz", "mm (16UC1, 0 = no return)", "Kinect-like depth frames"),
    Topic("/depth/calibration", CameraCalibration, "with each frame", "px", "pinhole intrinsics"),
    Topic("/tf", FrameTransforms, "with each frame", "m, quaternion", "camera and leg-base poses in world"),
)

BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}

# Every message class footprobe knows, by MCAP schema name (reader side); DriveState and DriveCommand for the
# one-message-per-joint logs of footprobe 0.1.0.
MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.DESCRIPTOR.full_name: cls
    for cls in (
        SessionInfo, Wrench, DriveStates, DriveCommands, DriveState, DriveCommand, CanFrame, CanFrameBatch,
        MarkerSample, ProbeEvent, ForceCommand, ExploreChoice, ExploreProgress, PoseInFrame, RawImage,
        CameraCalibration, PointCloud, FrameTransforms, FrameTransform,
    )
}


def topic(name: str) -> Topic:
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown topic {name!r}; known: {', '.join(BY_NAME)}") from None


def markdown_table() -> str:
    rows = ["| topic | schema | rate | units | content |", "| --- | --- | --- | --- | --- |"]
    rows += [f"| `{t.name}` | `{t.schema}` | {t.rate} | {t.units} | {t.description} |" for t in TOPICS]
    return "\n".join(rows)


# A probe's outcome on the wire (ProbeEvent.outcome) and back; a probe without a RESULT is incomplete.
OUTCOMES = {Outcome.SLIPPED: ProbeOutcome.SLIPPED, Outcome.HELD: ProbeOutcome.HELD,
            Outcome.SLIPPED_NORMAL: ProbeOutcome.SLIPPED_NORMAL, Outcome.ABORTED: ProbeOutcome.ABORTED}
OUTCOME_NAMES = {v: str(k) for k, v in OUTCOMES.items()} | {ProbeOutcome.OUTCOME_UNSPECIFIED: "incomplete"}
