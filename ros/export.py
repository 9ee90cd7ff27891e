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
- probe events, the force command, the session and the exploration as footprobe_msgs (logformat.rosmsg).
Left out: raw CAN frames (no ROS message holds a tick's batch; they stay in the footprobe log) and the drives'
CiA 402 words and currents (JointState has no field for them).
"""

from __future__ import annotations

import json
import os
import re
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from contract.errors import LogError
from contract.output import atomic_folder, check_folder, current_umask
from contract.urdf import leg_urdf
from logformat.reader import Log
from ros.streams import (
    camera_infos,
    camera_tf,
    force_commands,
    images,
    joint_commands,
    joint_states,
    leg_tf,
    markers,
    own_messages,
    poses,
    static_tf,
    wrenches,
)
from ros.typestore import (
    ATTACHMENTS_DIR,
    DESCRIPTION,
    LEG_TF,
    NOT_EXPORTED,
    ROS_DISTRO,
    STATIC_TF,
    TOPICS_ROS2,
    RosTypes,
    Stream,
)

ROSBAG2_VERSION: Literal[9] = 9  # metadata.yaml's format version, as rosbags writes it


# -- export -----------------------------------------------------------------------------------------------
@dataclass
class ExportReport:
    source: str
    output: str
    seconds: float = 0.0
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    left_out: dict[str, str] = field(default_factory=dict)


def export_ros2(source: str | Path, output: str | Path, force: bool = False) -> ExportReport:
    """Write `source` (a footprobe log) as a rosbag2 folder `output` with MCAP storage."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    started = time.perf_counter()
    check_folder(output, "metadata.yaml", [source], force)  # before reading: a refused output costs no time
    report = ExportReport(str(source), str(output))
    ros = RosTypes()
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

    return BagWriter(path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)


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


def _export_streams(log: Log, ros: RosTypes, report: ExportReport) -> list[tuple[str, str, Stream]]:
    """Every exported topic's (bag topic, type, stream). Each stream reads its topic as the writer asks for the next
    message (a k-way merge in time): what is held is one chunk per topic, whatever the log's length."""
    out: list[tuple[str, str, Stream]] = []
    builders: dict[str, Callable[[Log, RosTypes], Stream]] = {
        "/ft/wrench": wrenches, "/drives/state": joint_states, "/drives/command": joint_commands,
        "/foot/pose": poses, "/tracker/markers": markers, "/depth/image": images,
        "/depth/calibration": camera_infos, "/tf": camera_tf, "/probe/force_command": force_commands,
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
        out.append((name, typename, build(log, ros) if build else own_messages(log, topic, typename, ros)))
    if "/drives/state" in log.topics:  # on /tf with the camera's: the writer's time-ordered merge interleaves them
        out.append((LEG_TF, "tf2_msgs/msg/TFMessage", leg_tf(log, ros)))
    start = log.start_ns
    out.append((STATIC_TF, "tf2_msgs/msg/TFMessage", iter([(start, static_tf(ros, start))])))
    out.append((DESCRIPTION, "std_msgs/msg/String", iter([
        (start, ros.serialize(ros.types["std_msgs/msg/String"](leg_urdf()), "std_msgs/msg/String"))])))
    return out


def format_export(r: ExportReport) -> str:
    lines = [f"{r.output}: {r.messages} messages on {len(r.per_topic)} topics in {r.seconds:.1f} s (rosbag2, MCAP, "
             f"CDR)"]
    lines += [f"  {topic:22s} {n:9d}" for topic, n in sorted(r.per_topic.items())]
    lines += [f"  left out {topic}: {why}" for topic, why in r.left_out.items()]
    return "\n".join(lines)
