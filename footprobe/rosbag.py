"""footprobe logs as ROS 2 bags, and a lab's bags as footprobe logs (`footprobe export` / `footprobe import`).

rosbags (Apache-2.0, Ternaris) does the bag side: rosbag2 folders (metadata.yaml and MCAP or sqlite3 storage),
ROS 1 `.bag` files, and CDR / ROS 1 serialisation, all without a ROS install. Its alternatives: `mcap-ros2-support`
writes and reads MCAP with ROS 2 messages but no rosbag2 folder, no ROS 1 and no sqlite3; `rosbag2_py` needs a
ROS install. The one part of rosbags not used is its MCAP storage writer (no chunk CRCs): the MCAP file is Foxglove's
writer's (`_bag_writer`). The tests decode what we write with mcap-ros2-support and Foxglove's JavaScript reader.

Exported, per footprobe topic (`TOPICS_ROS2`):
- the F/T as geometry_msgs/msg/WrenchStamped in the sensor frame;
- the drives as sensor_msgs/msg/JointState, one message per tick with all joints (feedback and commands);
- the tracked foot as geometry_msgs/msg/PoseStamped, the markers as mocap4r2_msgs/msg/Markers: the message the
  MOCAP4ROS2 drivers (Vicon, OptiTrack, Qualisys, Technaid) publish and the REP draft on motion capture proposes;
  vrpn_client_ros and the vendors' own nodes give rigid-body poses only, which the foot pose already is;
- depth as sensor_msgs/msg/Image (16UC1, mm) and sensor_msgs/msg/CameraInfo; the camera pose and the leg's links
  (what robot_state_publisher would publish) on /tf, the fixed joints on /tf_static, the URDF on
  /robot_description (contract.urdf);
- probe events, the force command, the session and the exploration as footprobe_msgs (contract.logformat.rosmsg).
Left out: raw CAN frames (no ROS message holds a tick's batch; they stay in the footprobe log) and the drives'
CiA 402 words and currents (JointState has no field for them).
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np

from analysis.log import Log, LogError
from contract.leg import FT_BELOW_KNEE, HIP_HEIGHT, JOINTS, SHANK, THIGH
from contract.logformat.rosmsg import MESSAGES, msg_text, ros_type, to_fields
from contract.output import atomic_folder, check_folder, current_umask
from contract.urdf import BASE_FRAME, FOOT_FRAME, SENSOR_FRAME, WORLD_FRAME, leg_urdf
from footprobe.cdr import Template, split_ns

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


# -- export -----------------------------------------------------------------------------------------------
@dataclass
class ExportReport:
    source: str
    output: str
    seconds: float = 0.0
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    left_out: dict[str, str] = field(default_factory=dict)


class _Ros:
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


def export_ros2(source: str | Path, output: str | Path, force: bool = False) -> ExportReport:
    """Write `source` (a footprobe log) as a rosbag2 folder `output` with MCAP storage."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    started = time.perf_counter()
    check_folder(output, "metadata.yaml", [source], force)  # before reading: a refused output costs no time
    report = ExportReport(str(source), str(output))
    ros = _Ros()
    with Log.open(source) as log:
        if "/session" not in log.topics and not set(log.topics) & set(TOPICS_ROS2):
            raise LogError(f"{source} has none of footprobe's topics: nothing to export")
        streams = _export_streams(log, ros, report)
        custom = {name: json.dumps(meta, sort_keys=True) for name, meta in log.metadata().items()}
        attachments = {name: log.attachment(name) for name in log.attachment_names()}
        with atomic_folder(output, "metadata.yaml", [source], force) as tmp:
            latched = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                          QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
            writer = _bag_writer(tmp)
            for key, value in custom.items():
                writer.set_custom_data(key, value)
            with writer:
                connections = {}
                for topic, typename in sorted({(s[0], s[1]) for s in streams}):
                    qos = [latched] if topic in (STATIC_TF, DESCRIPTION) else []
                    connections[topic] = writer.add_connection(topic, typename, typestore=ros.store,
                                                               offered_qos_profiles=qos)
                counts = writer.write_merged(_merged_windows([(topic, stream) for topic, _, stream in streams]),
                                             connections)
                report.per_topic = {topic: n for topic, n in counts.items() if n}
            (tmp / "metadata.yaml").write_text(with_distro((tmp / "metadata.yaml").read_text()))
            os.chmod(tmp, 0o777 & ~current_umask())  # rosbags makes the folder 0755: it follows the umask as the rest
            if attachments:
                (tmp / ATTACHMENTS_DIR).mkdir()
                for name, blob in attachments.items():
                    (tmp / ATTACHMENTS_DIR / Path(name).name).write_bytes(blob)
    report.messages = sum(report.per_topic.values())
    report.seconds = time.perf_counter() - started
    return report


def _bag_writer(path: Path) -> Any:
    """rosbags' rosbag2 writer (metadata.yaml, connections, type hashes) over Foxglove's MCAP writer as its storage.

    rosbags' own MCAP storage writes every chunk with CRC 0 and zstd frames without checksums, so a flipped byte in
    a depth image decodes to other values and nobody can tell. Foxglove's writer (the one footprobe's recorder uses)
    checks every chunk with a CRC32, and writes a message in ~1.1 us (mcap's pure-Python writer: 4.7 us, here)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    class BagWriter(Writer):
        STORAGE_PLUGINS = {StoragePlugin.MCAP: _FoxgloveStorage}  # noqa: RUF012 - rosbags' own class attribute

        def write_merged(self, windows: Iterator[list[tuple[int, int, str, bytes]]],
                         connections: dict[str, Any]) -> dict[str, int]:
            """rosbags' `write` for time-ordered windows of (time, _, topic, data), the bookkeeping done once:
            its own checks `connection in self.connections` per message, a scan of the list comparing dataclasses
            field by field (a third of an export's time); every connection here is one this writer added."""
            storage: _FoxgloveStorage = self.storage  # type: ignore[assignment]  # open: the `with` block
            logs = {topic: storage.log_function(conn) for topic, conn in connections.items()}
            counts = dict.fromkeys(connections, 0)
            for window in windows:
                for t_ns, _, topic, data in window:
                    logs[topic](bytes(data), t_ns, None)  # rosbags' serialiser gives memoryviews; bytes(bytes): no copy
                counts.update({topic: counts[topic] + n for topic, n in Counter(w[2] for w in window).items()})
                self.min_timestamp = min(self.min_timestamp, window[0][0])
                self.max_timestamp = max(self.max_timestamp, window[-1][0])
            for topic, conn in connections.items():
                self.counts[conn.id] += counts[topic]
            return counts

    return BagWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)


class _FoxgloveStorage:
    """rosbags' StorageWriter protocol (rosbags.rosbag2.writer) on foxglove-sdk's MCAP writer: profile ros2, zstd
    chunks with CRCs, the rosbag2 metadata record rosbag2's own MCAP plugin writes."""

    def __init__(self, path: Path, compression: object) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self.path = path / f"{path.name}.mcap"
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._writer = foxglove.open_mcap(str(self.path), allow_overwrite=False, context=self._context,
                                          writer_options=MCAPWriteOptions(compression=MCAPCompression.Zstd,
                                                                          profile="ros2", compression_threads=0))
        self._schemas: dict[str, Any] = {}
        self._channels: dict[int, Any] = {}
        self._logs: dict[int, Any] = {}

    def add_msgtype(self, connection: Any) -> None:
        from rosbags.interfaces import MessageDefinitionFormat

        encoding = "ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG else "ros2idl"
        self._schemas[connection.msgtype] = self._foxglove.Schema(name=connection.msgtype, encoding=encoding,
                                                                  data=connection.msgdef.data.encode())

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        channel = self._channels[connection.id] = self._foxglove.Channel(
            connection.topic, schema=self._schemas[connection.msgtype],
            message_encoding=connection.ext.serialization_format, context=self._context,
            # as rosbag2's own MCAP plugin writes them: rosbag2 reading a bare .mcap takes the hash from here
            metadata={"offered_qos_profiles": offered_qos_profiles, "topic_type_hash": connection.digest or ""})
        self._logs[connection.id] = channel.base.log  # Channel.log's type checks skipped: the data is bytes

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        self._logs[connection.id](bytes(data), timestamp, None)  # bytes of bytes is the same object: no copy

    def log_function(self, connection: Any) -> Callable[[bytes, int, None], None]:
        """The channel's (data: bytes, log_time, sink) call: foxglove's Rust log, no Python wrapper between."""
        return self._logs[connection.id]

    def close(self, version: int, metadata: str) -> None:
        self._writer.write_metadata("rosbag2", {"serialized_metadata": with_distro(metadata)})
        self._writer.close()

    def abort(self) -> None:
        self._writer.close()
        self.path.unlink(missing_ok=True)


def with_distro(yaml_text: str) -> str:
    """rosbags' rosbag2 metadata names itself as the distro (`ros_distro: rosbags`, shown by `ros2 bag info`); the
    messages are ROS 2 Jazzy's (typestore), so the bag says jazzy."""
    return re.sub(r"^(\s*)ros_distro: rosbags$", rf"\g<1>ros_distro: {ROS_DISTRO}", yaml_text, flags=re.MULTILINE)


MERGE_WINDOW_NS = 1_000_000_000  # a second of every stream at a time: ~90 k messages of the demo's log, ~10 MB


def _merged_windows(streams: list[tuple[str, Stream]]) -> Iterator[list[tuple[int, int, str, bytes]]]:
    """The streams merged in time, a window at a time: each stream's messages before the window's end, then one
    stable sort by (time, stream) of the window (C's timsort on the streams' sorted runs: a third of heapq.merge's
    cost a message). A stream's index breaks ties in time (the leg's and the camera's transforms share /tf)."""
    heads: list[tuple[int, bytes] | None] = [next(stream, None) for _, stream in streams]
    while True:
        live = [head[0] for head in heads if head is not None]
        if not live:
            return
        end = min(live) + MERGE_WINDOW_NS
        window: list[tuple[int, int, str, bytes]] = []
        for k, (topic, stream) in enumerate(streams):
            head = heads[k]
            while head is not None and head[0] < end:
                window.append((head[0], k, topic, head[1]))
                head = next(stream, None)
            heads[k] = head
        window.sort(key=_time_and_stream)
        yield window


def _time_and_stream(item: tuple[int, int, str, bytes]) -> tuple[int, int]:
    return item[0], item[1]


def _export_streams(log: Log, ros: _Ros, report: ExportReport) -> list[tuple[str, str, Stream]]:
    """Every exported topic's (bag topic, type, stream). Each stream reads its topic as the writer asks for the next
    message (a k-way merge in time): what is held is one chunk per topic, whatever the log's length."""
    out: list[tuple[str, str, Stream]] = []
    builders: dict[str, Callable[[Log, _Ros], Stream]] = {
        "/ft/wrench": _wrenches, "/drives/state": _joint_states, "/drives/command": _joint_commands,
        "/foot/pose": _poses, "/tracker/markers": _markers, "/depth/image": _images,
        "/depth/calibration": _camera_infos, "/tf": _camera_tf, "/probe/force_command": _force_commands,
    }
    for topic in log.topics:
        if topic in NOT_EXPORTED:
            report.left_out[topic] = NOT_EXPORTED[topic]
            continue
        if topic not in TOPICS_ROS2:
            report.left_out[topic] = "not a footprobe topic"
            continue
        name, typename = TOPICS_ROS2[topic]
        build = builders.get(topic)
        out.append((name, typename, build(log, ros) if build else _own_messages(log, topic, typename, ros)))
    if "/drives/state" in log.topics:  # on /tf with the camera's: the writer's time-ordered merge interleaves them
        out.append((LEG_TF, "tf2_msgs/msg/TFMessage", _leg_tf(log, ros)))
    start = log.start_ns
    out.append((STATIC_TF, "tf2_msgs/msg/TFMessage", iter([(start, _static_tf(ros, start))])))
    out.append((DESCRIPTION, "std_msgs/msg/String", iter([
        (start, ros.serialize(ros.types["std_msgs/msg/String"](leg_urdf()), "std_msgs/msg/String"))])))
    return out


def _stamp(m: Any, t_ns: int) -> tuple[int, int]:
    """A header's (sec, nanosec): the sample's own time (what a ROS user reads header.stamp as); the log time, when
    it was received, is the bag's receive time. A message without its own time: the log time."""
    ts = m.timestamp
    return (ts.seconds, ts.nanos) if ts.seconds or ts.nanos else split_ns(t_ns)


class _Templates(dict[Any, Template]):
    """Templates by message shape (frame, joint names, marker count), made as shapes appear."""

    def __init__(self, make: Callable[[Any], Template]) -> None:
        super().__init__()
        self.make = make

    def __missing__(self, key: Any) -> Template:
        self[key] = self.make(key)
        return self[key]


def _wrenches(log: Log, ros: _Ros) -> Stream:
    W, Wrench, V = ros.types["geometry_msgs/msg/WrenchStamped"], ros.types["geometry_msgs/msg/Wrench"], ros.Vector3
    shapes = _Templates(lambda frame: Template(
        partial(ros.serialize, typename="geometry_msgs/msg/WrenchStamped"),
        lambda sec, ns, fx, fy, fz, tx, ty, tz: W(ros.Header(ros.Time(sec, ns), frame),
                                                  Wrench(V(fx, fy, fz), V(tx, ty, tz))), "iI" + "d" * 6))
    for _, t, m in log.messages("/ft/wrench"):
        ts = m.timestamp
        sec, ns = (ts.seconds, ts.nanos) if ts.seconds or ts.nanos else split_ns(t)  # see _stamp
        yield t, shapes[m.frame_id]((sec, ns, m.fx, m.fy, m.fz, m.tx, m.ty, m.tz))


def _joint_template(ros: _Ros, names: tuple[str, ...]) -> Template:
    JS, n = ros.types["sensor_msgs/msg/JointState"], len(names)
    return Template(partial(ros.serialize, typename="sensor_msgs/msg/JointState"),
                    lambda sec, ns, *v: JS(ros.Header(ros.Time(sec, ns), BASE_FRAME), list(names),
                                           np.array(v[:n]), np.array(v[n:2 * n]), np.array(v[2 * n:])),
                    "iI" + "d" * 3 * n)


def _drive_ticks(log: Log, topic: str, fields: tuple[str, str, str]) -> Iterator[tuple[int, Any, list[float]]]:
    """(log time, message, its three fields' values in JOINTS order, field by field) of a topic of one
    message a tick (every joint in it); an older log of one message per joint goes through _per_tick."""
    first = next((m for _, _, m in log.messages(topic)), None)
    if first is None:
        return
    if sorted(first.joint) != sorted(JOINTS):
        times, values = _per_tick(log, topic, fields)
        for t, v in zip(times.tolist(), values, strict=True):
            yield t, None, v.T.ravel().tolist()
        return
    order: dict[tuple[str, ...], list[int]] = {}
    f0, f1, f2 = fields
    own = list(JOINTS)
    for _, t, m in log.messages(topic):
        if m.joint == own:  # footprobe's own order: the arrays as they are (a C-level compare; slices are
            yield t, m, getattr(m, f0)[:] + getattr(m, f1)[:] + getattr(m, f2)[:]  # twice as quick as unpacking)
            continue
        joints = tuple(m.joint)
        k = order.get(joints)
        if k is None:
            if sorted(joints) != sorted(JOINTS):
                raise LogError(f"{log.path}: a {topic} message at {t} has joints {list(joints)}, not "
                               f"{', '.join(JOINTS)}")
            k = order.setdefault(joints, [joints.index(j) for j in JOINTS])
        a, b, c = getattr(m, f0), getattr(m, f1), getattr(m, f2)
        i, j, n = k
        yield t, m, [a[i], a[j], a[n], b[i], b[j], b[n], c[i], c[j], c[n]]


def _joint_stream(log: Log, ros: _Ros, topic: str, fields: tuple[str, str, str]) -> Stream:
    tpl = _joint_template(ros, JOINTS)
    for t, m, values in _drive_ticks(log, topic, fields):
        yield t, tpl((*(_stamp(m, t) if m is not None else split_ns(t)), *values))


def _joint_states(log: Log, ros: _Ros) -> Stream:
    return _joint_stream(log, ros, "/drives/state", ("position", "velocity", "torque"))


def _joint_commands(log: Log, ros: _Ros) -> Stream:
    return _joint_stream(log, ros, "/drives/command", ("target_position", "target_velocity", "target_torque"))


def _poses(log: Log, ros: _Ros) -> Stream:
    PS = ros.types["geometry_msgs/msg/PoseStamped"]
    shapes = _Templates(lambda frame: Template(
        partial(ros.serialize, typename="geometry_msgs/msg/PoseStamped"),
        lambda sec, ns, x, y, z, qx, qy, qz, qw: PS(ros.Header(ros.Time(sec, ns), frame),
                                                    ros.Pose(ros.Point(x, y, z), ros.Quaternion(qx, qy, qz, qw))),
        "iI" + "d" * 7))
    for _, t, m in log.messages("/foot/pose"):
        p, q = m.pose.position, m.pose.orientation
        yield t, shapes[m.frame_id]((*_stamp(m, t), p.x, p.y, p.z, q.x, q.y, q.z, q.w))


def _markers(log: Log, ros: _Ros) -> Stream:
    """One Markers message per tracker frame (the samples of one log time), with the markers seen in it (an occluded
    one is left out, as the MOCAP4ROS2 drivers do)."""
    Ms, M = ros.types["mocap4r2_msgs/msg/Markers"], ros.types["mocap4r2_msgs/msg/Marker"]

    def make(shape: tuple[str, int]) -> Template:
        frame, n = shape
        return Template(partial(ros.serialize, typename="mocap4r2_msgs/msg/Markers"),
                        lambda sec, ns, number, *v: Ms(ros.Header(ros.Time(sec, ns), frame), number, [
                            M(USE_INDEX, v[4 * i], "", ros.Point(*v[4 * i + 1: 4 * i + 4])) for i in range(n)]),
                        "iII" + "iddd" * n)

    shapes = _Templates(make)
    frame: list[Any] = []
    for _, t, m in log.messages("/tracker/markers"):
        if frame and t != frame[0][0]:
            yield frame[0][0], _marker_frame(shapes, frame)
            frame = []
        frame.append((t, m))
    if frame:
        yield frame[0][0], _marker_frame(shapes, frame)


def _marker_frame(shapes: _Templates, samples: list[tuple[int, Any]]) -> bytes:
    t, first = samples[0]
    seen = [m for _, m in samples if m.visible]
    values: list[Any] = [*_stamp(first, t), first.frame_number]
    for m in seen:
        values += (m.marker_id, m.x, m.y, m.z)
    return shapes[(first.frame_id, len(seen))](values)


def _force_commands(log: Log, ros: _Ros) -> Stream:
    FC = ros.types[TOPICS_ROS2["/probe/force_command"][1]]
    shapes = _Templates(lambda frame: Template(
        partial(ros.serialize, typename=TOPICS_ROS2["/probe/force_command"][1]),
        lambda sec, ns, pid, fx, fy, fz: FC(ros.Header(ros.Time(sec, ns), frame), pid, fx, fy, fz), "iIIddd"))
    for _, t, m in log.messages("/probe/force_command"):
        yield t, shapes[m.frame_id]((*_stamp(m, t), m.probe_id, m.fx, m.fy, m.fz))


def _images(log: Log, ros: _Ros) -> Stream:
    Image = ros.types["sensor_msgs/msg/Image"]
    for _, t, m in log.messages("/depth/image"):
        yield t, ros.serialize(Image(ros.Header(ros.Time(*_stamp(m, t)), m.frame_id), m.height, m.width, m.encoding,
                                     0, m.step, np.frombuffer(m.data, dtype=np.uint8)), "sensor_msgs/msg/Image")


def _camera_infos(log: Log, ros: _Ros) -> Stream:
    CI, ROI = ros.types["sensor_msgs/msg/CameraInfo"], ros.types["sensor_msgs/msg/RegionOfInterest"]
    for _, t, m in log.messages("/depth/calibration"):
        yield t, ros.serialize(CI(ros.Header(ros.Time(*_stamp(m, t)), m.frame_id), m.height, m.width,
                                  m.distortion_model, np.asarray(m.D, dtype=float), np.asarray(m.K, dtype=float),
                                  np.asarray(m.R, dtype=float), np.asarray(m.P, dtype=float), 0, 0,
                                  ROI(0, 0, 0, 0, False)), "sensor_msgs/msg/CameraInfo")


def _per_tick(log: Log, topic: str, fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """An older log's per-joint drive topic as ticks: the times of the first joint's messages, and (ticks, joints,
    fields), each joint's message nearest in time (on a bus they follow the tick)."""
    s = log.series(topic, ("joint", *fields))
    joints = s["joint"].astype(str)
    ref = s["t_ns"][joints == JOINTS[0]]
    out = np.empty((len(ref), len(JOINTS), len(fields)))
    for k, name in enumerate(JOINTS):
        m = joints == name
        if not m.any():
            raise LogError(f"{log.path}: {topic} has no messages of joint {name!r}")
        t = s["t_ns"][m]
        i = np.clip(np.searchsorted(t, ref), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(ref), dtype=np.intp)
        if len(t) > 1:
            i = np.where(np.abs(t[i - 1] - ref) <= np.abs(t[i] - ref), i - 1, i)
        out[:, k, :] = np.stack([s[f][m][i] for f in fields], axis=-1)
    return ref, out


def _transform(ros: _Ros, t_ns: int, parent: str, child: str, xyz: Iterable[float], quat: Iterable[float]) -> Any:
    return ros.TransformStamped(ros.header(t_ns, parent), child,
                                ros.Transform(ros.Vector3(*xyz), ros.Quaternion(*quat)))


def _camera_tf(log: Log, ros: _Ros) -> Stream:
    TF = ros.types["tf2_msgs/msg/TFMessage"]
    for _, t, m in log.messages("/tf"):
        tfs = [_transform(ros, tf.timestamp.ToNanoseconds() or t, tf.parent_frame_id, tf.child_frame_id,
                          (tf.translation.x, tf.translation.y, tf.translation.z),
                          (tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w)) for tf in m.transforms]
        yield t, ros.serialize(TF(tfs), "tf2_msgs/msg/TFMessage")


def _about(axis: str, angle: float) -> tuple[float, float, float, float]:
    s, c = math.sin(angle / 2), math.cos(angle / 2)
    return (s, 0.0, 0.0, c) if axis == "x" else (0.0, s, 0.0, c)


LEG_CHAIN = ((BASE_FRAME, "hip", (0.0, 0.0, 0.0), "x"), ("hip", "thigh", (0.0, 0.0, 0.0), "y"),
             ("thigh", "shank", (0.0, 0.0, -THIGH), "y"))  # the movable joints: parent, child, origin, axis


def _leg_tf(log: Log, ros: _Ros) -> Stream:
    """The movable joints' transforms, as robot_state_publisher publishes them from the joint states, at
    TF_RATE_HZ (the first tick of each period)."""
    TF = ros.types["tf2_msgs/msg/TFMessage"]
    def build(*v: Any) -> Any:
        return TF([ros.TransformStamped(ros.Header(ros.Time(v[9 * i], v[9 * i + 1]), parent), child, ros.Transform(
            ros.Vector3(*v[9 * i + 2: 9 * i + 5]), ros.Quaternion(*v[9 * i + 5: 9 * i + 9])))
            for i, (parent, child, _, _) in enumerate(LEG_CHAIN)])

    tpl = Template(partial(ros.serialize, typename="tf2_msgs/msg/TFMessage"), build, ("iI" + "d" * 7) * 3)
    period = int(1e9 / TF_RATE_HZ)
    for t, angles in _tick_positions(log, period):
        sec, ns = split_ns(t)
        v: list[Any] = []
        for (_, _, origin, axis), angle in zip(LEG_CHAIN, angles, strict=True):
            v += (sec, ns, *origin, *_about(axis, angle))
        yield t, tpl(v)


def _tick_positions(log: Log, period: int) -> Iterator[tuple[int, list[float]]]:
    """(time, joint positions in JOINTS order) of the first tick of each `period` ns: a message is decoded only
    when its time starts a period (nine in ten at 100 Hz of a 1 kHz loop are not)."""
    if "/drives/state" not in log.topics:
        return
    first = next((m for _, _, m in log.messages("/drives/state")), None)
    last = None
    if first is None or sorted(first.joint) != sorted(JOINTS):  # an older log: one message per joint
        for t, _, values in _drive_ticks(log, "/drives/state", ("position", "velocity", "torque")):
            if t // period != last:
                last = t // period
                yield t, values[:3]
        return
    cls = type(first)
    for t, data in log.raw_messages("/drives/state"):
        if t // period == last:
            continue
        last = t // period
        m = cls.FromString(data)
        k = [list(m.joint).index(j) for j in JOINTS] if tuple(m.joint) != JOINTS else (0, 1, 2)
        yield t, [m.position[i] for i in k]


def _static_tf(ros: _Ros, t_ns: int) -> bytes:
    one = (0.0, 0.0, 0.0, 1.0)
    return ros.serialize(ros.types["tf2_msgs/msg/TFMessage"]([
        _transform(ros, t_ns, WORLD_FRAME, BASE_FRAME, (0, 0, HIP_HEIGHT), one),
        _transform(ros, t_ns, "shank", SENSOR_FRAME, (0, 0, -FT_BELOW_KNEE), one),
        _transform(ros, t_ns, SENSOR_FRAME, FOOT_FRAME, (0, 0, -(SHANK - FT_BELOW_KNEE)), one),
    ]), "tf2_msgs/msg/TFMessage")


def _own_messages(log: Log, topic: str, typename: str, ros: _Ros) -> Stream:
    cls = ros.types[typename]
    for _, t, m in log.messages(topic):
        frame = getattr(m, "frame_id", "")
        yield t, ros.serialize(cls(ros.Header(ros.Time(*_stamp(m, t)), frame), **to_fields(m)), typename)


def format_export(r: ExportReport) -> str:
    lines = [f"{r.output}: {r.messages} messages on {len(r.per_topic)} topics in {r.seconds:.1f} s (rosbag2, MCAP, "
             f"CDR)"]
    lines += [f"  {topic:22s} {n:9d}" for topic, n in sorted(r.per_topic.items())]
    lines += [f"  left out {topic}: {why}" for topic, why in r.left_out.items()]
    return "\n".join(lines)
