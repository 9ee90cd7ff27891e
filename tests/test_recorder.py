"""Recorder behaviour: overflow is counted, bad input is refused, signals close the log cleanly."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from contract.errors import RecorderError
from logformat.header import RecorderConfig
from logformat.messages.drive_pb2 import DriveState
from logformat.messages.markers_pb2 import MarkerSample
from logformat.messages.probe_pb2 import ForceCommand, ProbeEvent
from logformat.messages.wrench_pb2 import Wrench
from logformat.reader import Log
from logformat.writer import Recorder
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
from logformat.messages.wrench_pb2 import Wrench
from logformat.header import RecorderConfig
from logformat.writer import Recorder, RecorderError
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


@pytest.mark.parametrize("writer", ["inline", "thread", "idle"])
def test_rows_and_messages_of_a_topic_keep_their_order(tmp_path: Path, writer: str) -> None:
    """Rows gathered in batches and messages written directly, on one topic and beside others: each topic reads
    back complete, in order, the values the producer gave (past a batch and a chunk, so chunks overlap).
    `idle`: written in the slack a real-time loop leaves (`Recorder.idle`), a little of it every tenth step."""
    path = tmp_path / "rows.mcap"
    t0 = 1_700_000_000_000_000_000
    with Recorder(path, RecorderConfig(threaded=writer == "thread", chunk_size=4096)) as rec:
        if writer == "idle":
            rec.write_in_idle()
        rows = rec.rows("/ft/wrench", Wrench, {"frame_id": "ft_sensor"})
        assert rec.rows("/ft/wrench", Wrench) is rows
        with pytest.raises(TypeError, match=r"rows of footprobe\.v1\.Wrench"):
            rec.rows("/ft/wrench", DriveState)
        for i in range(1000):
            t = t0 + i * 1_000_000
            if i % 97 == 0:  # directly, between the rows
                rec.write("/ft/wrench", Wrench(frame_id="ft_sensor", fz=float(i), rdt_sequence=i), t)
            else:
                rows.append(t, (0.0, 0.0, float(i), 0.0, 0.0, 0.0), (0, i, i, False), t + 5)
            rec.write("/probe/events", ProbeEvent(probe_id=i), t)
            if writer == "idle" and i % 10 == 0:
                rec.idle(time.monotonic() + 1e-4)
    with Log.open(path) as log:
        assert len(log.summary.chunk_indexes) > 2
        w = log.series("/ft/wrench", ("fz", "rdt_sequence", "frame_id"))
        assert w["rdt_sequence"].tolist() == list(range(1000)) and w["fz"].tolist() == [float(i) for i in range(1000)]
        assert set(w["frame_id"]) == {"ft_sensor"}
        assert all(t == t0 + i * 1_000_000 + (0 if i % 97 == 0 else 5) for i, t in enumerate(w["t_ns"].tolist()))
        assert [m.probe_id for _, _, m in log.messages("/probe/events")] == list(range(1000))
        assert int(log.metadata()["footprobe.recorder"]["messages_written"]) == 2000 + 1  # and /session


def test_a_block_of_rows_of_one_stamp_reads_back_across_batches(tmp_path: Path) -> None:
    """`Rows.extend` (a tracker frame's markers in one call): blocks of 5 rows of a stamp, beside single rows, fill
    and cross the 64-row batches and read back in order with their values."""
    path = tmp_path / "markers.mcap"
    t0 = 1_700_000_000_000_000_000
    with Recorder(path) as rec:
        rows = rec.rows("/tracker/markers", MarkerSample, {"frame_id": "world"})
        for frame in range(40):
            t = t0 + frame * 5_000_000
            index = np.arange(5)
            rows.extend(t, np.column_stack([index, np.full(5, frame), np.zeros(5)]) * 1e-3,
                        np.column_stack([index, index % 2, np.full(5, frame)]))
            rows.append(t + 1, (9e-3, frame * 1e-3, 0.0), (9, 1, frame))
        with pytest.raises(RecorderError, match="not open"):
            rec.close()
            rows.extend(t0, np.zeros((1, 3)), np.zeros((1, 3), dtype=np.int64))
    with Log.open(path) as log:
        m = log.series("/tracker/markers")
    assert len(m["t_ns"]) == 40 * 6
    frames = np.repeat(np.arange(40), 6)
    assert m["t_ns"].tolist() == (t0 + frames * 5_000_000 + np.tile([0, 0, 0, 0, 0, 1], 40)).tolist()
    assert m["marker_id"].tolist() == np.tile([0, 1, 2, 3, 4, 9], 40).tolist()
    np.testing.assert_array_equal(m["y"], frames * 1e-3)
    assert m["visible"].tolist() == np.tile([False, True, False, True, False, True], 40).tolist()
    assert m["frame_number"].tolist() == frames.tolist()


@pytest.mark.parametrize("idle", [False, True])
def test_rows_reach_the_file_within_the_flush_interval(tmp_path: Path, idle: bool) -> None:
    """The crash bound holds for rows: once the flush interval has passed (here at once), an append writes every
    topic's gathered rows and flushes the file; a process killed then loses none of them (recover reads them
    from the unfinished file). `idle`: written in the slack, and a loop that never leaves any: the next write
    writes what waits and flushes."""
    import shutil

    from logformat.recover import recover

    path, copy = tmp_path / "bound.mcap", tmp_path / "killed.mcap"
    rec = Recorder(path, RecorderConfig(flush_interval_s=1e-9)).open()
    try:
        if idle:
            rec.write_in_idle()
        force = rec.rows("/probe/force_command", ForceCommand, {"frame_id": "world"})
        wrench = rec.rows("/ft/wrench", Wrench, {"frame_id": "ft_sensor"})
        for i in range(5):
            force.append(10**18 + i, (1.0, 2.0, float(i)), (7,))
        wrench.append(10**18 + 5, (0.0,) * 6, (0, 1, 1, True))  # 6 rows in all, far below a batch
        rec.write("/probe/events", ProbeEvent(probe_id=3), 10**18 + 6)
        shutil.copyfile(rec.partial, copy)  # the file as a SIGKILL would leave it now
    finally:
        rec.close()
    recover(copy, tmp_path / "fixed.mcap")
    with Log.open(tmp_path / "fixed.mcap") as log:
        assert log.series("/probe/force_command")["fz"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert log.series("/ft/wrench")["saturated"].tolist() == [1]
        assert [m.probe_id for _, _, m in log.messages("/probe/events")] == [3]
    with pytest.raises(RecorderError, match="not open"):  # a closed log takes no more rows
        force.append(10**18 + 9, (1.0, 2.0, 3.0), (7,))


def test_in_idle_mode_no_write_waits_for_the_file_until_the_slack(tmp_path: Path) -> None:
    """`write_in_idle`: rows, messages and the flush wait in the queue; `idle` writes them, and only until its
    deadline (one past deadline writes nothing)."""
    with Recorder(tmp_path / "idle.mcap", RecorderConfig(flush_interval_s=1.0)) as rec:
        rec.write_in_idle()
        rows = rec.rows("/ft/wrench", Wrench, {"frame_id": "ft_sensor"})
        for i in range(200):  # three batches of rows handed over, and the messages
            rows.append(10**18 + i, (float(i),) * 6, (0, i, i, False))
            rec.write("/probe/events", ProbeEvent(probe_id=i), 10**18 + i)
        assert rec.written["/ft/wrench"] == 0 and rec.written["/probe/events"] == 0
        rec.idle(time.monotonic() - 1.0)  # no slack left
        assert rec.written["/probe/events"] == 0
        rec.idle(time.monotonic() + 60.0)
        assert rec.written["/ft/wrench"] == 192 and rec.written["/probe/events"] == 200  # 8 rows still gathering
    with Log.open(tmp_path / "idle.mcap") as log:
        assert log.series("/ft/wrench")["rdt_sequence"].tolist() == list(range(200))


def test_a_threaded_recorder_keeps_its_thread_and_ignores_the_slack(tmp_path: Path) -> None:
    """`write_in_idle` on a threaded recorder: refused (False), its thread alone writes the queue, and `idle`
    writes nothing (a rig on the wall clock asking it would race the thread)."""
    with Recorder(tmp_path / "t.mcap", RecorderConfig(threaded=True)) as rec:
        assert rec.write_in_idle() is False
        for i in range(500):
            rec.write("/probe/events", ProbeEvent(probe_id=i), 10**18 + i)
            rec.idle(time.monotonic() + 1.0)
    with Log.open(tmp_path / "t.mcap") as log:
        assert [m.probe_id for _, _, m in log.messages("/probe/events")] == list(range(500))
