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
