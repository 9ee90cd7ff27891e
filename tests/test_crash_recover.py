"""A recorder that is SIGKILLed loses at most ~1 s; `recover` saves the rest, and says what it dropped."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from contract.errors import LogError, TruncatedLogError
from logformat.reader import Log
from logformat.recover import recover
from tests.conftest import REPO, Output, run_cli


@pytest.fixture(scope="module")
def killed_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[int, int]], int]:
    """The partial log, the child's progress as (tick time, tick index) every 100th tick, and the kill's time."""
    path = tmp_path_factory.mktemp("crash") / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-m", "rig.samplelog", str(path), "--seconds", "120",
                              "--realtime", "--progress"], stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert child.stdout is not None
    lines = Output(child.stdout).wait_for_lines(40)  # ~4 s of data: it prints its tick time every 100 ms
    progress = [(int(line.split()[1]), int(line.split()[3])) for line in lines]
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=10)
    killed_at = time.time_ns()
    assert progress[-1][0] <= killed_at
    assert not path.exists()  # the log is NAME.partial until it is closed: the target never holds half a log
    return path.with_name(path.name + ".partial"), progress, killed_at


@pytest.mark.serial
def test_truncated_log_names_recover(killed_log: tuple[Path, list[tuple[int, int]], int]) -> None:
    path, _, _ = killed_log
    with pytest.raises(TruncatedLogError, match="footprobe recover"):
        Log.open(path)
    proc = run_cli("info", str(path))
    assert proc.returncode == 2 and "footprobe recover" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.serial
def test_recover_after_sigkill_loses_at_most_one_second(killed_log: tuple[Path, list[tuple[int, int]], int],
                                                        tmp_path: Path) -> None:
    path, progress, killed_ns = killed_log
    fixed = tmp_path / "fixed.mcap"
    proc = run_cli("recover", str(path), "-o", str(fixed), "--json", check=True)
    report = json.loads(proc.stdout)
    with Log.open(fixed) as log:
        wrench = log.series("/ft/wrench")
        n_depth = log.topics["/depth/image"].count
        assert "footprobe.recovered" in log.metadata()
    t = wrench["t_ns"]
    missing_s = (killed_ns - t[-1]) * 1e-9  # the ticks are stamped with the wall clock (--realtime)
    # every tick the child had made more than the flush interval (1 s) before the kill is recovered, whatever pace
    # it kept: its own progress lines say which tick it had reached when
    flushed = [i for t_ns, i in progress if t_ns <= killed_ns - 1_000_000_000]
    print(f"recovered {len(t)} wrench samples, {n_depth} depth frames; missing tail {missing_s:.3f} s; "
          f"dropped {report['dropped_bytes']} bytes")
    assert report["messages"] > 0 and report["file_size"] == path.stat().st_size
    # what is dropped is at most the chunk being written when the writer died (1 MiB plus the record across it)
    assert report["readable_bytes"] + report["dropped_bytes"] == report["file_size"]
    assert report["dropped_bytes"] < 2 * 1024 * 1024
    assert missing_s <= 1.0
    assert flushed and len(t) > flushed[-1]
    assert np.array_equal(wrench["rdt_sequence"], np.arange(len(t)))  # nothing lost in the middle
    assert n_depth >= 30 * (len(t) / 1000) - 2


def test_recover_keeps_metadata_and_refuses_garbage(tmp_path: Path, sample_log: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = sample_log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    report = recover(cut, tmp_path / "cut-fixed.mcap")
    assert report.bad_chunks + (report.dropped_bytes > 0) >= 1
    assert report.metadata >= 1 and report.messages > 0
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap at all" * 100)
    with pytest.raises(LogError, match="not an MCAP"):
        recover(garbage, tmp_path / "g.mcap")


@pytest.mark.parametrize("content", [b"", b"\x89MCAP0\r\n", b"\x89MCAP0\r\n" + b"\xff" * 5000, b"hello"])
def test_corrupt_input_gives_clear_errors(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    for args in (["info", str(bad)], ["recover", str(bad), "-o", str(tmp_path / "o.mcap")]):
        proc = run_cli(*args)
        if args[0] == "recover" and content.startswith(b"\x89MCAP"):
            assert proc.returncode == 0 and "recovered 0 messages" in proc.stdout
            continue
        assert proc.returncode == 2, proc.stderr
        assert "error:" in proc.stderr and "Traceback" not in proc.stderr


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    proc = run_cli("info", str(tmp_path / "nope.mcap"))
    assert proc.returncode == 2 and "cannot open" in proc.stderr
