"""The promises the hostile review of the newer commands found broken (issue #28), each as a user meets it: the
command line on real files, a real socket, a real process."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from numpy.lib import format as npy

from analysis.dem import Dem
from contract.output import hold_writing_lock, write_text
from contract.viewer import check_ports
from tests.conftest import REPO, Output, refused, run_cli, wait_until


# -- 1. an input is never an output, --force or not ------------------------------------------------------------
@pytest.fixture
def inputs(tmp_path: Path) -> dict[str, Path]:
    footholds = tmp_path / "in.csv"
    footholds.write_text("id,x,y\na,0.0,0.0\n")
    protocol = tmp_path / "protocol.toml"
    protocol.write_text("fz_max_n = 20.0\n")
    terrain = Dem(np.zeros((301, 301)), 0.001, (-0.15, -0.15)).save(tmp_path / "terrain.npz")
    rig = tmp_path / "rig.toml"
    rig.write_text('mode = "sim"\n[sim]\nfriction = 0.7\n')
    return {"footholds": footholds, "protocol": protocol, "terrain": terrain, "rig": rig}


@pytest.mark.parametrize(("command", "option", "name"), [
    ("probe", "--footholds", "footholds"), ("probe", "--protocol", "protocol"), ("probe", "--terrain", "terrain"),
    ("probe", "--rig", "rig"), ("scan", "--terrain", "terrain"), ("incline", "--protocol", "protocol"),
    ("explore", "--terrain", "terrain"), ("explore", "--protocol", "protocol")])
def test_no_session_writes_over_what_it_reads(inputs: dict[str, Path], command: str, option: str, name: str) -> None:
    target = inputs[name]
    before = target.read_bytes()
    extra = ["--budget", "2", "--holdout", "1"] if command == "explore" else []
    proc = run_cli(command, option, str(target), *extra, "-o", str(target), "--force")
    refused(proc, "is the input")
    assert target.read_bytes() == before and not (target.parent / (target.name + ".partial")).exists()


# -- 2. explore checks its DEM before any output ----------------------------------------------------------------
@pytest.mark.parametrize("heights", [np.full((301, 301), np.inf), np.zeros((1, 1)), np.full((301, 301), np.nan)])
def test_explore_refuses_a_useless_dem_before_touching_the_log(tmp_path: Path, heights: np.ndarray) -> None:
    dem = Dem(heights, 0.001, (-0.15, -0.15)).save(tmp_path / "bad.npz")
    log = tmp_path / "earlier.mcap"
    log.write_bytes(b"an earlier session's log")
    proc = run_cli("explore", "--dem", str(dem), "--budget", "2", "--holdout", "1", "-o", str(log), "--force")
    refused(proc)
    assert log.read_bytes() == b"an earlier session's log"
    fresh = tmp_path / "new.mcap"
    refused(run_cli("explore", "--dem", str(dem), "--budget", "2", "--holdout", "1", "-o", str(fresh)))
    assert not fresh.exists() and not (tmp_path / "new.mcap.partial").exists()


# -- 3. campaign manifests ----------------------------------------------------------------------------------------
def test_two_sessions_of_one_name_are_refused(tmp_path: Path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text("frictions = [0.8, 0.8000001]\n")
    refused(run_cli("campaign", str(toml), "-o", str(tmp_path / "out")), "would both be")
    assert not (tmp_path / "out").exists()


def test_a_folder_of_another_campaign_is_refused(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest

    out = tmp_path / "study"
    out.mkdir()
    earlier = CampaignConfig(terrains=["blocks"])
    write_manifest(out, {s.name: _row(s, earlier, out / f"{s.name}.mcap", "done") for s in earlier.sessions()})
    before = (out / "manifest.parquet").read_bytes()
    toml = tmp_path / "other.toml"
    toml.write_text('terrains = ["flat"]\n')
    refused(run_cli("campaign", str(toml), "-o", str(out)), "another campaign")
    assert (out / "manifest.parquet").read_bytes() == before


def test_a_copied_campaign_folder_is_read_from_its_own_logs(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest
    from footprobe.fanout import campaign_logs

    out = tmp_path / "study"
    out.mkdir()
    campaign = CampaignConfig()
    write_manifest(out, {s.name: _row(s, campaign, out / f"{s.name}.mcap", "done") for s in campaign.sessions()})
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(out)
    assert [p.parent for p in campaign_logs(copy)] == [copy]
    cwd = Path.cwd()
    os.chdir(tmp_path.parent)  # from another working directory too
    try:
        assert campaign_logs(copy)[0].parent == copy
    finally:
        os.chdir(cwd)


def test_a_campaign_product_is_bounded_before_the_folder_is_made(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig

    toml = tmp_path / "huge.toml"
    values = ", ".join(f"{0.1 + i * 1e-3:.4f}" for i in range(2000))
    toml.write_text(f"frictions = [{values}]\nseeds = [{', '.join(map(str, range(2000)))}]\n")
    refused(run_cli("campaign", str(toml), "-o", str(tmp_path / "out")), "100000")
    assert not (tmp_path / "out").exists()
    part = CampaignConfig(frictions=[0.5 + i * 1e-3 for i in range(2000)], seeds=list(range(2000)), max_sessions=2)
    assert len(part.sessions()) == 2  # never the whole product


def test_a_foreign_manifest_is_one_line(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = tmp_path / "study"
    out.mkdir()
    pq.write_table(pa.table({"something": [1, 2]}), out / "manifest.parquet")
    toml = tmp_path / "c.toml"
    toml.write_text("")
    refused(run_cli("campaign", str(toml), "-o", str(out)), "not a footprobe campaign manifest")
    refused(run_cli("label", str(out), "-o", str(tmp_path / "labels")), "not a footprobe campaign manifest")
    refused(run_cli("campaign", "--report", str(out)), "not a footprobe campaign manifest")


def test_predict_on_a_campaign_without_a_finished_session_is_one_line(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest

    out = tmp_path / "study"
    out.mkdir()
    campaign = CampaignConfig()
    write_manifest(out, {s.name: _row(s, campaign, out / f"{s.name}.mcap", "pending") for s in campaign.sessions()})
    dem = Dem(np.zeros((301, 301)), 0.001, (-0.15, -0.15)).save(tmp_path / "target.npz")
    refused(run_cli("predict", "--train", str(out), "--target", str(dem), "-o", str(tmp_path / "p.npz")),
             "nothing to train on")


# -- 5. a campaign stopped by a signal: its sessions close their logs -----------------------------------------------
@pytest.mark.parametrize("how", ["SIGTERM to the driver", "Ctrl-C to the process group"])
def test_a_stopped_campaign_closes_every_log(tmp_path: Path, how: str) -> None:
    from footprobe.campaign import read_manifest
    from logformat.reader import Log
    from logformat.topics import STOPPED_METADATA

    toml = tmp_path / "c.toml"
    toml.write_text('frictions = [0.8, 0.5]\nfootholds = ["grid:3x3"]\nscan_frames = 2\n')
    out = tmp_path / "out"
    exe = Path(sys.executable).with_name("footprobe")
    driver = subprocess.Popen([str(exe), "campaign", str(toml), "-o", str(out), "--workers", "2"], cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_until(lambda: len(list(out.glob("*.mcap.partial"))) == 2, 240, "both sessions' logs")
        if how.startswith("SIGTERM"):
            driver.send_signal(signal.SIGTERM)
        else:
            os.killpg(driver.pid, signal.SIGINT)
        assert driver.wait(timeout=180) == (143 if how.startswith("SIGTERM") else 130)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(driver.pid, signal.SIGKILL)
    assert driver.stderr is not None
    err = driver.stderr.read()
    assert "Traceback" not in err and "stopping: 2 session(s)" in err, err
    assert not list(out.glob("*.partial*")), sorted(out.iterdir())
    aside = sorted(out.glob("*.interrupted-*.mcap"))
    rows = read_manifest(out)
    assert len(aside) == 2 and [r["status"] for r in rows] == ["pending", "pending"], (aside, rows)
    for log, row in zip(aside, sorted(rows, key=lambda r: r["name"]), strict=True):
        assert log.name.startswith(row["name"]) and log.name in row["error"]
        with Log.open(log) as lg:  # whole: footer, index, and what the session got through
            stopped = lg.metadata()[STOPPED_METADATA]
            assert stopped["planned"] == "9" and int(stopped["probes"]) < 9


def test_a_stopped_log_in_a_sessions_place_is_set_aside_and_rerun(tmp_path: Path) -> None:
    """The driver died between the worker closing its log and setting it aside: the next run reruns it."""
    from footprobe.campaign import CAMPAIGN_METADATA, CampaignConfig, _plan, _row
    from logformat.topics import STOPPED_METADATA
    from logformat.writer import Recorder

    campaign = CampaignConfig()
    session = campaign.sessions()[0]
    out = tmp_path / "out"
    log = out / f"{session.name}.mcap"
    with Recorder(log) as rec:
        rec.add_metadata(CAMPAIGN_METADATA, {"config_hash": _row(session, campaign, log, "done").config_hash})
        rec.add_metadata(STOPPED_METADATA, {"probes": "1", "planned": "4"})
    rows, todo = _plan(campaign, [session], out, {}, retry_failed=False)
    assert todo == [session] and rows[session.name].status == "pending"
    assert not log.exists() and len(list(out.glob(f"{session.name}.interrupted-*.mcap"))) == 1


# -- 6. results are as readable as open() makes files ------------------------------------------------------------
@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    old = os.umask(umask)
    try:
        path = write_text(tmp_path / "report.md", "a result\n")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode


def test_a_written_dem_is_readable_by_colleagues(tmp_path: Path, sample_log: Path) -> None:
    old = os.umask(0o022)
    try:
        Dem(np.zeros((41, 41)), 0.001, (-0.02, -0.02)).save(tmp_path / "dem.npz")
    finally:
        os.umask(old)
    assert (tmp_path / "dem.npz").stat().st_mode & 0o777 == 0o644


# -- 7. an .npz is bounded by what its arrays' headers claim -------------------------------------------------------
def _bomb(path: Path, name: str = "heights") -> Path:
    header = io.BytesIO()
    npy.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (1 << 20, 1 << 20)})
    with zipfile.ZipFile(path, "w") as z:  # 8 TiB claimed in a few hundred bytes
        z.writestr(f"{name}.npy", header.getvalue() + b"\0" * 16)
    return path


@pytest.mark.parametrize("args", [
    ["probe", "--terrain", "{bomb}", "-o", "{out}.mcap"],
    ["explore", "--dem", "{bomb}", "-o", "{out}.mcap"],
    ["predict", "--train", "{log}", "--target", "{bomb}", "-o", "{out}.npz"],
    ["replay", "{log}", "--prediction", "{bomb}", "--save", "{out}.rrd"]])
def test_an_npz_whose_header_claims_terabytes_is_one_line(tmp_path: Path, sample_log: Path, args: list[str]) -> None:
    bomb = _bomb(tmp_path / "bomb.npz")
    assert bomb.stat().st_size < 1000
    filled = [a.format(bomb=bomb, out=tmp_path / "out", log=sample_log) for a in args]
    refused(run_cli(*filled), "GiB")


# -- 8. unbounded sizes -----------------------------------------------------------------------------------------------
def test_a_huge_foothold_grid_is_refused_at_once(tmp_path: Path) -> None:
    refused(run_cli("probe", "--footholds", "grid:100000x100000", "-o", str(tmp_path / "x.mcap")), "at most")
    refused(run_cli("synthetic", "--k", "3..100000000000"), "cluster counts")


# -- 10, 14, 15, 16, 19 ------------------------------------------------------------------------------------
def test_twin_exits_143_on_sigterm(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("footprobe")
    proc = subprocess.Popen([str(exe), "twin", "--duration", "120"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None
    err = Output(proc.stderr)
    Output(proc.stdout).line_with("twin:")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    assert "footprobe twin: interrupted (SIGTERM)" in err.rest()


@pytest.mark.parametrize(("option", "value", "field"), [
    ("--friction", "1e308", "friction"), ("protocol", "rotation_hz = 1e300", "rotation_hz"),
    ("rig", "[sim]\ntimestep_s = 1e-9", "timestep_s")])
def test_physical_parameters_have_physical_ranges(tmp_path: Path, option: str, value: str, field: str) -> None:
    args = ["probe", "--footholds", "grid:1x1", "-o", str(tmp_path / "x.mcap")]
    if option == "--friction":
        args += ["--friction", value]
    else:
        path = tmp_path / f"{option}.toml"
        path.write_text(value + "\n")
        args += [f"--{option}", str(path)]
    refused(run_cli(*args), field)
    assert not (tmp_path / "x.mcap").exists()


def test_label_json_is_json(sample_log: Path, tmp_path: Path) -> None:
    proc = run_cli("label", str(sample_log), "-o", str(tmp_path / "l.parquet"), "--json", check=True)

    def no_constants(c: str) -> None:
        raise AssertionError(f"{c} is not JSON")

    json.loads(proc.stdout, parse_constant=no_constants)


def test_a_refused_report_writes_neither_file(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest

    out = tmp_path / "study"
    out.mkdir()
    campaign = CampaignConfig()
    write_manifest(out, {s.name: _row(s, campaign, out / f"{s.name}.mcap", "pending") for s in campaign.sessions()})
    (out / "report.md").write_text("an earlier report")
    refused(run_cli("campaign", "--report", str(out)), "report.md")
    assert not (out / "report.png").exists() and (out / "report.md").read_text() == "an earlier report"


def test_a_log_being_written_is_said_to_be(tmp_path: Path) -> None:
    partial = tmp_path / "x.mcap.partial"
    partial.write_bytes(b"recording")
    lock = hold_writing_lock(partial)  # what a live Recorder holds
    try:
        refused(run_cli("probe", "--footholds", "grid:1x1", "-o", str(tmp_path / "x.mcap")),
                 "being written by another session")
    finally:
        assert lock is not None
        lock.close()
    refused(run_cli("probe", "--footholds", "grid:1x1", "-o", str(tmp_path / "x.mcap")), "did not finish")


def test_a_port_with_only_time_wait_sockets_is_free() -> None:
    """What a live view's port looks like after many rejected handshakes: the server (whose listener sets
    SO_REUSEADDR, as Rust's do) closed them first, and their sockets wait in TIME-WAIT."""
    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        client = socket.create_connection(("127.0.0.1", port))
        conn, _ = server.accept()
        conn.close()  # the server side closes first: its end of the connection waits in TIME-WAIT
        client.close()
    check_ports("127.0.0.1", {"--port": port}, "test server")  # no listener: free
    with socket.socket() as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", port))
        listener.listen()
        with pytest.raises(OSError, match=f"127.0.0.1:{port}"):
            check_ports("127.0.0.1", {"--port": port}, "test server")


def test_a_second_campaign_driver_on_one_folder_is_refused(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest

    out = tmp_path / "study"
    out.mkdir()
    campaign = CampaignConfig()  # what the first driver runs, and has written its manifest for
    write_manifest(out, {s.name: _row(s, campaign, out / f"{s.name}.mcap", "pending") for s in campaign.sessions()})
    before = (out / "manifest.parquet").read_bytes()
    (out / ".campaign.lock").touch()
    lock = hold_writing_lock(out / ".campaign.lock")  # what the running driver holds
    toml = tmp_path / "c.toml"
    toml.write_text("")
    try:
        refused(run_cli("campaign", str(toml), "-o", str(out)), "another campaign driver is running")
    finally:
        assert lock is not None
        lock.close()
    assert (out / "manifest.parquet").read_bytes() == before


# -- 12. the Net F/T's web server, whatever answers there ---------------------------------------------------------
def _serve_once(respond: Callable[[socket.socket], None], read_first: bool = True) -> int:
    """A loopback server that answers one connection with `respond` (after reading the request, or at once);
    its port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def run() -> None:
        with server:
            conn, _ = server.accept()
            with conn:
                if read_first:
                    conn.recv(4096)  # the request
                with contextlib.suppress(OSError):
                    respond(conn)

    threading.Thread(target=run, daemon=True).start()
    return server.getsockname()[1]


def _another_service(c: socket.socket) -> None:
    c.sendall(b"SSH-2.0-OpenSSH_9.2\r\n")


def _short_body(c: socket.socket) -> None:
    c.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 1000\r\n\r\n<netft><cfgcpf>1000</cfgcpf>")


def _flood(c: socket.socket) -> None:
    c.sendall(b"HTTP/1.1 200 OK\r\n\r\n")
    for _ in range(10_000):
        c.sendall(b"x" * 65536)


def _drip(c: socket.socket) -> None:
    c.sendall(b"HTTP/1.1 200 OK\r\n\r\n")
    for _ in range(200):
        c.sendall(b"x")
        threading.Event().wait(0.05)  # a slow peer, not a synchronisation: the client must give up first


@pytest.mark.parametrize("respond", [_another_service, _short_body, _flood, _drip])
def test_the_calibration_read_is_bounded_and_one_error(respond: Callable[[socket.socket], None]) -> None:
    from rig.forcetorque.rdt import RdtError, read_calibration

    port = _serve_once(respond)
    with pytest.raises(RdtError, match=f"127.0.0.1:{port}"):
        read_calibration("127.0.0.1", port, timeout_s=0.5)


@pytest.mark.parametrize("respond", [_another_service, _short_body, _flood, _drip])
def test_check_prints_its_table_whatever_answers_for_the_ft(tmp_path: Path,
                                                             respond: Callable[[socket.socket], None]) -> None:
    """As a user meets it: `footprobe check` on a rig file whose F/T web port is something else; the other
    devices are absent (a failed row each)."""
    from rig.twin import free_udp_port

    http = _serve_once(respond)
    rig = tmp_path / "rig.toml"
    rig.write_text(f'name = "lab"\nmode = "hardware"\n[drives.bus]\ninterface = "udp_multicast"\n'
                   f'channel = "239.74.163.2"\nport = {free_udp_port()}\n'
                   f'[forcetorque]\nhost = "127.0.0.1"\nport = {free_udp_port()}\nhttp_port = {http}\n'
                   f'[tracker]\nhost = "127.0.0.1"\nport = {free_udp_port()}\n[depth]\nkind = "none"\n')
    proc = run_cli("check", "--rig", str(rig), "--duration", "1", timeout=60)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    ft = [ln for ln in proc.stdout.splitlines() if ln.startswith("F/T ")]
    assert len(ft) == 1 and "FAIL" in ft[0] and f"127.0.0.1:{http}" in ft[0], proc.stdout
    assert any(ln.startswith("depth camera") and "PASS" in ln for ln in proc.stdout.splitlines())  # the whole table
    assert "check: 5 of 6 failed" in proc.stderr


# -- 11. a fan-out's failure is footprobe's one line, not Dask's tracebacks -----------------------------------------
def test_a_fan_out_failure_is_one_line(tmp_path: Path) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest

    out = tmp_path / "study"
    out.mkdir()
    campaign = CampaignConfig(frictions=[0.5, 0.8])
    write_manifest(out, {s.name: _row(s, campaign, out / f"{s.name}.mcap", "done") for s in campaign.sessions()})
    proc = run_cli("label", str(out), "-o", str(tmp_path / "labels"), "--workers", "1", script=True, timeout=120)
    refused(proc, "cannot open")
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("dask dashboard: ")]
    assert len(lines) == 1 and "Compute Failed" not in proc.stderr, proc.stderr


# -- 9. --scheduler: whatever answers there, one line within a deadline -------------------------------------------
def _silent(c: socket.socket) -> None:
    threading.Event().wait(30)  # accepts and says nothing (the client must give up first)


def _http(c: socket.socket) -> None:
    c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")


def _short_frame(c: socket.socket) -> None:
    c.sendall(b"\x10\x00\x00\x00")


@pytest.mark.parametrize(("peer", "words"), [(_silent, "no Dask handshake"), (_http, "not a Dask scheduler"),
                                             (_short_frame, "not a Dask scheduler")])
def test_a_scheduler_address_that_is_no_scheduler_is_one_line(tmp_path: Path, peer: Callable[[socket.socket], None],
                                                              words: str) -> None:
    from footprobe.campaign import CampaignConfig, _row, write_manifest

    out = tmp_path / "study"
    out.mkdir()
    campaign = CampaignConfig()
    write_manifest(out, {s.name: _row(s, campaign, out / f"{s.name}.mcap", "done") for s in campaign.sessions()})
    port = _serve_once(peer, read_first=False)
    refused(run_cli("label", str(out), "-o", str(tmp_path / "labels"), "--scheduler", f"tcp://127.0.0.1:{port}"),
             words)


# -- 13. Ctrl-C pressed again and again -----------------------------------------------------------------------------
def test_repeated_ctrl_c_closes_the_log_and_exits_130_without_a_traceback(tmp_path: Path) -> None:
    from logformat.reader import Log

    log = tmp_path / "int.mcap"
    exe = Path(sys.executable).with_name("footprobe")
    proc = subprocess.Popen([str(exe), "probe", "--footholds", "grid:3x3", "-o", str(log)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    err = Output(proc.stderr)
    err.wait_for("| 1/9")
    for _ in range(6):  # a user pressing Ctrl-C repeatedly while the session winds down
        proc.send_signal(signal.SIGINT)
        threading.Event().wait(0.05)
    assert proc.wait(timeout=60) == 130
    text = err.rest()
    assert "interrupted" in text and "Traceback" not in text and "Exception ignored" not in text, text[-3000:]
    with Log.open(log) as lg:
        assert lg.topics["/drives/state"].count > 0
