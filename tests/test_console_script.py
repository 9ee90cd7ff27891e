"""The installed `footprobe` console script, as a user runs it: every command's entry point and parser in a
process of its own. The behaviour of each command is tested in-process elsewhere (tests.conftest.run_cli)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from footprobe.cli import _build_parser
from tests.conftest import run_cli

COMMANDS = sorted(_build_parser().commands)


def test_every_command_is_covered() -> None:
    assert len(COMMANDS) >= 17 and {"probe", "label", "predict", "replay", "campaign", "check"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_the_console_script_runs_each_command(command: str) -> None:
    proc = run_cli(command, "--help", script=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: footprobe {command}"), proc.stdout[:200]


def test_the_console_script_reads_a_log(sample_log: Path) -> None:
    proc = run_cli("info", str(sample_log), "--json", script=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["topics"]


def test_the_console_script_reports_an_error_in_one_line(tmp_path: Path) -> None:
    proc = run_cli("info", str(tmp_path / "missing.mcap"), script=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("footprobe info: error: ")


def test_traceback_shows_the_whole_error(tmp_path: Path) -> None:
    proc = run_cli("--traceback", "info", str(tmp_path / "missing.mcap"))
    assert proc.returncode == 2
    assert "Traceback (most recent call last)" in proc.stderr and "footprobe info: error: " in proc.stderr
