"""ROS bags both ways: `footprobe export` (rosbag2, CDR) read by independent decoders, `footprobe import` of the
export and of bags other tools wrote (mcap-ros2-support's writer under a lab's names, a ROS 1 bag from rosbags),
labels found without the prober's events, the URDF, and the Foxglove layouts' paths."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from analysis.dem import dem_from_log
from analysis.labels import label_log
from contract.errors import LogError
from logformat.reader import Log
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session
from ros.bagimport import import_bag
from ros.bagmap import BagMap
from ros.typestore import TOPICS_ROS2, typestore
from tests.conftest import REPO, run_cli

JS = REPO / "tests" / "js"


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    log = tmp_path_factory.mktemp("rosbag") / "blocks.mcap"
    probe_session(RigConfig(sim=SimConfig(terrain="blocks")), parse_footholds("grid:3x3"), log, scan_frames=10,
                  progress=False)
    return log


@pytest.fixture(scope="module")
def bag(session: Path) -> Path:
    out = session.parent / "blocks_bag"
    run_cli("export", str(session), "-o", str(out), check=True)
    return out


def _mcap(bag: Path) -> Path:
    (mcap,) = bag.glob("*.mcap")
    return mcap


def test_the_export_is_a_rosbag2_bag_a_second_decoder_reads(session: Path, bag: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from ruamel.yaml import YAML

    info = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["version"] == 9
    listed = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    counts: dict[str, int] = {}
    first: dict[str, object] = {}
    with open(_mcap(bag), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            first.setdefault(channel.topic, msg)
    assert {k: v["message_count"] for k, v in listed.items()} == counts
    with Log.open(session) as log:
        topics = log.topics
        wrench = log.series("/ft/wrench", ("fx", "fz"))
        state = log.series("/drives/state", ("joint", "position"))
        events = log.events()
    assert counts["/ft/wrench"] == topics["/ft/wrench"].count
    assert counts["/joint_states"] == topics["/drives/state"].count  # one JointState a tick, as DriveStates
    assert counts["/probe/events"] == len(events)
    assert counts["/robot_description"] == counts["/tf_static"] == 1
    w = first["/ft/wrench"]
    assert (w.wrench.force.x, w.wrench.force.z) == (wrench["fx"][0], wrench["fz"][0])
    assert w.header.frame_id == "ft_sensor"
    js = first["/joint_states"]
    assert list(js.name) == ["hip_abduction", "hip_flexion", "knee"]
    assert js.position[2] == state["position"][state["joint"] == "knee"][0]
    ev = first["/probe/events"]
    assert (ev.probe_id, ev.foothold_id, ev.kind) == (events[0].probe_id, events[0].foothold_id, events[0].kind)
    assert first["/depth/image"].encoding == "16UC1"
    assert "<robot name=" in first["/robot_description"].data


def test_foxglove_javascript_reader_decodes_the_bag(session: Path, bag: Path) -> None:
    if not (JS / "node_modules").is_dir():
        pytest.fail("tests/js/node_modules is missing: `make test` installs it (npm ci in tests/js)")
    out = subprocess.run(["node", str(JS / "read_bag.mjs"), str(_mcap(bag))], capture_output=True, text=True,
                         timeout=300, check=True)
    got = json.loads(out.stdout)
    with Log.open(session) as log:
        n_wrench, n_state = log.topics["/ft/wrench"].count, log.topics["/drives/state"].count
        wrench = log.series("/ft/wrench", ("fy", "tz"))
        events = log.events()
    assert got["counts"]["/ft/wrench"] == n_wrench and got["counts"]["/joint_states"] == n_state
    assert got["counts"]["/probe/events"] == len(events)
    w = got["first"]["/ft/wrench"]["wrench"]
    assert (w["force"]["y"], w["torque"]["z"]) == (wrench["fy"][0], wrench["tz"][0])
    assert got["first"]["/probe/events"]["foothold_id"] == events[0].foothold_id
    assert got["first"]["/depth/image"]["data"]["bytes"] > 0


def test_round_trip_keeps_labels_dem_and_prediction(session: Path, bag: Path, tmp_path: Path) -> None:
    back = tmp_path / "back.mcap"
    run_cli("import", str(bag), "-o", str(back), check=True)
    with Log.open(session) as a, Log.open(back) as b:
        assert {t: i.count for t, i in a.topics.items() if t != "/can/frames"} == \
            {t: i.count for t, i in b.topics.items()}
        assert "footprobe.import" in b.metadata() and b.config() == a.config()
    la, lb = label_log(session)[0], label_log(back)[0]
    assert [(x.foothold_id, x.outcome) for x in la] == [(y.foothold_id, y.outcome) for y in lb]
    assert np.allclose([x.mu_f for x in la], [y.mu_f for y in lb], equal_nan=True, atol=1e-12)
    da, db = dem_from_log(session), dem_from_log(back)
    assert np.array_equal(np.isnan(da.heights), np.isnan(db.heights))
    assert np.nanmax(np.abs(da.heights - db.heights)) <= 1e-9
    for log, out in ((session, tmp_path / "a.npz"), (back, tmp_path / "b.npz")):
        run_cli("predict", "--train", str(log), "--target", str(log), "--model", "cluster", "-o", str(out),
                check=True)
    pa, pb = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert set(pa.files) == set(pb.files)
    for k in pa.files:
        if pa[k].dtype.kind == "f":
            assert np.allclose(pa[k], pb[k], equal_nan=True, atol=1e-9), k


def _lab_bag(session: Path, out: Path) -> None:
    """The session re-encoded the way a lab's ROS system records: mcap-ros2-support's writer, its own topic and
    joint names, the wrench in a sensor frame turned 90° about z from footprobe's, the foot as a motion-capture
    rigid body whose origin is its markers' centroid (the default of Vicon's and OptiTrack's software), no
    footprobe metadata and no probe events."""
    from mcap_ros2.writer import Writer as Ros2Writer

    from analysis.labels import MARKER_COLUMNS, marker_centroids

    store = typestore()
    msgdef = {name: store.generate_msgdef(name, ros_version=2)[0] for name in
              ("geometry_msgs/msg/WrenchStamped", "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped")}
    names = {"hip_abduction": "lf_haa", "hip_flexion": "lf_hfe", "knee": "lf_kfe"}
    with Log.open(session) as log, open(out, "wb") as f:
        writer = Ros2Writer(f)
        schemas = {k: writer.register_msgdef(k, v) for k, v in msgdef.items()}
        stamp = lambda t: {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}  # noqa: E731
        frames, centroids = marker_centroids(log.series("/tracker/markers", MARKER_COLUMNS))
        for t, (x, y, z) in zip(frames.tolist(), centroids.tolist(), strict=True):
            msg = {"header": {"stamp": stamp(t), "frame_id": "vicon_world"},
                   "pose": {"position": {"x": x, "y": y, "z": z},
                            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}
            writer.write_message("/vicon/foot", schemas["geometry_msgs/msg/PoseStamped"], msg, t, t)
        for topic, t, m in log.messages(["/ft/wrench", "/drives/state"]):
            if topic == "/ft/wrench":  # the lab's sensor x is footprobe's y: F_lab = Rz(-90°) F
                msg = {"header": {"stamp": stamp(t), "frame_id": "ati_mini45"},
                       "wrench": {"force": {"x": m.fy, "y": -m.fx, "z": m.fz},
                                  "torque": {"x": m.ty, "y": -m.tx, "z": m.tz}}}
                writer.write_message("/ati/ft", schemas["geometry_msgs/msg/WrenchStamped"], msg, t, t)
            else:  # one DriveStates a tick, every joint in it
                msg = {"header": {"stamp": stamp(t), "frame_id": ""}, "name": [names[j] for j in m.joint],
                       "position": list(m.position), "velocity": [], "effort": []}
                writer.write_message("/joint_states", schemas["sensor_msgs/msg/JointState"], msg, t, t)
        writer.finish()


LAB_MAP = """
[topics]
wrench = "/ati/ft"
joint_states = "/joint_states"
foot_pose = "/vicon/foot"
[joints]
hip_abduction = "lf_haa"
hip_flexion = "lf_hfe"
knee = "lf_kfe"
[frames]
world = "vicon_world"
[rig]
ft_rotation_rpy_deg = [0.0, 0.0, 90.0]
"""


def test_a_labs_bag_imports_by_its_map_and_its_probes_are_found(session: Path, tmp_path: Path) -> None:
    lab = tmp_path / "lab.mcap"
    _lab_bag(session, lab)
    (tmp_path / "MAP.toml").write_text(LAB_MAP)
    out = tmp_path / "lab_log.mcap"
    run_cli("import", str(lab), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    with Log.open(out) as log:
        assert "/probe/events" not in log.topics
        meta = log.metadata()["footprobe.import"]
        assert json.loads(meta["topics"])["wrench"] == "/ati/ft" and meta["map"].endswith("MAP.toml")
    found, summary = label_log(out)
    events = [lb for lb in label_log(session)[0] if lb.outcome in ("slipped", "held", "slipped_normal")]
    assert summary["source"] == "streams" and len(found) == len(events)
    for f, e in zip(found, events, strict=True):
        assert f.t_start_ns <= e.t_end_ns and e.t_start_ns <= f.t_end_ns  # the same probe
        assert abs(f.target_x - e.target_x) < 0.01 and abs(f.target_y - e.target_y) < 0.01
    assert [f.outcome for f in found] == [e.outcome for e in events]
    close = [abs(f.mu_f - e.mu_f) <= 0.01 for f, e in zip(found, events, strict=True)]
    assert sum(close) >= len(close) - 1, [(f.mu_f, e.mu_f) for f, e in zip(found, events, strict=True)]


def test_without_tracking_the_slip_comes_from_the_forces(session: Path, tmp_path: Path) -> None:
    """A lab's bag of the F/T and the joints only: its probes are found and their slip read from the forces."""
    lab = tmp_path / "lab.mcap"
    _lab_bag(session, lab)
    (tmp_path / "MAP.toml").write_text(LAB_MAP.replace('foot_pose = "/vicon/foot"\n', ""))
    out = tmp_path / "forces_only.mcap"
    run_cli("import", str(lab), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    with Log.open(out) as log:
        assert not {"/foot/pose", "/tracker/markers", "/probe/events"} & set(log.topics)
    found = label_log(out)[0]
    events = [lb for lb in label_log(session)[0] if lb.outcome in ("slipped", "held", "slipped_normal")]
    assert [f.outcome for f in found] == [e.outcome for e in events]
    assert all(abs(f.mu_f - e.mu_f) <= 0.1 for f, e in zip(found, events, strict=True)), \
        [(f.mu_f, e.mu_f) for f, e in zip(found, events, strict=True)]


def test_a_ros1_bag_imports(session: Path, bag: Path, tmp_path: Path) -> None:
    """The export's wrench, joint states and markers rewritten as a ROS 1 bag by rosbags' own writer."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.typesys import Stores, get_typestore

    ros1 = get_typestore(Stores.ROS1_NOETIC)
    ros1.register({k: v for k, v in typestore().fielddefs.items() if k.startswith("mocap4r2_msgs/")})
    path = tmp_path / "lab.bag"
    wanted = {"/ft/wrench", "/joint_states", "/tracker/markers"}
    with AnyReader([bag], default_typestore=typestore()) as reader, Ros1Writer(path) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=ros1) for c in reader.connections
                 if c.topic in wanted}
        for c, t, raw in reader.messages([c for c in reader.connections if c.topic in wanted]):
            msg = reader.deserialize(raw, c.msgtype)
            if hasattr(msg, "header"):  # ROS 1 headers have a sequence number
                msg.header = ros1.types["std_msgs/msg/Header"](0, msg.header.stamp, msg.header.frame_id)
            writer.write(conns[c.topic], t, ros1.serialize_ros1(msg, c.msgtype))
    (tmp_path / "MAP.toml").write_text('[topics]\nwrench = "/ft/wrench"\njoint_states = "/joint_states"\n'
                                       'markers = "/tracker/markers"\n')
    out = tmp_path / "from_ros1.mcap"
    run_cli("import", str(path), "-o", str(out), "--map", str(tmp_path / "MAP.toml"), check=True)
    with Log.open(session) as a, Log.open(out) as b:
        assert b.topics["/ft/wrench"].count == a.topics["/ft/wrench"].count
        assert b.topics["/tracker/markers"].count == a.topics["/tracker/markers"].count
    assert len(label_log(out)[0]) == len([lb for lb in label_log(session)[0] if lb.outcome != "aborted"])


@pytest.mark.parametrize(("edit", "message"), [
    ({"wrench": "/nope"}, "no topic '/nope' (the map's wrench)"),
    ({"wrench": "/joint_states"}, "cannot be the wrench"),
    ({"markers": "/ft/wrench"}, "/ft/wrench is geometry_msgs/msg/WrenchStamped, which cannot be the markers"),
    ({"depth": "/depth/image", "camera_info": "/depth/camera_info", "tf": "/tf_static", "tf_static": None},
     "no transform from 'world' to the depth frame"),
])
def test_a_map_that_does_not_fit_the_bag_is_one_line_and_writes_nothing(bag: Path, tmp_path: Path, edit: dict,
                                                                         message: str) -> None:
    topics = {"wrench": "/ft/wrench", "joint_states": "/joint_states", "foot_pose": "/foot/pose"} | edit
    bag_map = BagMap.model_validate({"topics": {k: v for k, v in topics.items() if v}})
    out = tmp_path / "out.mcap"
    with pytest.raises(LogError, match=message.replace("(", r"\(").replace(")", r"\)")):
        import_bag(bag, out, bag_map)
    assert not list(tmp_path.iterdir())


def test_a_bad_map_file_is_one_line(bag: Path, tmp_path: Path) -> None:
    m = tmp_path / "MAP.toml"
    for text, message in (("[topics\n", "not valid TOML"), ('[topics]\nwrench = "/ft/wrench"\n', "joint_states"),
                          ('[topics]\nwrench="/a"\njoint_states="/b"\n[joints]\nknee="j3"\n', "must name exactly"),
                          ('[topics]\nwrench="/a"\njoint_states="/b"\nfoo="/c"\n', "foo")):
        m.write_text(text)
        proc = run_cli("import", str(bag), "-o", str(tmp_path / "x.mcap"), "--map", str(m))
        assert proc.returncode == 2 and message in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    proc = run_cli("import", str(bag), "-o", str(tmp_path / "x.mcap"), "--map", str(m))
    assert not (tmp_path / "x.mcap").exists()
    bad_joint = '[topics]\nwrench="/ft/wrench"\njoint_states="/joint_states"\nfoot_pose="/foot/pose"\n' \
                '[joints]\nhip_abduction="a"\nhip_flexion="hip_flexion"\nknee="knee"\n'
    m.write_text(bad_joint)
    proc = run_cli("import", str(bag), "-o", str(tmp_path / "x.mcap"), "--map", str(m))
    assert proc.returncode == 2 and "has no joint a" in proc.stderr


def test_a_damaged_bag_is_one_line_writes_nothing_and_a_cut_one_recovers(bag: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    data = bytearray(_mcap(bag).read_bytes())
    with open(_mcap(bag), "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    inside = chunk.chunk_start_offset + chunk.chunk_length // 2  # in its compressed records: only the CRC can tell
    corrupt, cut = tmp_path / "corrupt.mcap", tmp_path / "cut.mcap"
    corrupt.write_bytes(bytes(data[:inside]) + bytes(b ^ 0x5A for b in data[inside:inside + 64]) +
                        bytes(data[inside + 64:]))
    cut.write_bytes(bytes(data[:len(data) // 2]))
    for damaged, message in ((corrupt, "is damaged"), (cut, "footprobe recover")):
        proc = run_cli("import", str(damaged), "-o", str(tmp_path / "out.mcap"))
        assert proc.returncode == 2 and message in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
        assert not [p for p in tmp_path.iterdir() if p.name.startswith("out")]
    run_cli("recover", str(cut), "-o", str(tmp_path / "fixed.mcap"), check=True)
    run_cli("import", str(tmp_path / "fixed.mcap"), "-o", str(tmp_path / "out.mcap"), check=True)
    with Log.open(tmp_path / "out.mcap") as log:
        assert log.topics["/ft/wrench"].count > 0


def test_export_refuses_to_replace_without_force_and_never_replaces_a_foreign_folder(session: Path, bag: Path,
                                                                                    tmp_path: Path) -> None:
    proc = run_cli("export", str(session), "-o", str(bag))
    assert proc.returncode == 2 and "exists; pass --force" in proc.stderr
    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep")
    proc = run_cli("export", str(session), "-o", str(foreign), "--force")
    assert proc.returncode == 2 and "never replaced" in proc.stderr and (foreign / "mine.txt").read_text() == "keep"
    copy = tmp_path / "copy"
    shutil.copytree(bag, copy)
    before = (copy / "metadata.yaml").read_text()
    run_cli("export", str(session), "-o", str(copy), "--force", check=True)
    assert (copy / "metadata.yaml").read_text().count("topic_metadata") == before.count("topic_metadata")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_events_and_streams_are_compared(session: Path) -> None:
    _, summary = label_log(session)
    check = summary["streams_check"]
    assert check["found"] == check["event_probes"] and check["extra"] == 0
    assert check["same_outcome"] == check["found"]
    assert check["within_count"] >= check["labelled_pairs"] - 1


def test_footprobe_msgs_as_committed_match_the_proto_schemas() -> None:
    """The committed .msg files, parsed by rosbags (not by our generator), have every field of their .proto message
    but the header's, in order, with the same widths."""
    from rosbags.typesys import get_types_from_msg

    from logformat.rosmsg import MESSAGES, ros_type

    # the .msg's base type for each protobuf field type (FieldDescriptor.TYPE_*): double, uint32, uint64, int32,
    # string, bool, enum
    expected = {1: "float64", 13: "uint32", 4: "uint64", 5: "int32", 9: "string", 8: "bool", 14: "uint8"}
    for cls in MESSAGES:
        path = REPO / "schemas" / "footprobe_msgs" / "msg" / f"{cls.DESCRIPTOR.name}.msg"
        _, fields = get_types_from_msg(path.read_text(), ros_type(cls))[ros_type(cls)]
        assert fields[0][0] == "header"
        proto = [fd for fd in cls.DESCRIPTOR.fields if fd.name not in ("timestamp", "frame_id")]
        assert [name for name, _ in fields[1:]] == [fd.name for fd in proto], cls.DESCRIPTOR.name
        for (_, (_, (base, _))), fd in zip(fields[1:], proto, strict=True):
            assert base == expected[fd.type], (cls.DESCRIPTOR.name, fd.name, base)


def test_the_urdf_is_the_leg(tmp_path: Path) -> None:
    """MuJoCo's own URDF parser reads the exported URDF; its foot lands where contract.leg puts it."""
    import mujoco

    from contract.leg import foot_position
    from contract.urdf import leg_urdf

    urdf = leg_urdf().replace("<robot name=\"footprobe_leg\">",
                              '<robot name="footprobe_leg"><mujoco><compiler fusestatic="false"/></mujoco>')
    model = mujoco.MjModel.from_xml_string(urdf)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for q in rng.uniform([-0.5, -1.5, -2.0], [0.5, 1.5, 0.0], size=(20, 3)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        assert np.allclose(data.body("foot").xpos, foot_position(q), atol=1e-9)


@pytest.mark.parametrize("kind", ["log", "ros2"])
def test_every_path_a_layout_names_is_in_a_real_log_or_bag(session: Path, bag: Path, kind: str,
                                                           tmp_path: Path) -> None:
    from ros.layouts import message_paths

    out = tmp_path / f"{kind}.json"
    run_cli("layout", "--for", kind, "-o", str(out), check=True)
    paths = message_paths(json.loads(out.read_text()))
    assert len(paths) > 10
    if kind == "log":
        from logformat.topics import MESSAGE_TYPES

        with Log.open(session) as log:
            topics = log.topics
        for topic, fields in paths:
            assert topic in topics, topic
            desc = MESSAGE_TYPES[topics[topic].schema].DESCRIPTOR
            for name in fields:
                fd = desc.fields_by_name.get(name)
                assert fd is not None, f"{topic}: {'.'.join(fields)}"
                desc = fd.message_type if fd.message_type else desc
    else:
        from rosbags.highlevel import AnyReader

        with AnyReader([bag], default_typestore=typestore()) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            defs = reader.typestore.fielddefs
        for topic, fields in paths:
            assert topic in types, topic
            typename = types[topic]
            for name in fields:
                members = dict(defs[typename][1])
                assert name in members, f"{topic}: {'.'.join(fields)}"
                node, spec = members[name]
                if node in (3, 4):  # an array or sequence: its element
                    node, spec = spec[0]
                typename = spec if node == 2 else ""  # a nested message, else a base type: nothing below it
    assert set(TOPICS_ROS2) >= {"/ft/wrench", "/probe/events"}
