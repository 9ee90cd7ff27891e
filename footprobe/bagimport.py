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
import json
import math
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
from contract.output import check_recording
from contract.probemaths import ProbeProtocol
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


class RigMap(BaseModel):
    """What the labeller needs of the lab's rig beyond the streams."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    ft_rotation_rpy_deg: tuple[float, float, float] = Field(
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
            raise ValueError(f"[joints] must name exactly {', '.join(JOINTS)} (footprobe's joint = the bag's name); "
                             f"got {', '.join(v) or 'none'}")
        if len(set(v.values())) != len(v):
            raise ValueError("[joints]: two footprobe joints map to the same bag joint")
        return v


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
    except tomllib.TOMLDecodeError as exc:
        raise LogError(f"{path}: not TOML: {exc}") from None
    try:
        return BagMap.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "map"
        raise LogError(f"{path}: {where}: {err['msg']}") from None


# -- import ----------------------------------------------------------------------------------------------------
@dataclass
class ImportReport:
    source: str
    output: str
    seconds: float = 0.0
    read: dict[str, int] = field(default_factory=dict)  # bag topic -> messages read
    written: dict[str, int] = field(default_factory=dict)  # footprobe topic -> messages written


def _verify_storage(path: Path) -> None:
    """Every chunk of the bag's MCAP files against its CRC, before anything is read: rosbags does not check them, and
    a flipped byte in a chunk would otherwise import as other values. (rosbag2's and footprobe's writers set the
    CRCs; a file without them passes on what the decompressor can tell.)"""
    from analysis.log import Log

    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path] if path.suffix == ".mcap" else []
    for f in files:
        with Log.open(f) as log:
            log.verify()


def _reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader, AnyReaderError

    if not path.exists():
        raise LogError(f"{path} does not exist")
    try:
        reader = AnyReader([path], default_typestore=footprobe_typestore())
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        mcap = next(iter(sorted(path.glob("*.mcap"))), path) if path.is_dir() else path
        hint = (f"; a recording cut short: `footprobe recover {mcap} -o FIXED.mcap` saves what is readable, and "
                f"FIXED.mcap imports" if mcap.suffix == ".mcap" else "")
        raise LogError(f"{path} is not a bag rosbags can read: {exc}{hint}") from None
    return reader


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
        self.edges: dict[str, tuple[str, list[int], list[np.ndarray]]] = {}  # child -> parent, times, T_parent_child

    def add(self, tf_msg: Any, static: bool) -> None:
        for tf in tf_msg.transforms:
            child, parent = tf.child_frame_id.lstrip("/"), tf.header.frame_id.lstrip("/")
            t = -1 if static else tf.header.stamp.sec * 1_000_000_000 + tf.header.stamp.nanosec
            tr, q = tf.transform.translation, tf.transform.rotation
            T = np.eye(4)
            T[:3, :3] = _quat_matrix(q.x, q.y, q.z, q.w)
            T[:3, 3] = (tr.x, tr.y, tr.z)
            _, times, mats = self.edges.setdefault(child, (parent, [], []))
            times.append(t)
            mats.append(T)

    def lookup(self, world: str, frame: str, t_ns: int) -> np.ndarray | None:
        T, node, seen = np.eye(4), frame, set()
        while node != world:
            if node not in self.edges or node in seen:
                return None
            seen.add(node)
            parent, times, mats = self.edges[node]
            i = int(np.searchsorted(times, t_ns, side="right")) - 1 if times[0] != -1 else len(times) - 1
            if i < 0:
                i = 0  # a pose that starts just after the frame: the first one
            T, node = mats[i] @ T, parent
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
            for conn, _, raw in reader.messages(connections=[conns[role]]):
                tree.add(reader.deserialize(raw, conn.msgtype), static=role == "tf_static")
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
    check_recording(output, force, [source])  # before reading: a refused output costs no time
    _verify_storage(source)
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
                rec.add_metadata("footprobe.import", {
                    "bag": str(source.resolve()), "map": map_path or "(the export's topics)",
                    "map_json": bag_map.model_dump_json(), "command": command,
                    "topics": json.dumps({role: getattr(bag_map.topics, role) for role in sorted(conns)}),
                })
                if "footprobe.import" in custom:  # an imported log exported again: its first import stays on record
                    rec.add_metadata(rec.unique_metadata_name("footprobe.import"), custom["footprobe.import"])
                for name, data in _attachments(source):
                    rec.attach(name, data, "application/json" if name.endswith(".json") else
                               "application/octet-stream")
                with _damage_is_an_error(source):
                    _copy(reader, conns, _Converter(bag_map, tree), rec, report)
            except BaseException:
                rec.discard()  # a bag read in part is no log: the target stays as it was
                raise
            report.written = dict(rec.written)
    finally:
        reader.close()
    report.seconds = time.perf_counter() - started
    return report


def _copy(reader: Any, conns: dict[str, Any], convert: _Converter, rec: Any, report: ImportReport) -> None:
    """Every mapped message, in the bag's time order, converted and written."""
    by_id = {c.id: role for role, c in conns.items() if role not in ("tf", "tf_static", "session")}
    for conn, _, raw in reader.messages(connections=[conns[r] for r in by_id.values()]):
        report.read[conn.topic] = report.read.get(conn.topic, 0) + 1
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception as exc:
            raise LogError(f"message {report.read[conn.topic]} on {conn.topic} does not decode as {conn.msgtype}: "
                           f"{exc}") from exc
        for topic, out, t_ns in convert(by_id[conn.id], msg):
            rec.write(topic, out, t_ns)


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
    return SessionInfo(rig_kind="imported", terrain=bag_map.terrain, command=command)


class _Converter:
    """One bag message -> the footprobe messages it becomes, with their times (the recorder stamps the messages
    with those times: cheaper than setting each timestamp here)."""

    def __init__(self, bag_map: BagMap, tree: _TfTree | None) -> None:
        self.map = bag_map
        self.tree = tree
        self.bag_joint = {name: k for k, name in enumerate(bag_map.joints[j] for j in JOINTS)}
        self.R = _rpy_matrix(bag_map.rig.ft_rotation_rpy_deg)
        self.rotate = not np.allclose(self.R, np.eye(3))
        self.marker_ids: dict[tuple[int, str], int] = {}
        self.seq = 0
        self.frames = 0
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

    def _wrench(self, m: Any) -> list[tuple[str, Any, int]]:
        t, f, tq = _stamp(m.header), m.wrench.force, m.wrench.torque
        force, torque = (f.x, f.y, f.z), (tq.x, tq.y, tq.z)
        if self.rotate:
            force, torque = tuple(self.R @ force), tuple(self.R @ torque)
        if not all(math.isfinite(v) for v in (*force, *torque)):
            raise LogError(f"a wrench at {t} ns is not finite: {force}, {torque}")
        self.seq += 1
        out = Wrench(frame_id="ft_sensor", fx=force[0], fy=force[1], fz=force[2], tx=torque[0], ty=torque[1],
                     tz=torque[2], rdt_sequence=self.seq, ft_sequence=self.seq)
        return [("/ft/wrench", out, t)]

    def _joints(self, m: Any) -> Iterator[tuple[int, float, float, float]]:
        """(footprobe joint index, position, velocity, effort) of the mapped joints present."""
        pos, vel, eff = m.position, m.velocity, m.effort
        for i, name in enumerate(m.name):
            k = self.bag_joint.get(name)
            if k is None:
                continue
            if len(pos) <= i or not math.isfinite(pos[i]):
                raise LogError(f"a joint state at {_stamp(m.header)} ns has no finite position for {name!r}")
            yield (k, float(pos[i]), float(vel[i]) if len(vel) > i else 0.0,
                   float(eff[i]) if len(eff) > i else 0.0)

    def _joint_states(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._drives(m, "/drives/state", DriveStates, ("position", "velocity", "torque"))

    def _joint_commands(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._drives(m, "/drives/command", DriveCommands, ("target_position", "target_velocity",
                                                                  "target_torque"))

    def _drives(self, m: Any, topic: str, cls: type[DriveStates | DriveCommands],
                fields: tuple[str, str, str]) -> list[tuple[str, Any, int]]:
        """One message of the mapped joints the JointState has (none: nothing): its position, velocity and
        effort in `fields`, every other array zeros (a reader takes arrays of one length)."""
        rows = list(self._joints(m))
        if not rows:
            return []
        k, *values = zip(*rows, strict=True)
        msg = cls(node_id=[i + 1 for i in k], joint=[JOINTS[i] for i in k])
        for name, column in zip(fields, values, strict=True):
            getattr(msg, name).extend(column)
        for f in cls.DESCRIPTOR.fields:
            if f.is_repeated and not len(getattr(msg, f.name)):
                getattr(msg, f.name).extend([0] * len(k))
        return [(topic, msg, _stamp(m.header))]

    def _foot_pose(self, m: Any) -> list[tuple[str, Any, int]]:
        t = _stamp(m.header)
        if hasattr(m, "pose"):
            p, q = m.pose.position, m.pose.orientation
        else:  # TransformStamped
            p, q = m.transform.translation, m.transform.rotation
        msg = wk.pose_in_frame(t, m.header.frame_id or self.map.frames.world, np.array([p.x, p.y, p.z]),
                               _quat_matrix(q.x, q.y, q.z, q.w))
        return [("/foot/pose", msg, t)]

    def _markers(self, m: Any) -> list[tuple[str, Any, int]]:
        """Markers get footprobe ids 0, 1, ... in the order they first appear (by index or name): the labeller's
        slip signal is the centroid of frames in which every marker is seen."""
        t, out = _stamp(m.header), []
        self.frames += 1
        for mk in m.markers:
            key = (int(mk.marker_index), str(mk.marker_name))
            mid = self.marker_ids.setdefault(key, len(self.marker_ids))
            p = mk.translation
            s = MarkerSample(frame_id=m.header.frame_id or self.map.frames.world, marker_id=mid, x=p.x, y=p.y, z=p.z,
                             visible=True, frame_number=int(m.frame_number) or self.frames)
            out.append(("/tracker/markers", s, t))
        return out

    def _depth(self, m: Any) -> list[tuple[str, Any, int]]:
        t, frame = _stamp(m.header), m.header.frame_id.lstrip("/")
        data = np.asarray(m.data, dtype=np.uint8)
        if m.encoding == "32FC1":
            metres = data.view("<f4" if not m.is_bigendian else ">f4").reshape(m.height, -1)[:, : m.width]
            mm = np.where(np.isfinite(metres) & (metres > 0), np.round(metres * 1000.0), 0).astype(np.uint16)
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
        K = np.asarray(m.k, dtype=float).reshape(3, 3)
        msg = wk.camera_calibration(t, K, int(m.width), int(m.height), m.header.frame_id.lstrip("/"))
        if len(m.d):
            msg.distortion_model = m.distortion_model
            msg.D[:] = [float(v) for v in m.d]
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
    return "\n".join(lines)
