"""rerun's own MCAP importer reads our logs: pinhole, transforms and depth image data."""

from __future__ import annotations

from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from analysis.replay import mcap_to_rrd
from contract.errors import LogError


def components(rrd: Path) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for col in RrdReader(str(rrd)).store().schema().component_columns():
        out.setdefault(col.entity_path, set()).add(col.component)
    return out


def test_rerun_convert_produces_expected_entities(sample_log: Path, tmp_path: Path) -> None:
    rrd = mcap_to_rrd(sample_log, tmp_path / "sample.rrd")
    comps = components(rrd)
    assert {"Pinhole:image_from_camera", "Pinhole:resolution"} <= comps["/depth/calibration"]
    assert {"Transform3D:translation", "Transform3D:quaternion"} <= comps["/tf"]
    assert {"Image:buffer", "Image:format"} <= comps["/depth/image"]
    # rerun maps foxglove.PoseInFrame to a pose in its frame
    assert {"InstancePoses3D:translations", "InstancePoses3D:quaternions", "CoordinateFrame:frame"} <= \
        comps["/foot/pose"]
    assert "footprobe.v1.Wrench:message" in comps["/ft/wrench"]


def test_truncated_log_is_refused_before_rerun_sees_it(sample_log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(sample_log.read_bytes()[:100_000])
    with pytest.raises(LogError, match="recover"):
        mcap_to_rrd(cut, tmp_path / "cut.rrd")
