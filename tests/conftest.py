from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rig.sim.gl import headless_default

headless_default()  # before any test imports MuJoCo: it reads MUJOCO_GL once
REPO = Path(__file__).resolve().parents[1]


def run_cli(*args: str, timeout: float = 300, check: bool = False) -> subprocess.CompletedProcess[str]:
    """Run the installed `footprobe` console script as a user would."""
    exe = Path(sys.executable).with_name("footprobe")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "footprobe"]
    proc = subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO,
                          env=os.environ | {"RERUN_ANALYTICS": "false"})
    if check and proc.returncode != 0:
        raise AssertionError(f"footprobe {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="session")
def sample_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rig.samplelog import record_sample_session

    path = tmp_path_factory.mktemp("sample") / "sample.mcap"
    record_sample_session(path, seconds=2.0)
    return path
