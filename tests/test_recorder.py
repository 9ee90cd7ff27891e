"""Recorder behaviour: overflow is counted, bad input is refused, signals close the log cleanly."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from analysis.log import Log
from contract.logformat.messages.drive_pb2 import DriveState
from contract.logformat.messages.wrench_pb2 import Wrench
from rig.recorder import Recorder, RecorderConfig, RecorderError
from tests.conftest import Output

REPO = Path(__file__).resolve().parents[1]


def test_queue_overflow_is_counted_and_logged(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "overflow.mcap"
    rec = Recorder(path, RecorderConfig(queue_size=50, threaded=True))
    with rec:
        accepted = sum(rec.write("/ft/wrench", Wrench(fz=float(i)), 10**18 + i) for i in range(20_000))
    assert rec.dropped["/ft/wrench"] == 20_000 - accepted > 0
    assert "dropped" in caplog.text
    with Log.open(path) as log:
        summary = log.metadata()["footprobe.recorder"]
        assert int(summary["messages_dropped"]) == rec.dropped.total()
        assert json.loads(summary["dropped_by_topic"]) == {"/ft/wrench": rec.dropped["/ft/wrench"]}
        assert log.topics["/ft/wrench"].count == accepted


def test_config_limits_are_enforced() -> None:
    with pytest.raises(ValidationError, match="chunk_size"):
        RecorderConfig(chunk_size=4 << 20)  # 4 MiB chunks: even the header can sit in a buffer at a crash
    with pytest.raises(ValidationError, match="flush_interval_s"):
        RecorderConfig(flush_interval_s=5.0)
    with pytest.raises(ValidationError, match="compression"):
        RecorderConfig(compression="bz2")


def test_wrong_message_type_for_topic_is_refused(tmp_path: Path) -> None:
    with Recorder(tmp_path / "t.mcap") as rec:
        with pytest.raises(TypeError, match=r"/ft/wrench.*footprobe.v1.Wrench"):
            rec.write("/ft/wrench", DriveState())
        with pytest.raises(TypeError, match="protobuf"):
            rec.write("/custom", {"fz": 1})  # type: ignore[arg-type]
        rec.write("/custom", DriveState(), 1)
        with pytest.raises(TypeError, match="/custom"):
            rec.write("/custom", Wrench(), 2)
    with pytest.raises(RecorderError, match="not open"):
        rec.write("/ft/wrench", Wrench())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_closes_the_log_cleanly(tmp_path: Path, sig: signal.Signals) -> None:
    path = tmp_path / f"{sig.name}.mcap"
    child = subprocess.Popen([sys.executable, "-m", "rig.samplelog", str(path), "--seconds", "60",
                              "--realtime", "--progress"], stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert child.stdout is not None
    Output(child.stdout).wait_for_lines(10)  # ~1 s of data: the child prints its tick time every 100 ms
    child.send_signal(sig)
    child.wait(timeout=30)
    with Log.open(path) as log:  # has a footer and index: no recover needed
        assert log.topics["/ft/wrench"].count > 500
        assert "footprobe.recorder" in log.metadata()


_FULL_DISK = """
import resource, signal, sys
from contract.logformat.messages.wrench_pb2 import Wrench
from rig.recorder import Recorder, RecorderConfig, RecorderError
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG instead of killing us
resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))  # the disk is full at 200 kB
rec = Recorder(sys.argv[1], RecorderConfig(threaded=sys.argv[2] == "thread", flush_interval_s=0.05)).open()
for i in range(300_000):
    rec.write("/ft/wrench", Wrench(fx=i, fy=2 * i), 10**18 + i)
try:
    rec.close()
except RecorderError as exc:
    print("RecorderError:", exc)
"""


@pytest.mark.parametrize("writer", ["thread", "inline"])
def test_writer_failure_is_reported_at_close(tmp_path: Path, writer: str) -> None:
    path = tmp_path / "x.mcap"
    proc = subprocess.run([sys.executable, "-c", _FULL_DISK, str(path), writer], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    partial = path.with_name("x.mcap.partial")
    assert "RecorderError" in proc.stdout and f"footprobe recover {partial}" in proc.stdout
    assert not path.exists()  # no half-written log under the name asked for
    assert partial.exists() and partial.stat().st_size <= 200_000  # what fit is still there, to recover


def test_chunks_close_at_the_configured_size(sample_log: Path) -> None:
    """A chunk closes once it reaches chunk_size: it holds at most that plus the message that crossed it."""
    from mcap.reader import make_reader

    with open(sample_log, "rb") as f:
        reader = make_reader(f)
        largest = max(len(m.data) for _, _, m in reader.iter_messages())
        chunks = reader.get_summary().chunk_indexes
    limit = RecorderConfig().chunk_size
    sizes = [c.uncompressed_size for c in chunks]
    print(f"{len(sizes)} chunks, largest {max(sizes)} bytes; chunk_size {limit}, largest message {largest}")
    assert len(sizes) > 1 and all(c.compression == "zstd" for c in chunks)
    assert max(sizes) <= limit + largest + 1024  # + the message's record header and index
