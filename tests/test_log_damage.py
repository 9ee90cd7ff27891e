"""A damaged byte anywhere in a log gives the data it held or a LogError naming `recover`: never another
exception, and never different values without an error."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from contract.errors import LogError
from logformat.header import RecorderConfig
from logformat.messages.markers_pb2 import MarkerSample
from logformat.messages.wrench_pb2 import Wrench
from logformat.reader import Log
from logformat.writer import Recorder
from tests.conftest import run_cli


def _small_log(path: Path, compression: str) -> Path:
    config = RecorderConfig(chunk_size=4096, compression=compression)
    with Recorder(path, config, handle_sigterm=False) as rec:
        rec.add_metadata("footprobe.protocol", {"json": '{"fz_max_n": 25.0}'})
        rec.attach("notes.txt", b"probe notes " * 20, "text/plain", t_ns=10**18)
        for i in range(400):
            t_ns = 10**18 + i * 1_000_000
            rec.write("/ft/wrench", Wrench(fx=0.5 * i, fy=-i, fz=25.0, rdt_sequence=i), t_ns)
            if i % 20 == 0:
                rec.write("/tracker/markers", MarkerSample(marker_id=i % 3, x=0.1 * i, visible=True), t_ns)
    return path


def _everything(path: Path) -> dict:
    """What footprobe's readers take from a log: the index, metadata, attachments and every message."""
    with Log.open(path) as log:
        topics = {t: (i.schema, i.count, i.start_ns, i.end_ns) for t, i in log.topics.items()}
        meta = log.metadata()
        attachments = {name: log.attachment(name) for name in log.attachment_names()}
        series = {t: {k: v.tolist() for k, v in log.series(t).items()} for t in ("/ft/wrench", "/tracker/markers")}
        merged = [(t, ns, m.SerializeToString()) for t, ns, m in log.messages()]
    meta.pop("footprobe.recorder", None)  # wall-clock timings of the writer itself
    meta.pop("footprobe.software", None)
    return {"topics": topics, "metadata": meta, "attachments": attachments, "series": series, "messages": merged}


class Sample:
    def __init__(self, compression: str, data: bytes, reference: dict) -> None:
        self.compression, self.data, self.reference = compression, data, reference

    def __repr__(self) -> str:  # hypothesis prints its inputs: not the 20 kB log
        return f"Sample({self.compression!r}, {len(self.data)} bytes)"


@pytest.fixture(scope="module", params=["zstd", "lz4"])
def small_log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Sample:
    path = _small_log(tmp_path_factory.mktemp("damage") / "small.mcap", request.param)
    reference = _everything(path)
    with Log.open(path) as log:
        assert len(reference["messages"]) == 421 and len(log.summary.chunk_indexes) > 3
    return Sample(request.param, path.read_bytes(), reference)


@settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.floats(0, 1, exclude_max=True), bit=st.integers(0, 7))
def test_a_flipped_bit_is_caught_or_harmless(small_log: Sample, tmp_path_factory: pytest.TempPathFactory,
                                             where: float, bit: int) -> None:
    data, reference = small_log.data, small_log.reference
    damaged = bytearray(data)
    damaged[int(where * len(data))] ^= 1 << bit  # 421 messages: 400 wrenches, 20 markers, the session
    path = tmp_path_factory.getbasetemp() / "flipped.mcap"
    path.write_bytes(bytes(damaged))
    try:
        got = _everything(path)
    except LogError as exc:
        assert "recover" in str(exc) or "not an MCAP file" in str(exc)
        return
    assert got == reference


def test_damaged_index_is_one_line_in_info_and_label(tmp_path: Path) -> None:
    path = _small_log(tmp_path / "x.mcap", "zstd")
    data = bytearray(path.read_bytes())
    for k in range(int(0.9 * len(data)), len(data) - 40, 97):  # the summary: chunk and message indexes
        data[k] ^= 0x5A
    path.write_bytes(bytes(data))
    for command in ("info", "label"):
        out = tmp_path / "labels.parquet"
        proc = run_cli(command, str(path), *(["-o", str(out)] if command == "label" else []))
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith(f"footprobe {command}: error: ") and proc.stderr.count("\n") == 1, proc.stderr
        assert "recover" in proc.stderr and not out.exists()
