"""footprobe's own messages as a ROS 2 package, `footprobe_msgs`, generated from the `.proto` schemas.

The exported bags (`footprobe export --format ros2`) use the standard ROS messages wherever one fits and these for
the rest: the probe events, the force command, the session and the exploration. The `.msg` files under
`schemas/footprobe_msgs/` are written from the protobuf descriptors (`make schemas`) and `make test` fails when they
drift, so the two never disagree.

The mapping, field by field and in order: `timestamp` (and `frame_id`, where the message has one) become the
`std_msgs/Header header`; enums become `uint8` with one constant per value (`PHASE_SWING = 1`); scalars keep their
width (`double` -> `float64`, `uint32` -> `uint32`, ...).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from logformat.messages.explore_pb2 import ExploreChoice, ExploreProgress
from logformat.messages.probe_pb2 import ForceCommand, ProbeEvent
from logformat.messages.session_pb2 import SessionInfo

M = TypeVar("M", bound=Message)

PACKAGE = "footprobe_msgs"
MESSAGES: tuple[type[Message], ...] = (ProbeEvent, ForceCommand, SessionInfo, ExploreChoice, ExploreProgress)

_SCALAR = {
    FieldDescriptor.TYPE_DOUBLE: "float64", FieldDescriptor.TYPE_FLOAT: "float32",
    FieldDescriptor.TYPE_INT32: "int32", FieldDescriptor.TYPE_SINT32: "int32", FieldDescriptor.TYPE_SFIXED32: "int32",
    FieldDescriptor.TYPE_UINT32: "uint32", FieldDescriptor.TYPE_FIXED32: "uint32",
    FieldDescriptor.TYPE_INT64: "int64", FieldDescriptor.TYPE_SINT64: "int64", FieldDescriptor.TYPE_SFIXED64: "int64",
    FieldDescriptor.TYPE_UINT64: "uint64", FieldDescriptor.TYPE_FIXED64: "uint64",
    FieldDescriptor.TYPE_BOOL: "bool", FieldDescriptor.TYPE_STRING: "string", FieldDescriptor.TYPE_ENUM: "uint8",
}


def ros_type(cls: type[Message]) -> str:
    """The ROS 2 type name of a footprobe message: footprobe_msgs/msg/ProbeEvent."""
    return f"{PACKAGE}/msg/{cls.DESCRIPTOR.name}"


def _fields(desc: Any) -> list[FieldDescriptor]:
    """The fields that are not the header's."""
    return [fd for fd in desc.fields if fd.name not in ("timestamp", "frame_id")]


def _constant(field: str, value: str) -> str:
    prefix = field.upper() + "_"
    return value if value.startswith(prefix) else prefix + value


def msg_text(cls: type[Message]) -> str:
    """The `.msg` definition of one footprobe message, comments from nowhere but this generator."""
    desc = cls.DESCRIPTOR
    lines = [f"# {desc.full_name}, generated from schemas/footprobe/v1 by logformat.rosmsg: do not edit",
             "std_msgs/Header header"]
    for fd in _fields(desc):
        if fd.is_repeated or fd.type == FieldDescriptor.TYPE_MESSAGE or fd.type not in _SCALAR:
            raise ValueError(f"{desc.full_name}.{fd.name}: no ROS mapping for this field")
        if fd.type == FieldDescriptor.TYPE_ENUM and fd.enum_type is not None:
            lines += [f"uint8 {_constant(fd.name, v.name)}={v.number}" for v in fd.enum_type.values]
        lines.append(f"{_SCALAR[fd.type]} {fd.name}")
    return "\n".join(lines) + "\n"


def package_files() -> dict[str, str]:
    """Every file of the footprobe_msgs package, by path inside it: a colcon package a lab builds to play the bags
    with `ros2 bag play` (the bags also embed these definitions, which Foxglove and rosbags read without a build)."""
    names = " ".join(f"msg/{cls.DESCRIPTOR.name}.msg" for cls in MESSAGES)
    files = {f"msg/{cls.DESCRIPTOR.name}.msg": msg_text(cls) for cls in MESSAGES}
    files["package.xml"] = f"""<?xml version="1.0"?>
<package format="3">
  <name>{PACKAGE}</name>
  <version>1.0.0</version>
  <description>footprobe's probe, session and exploration messages, from its .proto schemas</description>
  <maintainer email="footprobe@example.org">footprobe</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
"""
    files["CMakeLists.txt"] = f"""cmake_minimum_required(VERSION 3.8)
project({PACKAGE})
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
rosidl_generate_interfaces(${{PROJECT_NAME}} {names} DEPENDENCIES std_msgs)
ament_package()
"""
    return files


def to_fields(msg: Message) -> dict[str, Any]:
    """A footprobe message's non-header fields as {name: value} in the .msg's order (enums as their numbers)."""
    return {fd.name: getattr(msg, fd.name) for fd in _fields(msg.DESCRIPTOR)}


def from_fields(cls: type[M], fields: Mapping[str, Any], t_ns: int, frame_id: str = "") -> M:
    """The footprobe message of a decoded footprobe_msgs message's fields (and its header's stamp and frame)."""
    out = cls(**{fd.name: fields[fd.name] for fd in _fields(cls.DESCRIPTOR)})
    if "frame_id" in cls.DESCRIPTOR.fields_by_name:
        out.frame_id = frame_id  # type: ignore[attr-defined]  # the field is there: the descriptor says so
    out.timestamp.FromNanoseconds(t_ns)  # type: ignore[attr-defined]  # every footprobe message has a timestamp
    return out
