"""The locked environment: uv.lock matches pyproject.toml, a dependency changed without the lock is caught, and the
tools whose verdict the suite compares cannot float."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from tests.conftest import REPO

UV = REPO / ".uv" / "bin" / "uv"
# ruff, import-linter and mypy give the verdict; grpcio-tools' protoc and the protobuf runtime write the generated
# modules that the drift check compares byte for byte.
EXACT = {"ruff", "import-linter", "mypy", "grpcio-tools", "protobuf"}

needs_uv = pytest.mark.skipif(not UV.exists(), reason="uv is installed by `make setup` (.uv/bin/uv)")


def _lock_check(folder: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "UV_PYTHON": sys.executable, "UV_PYTHON_DOWNLOADS": "never"}
    return subprocess.run([str(UV), "lock", "--check", "--project", str(folder)], capture_output=True, text=True,
                          timeout=120, env=env)


def _dev_requirements() -> dict[str, Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["optional-dependencies"]["dev"]]
    return {r.name: r for r in reqs}


def test_the_verdict_tools_are_pinned_exactly() -> None:
    reqs = _dev_requirements()
    loose = {name for name in EXACT if not any(s.operator == "==" for s in reqs[name].specifier)}
    assert not loose, f"pin these exactly in the dev extra: {sorted(loose)}"


def test_every_direct_dependency_has_an_upper_bound() -> None:
    """Each direct dependency has an upper bound, so `make lock` cannot jump a major release unasked."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in [*project["dependencies"], *project["optional-dependencies"]["dev"]]]
    unbounded = [r.name for r in reqs if not any(s.operator in ("<", "<=", "==", "~=") for s in r.specifier)]
    assert not unbounded, f"give these an upper bound: {unbounded}"


@needs_uv
def test_the_lock_matches_pyproject() -> None:
    result = _lock_check(REPO)
    assert result.returncode == 0, result.stderr


@needs_uv
def test_a_dependency_changed_without_the_lock_fails_the_check(tmp_path: Path) -> None:
    for name in ("pyproject.toml", "uv.lock", "README.md"):
        shutil.copy(REPO / name, tmp_path / name)
    pyproject = tmp_path / "pyproject.toml"
    text = pyproject.read_text()
    assert '"tqdm>=4.66,<5"' in text
    pyproject.write_text(text.replace('"tqdm>=4.66,<5"', '"tqdm>=4.66,<4.67"'))
    result = _lock_check(tmp_path)
    assert result.returncode != 0
    assert "lock" in (result.stderr + result.stdout).lower()
