"""The promises of round three about processes and files rather than bags: every socket of the twin and its prober
on loopback, a CAN group on loopback, TOML paths beside their file, a bad scheduler or an empty campaign, a protocol
that cannot load its foot; each as a user meets it, on real processes and files.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from rig.config import RigConfig
from tests.conftest import REPO, refused, run_cli, wait_until


def test_a_protocol_whose_contact_threshold_is_above_its_load_is_refused_by_probe(tmp_path: Path) -> None:
    (tmp_path / "P.toml").write_text("contact_threshold_n = 30.0\nfz_max_n = 5.0\n")
    refused(run_cli("probe", "--footholds", "grid:1x1", "--protocol", str(tmp_path / "P.toml"), "-o",
                     str(tmp_path / "s.mcap")), "contact_threshold_n")
    assert not list(tmp_path.glob("s.mcap*"))


# -- 11. sockets ------------------------------------------------------------------------------------------
def _inet_sockets(pid: int) -> list[tuple[str, str, int]]:
    import psutil

    return [(c.type.name, c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections(kind="inet")
            if c.laddr]


def _on_this_machine_only(ip: str) -> bool:
    import ipaddress

    address = ipaddress.ip_address(ip)
    # a multicast group is bound as the group (rig.drives.loopbackbus): joined on loopback only
    return address.is_loopback or (address.version == 4 and address.is_multicast)


def test_every_socket_of_the_twin_and_its_prober_is_on_loopback(tmp_path: Path) -> None:
    """`footprobe twin` (a process) and a prober connected to it: `ss -ltnup` shows no socket on another
    interface, so no drive frame, F/T record or tracker frame can come from the network."""
    import psutil

    from rig.clock import WallClock
    from rig.registry import make_devices
    from rig.rig import Rig
    from rig.session import twin_process

    before = {s for s in _inet_sockets(os.getpid())}
    with twin_process(tmp_path, drives={"watchdog_s": 0.4}) as toml:
        (child,) = [p for p in psutil.Process().children(recursive=True) if "rig.twin" in " ".join(p.cmdline())]
        cfg = RigConfig.load(toml)
        cfg.depth.kind = "none"
        rig = Rig(cfg, WallClock(), make_devices(cfg))
        rig.connect(timeout_s=10.0)
        try:
            ours = [s for s in _inet_sockets(os.getpid()) if s not in before]
            theirs = _inet_sockets(child.pid)
        finally:
            rig.close()
    assert ours and theirs
    assert [s for s in ours + theirs if not _on_this_machine_only(s[1])] == [], (ours, theirs)


def test_the_in_process_twin_holds_no_socket_beyond_loopback() -> None:
    """`probe --rig twin`: the lock-step twin and its clients in one process."""
    from rig.clock import LockstepClock
    from rig.registry import make_devices
    from rig.rig import Rig
    from rig.twin import VirtualRig

    before = set(_inet_sockets(os.getpid()))
    cfg = RigConfig(mode="twin", depth={"kind": "none"})
    with VirtualRig(cfg) as twin:
        rig = Rig(twin.config, LockstepClock(twin), make_devices(twin.config, twin))
        with rig:
            rig.enable()
            for _ in range(50):
                rig.tick()
            opened = [s for s in _inet_sockets(os.getpid()) if s not in before]
    assert opened and [s for s in opened if not _on_this_machine_only(s[1])] == [], opened


def test_udp_multicast_can_on_loopback_takes_an_ipv4_group_only() -> None:
    from contract.errors import DriveError
    from rig.drives.config import CanBusConfig
    from rig.drives.master import open_bus

    with pytest.raises(DriveError, match="IPv4 multicast group"):
        open_bus(CanBusConfig(interface="udp_multicast", channel="ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"))
    bus = open_bus(CanBusConfig(interface="udp_multicast", channel="239.74.163.9", port=43998))
    try:
        assert bus._multicast._socket.getsockname() == ("239.74.163.9", 43998)  # the group's datagrams only
    finally:
        bus.shutdown()


def test_udp_multicast_can_on_loopback_hears_the_others_and_not_its_own_echo() -> None:
    """The kernel loops a group's datagrams back to their sender too; the bus drops its own, before decoding:
    a master reads the drives' frames, not the RPDOs and SYNC it sent (python-can's bus hands those on)."""
    import can

    from rig.drives.config import CanBusConfig
    from rig.drives.master import open_bus

    cfg = CanBusConfig(interface="udp_multicast", channel="239.74.163.10", port=43997)
    master, drive = open_bus(cfg), open_bus(cfg)
    try:
        assert master._multicast.own_address[0] == "127.0.0.1"
        for k in range(3):
            master.send(can.Message(arbitration_id=0x200 + k, data=bytes([k]), is_extended_id=False))
        drive.send(can.Message(arbitration_id=0x181, data=b"\x27\x06", is_extended_id=False))
        heard = [drive.recv(1.0) for _ in range(3)]
        assert [m.arbitration_id for m in heard if m is not None] == [0x200, 0x201, 0x202]
        got = master.recv(1.0)  # its own three come first on its socket, and are skipped
        assert got is not None and got.arbitration_id == 0x181 and bytes(got.data) == b"\x27\x06"
        assert master.recv(0.0) is None and drive.recv(0.0) is None
        for k in range(2):  # the control tick's drain, recv(0): the echoes skipped there too
            master.send(can.Message(arbitration_id=0x300 + k, data=b"", is_extended_id=False))
        assert [drive.recv(1.0).arbitration_id for _ in range(2)] == [0x300, 0x301]  # delivered to every member
        assert master.recv(0.0) is None
    finally:
        master.shutdown()
        drive.shutdown()


def test_udp_multicast_can_on_loopback_speaks_python_cans_own_frames() -> None:
    """The loopback bus's short path writes python-can's udp_multicast bytes (utils.pack_message) and reads them
    back as python-can does, every flag kept; a datagram that is no frame is python-can's CanOperationError."""
    import socket

    import can
    from can.interfaces.udp_multicast.utils import pack_message

    from rig.drives.config import CanBusConfig
    from rig.drives.master import open_bus

    cfg = CanBusConfig(interface="udp_multicast", channel="239.74.163.11", port=43996)
    sent = [can.Message(arbitration_id=0x181, data=b"\x27\x06", is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE, data=bytes(range(8)), is_extended_id=True),
            can.Message(arbitration_id=0x281, is_remote_frame=True, dlc=8, is_extended_id=False),
            can.Message(arbitration_id=0x80, data=b"", is_extended_id=False, channel="leg"),
            can.Message(arbitration_id=0x7FF, data=bytes(64), is_fd=True, bitrate_switch=True, is_extended_id=False)]
    a, b = open_bus(cfg), open_bus(cfg)
    try:
        for m in sent:
            a.send(m)
            data, _, _ = b._multicast.recv(1.0)
            assert data == pack_message(m)  # the wire bytes, key for key
        for m in sent:
            a.send(m)
        got = [b.recv(0.0) for _ in sent]
        for m, g in zip(sent, got, strict=True):
            assert g is not None and g.equals(m, timestamp_delta=None)
        with pytest.raises(BlockingIOError):  # the sender's own echoes never reached its socket (the kernel's filter)
            a._multicast._socket.recvmsg(4096, 1024, socket.MSG_DONTWAIT)
        a._multicast.send(b"\x81\xa3foo\x01")  # msgpack, not a frame
        with pytest.raises(can.CanOperationError, match="could not unpack"):
            b.recv(0.0)
        assert b.recv(0.0) is None  # nothing lost or left behind
    finally:
        a.shutdown()
        b.shutdown()


# -- 13, 14. configuration files and the scheduler ----------------------------------------------------------
def test_relative_paths_in_rig_and_campaign_toml_are_beside_the_file(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from contract.terrain import load_terrain
    from footprobe.campaign import CampaignConfig

    lab = tmp_path / "lab"
    lab.mkdir()
    (lab / "t.npz").write_bytes(load_terrain("blocks").to_npz())
    (lab / "f.csv").write_text("x,y\n0.0,0.0\n")
    (lab / "RIG.toml").write_text('[sim]\nterrain = "t.npz"\n')
    (lab / "CAMPAIGN.toml").write_text('terrains = ["t.npz", "flat"]\nfootholds = ["f.csv", "grid:1x1"]\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cfg = RigConfig.load(Path("../lab/RIG.toml"))
    assert Path(cfg.sim.terrain).resolve() == (lab / "t.npz").resolve()
    campaign = CampaignConfig.load(Path("../lab/CAMPAIGN.toml"))
    assert [Path(t).resolve() for t in campaign.terrains[:1]] == [(lab / "t.npz").resolve()]
    assert campaign.terrains[1] == "flat" and campaign.footholds[1] == "grid:1x1"
    assert Path(campaign.footholds[0]).resolve() == (lab / "f.csv").resolve()


def test_a_bad_scheduler_leaves_no_campaign_folder(tmp_path: Path) -> None:
    from rig.twin import free_tcp_port

    (tmp_path / "C.toml").write_text('footholds = ["grid:1x1"]\nscan_frames = 0\n')
    out = tmp_path / "campaign"
    refused(run_cli("campaign", str(tmp_path / "C.toml"), "-o", str(out), "--scheduler",
                     f"tcp://127.0.0.1:{free_tcp_port()}"), "--scheduler")
    assert not out.exists()


def test_a_campaign_report_with_no_finished_session_says_so_without_a_warning(tmp_path: Path) -> None:
    from footprobe.campaign import Row, write_manifest

    write_manifest(tmp_path, {"a": Row("a", "flat", 0.8, 0, "grid:1x1", "pending", "a.mcap", "0")})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        proc = run_cli("campaign", "--report", str(tmp_path), check=True)
    assert "Warning" not in proc.stderr, proc.stderr
    assert "0 done" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
def test_the_demos_second_process_stops_with_it(tmp_path: Path, signum: int) -> None:
    """`footprobe demo` killed (SIGKILL: nothing of it runs on) or stopped (SIGTERM, as Ctrl-C): its second process,
    the exploration's, stops too, and writes nothing into the report folder after it (it wrote a whole log into a
    killed demo's folder minutes later, and a stopped demo waited for it to finish). A stopped demo's exploration
    log is closed as the second process unwinds: published, readable, if its rig had connected, discarded if not
    (which of the two depends on when the signal comes); a killed one's stays partial."""
    import psutil

    exe = Path(sys.executable).with_name("footprobe")
    out = tmp_path / "demo"
    demo = subprocess.Popen([str(exe), "demo", "--out", str(out), "--footholds", "grid:2x2"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        parent = psutil.Process(demo.pid)
        wait_until(lambda: (out / "explore-grid.mcap.partial").exists(), 120, "the second process's exploration log")
        children = parent.children(recursive=True)
        assert children, "the demo started no second process"
        os.kill(demo.pid, signum)
        demo.wait(60)
        _, alive = psutil.wait_procs(children, timeout=60)
        assert alive == [], [p.cmdline() for p in alive]
    finally:
        if demo.poll() is None:
            demo.kill()
    after = sorted(p.name for p in out.iterdir())
    assert "README.md" not in after  # the demo did not finish
    if signum == signal.SIGKILL:
        assert "explore-grid.mcap" not in after  # never published by a process that outlived its demo
    elif "explore-grid.mcap" in after:  # closed as SIGTERM unwound the second process, before the demo ended
        from mcap.reader import make_reader

        with (out / "explore-grid.mcap").open("rb") as f:
            assert make_reader(f).get_summary() is not None
        assert "explore-grid.mcap.partial" not in after
