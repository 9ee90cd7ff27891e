"""A lab's ROS recording as a footprobe log (`footprobe import BAG -o LOG.mcap --map MAP.toml`).

BAG is a rosbag2 folder (MCAP or sqlite3 storage), a bare `.mcap` or `.db3`, or a ROS 1 `.bag`; rosbags reads all of
them (footprobe.rosbag says why rosbags). MAP.toml says which topic plays which part (`BagMap`). Everything the map
names is checked against the bag before the log is opened: the topics, their types, the joints, and the chain of
transforms from the world to the depth camera. The imported log says where it came from in its `footprobe.import`
metadata (the bag, its topics, the map).

    [topics]
    wrench = "/ati/ft"              # geometry_msgs/msg/WrenchStamped (or Wrench), sensor frame
    joint_states = "/joint_states"  # sensor_msgs/msg/JointState
    foot_pose = "/vicon/foot"       # geometry_msgs/msg/PoseStamped, world frame (or markers = ...)
    [joints]                        # footprobe's joint = the bag's joint name
    hip_abduction = "j1"
    hip_flexion = "j2"
    knee = "j3"
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from google.protobuf.message import Message
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from contract.errors import LogError
from contract.leg import FOOT_RADIUS, JOINTS, MASS_BELOW_SENSOR
from contract.logformat import wellknown as wk
from contract.logformat.messages.drive_pb2 import DriveCommands, DriveStates
from contract.logformat.messages.explore_pb2 import ExploreChoice, ExploreProgress
from contract.logformat.messages.markers_pb2 import MarkerSample
from contract.logformat.messages.probe_pb2 import ForceCommand, ProbeEvent
from contract.logformat.messages.session_pb2 import SessionInfo
from contract.logformat.messages.wrench_pb2 import Wrench
from contract.logformat.rosmsg import from_fields
from contract.output import OutputError, check_recording
from contract.pinhole import to_millimetres
from contract.probemaths import ProbeProtocol
from footprobe import cdr
from footprobe.rosbag import ATTACHMENTS_DIR, TOPICS_ROS2
from footprobe.rosbag import typestore as footprobe_typestore

# What each role accepts (ROS 1 types read as pkg/msg/Type too: rosbags names them so).
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "wrench": ("geometry_msgs/msg/WrenchStamped",),
    "joint_states": ("sensor_msgs/msg/JointState",),
    "joint_commands": ("sensor_msgs/msg/JointState",),
    "foot_pose": ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped"),
    "markers": ("mocap4r2_msgs/msg/Markers",),
    "depth": ("sensor_msgs/msg/Image",),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "tf": ("tf2_msgs/msg/TFMessage",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
    "probe_events": ("footprobe_msgs/msg/ProbeEvent",),
    "force_command": ("footprobe_msgs/msg/ForceCommand",),
    "session": ("footprobe_msgs/msg/SessionInfo",),
    "explore_choices": ("footprobe_msgs/msg/ExploreChoice",),
    "explore_progress": ("footprobe_msgs/msg/ExploreProgress",),
}
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


class TopicsMap(BaseModel):
    """Which bag topic plays which part. wrench and joint_states are required; the slip is seen in foot_pose or
    markers (without either, the labeller reads it from the forces, less precisely); the DEM needs depth,
    camera_info and tf."""

    model_config = ConfigDict(extra="forbid")

    wrench: str
    joint_states: str
    joint_commands: str | None = None
    foot_pose: str | None = None
    markers: str | None = None
    depth: str | None = None
    camera_info: str | None = None
    tf: str | None = None
    tf_static: str | None = None
    probe_events: str | None = None
    force_command: str | None = None
    session: str | None = None
    explore_choices: str | None = None
    explore_progress: str | None = None

    @model_validator(mode="after")
    def _complete(self) -> TopicsMap:
        if self.depth and not (self.camera_info and (self.tf or self.tf_static)):
            raise ValueError("depth needs camera_info and tf (or tf_static): the DEM needs the intrinsics and the pose")
        return self


class FramesMap(BaseModel):
    model_config = ConfigDict(extra="forbid")

    world: str = Field("world", description="the frame the foot pose, the markers and the DEM are in")


Degrees = Annotated[float, Field(ge=-360.0, le=360.0)]  # one turn either way: beyond it, a unit or a typo


class RigMap(BaseModel):
    """What the labeller needs of the lab's rig beyond the streams."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    ft_rotation_rpy_deg: tuple[Degrees, Degrees, Degrees] = Field(
        (0.0, 0.0, 0.0), description="the F/T sensor frame's orientation in the shank frame (roll, pitch, yaw about "
                                     "x, y, z): the wrench is turned into the shank frame at import")
    mass_below_sensor_kg: float = Field(MASS_BELOW_SENSOR, gt=0.0, lt=10.0,
                                        description="what the sensor carries: the lower shank and the foot")
    foot_radius_m: float = Field(FOOT_RADIUS, gt=0.0, description="the ball foot's radius")

    @field_validator("foot_radius_m")
    @classmethod
    def _our_ball(cls, v: float) -> float:
        if abs(v - FOOT_RADIUS) > 1e-6:
            raise ValueError(f"footprobe's analysis models a {FOOT_RADIUS * 100:g} cm ball "
                             f"(contract.leg.FOOT_RADIUS); a {v * 100:g} cm one is not supported yet")
        return v


class BagMap(BaseModel):
    """MAP.toml: topics, joint names, frames, rig geometry, and the probing protocol's thresholds."""

    model_config = ConfigDict(extra="forbid")

    topics: TopicsMap
    joints: dict[str, str] = Field(default_factory=lambda: {j: j for j in JOINTS})
    frames: FramesMap = Field(default_factory=FramesMap)
    rig: RigMap = Field(default_factory=RigMap)
    protocol: ProbeProtocol | None = Field(None, description="the protocol the probes ran with (its thresholds "
                                                             "label them); the bag's own, else footprobe's defaults")
    terrain: str = Field("", description="a name for the terrain, kept in the log")

    @field_validator("joints")
    @classmethod
    def _every_joint(cls, v: dict[str, str]) -> dict[str, str]:
        if set(v) != set(JOINTS):
            unknown, missing = [k for k in v if k not in JOINTS], [j for j in JOINTS if j not in v]
            got = (f"unknown {_few(unknown)}" if unknown else "") + ("; " if unknown and missing else "") + \
                  (f"missing {', '.join(missing)}" if missing else "")
            raise ValueError(f"[joints] must name exactly {', '.join(JOINTS)} (footprobe's joint = the bag's name); "
                             f"{got}")
        if len(set(v.values())) != len(v):
            raise ValueError("[joints]: two footprobe joints map to the same bag joint")
        return v


def _few(names: list[str], n: int = 3) -> str:
    """The first `n` names (each cut to 40 characters) and how many there are: an error line stays one line."""
    shown = ", ".join(repr(k if len(k) <= 40 else k[:40] + "...") for k in names[:n])
    return shown + (f" and {len(names) - n} more ({len(names)} in all)" if len(names) > n else "")


# The map of a bag `footprobe export` wrote: its topic names.
EXPORT_MAP = BagMap(topics=TopicsMap(
    wrench=TOPICS_ROS2["/ft/wrench"][0], joint_states=TOPICS_ROS2["/drives/state"][0],
    joint_commands=TOPICS_ROS2["/drives/command"][0], foot_pose=TOPICS_ROS2["/foot/pose"][0],
    markers=TOPICS_ROS2["/tracker/markers"][0], depth=TOPICS_ROS2["/depth/image"][0],
    camera_info=TOPICS_ROS2["/depth/calibration"][0], tf=TOPICS_ROS2["/tf"][0], tf_static="/tf_static",
    probe_events=TOPICS_ROS2["/probe/events"][0], force_command=TOPICS_ROS2["/probe/force_command"][0],
    session=TOPICS_ROS2["/session"][0], explore_choices=TOPICS_ROS2["/explore/choices"][0],
    explore_progress=TOPICS_ROS2["/explore/progress"][0]))


def load_map(path: str | Path) -> BagMap:
    """MAP.toml as a BagMap; one-line errors (a TOML syntax error, an unknown key, a missing topic)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise LogError(f"cannot read the map {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise LogError(f"{path}: not UTF-8 text (byte {exc.start}): a MAP.toml is TOML, which is UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise LogError(f"{path}: not TOML: {exc}") from None
    try:
        return BagMap.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p)[:40] for p in err["loc"]) or "map"
        more = f" (and {exc.error_count() - 1} more errors)" if exc.error_count() > 1 else ""
        raise LogError(f"{path}: {where}: {err['msg']}{more}") from None


# -- import ----------------------------------------------------------------------------------------------------
@dataclass
class ImportReport:
    source: str
    output: str
    seconds: float = 0.0
    read: dict[str, int] = field(default_factory=dict)  # bag topic -> messages read
    written: dict[str, int] = field(default_factory=dict)  # footprobe topic -> messages written
    checks: dict[str, str] = field(default_factory=dict)  # what the bag's storage let be checked, and what not
    warnings: list[str] = field(default_factory=list)  # said once each, on stderr, and kept in the log


def import_inputs(source: Path, map_path: str | Path | None) -> list[Path]:
    """What an import reads, none of which it may write: the bag (a folder and every file in it, or one file) and
    the map. An output inside the bag's folder is refused too: rosbag2 tools would take it for part of the bag."""
    files = [source, *(sorted(p for p in source.rglob("*") if p.is_file()) if source.is_dir() else [])]
    return [*files, *([Path(map_path)] if map_path else [])]


def _verify_storage(path: Path, report: ImportReport) -> None:
    """Every chunk of the bag's MCAP files against its CRC, before anything is read: rosbags does not check them, and
    a flipped byte in a chunk would otherwise import as other values. rosbag2's and footprobe's writers set the
    CRCs; rosbags' writer does not: such chunks are checked by their decompressed size only, and the report says
    so (`checks`, and once in `warnings`). sqlite3 and ROS 1 storage have no checksums at all."""
    from analysis.log import Log

    files = _mcap_files(path)
    chunks = unchecked = 0
    for f in files:
        with Log.open(f) as log:
            chunks += log.verify()
            unchecked += log.chunks_without_crc()
    if not files:
        report.checks["storage_crc"] = "none: the storage (sqlite3 or ROS 1) has no checksums"
        return
    report.checks["storage_crc"] = f"{chunks - unchecked} of {chunks} chunks checked by their CRC"
    if unchecked:
        report.warnings.append(
            f"{path}: {unchecked} of {chunks} chunks carry no CRC (the writer left them 0): a changed byte in them "
            "cannot be detected, only a wrong size or a non-finite value")


def _reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader, AnyReaderError

    if not path.exists():
        raise LogError(f"{path} does not exist")
    _check_metadata_file(path)
    try:
        reader = AnyReader([path], default_typestore=footprobe_typestore())
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise LogError(f"{path} is not a bag rosbags can read: {exc}{_hint(path)}") from None
    return reader


# a rosbag2 metadata.yaml is kB (ours, with footprobe's records, ~10 kB); YAML parses at ~3 s a MB
METADATA_LIMIT = 4 * 2**20


def _check_metadata_file(path: Path) -> None:
    """A rosbag2 folder's metadata.yaml within METADATA_LIMIT: parsing one grows with its size, so a huge one (a
    wrong file, or a damaged one) is refused before it is read, not minutes later."""
    meta = path / "metadata.yaml"
    if path.is_dir() and meta.is_file() and meta.stat().st_size > METADATA_LIMIT:
        raise LogError(f"{meta} is {meta.stat().st_size / 2**20:.0f} MB; a rosbag2 metadata.yaml is a few kB (at "
                       f"most {METADATA_LIMIT // 2**20} MB here): it is not one{_data_files_hint(path)}")


def _data_files_hint(path: Path) -> str:
    data = sorted([*path.glob("*.mcap"), *path.glob("*.db3")]) if path.is_dir() else []
    return f"; its data file imports on its own: `footprobe import {data[0]} ...`" if data else ""


def _hint(path: Path) -> str:
    """What to do about a bag rosbags cannot open: its folder's metadata.yaml missing or garbled (the data file
    imports on its own), or an MCAP file cut short (`recover` saves what is readable)."""
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        return f" (the folder has no metadata.yaml){_data_files_hint(path)}"
    mcap = next(iter(sorted(path.glob("*.mcap"))), path) if path.is_dir() else path
    if mcap.suffix == ".mcap" and mcap.is_file() and not _ends_with_magic(mcap):
        return (f"; {mcap.name} is a recording cut short: `footprobe recover {mcap} -o FIXED.mcap` saves what is "
                f"readable, and FIXED.mcap imports")
    if path.is_dir():
        return f" (its metadata.yaml is damaged or not rosbag2's){_data_files_hint(path)}"
    return ""


def _ends_with_magic(path: Path) -> bool:
    """An MCAP file that was closed ends with the magic bytes its writer wrote last."""
    magic = b"\x89MCAP0\r\n"
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 2 * len(magic):
            return False
        f.seek(-len(magic), 2)
        return f.read() == magic


def _bag_map(path: Path, bag_map: BagMap | None, reader: Any) -> tuple[BagMap, set[str]]:
    """The map to use and the roles it fills. Without a map: a bag `footprobe export` wrote (its topics)."""
    topics = {c.topic for c in reader.connections}
    if bag_map is not None:
        roles = {role for role, topic in bag_map.topics.model_dump().items() if topic}
        return bag_map, roles
    if EXPORT_MAP.topics.wrench not in topics or EXPORT_MAP.topics.joint_states not in topics:
        raise LogError(f"{path} is not a bag footprobe exported (no {EXPORT_MAP.topics.wrench} and "
                       f"{EXPORT_MAP.topics.joint_states}): give --map MAP.toml")
    roles = {role for role, topic in EXPORT_MAP.topics.model_dump().items() if topic and topic in topics}
    return EXPORT_MAP, roles


def check_bag(path: Path, bag_map: BagMap, roles: set[str], reader: Any) -> dict[str, Any]:
    """Every mapped topic exists with a type that fits its role; joints and frames are there. {role: connection}."""
    by_topic: dict[str, Any] = {}
    for c in reader.connections:
        by_topic.setdefault(c.topic, c)
    out = {}
    for role in sorted(roles):
        topic = getattr(bag_map.topics, role)
        if topic not in by_topic:
            raise LogError(f"{path}: no topic {topic!r} (the map's {role}); the bag has "
                           f"{', '.join(sorted(by_topic))}")
        msgtype = _full_type(by_topic[topic].msgtype)
        if msgtype not in ROLE_TYPES[role]:
            raise LogError(f"{path}: {topic} is {msgtype}, which cannot be the {role} "
                           f"(it takes {' or '.join(ROLE_TYPES[role])})")
        out[role] = by_topic[topic]
    if _first(reader, out["wrench"]) is None:  # required: without it there is no probe to find
        raise LogError(f"{path}: {bag_map.topics.wrench} has no messages (the map's wrench)")
    _check_joints(path, bag_map, out, reader)
    return out


def _full_type(name: str) -> str:
    """pkg/msg/Type, also for a schema named pkg/Type (ROS 1 style, as some MCAP writers name them)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _first(reader: Any, connection: Any) -> Any | None:
    for conn, _, raw in reader.messages(connections=[connection]):
        return reader.deserialize(raw, conn.msgtype)
    return None


def _check_joints(path: Path, bag_map: BagMap, conns: dict[str, Any], reader: Any) -> None:
    msg = _first(reader, conns["joint_states"])
    if msg is None:
        raise LogError(f"{path}: {bag_map.topics.joint_states} has no messages")
    missing = [name for name in bag_map.joints.values() if name not in msg.name]
    if missing:
        raise LogError(f"{path}: {bag_map.topics.joint_states} has no joint {', '.join(missing)} (its joints: "
                       f"{', '.join(msg.name)}); fix [joints] in the map")


class _TfTree:
    """The bag's transforms, to find the world -> camera pose at a depth frame's time (latest at or before, per
    edge; a static edge at any time). Small: the depth camera's chain is all that is asked."""

    def __init__(self) -> None:
        # child -> (parent, times, (x, y, z, qx, qy, qz, qw)): kept as read, a matrix made only where looked up
        self.edges: dict[str, tuple[str, list[int], list[tuple[float, ...]]]] = {}

    def add(self, tf_msg: Any, static: bool) -> None:
        for tf in tf_msg.transforms:
            tr, q = tf.transform.translation, tf.transform.rotation
            self.add_one(_stamp(tf.header), tf.header.frame_id, tf.child_frame_id, (tr.x, tr.y, tr.z, q.x, q.y, q.z,
                                                                                    q.w), static)

    def add_cdr(self, data: bytes, static: bool) -> None:
        for t, parent, child, values in cdr.tf_message(data):
            self.add_one(t, parent, child, values, static)

    def add_one(self, t: int, parent: str, child: str, values: tuple[float, ...], static: bool) -> None:
        _, times, poses = self.edges.setdefault(child.lstrip("/"), (parent.lstrip("/"), [], []))
        times.append(-1 if static else t)
        poses.append(values)

    def lookup(self, world: str, frame: str, t_ns: int) -> np.ndarray | None:
        T, node, seen = np.eye(4), frame, set()
        while node != world:
            if node not in self.edges or node in seen:
                return None
            seen.add(node)
            parent, times, poses = self.edges[node]
            i = int(np.searchsorted(times, t_ns, side="right")) - 1 if times[0] != -1 else len(times) - 1
            if i < 0:
                i = 0  # a pose that starts just after the frame: the first one
            x, y, z, *q = poses[i]
            edge = np.eye(4)
            edge[:3, :3] = _quat_matrix(*q)
            edge[:3, 3] = (x, y, z)
            T, node = edge @ T, parent
        return T


def _quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rpy_matrix(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    r, p, y = np.radians(rpy_deg)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _depth_tree(path: Path, bag_map: BagMap, conns: dict[str, Any], reader: Any) -> _TfTree | None:
    """The transforms, read before anything is written, and the check that the camera's frame is in them."""
    if "depth" not in conns:
        return None
    tree = _TfTree()
    for role in ("tf_static", "tf"):
        if role in conns:
            ros2 = getattr(conns[role].ext, "serialization_format", None) == "cdr"
            for _, raw in _topic_messages(reader, path, conns[role]):
                if ros2 and raw[:2] == cdr.CDR_LE:
                    tree.add_cdr(raw, static=role == "tf_static")
                else:
                    tree.add(reader.deserialize(raw, conns[role].msgtype), static=role == "tf_static")
    image = _first(reader, conns["depth"])
    if image is None:
        raise LogError(f"{path}: {bag_map.topics.depth} has no messages")
    if image.encoding not in DEPTH_ENCODINGS:
        raise LogError(f"{path}: {bag_map.topics.depth} is {image.encoding!r}; depth must be one of "
                       f"{', '.join(DEPTH_ENCODINGS)}")
    frame = image.header.frame_id.lstrip("/")
    t = image.header.stamp.sec * 1_000_000_000 + image.header.stamp.nanosec
    if tree.lookup(bag_map.frames.world, frame, t) is None:
        known = sorted({*tree.edges, *(e[0] for e in tree.edges.values())})
        raise LogError(f"{path}: no transform from {bag_map.frames.world!r} to the depth frame {frame!r} on "
                       f"{bag_map.topics.tf or bag_map.topics.tf_static}; frames: {', '.join(known) or 'none'}")
    return tree


def import_bag(source: str | Path, output: str | Path, bag_map: BagMap | None = None, map_path: str | None = None,
               force: bool = False, command: str = "") -> ImportReport:
    """Write the bag `source` as the footprobe log `output`."""
    from rig.recorder import Recorder

    started = time.perf_counter()
    source, output = Path(source), Path(output)
    report = ImportReport(str(source), str(output))
    if source.is_dir() and output.resolve().is_relative_to(source.resolve()):
        raise OutputError(f"{output} is inside the bag {source}: write the log outside the bag's folder")
    check_recording(output, force, import_inputs(source, map_path))  # before reading: a refused one costs no time
    _verify_storage(source, report)
    reader = _reader(source)
    try:
        with _damage_is_an_error(source):
            bag_map, roles = _bag_map(source, bag_map, reader)
            conns = check_bag(source, bag_map, roles, reader)
            tree = _depth_tree(source, bag_map, conns, reader)
            custom = _custom_data(source)
            session = _session(reader, conns, bag_map, command)
        with Recorder(output, session=session, force=force) as rec:
            try:
                _metadata(rec, custom, bag_map, map_path is not None)
                if "footprobe.import" in custom:  # an imported log exported again: its first import stays on record
                    rec.add_metadata(rec.unique_metadata_name("footprobe.import"), custom["footprobe.import"])
                for name, data in _attachments(source):
                    rec.attach(name, data, "application/json" if name.endswith(".json") else
                               "application/octet-stream")
                convert = _Converter(bag_map, tree)
                with _damage_is_an_error(source):
                    _copy(reader, source, conns, convert, rec, report, receive_time=bag_map is EXPORT_MAP)
                if convert.no_return:
                    report.checks["depth_no_return"] = (
                        f"{convert.no_return} 32FC1 pixels without a return (NaN, inf, <= 0, or beyond 65.535 m: "
                        f"{convert.beyond}) written as 0")
                rec.add_metadata("footprobe.import", {
                    "bag": str(source.resolve()), "map": map_path or "(the export's topics)",
                    "map_json": bag_map.model_dump_json(), "command": command,
                    "topics": json.dumps({role: getattr(bag_map.topics, role) for role in sorted(conns)}),
                    "checks": json.dumps(report.checks), "warnings": json.dumps(report.warnings),
                })
                rec.hand_over_rows()
                report.written = dict(rec.written)
            except BaseException:
                rec.discard()  # a bag read in part is no log: the target stays as it was
                raise
    finally:
        reader.close()
    report.seconds = time.perf_counter() - started
    return report


def _topic_messages(reader: Any, source: Path, conn: Any) -> Iterator[tuple[int, bytes]]:
    """One connection's (receive time, payload) in time order. MCAP storage is read with footprobe's reader (its
    chunks CRC-checked, as _verify_storage did, and ~4x quicker than rosbags' pure-Python MCAP parser), a split
    bag's files one after the other; other storage, or a topic on two channels of a file, with rosbags'."""
    from analysis.log import Log

    files = _mcap_files(source)
    logs = [Log.open(f) for f in files]
    try:
        if not logs or any(sum(ch.topic == conn.topic for ch in log.summary.channels.values()) > 1 for log in logs):
            for _, t, raw in reader.messages(connections=[conn]):
                yield t, raw
            return
        for log in logs:
            if conn.topic in log.topics:
                yield from log.raw_messages(conn.topic)
    finally:
        for log in logs:
            log.close()


def _mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob("*.mcap")) if path.is_dir() else [path] if path.suffix == ".mcap" else []


def _copy(reader: Any, source: Path, conns: dict[str, Any], convert: _Converter, rec: Any, report: ImportReport,
          receive_time: bool) -> None:
    """Every mapped message, topic by topic (in a topic, in time order: the log is indexed by time, and nothing a
    topic becomes depends on another's), converted and written: each stamped with its header's time (the
    sample's), logged at that time, or with `receive_time` at the bag's receive time. A footprobe export's receive
    times are the log times it was made from; a lab's recorder's are its subscriptions' arrival times, later than
    the samples by the ROS graph's jitter, so there the header is the better clock."""
    by_id = {c.id: role for role, c in sorted(conns.items()) if role not in ("tf", "tf_static", "session")}
    convert.attach(rec, receive_time)
    fast = convert.cdr_handlers({role: conns[role] for role in by_id.values()})
    for cid, role in by_id.items():
        conn = conns[role]
        n = _copy_topic(reader, source, conn, role, fast.get(cid), convert, rec, receive_time)
        report.read[conn.topic] = report.read.get(conn.topic, 0) + n


def _copy_topic(reader: Any, source: Path, conn: Any, role: str, handler: Callable[[bytes, int], list] | None,
                convert: _Converter, rec: Any, receive_time: bool) -> int:
    """One connection's messages converted and written (see _copy); how many there were."""
    n = 0
    for bag_ns, raw in _topic_messages(reader, source, conn):
        n += 1
        try:
            if handler is not None and raw[:2] == cdr.CDR_LE:
                converted = handler(raw, bag_ns)
            else:
                converted = convert(role, reader.deserialize(raw, conn.msgtype))
        except LogError:
            raise
        except Exception as exc:
            raise LogError(f"message {n} on {conn.topic} does not decode as {conn.msgtype}: {exc}") from exc
        for topic, out, t_ns in converted:
            if receive_time and t_ns != bag_ns and out.DESCRIPTOR.fields_by_name.get("timestamp"):
                out.timestamp.seconds, out.timestamp.nanos = divmod(t_ns, 1_000_000_000)
                t_ns = bag_ns
            rec.write(topic, out, t_ns)
    return n


@contextlib.contextmanager
def _damage_is_an_error(source: Path) -> Iterator[None]:
    """Whatever a damaged bag makes rosbags (or the decompressors, or struct) raise becomes one LogError naming it."""
    try:
        yield
    except LogError as exc:
        if str(exc).startswith(str(source)):
            raise
        raise LogError(f"{source}: {exc}") from None
    except (KeyboardInterrupt, SystemExit, MemoryError):
        raise
    except Exception as exc:
        raise LogError(f"{source} cannot be read to the end ({type(exc).__name__}: {exc}); it is damaged or "
                       f"truncated") from exc


def _metadata(rec: Any, custom: dict[str, dict[str, str]], bag_map: BagMap, mapped: bool) -> None:
    """The log's metadata: what the exported bag kept (the recorder writes its own software and recorder records),
    then the protocol, terrain and leg, from the map where it says so, else from the bag, else the defaults."""
    own = {"footprobe.recorder", "footprobe.software", "footprobe.config", "footprobe.import"}
    decided = {"footprobe.protocol": bag_map.protocol is not None, "footprobe.terrain": bool(bag_map.terrain),
               "footprobe.leg": mapped}
    for name, meta in custom.items():
        if name.startswith("footprobe.") and name not in own and not decided.get(name, False):
            rec.add_metadata(name, meta)
    if "footprobe.protocol" not in custom or decided["footprobe.protocol"]:
        rec.add_metadata("footprobe.protocol", {"json": (bag_map.protocol or ProbeProtocol()).model_dump_json()})
    if decided["footprobe.terrain"]:
        rec.add_metadata("footprobe.terrain", {"name": bag_map.terrain})
    if "footprobe.leg" not in custom or mapped:
        rec.add_metadata("footprobe.leg", {"mass_below_sensor_kg": repr(bag_map.rig.mass_below_sensor_kg)})


def _custom_data(source: Path) -> dict[str, dict[str, str]]:
    """The footprobe metadata `footprobe export` kept in metadata.yaml's custom_data."""
    meta = source / "metadata.yaml"
    if not meta.is_file():
        return {}
    from ruamel.yaml import YAML

    info = (YAML(typ="safe").load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
    out = {}
    for key, value in (info.get("custom_data") or {}).items():
        try:
            data = json.loads(value)
        except (TypeError, ValueError):
            continue
        if isinstance(data, dict) and all(isinstance(v, str) for v in data.values()):
            out[key] = data
    return out


def _attachments(source: Path) -> Iterator[tuple[str, bytes]]:
    folder = source / ATTACHMENTS_DIR if source.is_dir() else None
    if folder is not None and folder.is_dir():
        for p in sorted(folder.iterdir()):
            yield p.name, p.read_bytes()


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _session(reader: Any, conns: dict[str, Any], bag_map: BagMap, command: str) -> SessionInfo:
    """The bag's own session (a footprobe export), else one that says it was imported."""
    if "session" in conns:
        msg = _first(reader, conns["session"])
        if msg is not None:
            fields = {k: getattr(msg, k) for k in ("session_id", "software_version", "git_commit", "rig_kind",
                                                   "terrain", "command", "hostname", "schema_version", "seed")}
            return from_fields(SessionInfo, fields, _stamp(msg.header))
    # stamped at the bag's first message, so the log spans the bag's time (not the import's wall clock)
    session = SessionInfo(rig_kind="imported", terrain=bag_map.terrain, command=command)
    session.timestamp.FromNanoseconds(_first_stamp(reader, conns, receive_time=bag_map is EXPORT_MAP))
    return session


def _first_stamp(reader: Any, conns: dict[str, Any], receive_time: bool) -> int:
    """The earliest time the log will have of the mapped topics, the bag's start as the import sees it: their
    first messages' header stamps (see _copy), or with `receive_time` their times in the bag."""
    firsts = []
    for c in conns.values():
        for conn, t, raw in itertools.islice(reader.messages(connections=[c]), 1):
            msg = None if receive_time else reader.deserialize(raw, conn.msgtype)
            firsts.append(_stamp(msg.header) if msg is not None and hasattr(msg, "header") else t)
    return min(firsts, default=int(reader.start_time))


DriveKind = tuple[str, type[DriveStates | DriveCommands], tuple[str, str, str]]  # topic, message, its 3 fields
STATE: DriveKind = ("/drives/state", DriveStates, ("position", "velocity", "torque"))
COMMAND: DriveKind = ("/drives/command", DriveCommands, ("target_position", "target_velocity", "target_torque"))


@cache
def _zero_fields(message: str, fields: tuple[str, ...]) -> tuple[str, ...]:
    """The repeated fields of a drives message (by full name) a JointState does not fill."""
    cls = {c.DESCRIPTOR.full_name: c for c in (DriveStates, DriveCommands)}[message]
    return tuple(f.name for f in cls.DESCRIPTOR.fields
                 if f.is_repeated and f.name not in (*fields, "node_id", "joint"))


class _Converter:
    """One bag message -> the footprobe messages it becomes, with their times (the recorder stamps the messages
    with those times: cheaper than setting each timestamp here)."""

    def __init__(self, bag_map: BagMap, tree: _TfTree | None) -> None:
        self.map = bag_map
        self.tree = tree
        self.bag_joint = {name: k for k, name in enumerate(bag_map.joints[j] for j in JOINTS)}
        self.plans: dict[tuple[str, ...], tuple[list[int], list[int]]] = {}
        self.joint_reader = cdr.JointStateReader()
        self.last_names: object = None
        self.last_plan: tuple[list[int], list[int]] = ([], [])
        self.R = _rpy_matrix(bag_map.rig.ft_rotation_rpy_deg)
        self.rotate = not np.allclose(self.R, np.eye(3))
        self.marker_ids: dict[tuple[int, str], int] = {}
        self.seq = 0
        self.frames = 0
        self.no_return = 0  # 32FC1 depth pixels without a return (NaN, inf, <= 0, beyond 16UC1's 65.535 m)
        self.beyond = 0  # of those, finite positive depths beyond 65.535 m: not a distance any depth camera measures
        self.handlers = {
            "wrench": self._wrench, "joint_states": self._joint_states, "joint_commands": self._joint_commands,
            "foot_pose": self._foot_pose, "markers": self._markers, "depth": self._depth,
            "camera_info": self._camera_info, "probe_events": self._own(ProbeEvent, "/probe/events"),
            "force_command": self._own(ForceCommand, "/probe/force_command"),
            "explore_choices": self._own(ExploreChoice, "/explore/choices"),
            "explore_progress": self._own(ExploreProgress, "/explore/progress"),
        }

    def __call__(self, role: str, msg: Any) -> list[tuple[str, Any, int]]:
        return self.handlers[role](msg)

    def attach(self, rec: Any, receive_time: bool) -> None:
        """Write the volume of a bag through the recorder's rows (`Recorder.rows`: a fifth of a protobuf
        object's cost), each at its header's stamp, logged then or, with `receive_time`, at the bag's time."""
        self.rec, self.receive_time = rec, receive_time
        joints = {"node_id": [k + 1 for k in range(len(JOINTS))], "joint": list(JOINTS)}
        self.rows = {"/ft/wrench": rec.rows("/ft/wrench", Wrench, {"frame_id": "ft_sensor"}),
                     STATE[0]: rec.rows(STATE[0], DriveStates, joints, len(JOINTS)),
                     COMMAND[0]: rec.rows(COMMAND[0], DriveCommands, joints, len(JOINTS))}
        self.frame_rows: dict[str, tuple[str, Any]] = {}  # topic -> (its frame, its rows): one frame per topic

    def cdr_handlers(self, conns: dict[str, Any]) -> dict[int, Callable[[bytes, int], list[tuple[str, Any, int]]]]:
        """{connection id: handler of its raw CDR payloads} for the roles footprobe.cdr reads (the volume of a
        bag); the other roles, and ROS 1 payloads, are rosbags' to deserialise first."""
        raw = {"wrench": self._wrench_cdr, "joint_states": self._joint_states_cdr,
               "joint_commands": self._joint_commands_cdr, "markers": self._markers_cdr,
               "force_command": self._force_command_cdr}
        out: dict[int, Callable[[bytes, int], list[tuple[str, Any, int]]]] = {}
        for role, conn in conns.items():
            if getattr(conn.ext, "serialization_format", None) != "cdr":
                continue
            if role == "foot_pose":
                out[conn.id] = self._pose_cdr if _full_type(conn.msgtype).endswith("PoseStamped") else \
                    self._transform_cdr
            elif role in raw:
                out[conn.id] = raw[role]
        return out

    # -- the wrench
    def _wrench(self, m: Any) -> list[tuple[str, Any, int]]:
        f, tq = m.wrench.force, m.wrench.torque
        return self._wrench_values(_stamp(m.header), (f.x, f.y, f.z, tq.x, tq.y, tq.z))

    def _wrench_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        t, _, v = cdr.wrench_stamped(data)
        v = self._in_shank(t, v)
        self.rows["/ft/wrench"].append(t, v, (0, self.seq, self.seq, False), bag_ns if self.receive_time else t)
        return []

    def _wrench_values(self, t: int, v: tuple[float, ...]) -> list[tuple[str, Any, int]]:
        fx, fy, fz, tx, ty, tz = self._in_shank(t, v)
        out = Wrench(frame_id="ft_sensor", fx=fx, fy=fy, fz=fz, tx=tx, ty=ty, tz=tz, rdt_sequence=self.seq,
                     ft_sequence=self.seq)
        return [("/ft/wrench", out, t)]

    def _in_shank(self, t: int, v: tuple[float, ...]) -> tuple[float, ...]:
        """A wrench (force, torque) in the shank frame, checked finite, and the next sequence number taken."""
        if self.rotate:
            v = (*(self.R @ v[:3]).tolist(), *(self.R @ v[3:]).tolist())
        if not math.isfinite(sum(v)) and not all(math.isfinite(x) for x in v):  # a sum of huge ones can overflow
            raise LogError(f"a wrench at {t} ns is not finite: {v}")
        self.seq += 1
        return v

    # -- the joints
    def _joint_states(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._drives(_stamp(m.header), m.name, m.position, m.velocity, m.effort, STATE)

    def _joint_commands(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._drives(_stamp(m.header), m.name, m.position, m.velocity, m.effort, COMMAND)

    def _joint_states_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._drive_rows(*self.joint_reader(data), STATE, bag_ns)

    def _joint_commands_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._drive_rows(*self.joint_reader(data), COMMAND, bag_ns)

    def _drive_rows(self, t: int, names: Any, pos: Any, vel: Any, eff: Any, kind: DriveKind,
                    bag_ns: int) -> list[tuple[str, Any, int]]:
        """A JointState with every joint: a row, as _drives would make its message; else _drives."""
        index = self._plan_for(names)[0]
        if len(index) != len(JOINTS) or len(pos) <= max(index):
            return self._drives(t, names, pos, vel, eff, kind)
        a, b, c = index
        values = [pos[a], pos[b], pos[c]]
        if not math.isfinite(values[0] + values[1] + values[2]):  # NaN and inf carry through a sum
            return self._drives(t, names, pos, vel, eff, kind)  # its error names the joint
        n = max(index)
        for column in (vel, eff):  # a JointState may leave velocity or effort empty: zeros
            values += [column[a], column[b], column[c]] if len(column) > n else \
                [float(column[i]) if len(column) > i else 0.0 for i in index]
        values += (0.0, 0.0, 0.0)  # current
        ints = (0,) * (9 if kind is STATE else 6)  # statusword, mode, error code; controlword, mode
        self.rows[kind[0]].append(t, values, ints, bag_ns if self.receive_time else t)
        return []

    def _plan_for(self, names: Any) -> tuple[list[int], list[int]]:
        """For a JointState's names: the bag indices of the mapped joints present, in footprobe's joint order
        (what readers index by position), and their footprobe indices; made once per list of names."""
        if names is self.last_names:  # the JointStateReader's list, again: the same shape
            return self.last_plan
        key = tuple(names)
        plan = self.plans.get(key)
        if plan is None:
            found = sorted((k, i) for i, name in enumerate(key) if (k := self.bag_joint.get(name)) is not None)
            plan = self.plans[key] = [i for _, i in found], [k for k, _ in found]
        self.last_names, self.last_plan = names, plan
        return plan

    def _drives(self, t: int, names: Any, pos: Any, vel: Any, eff: Any, kind: DriveKind) -> list[tuple[str, Any, int]]:
        """One message of the mapped joints the JointState has (none: nothing): its position, velocity and effort
        in the kind's fields, every other array zeros (a reader takes arrays of one length)."""
        index, ks = self._plan_for(names)
        if not index:
            return []
        position = [float(pos[i]) if len(pos) > i else math.nan for i in index]
        if not all(math.isfinite(x) for x in position):
            bad = next(i for i, x in zip(index, position, strict=True) if not math.isfinite(x))
            raise LogError(f"a joint state at {t} ns has no finite position for {names[bad]!r}")
        velocity = [float(vel[i]) if len(vel) > i else 0.0 for i in index]
        effort = [float(eff[i]) if len(eff) > i else 0.0 for i in index]
        topic, cls, fields = kind
        zeros = [0] * len(index)
        arrays: dict[str, Any] = {fields[0]: position, fields[1]: velocity, fields[2]: effort}
        arrays |= {name: zeros for name in _zero_fields(cls.DESCRIPTOR.full_name, fields)}
        msg = cls(node_id=[k + 1 for k in ks], joint=[JOINTS[k] for k in ks], **arrays)
        return [(topic, msg, t)]

    # -- the tracking
    def _foot_pose(self, m: Any) -> list[tuple[str, Any, int]]:
        if hasattr(m, "pose"):
            p, q = m.pose.position, m.pose.orientation
        else:  # TransformStamped
            p, q = m.transform.translation, m.transform.rotation
        return self._pose_values(_stamp(m.header), m.header.frame_id, (p.x, p.y, p.z, q.x, q.y, q.z, q.w))

    def _pose_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._pose_values(*cdr.pose_stamped(data))

    def _transform_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._pose_values(*cdr.transform_stamped(data))

    def _pose_values(self, t: int, frame: str, v: tuple[float, ...]) -> list[tuple[str, Any, int]]:
        if not all(math.isfinite(x) for x in v):
            raise LogError(f"a foot pose at {t} ns is not finite")
        msg = wk.pose_in_frame(t, frame or self.map.frames.world, np.array(v[:3]), _quat_matrix(*v[3:]))
        return [("/foot/pose", msg, t)]

    def _markers(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._marker_values(_stamp(m.header), m.header.frame_id, int(m.frame_number),
                                   [(int(mk.marker_index), str(mk.marker_name),
                                     (mk.translation.x, mk.translation.y, mk.translation.z)) for mk in m.markers])

    def _markers_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        t, frame, number, markers = cdr.markers(data)
        rows = self._frame_rows("/tracker/markers", MarkerSample, frame or self.map.frames.world)
        if rows is None:
            return self._marker_values(t, frame, number, markers)
        self.frames += 1
        number, log_ns = number or self.frames, bag_ns if self.receive_time else t
        for key_index, key_name, xyz in markers:
            rows.append(t, xyz, (self._marker_id(t, key_index, key_name, xyz), True, number), log_ns)
        return []

    def _marker_id(self, t: int, index: int, name: str, xyz: tuple[float, ...]) -> int:
        """A marker's footprobe id, checked finite: 0, 1, ... in the order markers first appear (by index or
        name); the labeller's slip signal is the centroid of frames in which every marker is seen."""
        if not all(math.isfinite(v) for v in xyz):
            raise LogError(f"a marker at {t} ns is not finite")
        return self.marker_ids.setdefault((index, name), len(self.marker_ids))

    def _frame_rows(self, topic: str, cls: type[Message], frame: str) -> Any | None:
        """The topic's rows if `frame` is the one its rows carry (the first message's), else None."""
        have = self.frame_rows.get(topic)
        if have is None:
            have = self.frame_rows.setdefault(topic, (frame, self.rec.rows(topic, cls, {"frame_id": frame})))
        return have[1] if have[0] == frame else None

    def _marker_values(self, t: int, frame: str, number: int,
                       markers: list[tuple[int, str, tuple[float, ...]]]) -> list[tuple[str, Any, int]]:
        """A Markers message as MarkerSamples (ids: _marker_id)."""
        self.frames += 1
        frame, number, out = frame or self.map.frames.world, number or self.frames, []
        for key_index, key_name, (x, y, z) in markers:
            mid = self._marker_id(t, key_index, key_name, (x, y, z))
            out.append(("/tracker/markers", MarkerSample(frame_id=frame, marker_id=mid, x=x, y=y, z=z, visible=True,
                                                         frame_number=number), t))
        return out

    def _force_command_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        t, frame, probe_id, (fx, fy, fz) = cdr.force_command(data)
        rows = self._frame_rows("/probe/force_command", ForceCommand, frame)
        if rows is not None:
            rows.append(t, (fx, fy, fz), (probe_id,), bag_ns if self.receive_time else t)
            return []
        msg = ForceCommand(frame_id=frame, probe_id=probe_id, fx=fx, fy=fy, fz=fz)
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(t, 1_000_000_000)
        return [("/probe/force_command", msg, t)]

    def _depth(self, m: Any) -> list[tuple[str, Any, int]]:
        t, frame = _stamp(m.header), m.header.frame_id.lstrip("/")
        data = np.asarray(m.data, dtype=np.uint8)
        if m.encoding == "32FC1":
            metres = data.view("<f4" if not m.is_bigendian else ">f4").reshape(m.height, -1)[:, : m.width]
            mm = to_millimetres(metres)
            self.no_return += int(np.count_nonzero(mm == 0))
            self.beyond += int(np.count_nonzero((mm == 0) & np.isfinite(metres) & (metres > 0)))
        else:
            mm = data.view("<u2" if not m.is_bigendian else ">u2").reshape(m.height, -1)[:, : m.width]
        out: list[tuple[str, Any, int]] = [("/depth/image", wk.depth_image(t, mm, frame), t)]
        assert self.tree is not None
        T = self.tree.lookup(self.map.frames.world, frame, t)
        if T is None:
            raise LogError(f"no transform from {self.map.frames.world!r} to {frame!r} at {t} ns")
        out.append(("/tf", wk.frame_transforms(t, [wk.frame_transform(t, self.map.frames.world, frame, T)]), t))
        return out

    def _camera_info(self, m: Any) -> list[tuple[str, Any, int]]:
        t = _stamp(m.header)
        ros1 = not hasattr(m, "k")  # ROS 1 names the arrays K and D, ROS 2 k and d
        K, D = (m.K, m.D) if ros1 else (m.k, m.d)
        K = np.asarray(K, dtype=float)
        if K.size != 9 or not np.isfinite(K).all():
            raise LogError(f"a camera_info at {t} ns has no finite 3x3 K: {K.tolist()}")
        msg = wk.camera_calibration(t, K.reshape(3, 3), int(m.width), int(m.height), m.header.frame_id.lstrip("/"))
        if len(D):
            msg.distortion_model = m.distortion_model
            msg.D[:] = [float(v) for v in D]
        return [("/depth/calibration", msg, t)]

    def _own(self, cls: type[Message], topic: str) -> Any:
        names = [fd.name for fd in cls.DESCRIPTOR.fields if fd.name not in ("timestamp", "frame_id")]

        def convert(m: Any) -> list[tuple[str, Any, int]]:
            t = _stamp(m.header)
            return [(topic, from_fields(cls, {n: getattr(m, n) for n in names}, t, m.header.frame_id), t)]

        return convert


def format_import(r: ImportReport) -> str:
    lines = [f"{r.output}: {sum(r.written.values())} messages from {sum(r.read.values())} in the bag, "
             f"{r.seconds:.1f} s"]
    lines += [f"  {topic:22s} {n:9d}" for topic, n in sorted(r.written.items())]
    lines += [f"  {name}: {what}" for name, what in r.checks.items()]
    return "\n".join(lines)
