"""Live view of a running session, watched by clients footprobe did not write: a WebSocket client speaking the
published Foxglove WebSocket protocol (foxglove.sdk.v1), and rerun's own viewer executable saving the stream."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from logformat.messages.probe_pb2 import ProbeEvent
from logformat.messages.wrench_pb2 import Wrench
from logformat.reader import Log
from tests.conftest import REPO, Output


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def start_session(tmp_path: Path, *live: str, footholds: str = "grid:2x2",
                  scan_frames: int = 3) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / "live.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "footprobe", "probe", "--footholds", footholds, "--scan-frames",
                             str(scan_frames), "-o", str(log), "--json", *live], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=os.environ | {"RERUN_ANALYTICS": "false"})
    return proc, log


def wait_for_url(proc: subprocess.Popen) -> str:
    assert proc.stderr is not None
    line = Output(proc.stderr).line_with("live view")
    return line.split(": ", 1)[1].strip()


async def foxglove_subscribe(url: str, topic: str, seconds: float,
                             wanted: int | None = None) -> tuple[set[str], dict, list[bytes]]:
    """A client of the Foxglove WebSocket protocol that subscribes to `topic` in the handler of the first
    advertisement naming it (as Foxglove with a saved layout does): the first advertisement's topics, the
    channel, and the payloads received (until `wanted` of them, or `seconds`)."""
    import websockets

    first: set[str] | None = None
    channel: dict = {}
    payloads: list[bytes] = []
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and (wanted is None or len(payloads) < wanted):
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] != "advertise":
                    continue
                first = {c["topic"] for c in msg["channels"]} if first is None else first
                for c in msg["channels"] if not channel else ():
                    if c["topic"] == topic:
                        channel = c
                        await ws.send(json.dumps({"op": "subscribe",
                                                  "subscriptions": [{"id": 1, "channelId": c["id"]}]}))
            elif raw[0] == 0x01 and struct.unpack_from("<BI", raw)[1] == 1:  # message data: op, subscription id
                payloads.append(raw[13:])  # after the log time
    return first or set(), channel, payloads


async def foxglove_count(url: str, topic: str, seconds: float) -> tuple[dict, list[bytes]]:
    """Subscribe to `topic`; the channel and the payloads received in `seconds`."""
    _, channel, payloads = await foxglove_subscribe(url, topic, seconds)
    return channel, payloads


def test_foxglove_live_view_streams_the_log_channels(tmp_path: Path) -> None:
    port = free_port()
    proc, log = start_session(tmp_path, "--live", "foxglove", "--live-port", str(port))
    try:
        url = wait_for_url(proc)
        assert url == f"ws://127.0.0.1:{port}"
        channel, payloads = asyncio.run(foxglove_count(url, "/ft/wrench", 5.0))
    finally:
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    print(f"live: {len(payloads)} /ft/wrench messages in 5 s; session {json.loads(out)['realtime_factor']}x")
    assert channel["schemaName"] == "footprobe.v1.Wrench" and channel["encoding"] == "protobuf"
    assert payloads  # how many a second arrive is the machine's speed: bench_rig measures the live view
    wrench = Wrench.FromString(payloads[-1])
    assert wrench.frame_id == "ft_sensor" and wrench.rdt_sequence > 0  # the log's own messages, decodable
    assert not listening(port)  # the server stopped with the session
    with Log.open(log) as lg:
        assert lg.topics["/ft/wrench"].count > len(payloads)  # the log has everything, live or not


def test_every_channel_is_advertised_when_the_live_view_starts(tmp_path: Path) -> None:
    port = free_port()
    # one probe, no scan: the depth topics are advertised all the same, before anything is written
    proc, _ = start_session(tmp_path, "--live", "foxglove", "--live-port", str(port), footholds="grid:1x1",
                            scan_frames=0)
    try:
        url = wait_for_url(proc)
        first, _, events = asyncio.run(foxglove_subscribe(url, "/probe/events", 120.0, wanted=3))
    finally:
        proc.communicate(timeout=300)
    assert {"/probe/events", "/ft/wrench", "/drives/state", "/tracker/markers", "/depth/image", "/tf"} <= first
    assert len(events) >= 3
    # subscribed before the first event was written: the session's first event is the first to arrive
    assert ProbeEvent.FromString(events[0]).kind == ProbeEvent.PROBE_START


def test_rerun_live_view_streams_the_replay_entities(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from contract.viewer import rerun_binary

    web, grpc = free_port(), free_port()
    proc, _ = start_session(tmp_path, "--live", "rerun", "--live-port", str(web), "--live-grpc-port", str(grpc))
    saved = tmp_path / "live.rrd"
    try:
        url = wait_for_url(proc)
        assert url.startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}")
        assert listening(web) and listening(grpc)
        # rerun's viewer as the client: it saves what the stream carries, and stops when the stream ends
        client = subprocess.run([rerun_binary(), f"rerun+http://127.0.0.1:{grpc}/proxy", "--port", "auto",
                                 "--save", str(saved)], capture_output=True, text=True, timeout=300)
    finally:
        _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert client.returncode == 0, client.stderr[-2000:]
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(saved)).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    print("live rerun entities:", rows)
    for entity in ("/plots/force", "/world/leg/links", "/world/leg/contact_force", "/plots/joints/knee/position",
                   "/world/tracker/markers", "/events"):
        assert rows.get(entity, 0) > 0, entity
    # the markers at the scene's rate, as the leg (drawn only when they came first after the leg's scene, they were
    # 9 of the leg's 29 here, and 0 once under load)
    assert rows["/world/tracker/markers"] >= rows["/world/leg/links"] // 2
    assert not listening(web) and not listening(grpc)  # the viewer's servers went with the session


@pytest.mark.parametrize("kind", ["foxglove", "rerun"])
def test_live_view_on_a_taken_port_is_one_clear_line(kind: str, tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "footprobe", "probe", "--footholds", "grid:1x1", "--scan-frames",
                               "0", "-o", str(tmp_path / "x.mcap"), "--live", kind, "--live-port", str(port)],
                              cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert str(port) in proc.stderr and "live view" in proc.stderr
    assert not (tmp_path / "x.mcap").exists()  # refused before the session opened its log


def _gone(pid: int, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
        time.sleep(0.1)
    return False


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def test_a_killed_session_takes_its_viewer_along(tmp_path: Path) -> None:
    """SIGKILL leaves no handler to run: the viewer must still go (it is started with PR_SET_PDEATHSIG)."""
    web, grpc = free_port(), free_port()
    proc, _ = start_session(tmp_path, "--live", "rerun", "--live-port", str(web), "--live-grpc-port", str(grpc))
    try:
        wait_for_url(proc)
        viewers = _children(proc.pid)
        assert viewers and listening(grpc)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert all(_gone(pid) for pid in viewers) and not listening(grpc)


def test_a_killed_parent_takes_its_twin_along(tmp_path: Path) -> None:
    script = ("import sys, time\nfrom pathlib import Path\nfrom rig.session import twin_process\n"
              "with twin_process(Path(sys.argv[1])):\n    print('up', flush=True)\n    time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert parent.stdout is not None and Output(parent.stdout).line_with("up").strip() == "up"
        twins = _children(parent.pid)
        assert twins
    finally:
        parent.kill()
        parent.wait(timeout=30)
    assert all(_gone(pid) for pid in twins)
