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

import heapq
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from analysis.log import Log, LogError
from contract.leg import FT_BELOW_KNEE, HIP_HEIGHT, JOINTS, SHANK, THIGH
from contract.logformat.rosmsg import MESSAGES, msg_text, ros_type, to_fields
from contract.output import atomic_folder, check_folder
from contract.urdf import BASE_FRAME, FOOT_FRAME, SENSOR_FRAME, WORLD_FRAME, leg_urdf

# mocap4r2_msgs (MOCAP4ROS2-Project/mocap4r2_msgs, Apache-2.0), as its packages define them: rosbags ships no copy
MOCAP4R2 = {
    "mocap4r2_msgs/msg/Marker": "int8 USE_NAME=0\nint8 USE_INDEX=1\nint8 USE_BOTH=2\n\nint8 id_type\n"
                                "int32 marker_index\nstring marker_name\ngeometry_msgs/Point translation\n",
    "mocap4r2_msgs/msg/Markers": "std_msgs/Header header\nuint32 frame_number\nmocap4r2_msgs/Marker[] markers\n",
}
USE_INDEX = 1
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


Stream = tuple[np.ndarray, Iterable[bytes]]  # log times and the serialised messages in that order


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
                merged = heapq.merge(*(_tagged(k, topic, times, data) for k, (topic, _, times, data)
                                       in enumerate(streams)))
                for t_ns, _, topic, data in merged:
                    writer.write(connections[topic], t_ns, data)
                    report.per_topic[topic] = report.per_topic.get(topic, 0) + 1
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

    def add_msgtype(self, connection: Any) -> None:
        from rosbags.interfaces import MessageDefinitionFormat

        encoding = "ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG else "ros2idl"
        self._schemas[connection.msgtype] = self._foxglove.Schema(name=connection.msgtype, encoding=encoding,
                                                                  data=connection.msgdef.data.encode())

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        self._channels[connection.id] = self._foxglove.Channel(
            connection.topic, schema=self._schemas[connection.msgtype],
            message_encoding=connection.ext.serialization_format, context=self._context,
            metadata={"offered_qos_profiles": offered_qos_profiles})

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        self._channels[connection.id].log(bytes(data), log_time=timestamp)

    def close(self, version: int, metadata: str) -> None:
        self._writer.write_metadata("rosbag2", {"serialized_metadata": metadata})
        self._writer.close()

    def abort(self) -> None:
        self._writer.close()
        self.path.unlink(missing_ok=True)


def _tagged(k: int, topic: str, times: np.ndarray, data: Iterable[bytes]) -> Iterator[tuple[int, int, str, bytes]]:
    """A stream's messages for the time-ordered merge; `k`, the stream's own index, breaks ties in time (the leg's and
    the camera's transforms share /tf) before the payloads would be compared."""
    for t, d in zip(times.tolist(), data, strict=True):
        yield t, k, topic, d


def _export_streams(log: Log, ros: _Ros, report: ExportReport) -> list[tuple[str, str, np.ndarray, list[bytes]]]:
    """Every exported topic's (bag topic, type, times, serialised messages), built from the log's columns."""
    out = []
    builders: dict[str, Callable[[Log, _Ros], Stream]] = {
        "/ft/wrench": _wrenches, "/drives/state": _joint_states, "/drives/command": _joint_commands,
        "/foot/pose": _poses, "/tracker/markers": _markers, "/depth/image": _images,
        "/depth/calibration": _camera_infos, "/tf": _camera_tf,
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
        times, data = build(log, ros) if build else _own_messages(log, topic, typename, ros)
        out.append((name, typename, times, list(data)))
    if "/drives/state" in log.topics:  # on /tf with the camera's: the writer's time-ordered merge interleaves them
        times, data = _leg_tf(log, ros)
        out.append((LEG_TF, "tf2_msgs/msg/TFMessage", times, list(data)))
    start = log.start_ns
    out.append((STATIC_TF, "tf2_msgs/msg/TFMessage", np.array([start]), [_static_tf(ros, start)]))
    out.append((DESCRIPTION, "std_msgs/msg/String", np.array([start]),
                [ros.serialize(ros.types["std_msgs/msg/String"](leg_urdf()), "std_msgs/msg/String")]))
    return out


def _wrenches(log: Log, ros: _Ros) -> Stream:
    s = log.series("/ft/wrench", ("frame_id", "fx", "fy", "fz", "tx", "ty", "tz"))
    W, Wrench, V = ros.types["geometry_msgs/msg/WrenchStamped"], ros.types["geometry_msgs/msg/Wrench"], ros.Vector3
    cols = [s[c].tolist() for c in ("fx", "fy", "fz", "tx", "ty", "tz")]
    data = [ros.serialize(W(ros.header(t, frame), Wrench(V(fx, fy, fz), V(tx, ty, tz))),
                          "geometry_msgs/msg/WrenchStamped")
            for t, frame, fx, fy, fz, tx, ty, tz in zip(s["t_ns"].tolist(), s["frame_id"].tolist(), *cols,
                                                        strict=True)]
    return s["t_ns"], data


def _per_tick(log: Log, topic: str, fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A per-joint drive topic as ticks: the times of the first joint's messages, and (ticks, joints, fields),
    each joint's message nearest in time (in sim all three share the tick's time; on a bus they follow it)."""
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


def _joint_msgs(ros: _Ros, times: np.ndarray, values: np.ndarray) -> list[bytes]:
    JS, names = ros.types["sensor_msgs/msg/JointState"], list(JOINTS)
    return [ros.serialize(JS(ros.header(t, BASE_FRAME), names, v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy()),
                          "sensor_msgs/msg/JointState") for t, v in zip(times.tolist(), values, strict=True)]


def _joint_states(log: Log, ros: _Ros) -> Stream:
    times, values = _per_tick(log, "/drives/state", ("position", "velocity", "torque"))
    return times, _joint_msgs(ros, times, values)


def _joint_commands(log: Log, ros: _Ros) -> Stream:
    times, values = _per_tick(log, "/drives/command", ("target_position", "target_velocity", "target_torque"))
    return times, _joint_msgs(ros, times, values)


def _poses(log: Log, ros: _Ros) -> Stream:
    cols = ("frame_id", *(f"pose.position.{a}" for a in "xyz"), *(f"pose.orientation.{a}" for a in "xyzw"))
    s = log.series("/foot/pose", cols)
    PS = ros.types["geometry_msgs/msg/PoseStamped"]
    data = [ros.serialize(PS(ros.header(t, f), ros.Pose(ros.Point(x, y, z), ros.Quaternion(qx, qy, qz, qw))),
                          "geometry_msgs/msg/PoseStamped")
            for t, f, x, y, z, qx, qy, qz, qw in zip(s["t_ns"].tolist(), *(s[c].tolist() for c in cols), strict=True)]
    return s["t_ns"], data


def _markers(log: Log, ros: _Ros) -> Stream:
    """One Markers message per tracker frame, with the markers seen in it (an occluded one is left out, as the
    MOCAP4ROS2 drivers do)."""
    s = log.series("/tracker/markers", ("frame_id", "marker_id", "x", "y", "z", "visible", "frame_number"))
    Ms, M = ros.types["mocap4r2_msgs/msg/Markers"], ros.types["mocap4r2_msgs/msg/Marker"]
    times, start = np.unique(s["t_ns"], return_index=True)
    bounds = [*start.tolist(), len(s["t_ns"])]
    ids, vis, frame_no = s["marker_id"].tolist(), s["visible"].tolist(), s["frame_number"].tolist()
    xyz, frames = np.stack([s["x"], s["y"], s["z"]], axis=-1).tolist(), s["frame_id"].tolist()
    data = []
    for k, t in enumerate(times.tolist()):
        a, b = bounds[k], bounds[k + 1]
        seen = [M(USE_INDEX, ids[i], "", ros.Point(*xyz[i])) for i in range(a, b) if vis[i]]
        data.append(ros.serialize(Ms(ros.header(t, frames[a]), frame_no[a], seen), "mocap4r2_msgs/msg/Markers"))
    return times, data


def _images(log: Log, ros: _Ros) -> Stream:
    Image, times, data = ros.types["sensor_msgs/msg/Image"], [], []
    for _, t, m in log.messages("/depth/image"):
        times.append(t)
        data.append(ros.serialize(Image(ros.header(t, m.frame_id), m.height, m.width, m.encoding, 0, m.step,
                                        np.frombuffer(m.data, dtype=np.uint8)), "sensor_msgs/msg/Image"))
    return np.asarray(times, dtype=np.int64), data


def _camera_infos(log: Log, ros: _Ros) -> Stream:
    CI, ROI = ros.types["sensor_msgs/msg/CameraInfo"], ros.types["sensor_msgs/msg/RegionOfInterest"]
    times, data = [], []
    for _, t, m in log.messages("/depth/calibration"):
        times.append(t)
        data.append(ros.serialize(CI(ros.header(t, m.frame_id), m.height, m.width, m.distortion_model,
                                     np.asarray(m.D, dtype=float), np.asarray(m.K, dtype=float),
                                     np.asarray(m.R, dtype=float), np.asarray(m.P, dtype=float), 0, 0,
                                     ROI(0, 0, 0, 0, False)), "sensor_msgs/msg/CameraInfo"))
    return np.asarray(times, dtype=np.int64), data


def _transform(ros: _Ros, t_ns: int, parent: str, child: str, xyz: Iterable[float], quat: Iterable[float]) -> Any:
    return ros.TransformStamped(ros.header(t_ns, parent), child,
                                ros.Transform(ros.Vector3(*xyz), ros.Quaternion(*quat)))


def _camera_tf(log: Log, ros: _Ros) -> Stream:
    TF, times, data = ros.types["tf2_msgs/msg/TFMessage"], [], []
    for _, t, m in log.messages("/tf"):
        tfs = [_transform(ros, tf.timestamp.ToNanoseconds() or t, tf.parent_frame_id, tf.child_frame_id,
                          (tf.translation.x, tf.translation.y, tf.translation.z),
                          (tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w)) for tf in m.transforms]
        times.append(t)
        data.append(ros.serialize(TF(tfs), "tf2_msgs/msg/TFMessage"))
    return np.asarray(times, dtype=np.int64), data


def _about(axis: str, angle: float) -> tuple[float, float, float, float]:
    s, c = math.sin(angle / 2), math.cos(angle / 2)
    return (s, 0.0, 0.0, c) if axis == "x" else (0.0, s, 0.0, c)


def _leg_tf(log: Log, ros: _Ros) -> Stream:
    """The movable joints' transforms, as robot_state_publisher publishes them from the joint states, at
    TF_RATE_HZ."""
    times, q = _per_tick(log, "/drives/state", ("position",))
    keep = np.flatnonzero(np.diff(times // int(1e9 / TF_RATE_HZ), prepend=-1) > 0)
    TF, data = ros.types["tf2_msgs/msg/TFMessage"], []
    for t, (a, f, k) in zip(times[keep].tolist(), q[keep, :, 0].tolist(), strict=True):
        data.append(ros.serialize(TF([
            _transform(ros, t, BASE_FRAME, "hip", (0, 0, 0), _about("x", a)),
            _transform(ros, t, "hip", "thigh", (0, 0, 0), _about("y", f)),
            _transform(ros, t, "thigh", "shank", (0, 0, -THIGH), _about("y", k)),
        ]), "tf2_msgs/msg/TFMessage"))
    return times[keep], data


def _static_tf(ros: _Ros, t_ns: int) -> bytes:
    one = (0.0, 0.0, 0.0, 1.0)
    return ros.serialize(ros.types["tf2_msgs/msg/TFMessage"]([
        _transform(ros, t_ns, WORLD_FRAME, BASE_FRAME, (0, 0, HIP_HEIGHT), one),
        _transform(ros, t_ns, "shank", SENSOR_FRAME, (0, 0, -FT_BELOW_KNEE), one),
        _transform(ros, t_ns, SENSOR_FRAME, FOOT_FRAME, (0, 0, -(SHANK - FT_BELOW_KNEE)), one),
    ]), "tf2_msgs/msg/TFMessage")


def _own_messages(log: Log, topic: str, typename: str, ros: _Ros) -> Stream:
    cls = ros.types[typename]
    times, data = [], []
    for _, t, m in log.messages(topic):
        times.append(t)
        frame = getattr(m, "frame_id", "")
        data.append(ros.serialize(cls(ros.header(t, frame), **to_fields(m)), typename))
    return np.asarray(times, dtype=np.int64), data


def format_export(r: ExportReport) -> str:
    lines = [f"{r.output}: {r.messages} messages on {len(r.per_topic)} topics in {r.seconds:.1f} s (rosbag2, MCAP, "
             f"CDR)"]
    lines += [f"  {topic:22s} {n:9d}" for topic, n in sorted(r.per_topic.items())]
    lines += [f"  left out {topic}: {why}" for topic, why in r.left_out.items()]
    return "\n".join(lines)
