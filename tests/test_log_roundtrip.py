"""Every message type goes through the recorder and comes back from the reader unchanged."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message
from mcap.reader import make_reader

from contract.pinhole import camera_pose
from logformat.reader import Log
from logformat.topics import TOPICS
from logformat.writer import Recorder
from rig.samplelog import CAMERA_HEIGHT_M, K, plane_depth

T0 = 1_700_000_000_000_000_000


def filled(cls: type[Message], seed: int = 1) -> Message:
    """A message with every field set to a distinct, non-default value (timestamps left unset)."""
    msg = cls()
    for i, fd in enumerate(cls.DESCRIPTOR.fields, start=seed):
        if fd.message_type is not None and fd.message_type.full_name == "google.protobuf.Timestamp":
            continue
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            if fd.is_repeated:
                getattr(msg, fd.name).add().CopyFrom(filled(fd.message_type._concrete_class, i))
            else:
                getattr(msg, fd.name).CopyFrom(filled(fd.message_type._concrete_class, i))
            continue
        value = _value(fd, i)
        if fd.is_repeated:
            getattr(msg, fd.name).extend([value, value])
        else:
            setattr(msg, fd.name, value)
    return msg


def _value(fd: FieldDescriptor, i: int) -> object:
    if fd.type == FieldDescriptor.TYPE_ENUM:
        return fd.enum_type.values[-1].number
    if fd.type in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        return i + 0.5
    if fd.type == FieldDescriptor.TYPE_BOOL:
        return True
    if fd.type == FieldDescriptor.TYPE_STRING:
        return f"s{i}"
    if fd.type == FieldDescriptor.TYPE_BYTES:
        return bytes([i % 256, 0, 255])
    return i + 1


@pytest.fixture(scope="module")
def roundtrip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, list[Message]]]:
    path = tmp_path_factory.mktemp("rt") / "all.mcap"
    sent: dict[str, list[Message]] = {}
    with Recorder(path) as rec:
        for k, topic in enumerate(TOPICS):
            if topic.name == "/session":
                continue
            for j in range(3):
                msg = filled(topic.message, seed=k + j)
                rec.write(topic.name, msg, T0 + 1000 * j + k)
                sent.setdefault(topic.name, []).append(msg)
    return path, sent


def test_every_message_type_round_trips(roundtrip: tuple[Path, dict[str, list[Message]]]) -> None:
    path, sent = roundtrip
    with Log.open(path) as log:
        got: dict[str, list[Message]] = {}
        for topic, t_ns, msg in log.messages(list(sent)):
            got.setdefault(topic, []).append(msg)
            if msg.DESCRIPTOR.fields_by_name.get("timestamp"):
                assert msg.timestamp.ToNanoseconds() == t_ns  # timestamp == log_time == acquisition time
    assert set(got) == set(sent)
    for topic, msgs in sent.items():
        assert got[topic] == msgs, topic


def test_no_timestamp_left_unset(roundtrip: tuple[Path, dict[str, list[Message]]]) -> None:
    path, _ = roundtrip
    before = time.time_ns()
    with open(path, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages():
            assert msg.log_time >= T0 or channel.topic == "/session"
            assert msg.publish_time == msg.log_time <= before or channel.topic == "/session", \
                "Foxglove's writer sets publish_time to the acquisition time too"
    with Log.open(path) as log:
        (session,) = [m for _, _, m in log.messages("/session")]
        assert session.timestamp.ToNanoseconds() > 0 and session.session_id and session.software_version


def test_series_gives_numpy_columns(sample_log: Path) -> None:
    with Log.open(sample_log) as log:
        w = log.series("/ft/wrench")
        assert w["fz"].dtype == np.float64 and w["rdt_sequence"].dtype == np.uint32
        assert len(w["t_ns"]) == log.topics["/ft/wrench"].count == 2000
        assert np.all(np.diff(w["t_ns"]) > 0)
        assert np.array_equal(w["rdt_sequence"], np.arange(2000))
        pose = log.series("/foot/pose")
        assert "pose.position.x" in pose
        with pytest.raises(KeyError, match="columns"):
            w["nope"]


def test_depth_frames_carry_intrinsics_and_pose(sample_log: Path) -> None:
    with Log.open(sample_log) as log:
        frames = iter(log.depth_frames())
        frame = next(frames)
        assert frame.depth_m.shape == (480, 640) and frame.depth_m.dtype == np.float32
        np.testing.assert_allclose(frame.K, K)
        np.testing.assert_allclose(frame.T_world_camera, camera_pose(CAMERA_HEIGHT_M), atol=1e-12)
        # the decoded depth is the plane the sample rendered, to the mm quantisation and the noise
        truth = plane_depth(camera_pose(CAMERA_HEIGHT_M)) * 1e-3
        assert np.nanmedian(np.abs(frame.depth_m - truth)) < 3e-3
        assert sum(1 for _ in frames) + 1 == log.topics["/depth/image"].count


def test_log_carries_software_and_config(tmp_path: Path) -> None:
    from pydantic import BaseModel

    class Cfg(BaseModel):
        kind: str = "virtual"
        friction: float = 0.8

    path = tmp_path / "cfg.mcap"
    with Recorder(path, rig_config=Cfg()) as rec:
        rec.attach("terrain_ground_truth.npz", b"\x00" * 10)
    with Log.open(path) as log:
        assert log.config() == {"kind": "virtual", "friction": 0.8}
        meta = log.metadata()
        assert meta["footprobe.software"]["version"] and meta["footprobe.software"]["git_commit"]
        assert meta["footprobe.config"]["model"] == "Cfg"
        assert set(log.attachment_names()) == {"rig_config.json", "terrain_ground_truth.npz"}
        assert log.attachment("terrain_ground_truth.npz") == b"\x00" * 10


def test_single_topic_fast_path_agrees_with_mcap_reader(sample_log: Path) -> None:
    with open(sample_log, "rb") as f:
        ref = [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=["/drives/state"])]
    with Log.open(sample_log) as log:
        got = [(t, msg.SerializeToString()) for _, t, msg in log.messages("/drives/state")]
    assert len(got) == 2000 and got == ref  # one DriveStates a tick, every joint in it
