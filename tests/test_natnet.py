"""NatNet as Motive sends it: 3.1 and 4.1 bitstreams with every section present, the connect handshake and version
detection, multicast, marker ids and the tracker -> world transform, on real loopback sockets."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.sim.natnet import NatNetEmulator
from rig.tracker import natnet
from rig.tracker.config import TrackerConfig
from rig.twin import free_udp_port
from tests.conftest import collect
from tests.natnet_frames import Body, Frame, write


def rich_frame() -> Frame:
    return Frame(
        number=9001, timestamp=321.5,
        labeled=[(1 << 16 | 1, (0.1, 0.2, 0.3), False), (1 << 16 | 2, (0.4, 0.5, 0.6), True),
                 (7, (1.0, 1.0, 1.0), False)],
        marker_sets={"foot": [(0.1, 0.2, 0.3), (0.4, 0.5, 0.6)], "all": [(9.0, 9.0, 9.0)]},
        legacy=[(2.0, 2.0, 2.0)],
        bodies=[Body(1, (0.01, 0.02, 0.03), (0.0, 0.0, 0.7071068, 0.7071068)), Body(4, (1.0, 2.0, 3.0), valid=False)],
        skeletons=[(2, [Body(65537, (0.5, 0.5, 0.5)), Body(65538, (0.6, 0.6, 0.6))])],
        assets=[(3, [Body(196609, (0.7, 0.7, 0.7))], [(196610, (0.8, 0.8, 0.8))])],
        force_plates=[(1, [[1.0, 2.0, 3.0], [4.0]])],
        devices=[(2, [[0.5] * 8])],
    )


@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
def test_every_section_is_parsed_or_skipped(version: tuple[int, int]) -> None:
    f = natnet.decode_frame(write(rich_frame(), *version), version)
    assert (f.frame_number, f.timestamp) == (9001, 321.5)
    assert [(m.marker_id, m.occluded) for m in f.markers] == [(65537, False), (65538, True), (7, False)]
    assert f.markers[0].position == pytest.approx((0.1, 0.2, 0.3))
    ids = [b.body_id for b in f.rigid_bodies]
    assert ids == ([1, 4, 65537, 65538, 196609] if version >= (4, 1) else [1, 4, 65537, 65538])
    assert f.rigid_bodies[0].orientation == pytest.approx((0.0, 0.0, 0.7071068, 0.7071068))
    assert f.rigid_bodies[0].tracking_valid and not f.rigid_bodies[1].tracking_valid


def test_the_wrong_version_is_a_clear_error() -> None:
    with pytest.raises(natnet.NatNetError):
        natnet.decode_frame(write(rich_frame(), 4, 1), (3, 1))
    with pytest.raises(natnet.NatNetError, match="not supported"):
        natnet.parse_version("2.9")


@settings(deadline=None)
@given(st.integers(0, 600), st.sampled_from([(3, 1), (4, 1)]))
def test_truncated_rich_frames_are_errors(cut: int, version: tuple[int, int]) -> None:
    full = write(rich_frame(), *version)
    if cut < len(full):
        with pytest.raises(natnet.NatNetError):
            natnet.decode_frame(full[:cut], version)


def _stream(cfg: TrackerConfig, twin_cfg: TrackerConfig, points: np.ndarray, frames: int = 3) -> natnet.NatNetClient:
    client = natnet.NatNetClient(cfg)
    emu = NatNetEmulator(twin_cfg)
    client.connect()
    try:
        deadline = time.monotonic() + 2.0
        got = []
        while len(got) < frames and time.monotonic() < deadline:
            emu.poll_requests()
            emu.emit(time.monotonic(), points)
            time.sleep(0.005)
            got += client.receive(time.time_ns())
        assert len(got) >= frames, f"{len(got)} frames in 2 s"
        np.testing.assert_allclose(got[-1].positions, client_expected(points), atol=1e-5)
        return client
    finally:
        client.disconnect()
        emu.close()


def client_expected(points: np.ndarray) -> np.ndarray:
    return points


@pytest.mark.parametrize("version", ["3.1", "4.1"])
def test_unicast_handshake_detects_the_servers_version(version: str) -> None:
    port, command = free_udp_port(), free_udp_port()
    twin = TrackerConfig(port=port, server="127.0.0.1", command_port=command, natnet_version=version, noise_m=0.0)
    # the client is configured for 4.1 and learns the server's bitstream from NAT_SERVERINFO
    client_cfg = twin.model_copy(update={"natnet_version": "4.1"})
    pts = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.0, 0.01, 0.1]])
    client = _stream(client_cfg, twin, pts)
    assert client.version == natnet.parse_version(version)
    assert client.server_info is not None and client.server_info.application == "footprobe twin"
    assert client.malformed == 0


def test_multicast_as_motive_defaults() -> None:
    port = free_udp_port()
    cfg = TrackerConfig(port=port, multicast_group="239.255.42.99", multicast_interface="127.0.0.1", noise_m=0.0)
    pts = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.0, 0.01, 0.1]])
    _stream(cfg, cfg, pts)


def test_marker_ids_and_the_world_transform() -> None:
    # Motive's default frame is Y up: tracker (x, y, z) -> world (x, -z, y), and 1 m off along world x
    T = [[1.0, 0, 0, 1.0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]]
    cfg = TrackerConfig(port=free_udp_port(), noise_m=0.0, T_world_tracker=T, marker_ids=[65537, 65538, 65539])
    pts = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.0, 0.01, 0.1]])
    client = natnet.NatNetClient(cfg)
    emu = NatNetEmulator(cfg)  # streams tracker-frame positions under the Motive ids
    client.connect()
    try:
        tracker_pts = (pts - [1.0, 0, 0]) @ np.array(T)[:3, :3]  # what Motive sends
        frame = natnet.MocapFrame(1, 0.0, tuple(natnet.LabeledMarker(65537 + i, tuple(p), False)
                                                for i, p in enumerate(tracker_pts)))
        emu.sock.sendto(natnet.encode_frame(frame), emu.target)
        emu.emit(0.01, pts)  # the emulator applies the inverse itself
        got = collect(lambda: client.receive(time.time_ns()), lambda g: len(g) >= 2)
        assert len(got) == 2
        for obs in got:
            np.testing.assert_allclose(obs.positions, pts, atol=1e-6)
            assert obs.visible.all()
    finally:
        client.disconnect()
        emu.close()
    with pytest.raises(ValueError, match="rigid transform"):
        TrackerConfig(T_world_tracker=[[2.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def test_no_server_answer_is_named() -> None:
    cfg = TrackerConfig(port=free_udp_port(), server="127.0.0.1", command_port=free_udp_port())
    client = natnet.NatNetClient(cfg)
    client.connect()
    try:
        assert client.receive(time.time_ns()) == []
        assert "no NAT_SERVERINFO from 127.0.0.1" in client.describe()
    finally:
        client.disconnect()


def test_optitracks_own_client_gets_unicast_frames_from_the_twin() -> None:
    """OptiTrack's NatNetClient.py (natnetsdk on PyPI) in unicast: it connects and keeps itself alive on its
    command socket and reads the frames there, as Motive sends them; the twin streams to that socket."""
    import contextlib
    import io
    import socket
    import struct
    import threading

    from natnetsdk.NatNetClient import NatNetClient as OptiTrackClient

    cfg = TrackerConfig(host="127.0.0.1", port=free_udp_port(), server="127.0.0.1", command_port=free_udp_port())
    emu = NatNetEmulator(cfg)
    frames: list[dict] = []
    client = OptiTrackClient()
    client.set_client_address("127.0.0.1")
    client.set_server_address("127.0.0.1")
    client.set_use_multicast(False)
    client.set_print_level(0)
    client.command_port = cfg.command_port
    client.new_frame_listener = frames.append
    chatter = io.StringIO()
    with contextlib.redirect_stdout(chatter):  # the SDK's sample prints as it goes
        try:
            assert client.run()
            pts = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.0, 0.01, 0.1]])
            deadline = time.monotonic() + 10
            while len(frames) < 10 and time.monotonic() < deadline:
                emu.poll_requests()
                emu.emit(time.monotonic(), pts)
                threading.Event().wait(0.005)  # a 200 Hz stream
        finally:
            # the sample's shutdown closes its sockets and joins its threads, but a recvfrom blocked on a closed
            # socket never returns on Linux: a keep-alive to each socket wakes its thread to see the stop
            client.stop_threads = True
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as waker:
                for s in (client.data_socket, client.command_socket):
                    if s is not None:
                        waker.sendto(struct.pack("<HH", natnet.NAT_KEEPALIVE, 0), s.getsockname())
            client.shutdown()
            emu.close()
    assert len(frames) >= 10, chatter.getvalue()[-2000:]
    numbers = [f["frame_number"] for f in frames]
    assert numbers == sorted(numbers) and emu.client is not None
