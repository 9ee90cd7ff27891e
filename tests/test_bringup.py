"""`footprobe check --rig RIG.toml` against `footprobe twin` in another process, through a hardware-mode file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rig.config import RigConfig
from rig.session import twin_process
from rig.twin import free_udp_port
from tests.conftest import hardware_toml, realsense_recording, run_cli

pytestmark = pytest.mark.serial  # a process paced to the wall clock: the machine to itself



def test_check_passes_against_a_twin_and_fails_naming_a_dead_device(tmp_path: Path) -> None:
    with twin_process(tmp_path, drives={"emulated_mapping": "alternate"}) as twin_toml:
        rig = hardware_toml(RigConfig.load(twin_toml), tmp_path / "rig.toml")
        frames = [np.full((48, 64), 750, np.uint16)] * 6  # the camera: a recording, relative to the file
        realsense_recording(tmp_path / "camera.db3", frames, 0.001, 60.0, 60.0, 31.5, 23.5, 0.0, 33.3)
        rig.write_text(rig.read_text().replace('kind = "none"', 'kind = "realsense"\nbag = "camera.db3"'))
        good = run_cli("check", "--rig", str(rig), "--duration", "1.5", timeout=120)
        dead = tmp_path / "dead-ft.toml"  # the F/T at a port nothing serves
        dead.write_text(rig.read_text().replace(f"port = {RigConfig.load(rig).forcetorque.port}\n",
                                                f"port = {free_udp_port()}\ncounts_per_force = 1e6\n"
                                                "counts_per_torque = 1e6\n", 1))
        bad = run_cli("check", "--rig", str(dead), "--duration", "1", timeout=120)
    print(good.stdout, good.stderr)
    assert good.returncode == 0, good.stdout + good.stderr
    lines = good.stdout.splitlines()
    drives = [ln for ln in lines if ln.startswith("drive ")]
    assert len(drives) == 3 and all("PASS" in ln and "vendor 0x00F00DBE" in ln for ln in drives)
    assert any(ln.startswith("F/T") and "1e+06 counts/N" in ln and "PASS" in ln for ln in lines)  # read over HTTP
    assert any(ln.startswith("tracker") and "PASS" in ln for ln in lines)
    assert any(ln.startswith("depth realsense") and "fx 60.0" in ln and "scale 1 mm" in ln and "PASS" in ln
               for ln in lines)
    print(bad.stdout, bad.stderr)
    assert bad.returncode == 1
    assert any(ln.startswith("F/T") and "FAIL" in ln and "no RDT records" in ln for ln in bad.stdout.splitlines())
    assert "failed: F/T" in bad.stderr
    twin_cfg = run_cli("check", "--rig", str(twin_toml), timeout=60)
    assert twin_cfg.returncode != 0 and "not 'hardware'" in twin_cfg.stderr
