"""The .proto files in schemas/ are the single source of truth for the generated code."""

from __future__ import annotations

import pytest

from logformat import codegen
from logformat.topics import SCHEMA_PACKAGE, TOPICS, markdown_table


def test_generated_code_matches_schemas() -> None:
    assert codegen.proto_files(), "no .proto files found under schemas/"
    assert codegen.drift() == [], "run `make schemas`; commit logformat/messages/, schemas/footprobe_msgs/"


def test_every_topic_uses_a_versioned_or_foxglove_schema() -> None:
    for t in TOPICS:
        package = t.schema.rsplit(".", 1)[0]
        assert package in (SCHEMA_PACKAGE, "foxglove"), t
    names = {t.schema for t in TOPICS}
    # rerun and Foxglove only import these under their exact well-known names
    assert {"foxglove.RawImage", "foxglove.CameraCalibration", "foxglove.FrameTransforms",
            "foxglove.PoseInFrame"} <= names


def test_the_docs_document_every_topic() -> None:
    readme = (codegen.REPO / "docs" / "log-format.md").read_text()
    assert markdown_table() in readme, \
        "docs/log-format.md: the topic table is stale: paste logformat.topics.markdown_table()"



def test_rows_are_the_bytes_upb_writes() -> None:
    """Every message the control tick logs as rows encodes, for any values, to what upb writes for the same
    message: NaN, inf, -0.0 and 0.0 (left out), negative int32, uint32 past a byte, bools, zero time parts."""
    import functools
    import itertools
    import math

    import numpy as np
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    from logformat.messages.drive_pb2 import DriveCommands, DriveStates
    from logformat.messages.markers_pb2 import MarkerSample
    from logformat.messages.probe_pb2 import ForceCommand
    from logformat.messages.wrench_pb2 import Wrench
    from logformat.rows import RowLayout

    rng = np.random.default_rng(7)
    joints = {"node_id": [1, 2, 3], "joint": ["hip_abduction", "hip_flexion", "knee"]}
    layouts = [RowLayout(Wrench, {"frame_id": "ft_sensor"}), RowLayout(ForceCommand, {"frame_id": "world"}),
               RowLayout(MarkerSample, {"frame_id": ""}), RowLayout(PoseInFrame, {"frame_id": "world"}),
               RowLayout(DriveStates, joints, 3),
               RowLayout(DriveCommands, joints, {f: 3 for f in ("target_position", "target_velocity",
                                                                 "target_torque", "target_current", "controlword",
                                                                 "mode")})]
    specials = [math.nan, math.inf, -math.inf, -0.0, 0.0, 5e-324]
    for layout in layouts:
        fields = layout.cls.DESCRIPTOR.fields_by_name
        stamps, floats, ints, want = [], [], [], []
        for k in range(400):
            t = [0, 999, 2_000_000_000, 1_765_000_000_000_000_001][k % 4] + int(rng.integers(0, 2)) * k
            f = [float(v) if rng.random() < 0.7 else specials[int(rng.integers(len(specials)))]
                 for v in rng.normal(size=len(layout.floats))]
            i = []
            for name in layout.ints:
                kind = fields[name.split("[")[0]].type
                i.append(int(rng.integers(0, 2)) if kind == fields[name.split("[")[0]].TYPE_BOOL
                         else int(rng.integers(-2**31, 2**31)) if kind == fields[name.split("[")[0]].TYPE_INT32
                         else int(rng.integers(0, 2**32)) if rng.random() < 0.5 else int(rng.integers(0, 3)))
            msg = layout.cls()
            for names, values in ((layout.floats, f), (layout.ints, i)):
                for name, v in zip(names, values, strict=True):
                    *path, base = name.split("[")[0].split(".")  # a nested message's field: pose.position.x
                    owner = functools.reduce(getattr, path, msg)
                    if "[" in name:
                        getattr(owner, base).append(v)
                    else:
                        setattr(owner, base, v)  # sets the messages around it too, as a builder does
            for name, v in (("frame_id", "ft_sensor" if layout.cls is Wrench else "world"),):
                if name in fields and layout.cls in (Wrench, ForceCommand, PoseInFrame):
                    setattr(msg, name, v)
            if "node_id" in fields:
                msg.node_id.extend(joints["node_id"])
                msg.joint.extend(joints["joint"])
            msg.timestamp.seconds, msg.timestamp.nanos = divmod(t, 1_000_000_000)  # set, as the recorder does
            stamps.append(t)
            floats.append(f)
            ints.append(i)
            want.append(msg.SerializeToString())
        data, offsets = layout.encode(stamps, floats, ints)
        got = [data[a:b] for a, b in itertools.pairwise(offsets)]
        assert got == want, layout.cls.__name__
    # a nested message's body of 128 bytes or more takes a longer length: the body moves up behind it
    from google.protobuf.internal.encoder import _VarintBytes

    from logformat.rows import _close_nested

    for size in (127, 128, 300, 20_000):
        body = rng.integers(0, 256, size).astype(np.uint8)
        out = np.zeros(size + 8, dtype=np.uint8)
        out[0], out[2:2 + size] = 0x1A, body
        end = _close_nested(out, 0, 2 + size)
        assert out[:end].tobytes() == b"\x1a" + _VarintBytes(size) + body.tobytes()  # protobuf's own varint
    wrench = layouts[0]
    for ints in ([0, 2**32, 0, 0], [0, 0, 0, 2], [-1, 0, 0, 0]):  # uint32 past its range, a bool of 2, a uint32 < 0
        with pytest.raises(ValueError, match="outside its field's range"):
            wrench.encode([1], [[0.0] * 6], [ints])
    with pytest.raises(ValueError, match="negative timestamp"):
        wrench.encode([-1], [[0.0] * 6], [[0] * 4])
    with pytest.raises(TypeError, match="strings only as constants"):
        RowLayout(Wrench)

