"""A lab's ROS recording as a footprobe log (`footprobe import BAG -o LOG.mcap --map MAP.toml`).

BAG is a rosbag2 folder (MCAP or sqlite3 storage), a bare `.mcap` or `.db3`, or a ROS 1 `.bag`; rosbags reads all of
them (ros.export says why rosbags). MAP.toml says which topic plays which part (`BagMap`). Everything the map
names is checked against the bag before the log is opened: the topics, their types, the joints, and the chain of
transforms from the world to the depth camera. The imported log says where it came from in its `footprobe.import`
metadata (the bag, its topics, the map). `ros.bagmap` shows a map.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from contract.errors import LogError
from contract.output import OutputError, check_recording
from contract.probemaths import ProbeProtocol
from logformat.messages.session_pb2 import SessionInfo
from logformat.rosmsg import from_fields
from ros import cdr
from ros.bagmap import DEPTH_ENCODINGS, EXPORT_MAP, ROLE_TYPES, BagMap, full_type
from ros.convert import Converter
from ros.tftree import TfTree, stamp_ns
from ros.typestore import ATTACHMENTS_DIR
from ros.typestore import typestore as footprobe_typestore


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
    from logformat.reader import Log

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
        msgtype = full_type(by_topic[topic].msgtype)
        if msgtype not in ROLE_TYPES[role]:
            raise LogError(f"{path}: {topic} is {msgtype}, which cannot be the {role} "
                           f"(it takes {' or '.join(ROLE_TYPES[role])})")
        out[role] = by_topic[topic]
    if _first(reader, out["wrench"]) is None:  # required: without it there is no probe to find
        raise LogError(f"{path}: {bag_map.topics.wrench} has no messages (the map's wrench)")
    _check_joints(path, bag_map, out, reader)
    return out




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


def _depth_tree(path: Path, bag_map: BagMap, conns: dict[str, Any], reader: Any) -> TfTree | None:
    """The transforms, read before anything is written, and the check that the camera's frame is in them."""
    if "depth" not in conns:
        return None
    tree = TfTree()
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
    from logformat.writer import Recorder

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
                convert = Converter(bag_map, tree)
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
    from logformat.reader import Log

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


def _copy(reader: Any, source: Path, conns: dict[str, Any], convert: Converter, rec: Any, report: ImportReport,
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
                convert: Converter, rec: Any, receive_time: bool) -> int:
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


def _session(reader: Any, conns: dict[str, Any], bag_map: BagMap, command: str) -> SessionInfo:
    """The bag's own session (a footprobe export), else one that says it was imported."""
    if "session" in conns:
        msg = _first(reader, conns["session"])
        if msg is not None:
            fields = {k: getattr(msg, k) for k in ("session_id", "software_version", "git_commit", "rig_kind",
                                                   "terrain", "command", "hostname", "schema_version", "seed")}
            return from_fields(SessionInfo, fields, stamp_ns(msg.header))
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
            firsts.append(stamp_ns(msg.header) if msg is not None and hasattr(msg, "header") else t)
    return min(firsts, default=int(reader.start_time))


def format_import(r: ImportReport) -> str:
    lines = [f"{r.output}: {sum(r.written.values())} messages from {sum(r.read.values())} in the bag, "
             f"{r.seconds:.1f} s"]
    lines += [f"  {topic:22s} {n:9d}" for topic, n in sorted(r.written.items())]
    lines += [f"  {name}: {what}" for name, what in r.checks.items()]
    return "\n".join(lines)
