"""`footprobe replay --serve`: the URL it prints shows the recording in a real browser, a busy port is said
first, and the viewer stops with footprobe."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.chromium import chromium, visit
from tests.conftest import REPO, Output, run_cli

needs_chromium = pytest.mark.skipif(chromium() is None, reason="needs Debian's chromium (make test installs it)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.serial
@needs_chromium
def test_the_printed_url_shows_the_recording_and_the_viewer_stops_with_us(sample_log: Path,
                                                                          tmp_path: Path) -> None:
    web, grpc = _free_port(), _free_port()
    exe = Path(sys.executable).with_name("footprobe")
    proc = subprocess.Popen([str(exe), "replay", str(sample_log), "--serve", "--web-port", str(web), "--grpc-port",
                             str(grpc)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env=os.environ | {"RERUN_ANALYTICS": "false"})
    try:
        assert proc.stdout is not None
        line = Output(proc.stdout).line_with("http://")
        url = line[line.index("http://"):].strip()
        assert f"?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy" in url
        page = visit(url, 60, screenshot=tmp_path / "viewer.png", until=lambda p: p.bytes_from(grpc) > 100_000)
        print(f"the page read {page.bytes_from(grpc)} bytes of recording from the gRPC port; screenshot in {tmp_path}")
        assert page.bytes_from(grpc) > 100_000  # the recording, not only a handshake
        # what the old URL opened: rerun's welcome screen, which never reads the recording
        bare = visit(f"http://127.0.0.1:{web}", 30, after_load_s=3)
        assert bare.bytes_from(web) > 0 and bare.bytes_from(grpc) == 0
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    assert "footprobe replay: interrupted (SIGTERM)" in err and "Traceback" not in err
    deadline = time.monotonic() + 10
    while (_listening(web) or _listening(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _listening(web) and not _listening(grpc)  # the rerun binary went with footprobe


def test_a_busy_web_port_is_said_before_any_work(sample_log: Path, tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        started = time.monotonic()
        proc = run_cli("replay", str(sample_log), "--serve", "--web-port", str(port), "--grpc-port",
                       str(_free_port()))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert f"127.0.0.1:{port}" in proc.stderr and "web viewer" not in proc.stdout
    print(f"refused in {time.monotonic() - started:.1f} s")


def _views(container: object) -> list[object]:
    import rerun.blueprint as rrb

    out = []
    for item in getattr(container, "contents", None) or []:
        if isinstance(item, rrb.SpaceView if hasattr(rrb, "SpaceView") else rrb.View):
            out.append(item)
        elif not isinstance(item, str):
            out += _views(item)
    return out


def test_each_map_has_its_own_view() -> None:
    from analysis.replay import blueprint

    origins = [str(v.origin) for v in _views(blueprint().root_container)]
    for entity in ("/maps/dem", "/maps/clusters", "/maps/prediction"):
        assert origins.count(entity) == 1, origins
    assert "/maps" not in origins  # one view over all three maps drew them on top of each other


def test_sigint_stops_the_viewer_too(sample_log: Path) -> None:
    web, grpc = _free_port(), _free_port()
    exe = Path(sys.executable).with_name("footprobe")
    proc = subprocess.Popen([str(exe), "replay", str(sample_log), "--serve", "--web-port", str(web), "--grpc-port",
                             str(grpc)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env=os.environ | {"RERUN_ANALYTICS": "false"})
    assert proc.stdout is not None
    Output(proc.stdout).line_with("http://")
    assert _listening(web) and _listening(grpc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "footprobe replay: interrupted" in err
    deadline = time.monotonic() + 10
    while (_listening(web) or _listening(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _listening(web) and not _listening(grpc)
