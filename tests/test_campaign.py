"""Campaigns on Dask: a small one on a LocalCluster, its driver SIGKILLed and the campaign resumed; a failed
session is a row; the analysis over a campaign folder equals the analysis of each log alone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from footprobe.campaign import CampaignConfig, read_manifest, run_campaign
from tests.conftest import REPO, run_cli

CAMPAIGN = """
terrains = ["flat", "incline:20"]
frictions = [0.8, 0.5]
seeds = [0]
footholds = ["grid:1x2"]
scan_frames = 2
"""


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def _alive(pids: set[int]) -> set[int]:
    return {p for p in pids if Path(f"/proc/{p}").exists()
            and (Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z")}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 sessions of grid:1x2, the driver SIGKILLed after the first finished, then resumed."""
    base = tmp_path_factory.mktemp("campaign")
    toml = base / "campaign.toml"
    toml.write_text(CAMPAIGN)
    out = base / "out"
    exe = Path(sys.executable).with_name("footprobe")
    driver = subprocess.Popen([str(exe), "campaign", str(toml), "-o", str(out), "--workers", "2", "--json"],
                              cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and driver.poll() is None:
        if any(r["status"] == "done" for r in read_manifest(out)) if (out / "manifest.parquet").exists() else False:
            break
        time.sleep(0.2)
    workers = _descendants(driver.pid)
    assert driver.poll() is None and workers, "the campaign ended before it could be killed"
    first = {r["name"]: os.stat(out / r["log"]).st_mtime_ns for r in read_manifest(out) if r["status"] == "done"}
    driver.send_signal(signal.SIGKILL)
    driver.wait(timeout=30)
    deadline = time.monotonic() + 30
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(workers), "Dask's nannies and workers outlived their driver"
    resumed = run_cli("campaign", str(toml), "-o", str(out), "--workers", "2", "--json", check=True, timeout=600)
    result = json.loads(resumed.stdout)
    assert result["sessions"] == 4 and result["done"] == 4 and result["failed"] == 0
    assert result["skipped"] >= len(first)
    for r in read_manifest(out):
        if r["name"] in first:  # done before the kill: skipped, its log untouched
            assert os.stat(out / r["log"]).st_mtime_ns == first[r["name"]]
    return out


def test_the_resumed_campaign_has_every_session_done(campaign: Path) -> None:
    rows = read_manifest(campaign)
    assert sorted(r["name"] for r in rows) == sorted(
        f"{t}_mu{f:g}_seed0_grid-1x2" for t in ("flat", "incline-20") for f in (0.8, 0.5))
    for r in rows:
        assert r["status"] == "done" and r["error"] == "" and (campaign / r["log"]).is_file(), r
        assert r["slipped"] + r["held"] + r["slipped_normal"] + r["aborted"] == 2
    flat = {r["friction"]: r["mu_f_median"] for r in rows if r["terrain"] == "flat"}
    assert flat[0.8] > flat[0.5] + 0.2  # the physics shows through the manifest
    again = json.loads(run_cli("campaign", str(campaign.parent / "campaign.toml"), "-o", str(campaign), "--json",
                               check=True).stdout)
    assert again["skipped"] == 4 and again["done"] == 4


def test_the_analysis_of_a_campaign_equals_each_log_alone(campaign: Path, tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    logs = [campaign / r["log"] for r in read_manifest(campaign)]  # the campaign's order: the training order
    run_cli("label", str(campaign), "-o", str(tmp_path / "labels"), "--workers", "2", check=True)
    run_cli("dem", str(campaign), "-o", str(tmp_path / "dem"), "--workers", "2", check=True)
    for log in logs[:2]:
        alone = tmp_path / f"{log.stem}.parquet"
        run_cli("label", str(log), "-o", str(alone), check=True)
        assert pq.read_table(tmp_path / "labels" / alone.name).equals(pq.read_table(alone))
        dem = tmp_path / f"{log.stem}.npz"
        run_cli("dem", str(log), "-o", str(dem), check=True)
        with np.load(dem) as a, np.load(tmp_path / "dem" / dem.name) as b:
            assert a.files == b.files and all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
                                              for k in a.files)
    target = str(logs[0])
    fanned, alone = tmp_path / "fanned.npz", tmp_path / "alone.npz"
    run_cli("predict", "--train", str(campaign), "--target", target, "--k", "3", "-o", str(fanned), "--workers", "2",
            check=True)
    run_cli("predict", "--train", *map(str, logs), "--target", target, "--k", "3", "-o", str(alone), check=True)
    with np.load(fanned) as a, np.load(alone) as b:
        for key in ("cluster_mu", "test_mu", "test_pred", "mu_map", "cluster_map"):
            np.testing.assert_array_equal(a[key], b[key])


def test_a_failing_session_is_a_row_and_the_rest_go_on(tmp_path: Path) -> None:
    terrain = tmp_path / "ridge.npz"
    np.savez(terrain, heights=np.zeros((301, 301)), cell_size=0.001)
    campaign = CampaignConfig(terrains=["flat", str(terrain)], footholds=["grid:1x1"], scan_frames=0)
    terrain.unlink()  # gone before its session runs: that session fails in its worker
    result = run_campaign(campaign, tmp_path / "out", workers=1, progress=False)
    assert (result.done, result.failed) == (1, 1)
    rows = {r["terrain"]: r for r in read_manifest(tmp_path / "out")}
    assert rows["flat"]["status"] == "done"
    assert rows[str(terrain)]["status"] == "failed" and "no terrain file" in rows[str(terrain)]["error"]
    assert "\n" not in rows[str(terrain)]["error"]


def test_a_bad_campaign_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "c.toml"
    bad.write_text('terrains = ["incline:99"]\nfrictions = [nan]\n')
    proc = run_cli("campaign", str(bad), "-o", str(tmp_path / "out"))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "frictions" in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()
