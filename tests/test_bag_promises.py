"""The promises a hostile run found broken in the bags and what real ROS tools saw (round three), each as a user meets
it: the command line on real files, bags written by other libraries (rosbags' own writer, mcap-ros2-support,
ROS 1's own rosbag in Debian's python3), real processes and their sockets."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from contract.leg import JOINTS
from logformat.reader import Log
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session
from ros.typestore import TOPICS_ROS2, typestore
from tests.conftest import REPO, refused, run_cli

ROS1_PYTHON = "/usr/bin/python3"  # Debian's, with python3-rosbag (make test installs it)


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`footprobe probe --terrain blocks --footholds grid:2x2 --scan-frames 2 --seed 1 -o base.mcap`."""
    log = tmp_path_factory.mktemp("bags") / "base.mcap"
    probe_session(RigConfig(sim=SimConfig(terrain="blocks", seed=1)), parse_footholds("grid:2x2"), log,
                  scan_frames=2, progress=False)
    return log


@pytest.fixture(scope="module")
def bag1(base: Path) -> Path:
    out = base.parent / "bag1"
    run_cli("export", str(base), "-o", str(out), check=True)
    return out




def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _rosbags_bag(bag1: Path, out: Path, storage: str, topics: set[str]) -> None:
    """Some of bag1's topics rewritten by rosbags' own rosbag2 writer: MCAP storage with CRC 0 chunks, or sqlite3."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with AnyReader([bag1], default_typestore=typestore()) as reader, \
            Writer(out, version=9, storage_plugin=plugin) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=typestore()) for c in reader.connections
                 if c.topic in topics}
        for c, t, raw in reader.messages([c for c in reader.connections if c.topic in topics]):
            writer.write(conns[c.topic], t, raw)


MAP = '[topics]\nwrench = "/ft/wrench"\njoint_states = "/joint_states"\n'


# -- 1. an import never writes over what it reads ------------------------------------------------------------
@pytest.mark.parametrize("target", ["bag1/bag1.mcap", "bag1/metadata.yaml",
                                    "bag1/footprobe_attachments/rig_config.json", "bag1/new.mcap", "MAP.toml"])
def test_import_force_never_writes_over_its_bag_or_its_map(bag1: Path, tmp_path: Path, target: str) -> None:
    bag = tmp_path / "bag1"
    shutil.copytree(bag1, bag)
    (tmp_path / "MAP.toml").write_text(MAP)
    before = _digest(tmp_path)
    proc = run_cli("import", str(bag), "-o", str(tmp_path / target), "--map", str(tmp_path / "MAP.toml"), "--force")
    refused(proc)
    assert _digest(tmp_path) == before  # nothing changed, nothing added
    run_cli("import", str(bag), "-o", str(tmp_path / "ok.mcap"), check=True)  # the bag still imports


def test_import_force_never_writes_over_a_db3_bags_data(bag1: Path, tmp_path: Path) -> None:
    bag = tmp_path / "D"
    _rosbags_bag(bag1, bag, "sqlite3", {"/ft/wrench", "/joint_states"})
    (tmp_path / "MAP.toml").write_text(MAP)
    (db3,) = bag.glob("*.db3")
    before = _digest(tmp_path)
    refused(run_cli("import", str(bag), "-o", str(db3), "--map", str(tmp_path / "MAP.toml"), "--force"))
    refused(run_cli("import", str(db3), "-o", str(db3), "--map", str(tmp_path / "MAP.toml"), "--force"))
    assert _digest(tmp_path) == before


def test_a_bag_whose_wrench_topic_is_empty_is_refused_in_one_line(bag1: Path, tmp_path: Path) -> None:
    """(#37's) a required topic with no messages: one line at import, not a log of 0 probes."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / "empty_wrench"
    with AnyReader([bag1], default_typestore=typestore()) as reader, \
            Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=typestore()) for c in reader.connections
                 if c.topic in ("/ft/wrench", "/joint_states")}
        for c, t, raw in reader.messages([c for c in reader.connections if c.topic == "/joint_states"]):
            writer.write(conns[c.topic], t, raw)
    (tmp_path / "MAP.toml").write_text(MAP)
    refused(run_cli("import", str(bag), "-o", str(tmp_path / "out.mcap"), "--map", str(tmp_path / "MAP.toml")),
             "/ft/wrench has no messages")
    assert not list(tmp_path.glob("out.mcap*"))


# -- 2. chunks without CRCs ---------------------------------------------------------------------------------
def test_a_bag_without_chunk_crcs_says_so_once_and_in_the_log(bag1: Path, tmp_path: Path) -> None:
    bag = tmp_path / "nocrc"
    _rosbags_bag(bag1, bag, "mcap", {"/ft/wrench", "/joint_states"})
    (tmp_path / "MAP.toml").write_text(MAP)
    out = tmp_path / "out.mcap"
    proc = run_cli("import", str(bag), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    said = [line for line in proc.stderr.splitlines() if "carry no CRC" in line]
    assert len(said) == 1 and said[0].startswith("warning: "), proc.stderr
    with Log.open(out) as log:
        meta = log.metadata()["footprobe.import"]
    assert json.loads(meta["checks"])["storage_crc"].startswith("0 of ")
    assert "carry no CRC" in json.loads(meta["warnings"])[0]
    # a flipped byte in such a bag: an error of one line, or the import with the warning, never silence
    (mcap,) = bag.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2] ^= 0xFF
    mcap.write_bytes(bytes(data))
    proc = run_cli("import", str(bag), "-o", str(tmp_path / "flipped.mcap"), "--map", str(tmp_path / "MAP.toml"))
    assert "Traceback" not in proc.stderr
    assert proc.returncode == 2 or "carry no CRC" in proc.stderr, (proc.returncode, proc.stderr)
    # footprobe's own export sets every CRC: nothing to say
    proc = run_cli("import", str(bag1), "-o", str(tmp_path / "own.mcap"), check=True)
    assert "CRC" not in proc.stderr and "chunks checked by their CRC" in proc.stdout


# -- 3. 32FC1 depth beyond 16UC1 ---------------------------------------------------------------------------
def _depth_bag(bag1: Path, out: Path, depth_m: np.ndarray) -> None:
    """bag1's wrench, joints and camera, its depth frames replaced by one 32FC1 image (rosbags' writer)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    keep = {"/ft/wrench", "/joint_states", "/depth/camera_info", "/tf"}
    with AnyReader([bag1], default_typestore=store) as reader, \
            Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections
                 if c.topic in keep}
        image = writer.add_connection("/depth/image", "sensor_msgs/msg/Image", typestore=store)
        first = None
        for c, t, raw in reader.messages([c for c in reader.connections if c.topic in keep | {"/depth/image"}]):
            if c.topic == "/depth/image":
                if first is None:
                    first = reader.deserialize(raw, c.msgtype)
                    h, w = depth_m.shape
                    msg = store.types["sensor_msgs/msg/Image"](first.header, h, w, "32FC1", 0, 4 * w,
                                                               depth_m.astype("<f4").view(np.uint8).ravel())
                    writer.write(image, t, store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
                continue
            writer.write(conns[c.topic], t, raw)


def test_32fc1_depth_beyond_16uc1_is_no_return_counted_and_reported(bag1: Path, tmp_path: Path) -> None:
    with Log.open(bag1.parent / "base.mcap") as log:
        img = next(m for _, _, m in log.messages("/depth/image"))
    depth = np.full((img.height, img.width), 0.8, dtype=np.float32)
    depth.ravel()[:6] = [np.nan, np.inf, -np.inf, 3e38, 70.0, -1.0]
    bag = tmp_path / "depth32"
    _depth_bag(bag1, bag, depth)
    (tmp_path / "MAP.toml").write_text(MAP + 'depth = "/depth/image"\ncamera_info = "/depth/camera_info"\n'
                                             'tf = "/tf"\n')
    out = tmp_path / "out.mcap"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's overflow warnings were the only trace of the bad values
        proc = run_cli("import", str(bag), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    assert "RuntimeWarning" not in proc.stderr
    assert "6 32FC1 pixels without a return" in proc.stdout and "65.535 m: 2)" in proc.stdout, proc.stdout
    with Log.open(out) as log:
        mm = np.frombuffer(next(m for _, _, m in log.messages("/depth/image")).data, dtype="<u2")
        assert "depth_no_return" in json.loads(log.metadata()["footprobe.import"]["checks"])
    assert mm[:6].tolist() == [0] * 6 and mm[6] == 800


# -- 4. a ROS 1 bag by ROS 1's own library -----------------------------------------------------------------
def _ros1_python() -> bool:
    if not Path(ROS1_PYTHON).exists():
        return False
    probe = subprocess.run([ROS1_PYTHON, "-c", "import rosbag, sensor_msgs.msg, geometry_msgs.msg, tf2_msgs.msg"],
                           capture_output=True)
    return probe.returncode == 0


BAG_JOINTS = ("knee", "hip_abduction", "hip_flexion")  # a real bag's order, not footprobe's


def _ros1_messages(base: Path) -> list:
    """base.mcap's wrench, joint states (in BAG_JOINTS order), foot pose and camera as plain JSON (ros1_bag.py)."""
    out: list = []
    with Log.open(base) as log:
        for topic, t, m in log.messages(["/ft/wrench", "/drives/state", "/foot/pose", "/depth/image",
                                         "/depth/calibration", "/tf"]):
            if topic == "/ft/wrench":
                out.append(["/ati/ft", "geometry_msgs/WrenchStamped", t, {
                    "frame": "ati", "force": [m.fx, m.fy, m.fz], "torque": [m.tx, m.ty, m.tz]}])
            elif topic == "/drives/state":
                k = [list(m.joint).index(j) for j in BAG_JOINTS]
                out.append(["/joint_states", "sensor_msgs/JointState", t, {
                    "name": list(BAG_JOINTS), "position": [m.position[i] for i in k],
                    "velocity": [m.velocity[i] for i in k], "effort": [m.torque[i] for i in k]}])
            elif topic == "/foot/pose":
                p, q = m.pose.position, m.pose.orientation
                out.append(["/foot", "geometry_msgs/PoseStamped", t, {
                    "frame": "world", "position": [p.x, p.y, p.z], "orientation": [q.x, q.y, q.z, q.w]}])
            elif topic == "/depth/image":
                out.append(["/camera/depth", "sensor_msgs/Image", t, {
                    "frame": m.frame_id, "height": m.height, "width": m.width, "encoding": m.encoding,
                    "step": m.step, "data": list(m.data)}])
            elif topic == "/depth/calibration":
                out.append(["/camera/info", "sensor_msgs/CameraInfo", t, {
                    "frame": m.frame_id, "height": m.height, "width": m.width, "distortion_model": m.distortion_model,
                    "K": list(m.K), "D": list(m.D), "R": list(m.R), "P": list(m.P)}])
            else:
                out.append(["/tf", "tf2_msgs/TFMessage", t, {"transforms": [{
                    "t": tf.timestamp.ToNanoseconds() or t, "parent": tf.parent_frame_id, "child": tf.child_frame_id,
                    "translation": [tf.translation.x, tf.translation.y, tf.translation.z],
                    "rotation": [tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]} for tf in m.transforms]}])
    return out


ROS1_MAP = """[topics]
wrench = "/ati/ft"
joint_states = "/joint_states"
foot_pose = "/foot"
depth = "/camera/depth"
camera_info = "/camera/info"
tf = "/tf"
"""


@pytest.mark.skipif(not _ros1_python(), reason="Debian's python3-rosbag is not installed (make test installs it)")
def test_a_ros1_bag_by_ros1s_own_library_gives_the_dem_and_the_joints_in_footprobes_order(base: Path,
                                                                                          tmp_path: Path) -> None:
    from analysis.dem import dem_from_log

    (tmp_path / "messages.json").write_text(json.dumps(_ros1_messages(base)))
    bag = tmp_path / "lab.bag"
    subprocess.run([ROS1_PYTHON, str(REPO / "tests" / "ros1_bag.py"), str(tmp_path / "messages.json"), str(bag)],
                   check=True, capture_output=True, timeout=300)
    check = subprocess.run([ROS1_PYTHON, "-c", "import rosbag, sys; b = rosbag.Bag(sys.argv[1]); "
                            "print(b.get_message_count())", str(bag)], capture_output=True, text=True, check=True)
    assert int(check.stdout) > 1000  # the real reader reads it whole
    (tmp_path / "MAP.toml").write_text(ROS1_MAP)
    out = tmp_path / "from_ros1.mcap"
    run_cli("import", str(bag), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    with Log.open(base) as a, Log.open(out) as b:
        ka = next(m for _, _, m in a.messages("/depth/calibration"))
        kb = next(m for _, _, m in b.messages("/depth/calibration"))
        assert list(kb.K) == list(ka.K) and list(kb.D) == list(ka.D)  # ROS 1's K and D, read
        first = [next(m for _, _, m in log.messages("/drives/state")) for log in (a, b)]
    assert list(first[1].joint) == list(JOINTS)  # footprobe's order, whatever the bag's
    assert list(first[1].position) == pytest.approx(list(first[0].position), abs=1e-12)
    da, db = dem_from_log(base), dem_from_log(out)
    assert np.array_equal(np.isnan(da.heights), np.isnan(db.heights))
    assert np.nanmax(np.abs(da.heights - db.heights)) < 1e-6


# -- 5. the imported session's stamp -------------------------------------------------------------------------
def test_an_imported_log_spans_the_bags_time_with_its_session_first(bag1: Path, tmp_path: Path) -> None:
    bag = tmp_path / "lab"
    _rosbags_bag(bag1, bag, "mcap", {"/ft/wrench", "/joint_states"})  # no /session: the import makes one
    (tmp_path / "MAP.toml").write_text(MAP)
    out = tmp_path / "out.mcap"
    run_cli("import", str(bag), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    with Log.open(bag1.parent / "base.mcap") as a, Log.open(out) as b:
        stamps = [next(m for _, _, m in a.messages(topic)).timestamp.ToNanoseconds()
                  for topic in ("/ft/wrench", "/drives/state")]
        assert b.topics["/session"].start_ns == b.start_ns == min(stamps)  # first, at the data's own start
        assert b.end_ns <= a.end_ns + 1_000_000  # not the import's wall clock, minutes later
        assert b.duration_s == pytest.approx(a.topics["/ft/wrench"].end_ns * 1e-9 - min(stamps) * 1e-9, abs=0.01)


# -- 6, 7, 8, 10: bounds and one-line errors -----------------------------------------------------------------
def test_a_metadata_yaml_beyond_its_bound_is_refused_before_it_is_parsed(bag1: Path, tmp_path: Path) -> None:
    bag = tmp_path / "big"
    shutil.copytree(bag1, bag)
    with open(bag / "metadata.yaml", "a") as f:
        f.write("# padding\n" * 600_000)
    refused(run_cli("import", str(bag), "-o", str(tmp_path / "out.mcap")), "metadata.yaml is", "MB",
             "footprobe import")  # and the way out: the data file on its own


def test_a_map_with_300000_unknown_joints_is_one_short_line(bag1: Path, tmp_path: Path) -> None:
    (tmp_path / "MAP.toml").write_text(MAP + "[joints]\n" + "".join(f'j{i} = "x{i}"\n' for i in range(300_000)))
    line = refused(run_cli("import", str(bag1), "-o", str(tmp_path / "out.mcap"), "--map",
                            str(tmp_path / "MAP.toml")), "'j0'", "300000 in all")
    assert len(line) < 600, len(line)
    assert not (tmp_path / "out.mcap").exists()


@pytest.mark.parametrize(("table", "words"), [
    ("[rig]\nft_rotation_rpy_deg = [1e308, 0.0, 0.0]\n", "ft_rotation_rpy_deg"),
    ("[rig]\nft_rotation_rpy_deg = [nan, 0.0, 0.0]\n", "ft_rotation_rpy_deg"),
    ("[rig]\nmass_below_sensor_kg = 1e308\n", "mass_below_sensor_kg"),
    ("[protocol]\nfz_max_n = 1e308\n", "fz_max_n"),
    ("[protocol]\nrotation_hz = 1e308\n", "rotation_hz"),
    ("[protocol]\ncontact_threshold_n = 30.0\nfz_max_n = 5.0\n", "contact_threshold_n = 30.0 N is not below fz_max_n"),
])
def test_a_map_beyond_what_a_rig_can_be_is_refused(bag1: Path, tmp_path: Path, table: str, words: str) -> None:
    (tmp_path / "MAP.toml").write_text(MAP + table)
    refused(run_cli("import", str(bag1), "-o", str(tmp_path / "out.mcap"), "--map", str(tmp_path / "MAP.toml")),
             words)
    assert not (tmp_path / "out.mcap").exists()


# -- 9. a DEM extent too small to align ----------------------------------------------------------------------
def test_a_dem_of_an_extent_too_small_to_align_is_reported_honestly(base: Path, tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        proc = run_cli("dem", str(base), "--extent", "0.12,0.15,0.12,0.15", "-o", str(tmp_path / "d.npz"))
    assert "Warning" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    if proc.returncode == 0:
        report = proc.stdout
        assert "nan" not in report.lower() and "not aligned" in report, report
        shift = report.split("ICP shift")[1] if "ICP shift" in report else ""
        assert "e+" not in shift
    else:
        refused(proc, "extent")


# -- 12. the umask --------------------------------------------------------------------------------------------
def test_an_export_follows_the_umask(base: Path, tmp_path: Path) -> None:
    old = os.umask(0o002)
    try:
        run_cli("export", str(base), "-o", str(tmp_path / "bag"), check=True)
    finally:
        os.umask(old)
    modes = {str(p.relative_to(tmp_path)): p.stat().st_mode & 0o777 for p in [tmp_path / "bag",
                                                                               *(tmp_path / "bag").rglob("*")]}
    assert all(mode == (0o775 if (tmp_path / name).is_dir() else 0o664) for name, mode in modes.items()), modes


# -- 15-19: what ROS and Foxglove users see ---------------------------------------------------------------------
def test_imported_drive_states_are_in_footprobes_joint_order(bag1: Path, tmp_path: Path) -> None:
    from mcap_ros2.writer import Writer as Ros2Writer

    store = typestore()
    msgdef = {n: store.generate_msgdef(n, ros_version=2)[0] for n in ("geometry_msgs/msg/WrenchStamped",
                                                                      "sensor_msgs/msg/JointState")}
    lab = tmp_path / "lab.mcap"
    with Log.open(bag1.parent / "base.mcap") as log, open(lab, "wb") as f:
        writer = Ros2Writer(f)
        schemas = {k: writer.register_msgdef(k, v) for k, v in msgdef.items()}
        for topic, t, m in log.messages(["/ft/wrench", "/drives/state"]):
            stamp = {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}
            if topic == "/ft/wrench":
                writer.write_message("/ft/wrench", schemas["geometry_msgs/msg/WrenchStamped"], {
                    "header": {"stamp": stamp, "frame_id": "ft"}, "wrench": {
                        "force": {"x": m.fx, "y": m.fy, "z": m.fz}, "torque": {"x": m.tx, "y": m.ty, "z": m.tz}}}, t, t)
            else:
                k = [list(m.joint).index(j) for j in BAG_JOINTS]
                writer.write_message("/joint_states", schemas["sensor_msgs/msg/JointState"], {
                    "header": {"stamp": stamp, "frame_id": ""}, "name": list(BAG_JOINTS),
                    "position": [m.position[i] for i in k], "velocity": [m.velocity[i] for i in k],
                    "effort": [m.torque[i] for i in k]}, t, t)
        writer.finish()
    (tmp_path / "MAP.toml").write_text(MAP)
    out = tmp_path / "out.mcap"
    run_cli("import", str(lab), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    with Log.open(bag1.parent / "base.mcap") as a, Log.open(out) as b:
        sa, sb = (log.series("/drives/state", ("joint", "position")) for log in (a, b))
    assert sb["joint"][:3].tolist() == list(JOINTS)
    assert np.allclose(sb["position"], sa["position"], atol=1e-12)  # position[k] is the same joint as in the log


def test_the_plot_panels_carry_the_titles_foxglove_and_lichtblick_read(tmp_path: Path) -> None:
    for kind in ("log", "ros2"):
        out = tmp_path / f"{kind}.json"
        run_cli("layout", "--for", kind, "-o", str(out), check=True)
        plots = [c for k, c in json.loads(out.read_text())["configById"].items() if k.startswith("Plot!")]
        assert len(plots) == 3
        for config in plots:
            assert "title" not in config
            assert config["foxglovePanelTitle"] and config["foxglovePanelTitle"] == config["lichtblickPanelTitle"]


def _bag_messages(bag: Path, topic: str) -> list[tuple[int, object]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(conns)]


def test_exported_header_stamps_are_each_samples_own_time(base: Path, bag1: Path) -> None:
    with Log.open(base) as log:
        own = [(t, m.timestamp.ToNanoseconds()) for _, t, m in log.messages("/ft/wrench")]
    exported = [(t, m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
                for t, m in _bag_messages(bag1, TOPICS_ROS2["/ft/wrench"][0])]
    assert exported == own  # the receive time as the bag's, the sample's own in the header
    assert any(t != s for t, s in own)  # the two differ in footprobe's log: the test could fail


def test_the_exported_channels_carry_rosbag2s_type_hash_and_a_ros_distro(bag1: Path) -> None:
    from mcap.reader import make_reader
    from ruamel.yaml import YAML

    info = YAML(typ="safe").load((bag1 / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert info["ros_distro"] == "jazzy"
    (mcap,) = bag1.glob("*.mcap")
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: c.metadata for c in summary.channels.values()}
        record = next(m for m in reader.iter_metadata() if m.name == "rosbag2")
    assert {topic: meta["topic_type_hash"] for topic, meta in channels.items()} == hashes
    assert all(h.startswith("RIHS01_") for h in hashes.values())
    assert "ros_distro: jazzy" in record.metadata["serialized_metadata"]


def test_docs_say_what_the_writer_does_with_zstd_content_sizes(bag1: Path) -> None:
    """pybag-sdk needs a zstd frame's content size; foxglove-sdk's writer leaves it out (valid zstd). docs/ros.md
    says which, and this holds it to the file the writer makes."""
    import struct

    import zstandard
    from mcap.reader import make_reader

    (mcap,) = bag1.glob("*.mcap")
    with open(mcap, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.chunk_indexes
        index = summary.chunk_indexes[0]
        assert index.compression == "zstd"
        f.seek(index.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4)  # opcode, length, times, size, CRC
        (n,) = struct.unpack("<I", f.read(4))
        f.seek(n + 8, 1)  # the compression's name, the records' length
        frame = f.read(32)
    has_size = zstandard.get_frame_parameters(frame).content_size != zstandard.CONTENTSIZE_UNKNOWN
    docs = (REPO / "docs" / "ros.md").read_text()
    said = "without the content size" if not has_size else "with the content size"
    assert said in docs, f"docs/ros.md should say the chunks' zstd frames are {said}"
    with open(mcap, "rb") as f:
        assert make_reader(f).get_summary() is not None


# -- 20. smaller ------------------------------------------------------------------------------------------------
def test_a_bag_without_or_with_a_garbled_metadata_yaml_gets_the_right_hint(bag1: Path, tmp_path: Path) -> None:
    bag = tmp_path / "lab"
    shutil.copytree(bag1, bag)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [garbled\n")
    line = refused(run_cli("import", str(bag), "-o", str(tmp_path / "a.mcap")), "metadata.yaml", "footprobe import")
    assert "recover" not in line
    (bag / "metadata.yaml").unlink()
    line = refused(run_cli("import", str(bag), "-o", str(tmp_path / "b.mcap")), "no metadata.yaml",
                    "footprobe import")
    assert "recover" not in line
    (mcap,) = bag.glob("*.mcap")
    run_cli("import", str(mcap), "-o", str(tmp_path / "c.mcap"), check=True)  # the hint's fix works


def test_a_map_that_is_not_utf8_names_its_file(bag1: Path, tmp_path: Path) -> None:
    (tmp_path / "MAP.toml").write_bytes(MAP.encode() + b'terrain = "\xff\xfe"\n')
    refused(run_cli("import", str(bag1), "-o", str(tmp_path / "out.mcap"), "--map", str(tmp_path / "MAP.toml")),
             str(tmp_path / "MAP.toml"), "UTF-8")


def test_a_log_read_after_its_with_block_says_it_is_closed(base: Path) -> None:
    from contract.errors import LogError

    with Log.open(base) as log:
        pass
    with pytest.raises(LogError, match="is closed") as err:
        log.metadata()
    assert "recover" not in str(err.value) and "damaged" not in str(err.value)
