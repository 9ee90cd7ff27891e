"""The .proto files in schemas/ are the single source of truth for the generated code."""

from __future__ import annotations

from contract.logformat import codegen
from contract.logformat.topics import SCHEMA_PACKAGE, TOPICS, markdown_table


def test_generated_code_matches_schemas() -> None:
    assert codegen.proto_files(), "no .proto files found under schemas/"
    assert codegen.drift() == [], "run `make schemas`; commit contract/logformat/messages/, schemas/footprobe_msgs/"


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
        "docs/log-format.md: the topic table is stale: paste contract.logformat.topics.markdown_table()"


def test_the_drive_encoders_write_upbs_bytes() -> None:
    """The hand encoders of the per-tick drive messages write, for any values, what upb writes for the same
    message: NaN, inf, -0.0, negative modes, zero time parts and status words past a byte included."""
    import math

    import numpy as np

    from contract.logformat.drives import drive_commands_encoder, drive_states_encoder
    from contract.logformat.messages.drive_pb2 import DriveCommands, DriveStates

    rng = np.random.default_rng(7)
    ids, joints = [1, 2, 3], ["hip_abduction", "hip_flexion", "knee"]
    specials = [math.nan, math.inf, -0.0, 0.0, -1e300]
    for encoder, cls in ((drive_states_encoder(ids, joints), DriveStates),
                         (drive_commands_encoder(ids, joints), DriveCommands)):
        for k in range(300):
            t_ns = [0, 999, 2_000_000_000, 1_765_000_000_000_000_001][k % 4] + int(rng.integers(0, 2)) * k
            doubles = [[float(v) for v in rng.normal(size=3)] for _ in encoder.doubles]
            doubles[k % len(doubles)][k % 3] = specials[k % len(specials)]
            ints = [[int(v) for v in rng.integers(-300, 70_000, 3)] for _ in encoder.ints]
            if cls is DriveStates:
                ints[0] = [abs(v) for v in ints[0]]  # uint32 statusword; mode (int32) may be negative
                ints[2] = [abs(v) for v in ints[2]]
            else:
                ints[0] = [abs(v) for v in ints[0]]
            want = cls(node_id=ids, joint=joints, **dict(zip(encoder.doubles, doubles, strict=True)),
                       **dict(zip(encoder.ints, ints, strict=True)))
            want.timestamp.seconds, want.timestamp.nanos = divmod(t_ns, 1_000_000_000)  # set, as the recorder does
            got = encoder.encode(t_ns, *doubles, tuple(v for row in ints for v in row))
            assert got == want.SerializeToString(), (cls.__name__, k)
            assert cls.FromString(got) == want or any(math.isnan(v) for d in doubles for v in d)
