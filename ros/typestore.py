"""The ROS side's types: ROS 2 Jazzy's messages, footprobe_msgs and mocap4r2_msgs in one rosbags typestore, and
which footprobe topic becomes which bag topic (`TOPICS_ROS2`): what the export writes and the import reads back.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import cache
from typing import Any

from logformat.rosmsg import MESSAGES, msg_text, ros_type

# mocap4r2_msgs (MOCAP4ROS2-Project/mocap4r2_msgs, Apache-2.0), as its packages define them: rosbags ships no copy
MOCAP4R2 = {
    "mocap4r2_msgs/msg/Marker": "int8 USE_NAME=0\nint8 USE_INDEX=1\nint8 USE_BOTH=2\n\nint8 id_type\n"
                                "int32 marker_index\nstring marker_name\ngeometry_msgs/Point translation\n",
    "mocap4r2_msgs/msg/Markers": "std_msgs/Header header\nuint32 frame_number\nmocap4r2_msgs/Marker[] markers\n",
}
USE_INDEX = 1
ROS_DISTRO = "jazzy"  # the typestore's messages
TF_RATE_HZ = 100.0  # the leg's link transforms on /tf: enough to watch; the joint states keep every tick

# footprobe topic -> (bag topic, ROS type)
TOPICS_ROS2: dict[str, tuple[str, str]] = {
    "/ft/wrench": ("/ft/wrench", "geometry_msgs/msg/WrenchStamped"),
    "/drives/state": ("/joint_states", "sensor_msgs/msg/JointState"),
    "/drives/command": ("/joint_commands", "sensor_msgs/msg/JointState"),
    "/foot/pose": ("/foot/pose", "geometry_msgs/msg/PoseStamped"),
    "/tracker/markers": ("/tracker/markers", "mocap4r2_msgs/msg/Markers"),
    "/depth/image": ("/depth/image", "sensor_msgs/msg/Image"),
    "/depth/calibration": ("/depth/camera_info", "sensor_msgs/msg/CameraInfo"),
    "/tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "/probe/events": ("/probe/events", "footprobe_msgs/msg/ProbeEvent"),
    "/probe/force_command": ("/probe/force_command", "footprobe_msgs/msg/ForceCommand"),
    "/session": ("/session", "footprobe_msgs/msg/SessionInfo"),
    "/explore/choices": ("/explore/choices", "footprobe_msgs/msg/ExploreChoice"),
    "/explore/progress": ("/explore/progress", "footprobe_msgs/msg/ExploreProgress"),
}
LEG_TF, STATIC_TF, DESCRIPTION = "/tf", "/tf_static", "/robot_description"
# the log's attachments (the rig configuration, a virtual rig's ground truth) as files in the bag's folder, which
# ROS tools leave alone and `footprobe import` puts back
ATTACHMENTS_DIR = "footprobe_attachments"
NOT_EXPORTED = {"/can/frames": "raw CAN frames have no ROS message; they stay in the footprobe log"}


@cache
def typestore() -> Any:
    """ROS 2 Jazzy's standard messages, footprobe_msgs and mocap4r2_msgs."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, text in MOCAP4R2.items():
        types.update(get_types_from_msg(text, name))
    for cls in MESSAGES:
        types.update(get_types_from_msg(msg_text(cls), ros_type(cls)))
    store.register(types)
    return store


class RosTypes:
    """The typestore's message classes, by short name, and the two small builders every message needs."""

    def __init__(self) -> None:
        self.store = typestore()
        t = self.store.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self.Vector3, self.Point = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Point"]
        self.Quaternion, self.Pose = t["geometry_msgs/msg/Quaternion"], t["geometry_msgs/msg/Pose"]
        self.Transform = t["geometry_msgs/msg/Transform"]
        self.TransformStamped = t["geometry_msgs/msg/TransformStamped"]
        self.types = t

    def header(self, t_ns: int, frame: str) -> Any:
        return self.Header(self.Time(t_ns // 1_000_000_000, t_ns % 1_000_000_000), frame)

    def serialize(self, msg: Any, typename: str) -> bytes:
        return self.store.serialize_cdr(msg, typename)


Stream = Iterator[tuple[int, bytes]]  # (log time, serialised message) in time order
