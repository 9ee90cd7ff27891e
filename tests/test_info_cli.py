from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import run_cli


def test_info_json_has_the_documented_keys(sample_log: Path) -> None:
    info = json.loads(run_cli("info", str(sample_log), "--json", check=True).stdout)
    assert {"path", "duration_s", "topics", "metadata", "attachments"} <= set(info)
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/ft/wrench"]["schema"] == "footprobe.v1.Wrench"
    assert topics["/ft/wrench"]["count"] == 2000
    assert abs(topics["/ft/wrench"]["rate_hz"] - 1000) < 1
    assert abs(topics["/depth/image"]["rate_hz"] - 30) < 1.5
    assert 1.9 < info["duration_s"] < 2.1
    assert "footprobe.software" in info["metadata"]


def test_info_text(sample_log: Path) -> None:
    out = run_cli("info", str(sample_log), check=True).stdout
    info = json.loads(run_cli("info", str(sample_log), "--json", check=True).stdout)
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith("  /")}
    assert set(rows) == {t["topic"] for t in info["topics"]}
    for t in info["topics"]:  # the table says what --json says
        assert rows[t["topic"]][1] == t["schema"] and int(rows[t["topic"]][2]) == t["count"], t
