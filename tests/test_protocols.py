"""Net F/T RDT and NatNet codecs and clients on real loopback sockets; fuzzed decoders."""

from __future__ import annotations

import socket
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contract import leg
from rig.forcetorque import rdt
from rig.forcetorque.config import ForceTorqueConfig
from rig.sim.natnet import NatNetEmulator
from rig.sim.netft import NetFTEmulator
from rig.tracker import natnet
from rig.tracker.config import TrackerConfig
from rig.twin import free_tcp_port, free_udp_port
from tests.conftest import collect, wait_until


@settings(deadline=None)
@given(st.binary(max_size=80))
def test_rdt_decoders_reject_garbage_clearly(data: bytes) -> None:
    for decode in (rdt.decode_record, rdt.decode_request):
        try:
            decode(data)
        except rdt.RdtError as exc:
            assert str(exc)


@settings(deadline=None)
@given(st.tuples(*[st.integers(0, 2**32 - 1)] * 3), st.tuples(*[st.integers(-2**31, 2**31 - 1)] * 6))
def test_rdt_record_round_trip(seq: tuple[int, int, int], counts: tuple[int, ...]) -> None:
    rec = rdt.RdtRecord(*seq, counts)
    data = rdt.encode_record(rec)
    assert len(data) == 36 and rdt.decode_record(data) == rec
    # network byte order, as the Net F/T sends it
    assert struct.unpack(">I", data[:4])[0] == seq[0]


def test_rdt_request_layout() -> None:
    assert rdt.encode_request(rdt.CMD_START_REALTIME, 0) == bytes.fromhex("1234000200000000")
    with pytest.raises(rdt.RdtError, match="header"):
        rdt.decode_request(bytes.fromhex("4321000200000000"))


def _stream(ft: NetFTEmulator, n: int) -> None:
    for _ in range(n):
        ft.emit(np.array([1.0, -2.0, 25.0, 0.01, 0.02, -0.03]))


def test_client_scales_counts_and_counts_losses() -> None:
    cfg = ForceTorqueConfig(port=free_udp_port(), http_port=free_tcp_port(), counts_per_force=1e6,
                            counts_per_torque=1e6, noise_force=0.0,
                            noise_torque=0.0, offset_force=(0.0, 0.0, 0.0))
    emu = NetFTEmulator(cfg)
    client = rdt.NetFTClient(cfg)
    client.connect()
    try:
        wait_until(lambda: (emu.poll_requests(), emu.client is not None)[1], what="the client's start request")
        _stream(emu, 100)
        samples = collect(lambda: client.receive(0), lambda s: len(s) >= 100)
        assert len(samples) == 100 and client.lost == 0
        np.testing.assert_allclose(samples[-1].force, [1.0, -2.0, 25.0], atol=1e-6)
        np.testing.assert_allclose(samples[-1].torque, [0.01, 0.02, -0.03], atol=1e-6)
        emu.drop_probability = 0.3
        before = emu.sent
        _stream(emu, 200)
        got = collect(lambda: client.receive(0), lambda s: len(s) >= emu.sent - before)
        assert emu.sent - before < 200  # some were dropped
        assert client.lost == 200 - len(got) - (emu.rdt_sequence - client.last_rdt)
        # a record from the past and a runt datagram
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(rdt.encode_record(rdt.RdtRecord(5, 5, 0, (0,) * 6)), client.sock.getsockname())
        raw.sendto(b"\x00" * 10, client.sock.getsockname())
        raw.close()
        wait_until(lambda: (client.receive(0), client.out_of_order + client.malformed >= 2)[1])
        assert client.out_of_order == 1 and client.malformed == 1
        client.tare(got[-10:])
        emu.drop_probability = 0.0
        _stream(emu, 5)
        np.testing.assert_allclose(collect(lambda: client.receive(0), lambda s: len(s) >= 5)[-1].force, 0.0,
                                   atol=1e-6)
    finally:
        client.disconnect()
        emu.close()


def handmade_natnet(frame: int, markers: list[tuple[int, float, float, float, bool]]) -> bytes:
    """A NatNet 3.x frame of data built field by field from the layout (independent of our encoder)."""
    body = struct.pack("<i", frame)
    body += struct.pack("<i", 1) + b"foot\0" + struct.pack("<i", 1) + struct.pack("<3f", 9, 9, 9)  # a marker set
    body += struct.pack("<i", 0)  # unlabeled
    body += struct.pack("<ii", 0, 0)  # rigid bodies, skeletons
    body += struct.pack("<i", len(markers))
    for mid, x, y, z, occluded in markers:
        body += struct.pack("<i", mid) + struct.pack("<3f", x, y, z) + struct.pack("<f", 0.01)
        body += struct.pack("<h", 1 if occluded else 0) + struct.pack("<f", 0.0001)
    body += struct.pack("<ii", 0, 0)  # force plates, devices
    body += struct.pack("<II", 0, 0) + struct.pack("<d", 12.5) + struct.pack("<QQQ", 1, 2, 3)
    body += struct.pack("<hi", 0, 0)
    return struct.pack("<HH", 7, len(body)) + body


def test_natnet_decoder_reads_a_handmade_frame() -> None:
    f = natnet.decode_frame(handmade_natnet(42, [(0, 0.1, 0.2, 0.3, False), (2, -1.0, 0.5, 0.25, True)]), (3, 0))
    assert f.frame_number == 42 and f.timestamp == 12.5 and len(f.markers) == 2
    assert f.markers[0].position == pytest.approx((0.1, 0.2, 0.3)) and not f.markers[0].occluded
    assert f.markers[1].marker_id == 2 and f.markers[1].occluded
    for version in ((3, 1), (4, 0), (4, 1)):
        assert natnet.decode_frame(natnet.encode_frame(f, version), version).markers == f.markers


@settings(deadline=None)
@given(st.binary(max_size=200))
def test_natnet_decoder_rejects_garbage_clearly(data: bytes) -> None:
    try:
        natnet.decode_frame(data)
    except natnet.NatNetError as exc:
        assert str(exc)


@settings(deadline=None)
@given(st.integers(0, 400))
def test_natnet_truncation_is_an_error(cut: int) -> None:
    full = handmade_natnet(1, [(0, 0.0, 0.0, 0.0, False)] * 3)
    if cut < len(full):
        with pytest.raises(natnet.NatNetError):
            natnet.decode_frame(full[:cut], (3, 0))


def test_tracker_client_and_emulator() -> None:
    cfg = TrackerConfig(port=free_udp_port(), noise_m=0.0)
    client = natnet.NatNetClient(cfg)
    client.connect()
    emu = NatNetEmulator(cfg)
    try:
        pts = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.0, 0.01, 0.1]])
        emu.emit(0.0, pts)
        emu.model.frame += 3  # three frames lost on the way
        emu.emit(0.005, pts + 0.001)
        obs = collect(lambda: client.receive(1_000_000_000), lambda o: len(o) >= 2)
        assert len(obs) == 2 and client.frames_lost == 3
        np.testing.assert_allclose(obs[-1].positions, pts + 0.001, atol=1e-6)
        assert obs[-1].t_ns == 1_000_000_000 - int(cfg.latency_s * 1e9)
    finally:
        client.disconnect()
        emu.close()


def test_foot_fit_recovers_a_rigid_motion() -> None:
    model = np.array([[0.018, 0, 0.05], [-0.009, 0.0156, 0.05], [-0.009, -0.0156, 0.05]])
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    origin = np.array([0.1, -0.05, 0.02])
    observed = model @ R.T + origin
    np.testing.assert_allclose(leg.foot_from_markers(observed, np.ones(3, bool), model), origin, atol=1e-12)
    assert leg.foot_from_markers(observed, np.array([True, True, False]), model) is None


def test_calibration_is_read_from_the_sensors_web_server() -> None:
    """Counts left unset: the client reads netftapi2.xml over HTTP (the twin serves it) and scales by it."""
    twin = ForceTorqueConfig(port=free_udp_port(), http_port=free_tcp_port(), counts_per_force=2_500_000.0,
                             counts_per_torque=400_000.0, noise_force=0.0, noise_torque=0.0,
                             offset_force=(0.0, 0.0, 0.0))
    emu = NetFTEmulator(twin)
    client = rdt.NetFTClient(twin.model_copy(update={"counts_per_force": None, "counts_per_torque": None}))
    try:
        client.connect()
        assert (client.counts_per_force, client.counts_per_torque) == (2_500_000.0, 400_000.0)
        wait_until(lambda: (emu.poll_requests(), emu.client is not None)[1], what="the client's start request")
        emu.emit(np.array([1.0, -2.0, 12.5, 0.1, 0.0, -0.05]))
        w = collect(lambda: client.receive(1), lambda s: len(s) >= 1)[-1]
        np.testing.assert_allclose(w.force, [1.0, -2.0, 12.5], atol=1e-6)
        np.testing.assert_allclose(w.torque, [0.1, 0.0, -0.05], atol=1e-5)
    finally:
        client.disconnect()
        emu.close()
    nowhere = ForceTorqueConfig(port=free_udp_port(), http_port=free_tcp_port())
    with pytest.raises(rdt.RdtError, match=r"cannot read the F/T calibration from http://127\.0\.0\.1"):
        rdt.NetFTClient(nowhere).connect()
    for bad in (b"<netft><cfgcpf>1e6</cfgcpf></netft>", b"not xml",
                b"<netft><cfgcpf>-1</cfgcpf><cfgcpt>1</cfgcpt></netft>"):
        with pytest.raises(rdt.RdtError, match="calibration XML"):
            rdt.parse_calibration(bad)
