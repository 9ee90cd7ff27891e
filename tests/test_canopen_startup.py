"""CANopen start-up as real drives need it: identity, supported modes, PDO mapping over SDO, timing, heartbeats,
EDS checks; the emulator's CiA 301 PDO semantics, checked with the independent `canopen` package."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import canopen
import numpy as np
import pytest

from contract.errors import ConfigError, DriveError
from rig.config import RigConfig
from rig.drives import canopen as co
from rig.drives import pdo
from rig.drives.config import DrivesConfig, PdoMapping
from rig.drives.master import DriveChain, FastVirtualBus
from rig.sim import canopen as emulator
from rig.sim.canbus import DriveNetwork, object_dictionary
from tests.conftest import wait_until


class Wire:
    """A master and three emulated drives on one virtual channel, stepped by hand: no threads, no clock."""

    def __init__(self, cfg: DrivesConfig) -> None:
        channel = f"t-{uuid.uuid4().hex[:6]}"
        self.cfg = cfg
        self.net = DriveNetwork(FastVirtualBus(channel=channel), cfg)
        self.chain = DriveChain(cfg, FastVirtualBus(channel=channel))
        self.t = 0.0
        self.q = np.zeros(3)  # the joints the drives' encoders see

    def wait(self) -> None:
        self.t += self.cfg.sync_period_s
        self.net.poll(self.t, self.q, np.zeros(3))

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.chain.send_commands()
            self.wait()
            self.chain.receive(int(self.t * 1e9))

    def close(self) -> None:
        self.chain.bus.shutdown()
        self.net.bus.shutdown()


@pytest.fixture
def wire(request: pytest.FixtureRequest) -> Iterator[Wire]:
    w = Wire(getattr(request, "param", DrivesConfig()))
    w.chain.connect()
    yield w
    w.close()


@pytest.mark.parametrize("wire", [DrivesConfig(emulated_mapping="alternate")], indirect=True)
def test_start_up_remaps_another_vendors_drives(wire: Wire) -> None:
    d = wire.net.drives[2]
    assert [ch.layout.entries for ch in d.tpdo if ch.layout] == [tuple(p) for p in emulator.ALTERNATE_TPDOS]
    wire.chain.configure(wire.wait)
    # what the drive now carries is footprobe's mapping, on every SYNC, and the unused third TPDO is off
    assert [ch.layout.entries for ch in d.tpdo if ch.valid] == [tuple(p) for p in pdo.DEFAULT_TPDOS]
    assert [ch.transmission for ch in d.tpdo if ch.valid] == [1, 1]
    assert [ch.layout.entries for ch in d.rpdo if ch.valid] == [tuple(p) for p in pdo.DEFAULT_RPDOS]
    assert (d.cycle_period_us, d.interpolation, d.heartbeat_s) == (1000, (1, -3), 0.1)
    assert d.consumer == 127 << 16 | 500
    ident = wire.chain.identities[2]
    assert (ident.vendor_id, ident.product_code, ident.serial) == (emulator.VENDOR_ID, emulator.PRODUCT_CODE,
                                                                   0x00010002)
    wire.q[1] = 0.25  # rad: the feedback must carry it
    wire.tick(3)
    fb = wire.chain.feedback[2]
    assert fb.state == co.State.SWITCH_ON_DISABLED and fb.t_ns > 0
    assert fb.position == pytest.approx(0.25, abs=1e-4)


@pytest.mark.parametrize("wire", [DrivesConfig(emulated_mapping="alternate")], indirect=True)
def test_without_start_up_the_alternate_drives_stay_silent(wire: Wire) -> None:
    wire.chain.send(co.nmt_frame(co.Nmt.START))
    wire.chain.started = True
    wire.tick(5)
    assert all(fb.t_ns == 0 for fb in wire.chain.feedback.values())  # event-driven TPDOs, no timer: nothing


def test_twin_with_alternate_mapping_enables_and_moves(tmp_path: Path) -> None:
    from rig.clock import LockstepClock
    from rig.registry import make_devices
    from rig.rig import Rig
    from rig.twin import VirtualRig

    cfg = RigConfig(mode="twin", drives=DrivesConfig(emulated_mapping="alternate"), depth={"kind": "none"})
    with VirtualRig(cfg) as twin:
        rig = Rig(twin.config, LockstepClock(twin), make_devices(twin.config, twin))
        with rig:
            rig.enable()
            q0 = rig.drives.positions()
            target = q0 + np.array([0.0, 0.05, 0.0])
            rig.drives.set_positions(target, rig.kinematics.gravity_torques(target))
            for _ in range(300):
                rig.tick()
            assert rig.drives.positions()[1] == pytest.approx(q0[1] + 0.05, abs=0.01)
            assert twin.sim.joint_positions()[1] == pytest.approx(q0[1] + 0.05, abs=0.01)


def test_start_up_refuses_a_drive_without_csp(wire: Wire, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(emulator, "SUPPORTED_MODES", 1 << 9)  # CST only
    with pytest.raises(DriveError, match=r"drive 1 \(hip_abduction\) does not support CSP \(0x6502 = 0x00000200\)"):
        wire.chain.configure(wire.wait)


def test_start_up_refuses_a_drive_of_another_profile(wire: Wire, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(emulator, "DEVICE_TYPE", 0x00000191)  # CiA 401, an I/O module
    with pytest.raises(DriveError, match="profile 401, not a CiA 402 drive"):
        wire.chain.configure(wire.wait)


def test_start_up_names_a_silent_node(wire: Wire) -> None:
    nodes = [n.model_copy(update={"node_id": 5}) if n.joint == "knee" else n for n in wire.cfg.nodes]
    chain = DriveChain(wire.cfg.model_copy(update={"nodes": nodes}), wire.chain.bus)  # no drive answers as 5
    chain.connect()
    with pytest.raises(DriveError, match=r"drive 5 \(knee\): no answer to SDO 0x1000:00 within 500 control"):
        chain.configure(wire.wait)


def test_lost_heartbeats_both_ways(wire: Wire) -> None:
    wire.chain.configure(wire.wait)
    wire.tick(200)
    assert wire.chain.faulted() == []
    wire.net.drives[3].heartbeat_s = 10.0  # drive 3 stops producing
    wire.tick(800)
    assert wire.chain.faulted() == [3] and wire.chain.feedback[3].error_code == co.EMCY_HEARTBEAT


def test_a_drive_that_loses_the_masters_heartbeat_faults(wire: Wire) -> None:
    wire.chain.configure(wire.wait)
    for d in wire.net.drives.values():
        d.watchdog_s = 100.0  # RPDOs keep coming: only the heartbeat consumer (0x1016) can fault it
    for _ in range(10):
        wire.chain.request_enable()
        wire.tick()
    assert all(d.state == co.State.OPERATION_ENABLED for d in wire.net.drives.values())
    wire.tick(300)
    assert all(d.state == co.State.OPERATION_ENABLED for d in wire.net.drives.values())
    wire.chain._heartbeat_every = 10**9  # the master stops producing
    wire.tick(700)
    assert all(d.state == co.State.FAULT and d.error_code == co.EMCY_WATCHDOG for d in wire.net.drives.values())


def test_eds_check(tmp_path: Path, wire: Wire) -> None:
    od = object_dictionary(wire.net.drives[1])
    good = tmp_path / "drive.eds"
    canopen.export_od(od, str(good), doc_type="eds")
    del od[0x60B2]  # no torque offset object
    missing = tmp_path / "missing.eds"
    canopen.export_od(od, str(missing), doc_type="eds")
    od = object_dictionary(wire.net.drives[1])
    od[0x6077].data_type = 0x4  # INTEGER32 where footprobe maps 16 bits
    wide = tmp_path / "wide.eds"
    canopen.export_od(od, str(wide), doc_type="eds")
    toml = tmp_path / "rig.toml"
    for eds, error in ((good, None), (missing, r"RPDO1 maps 0x60B2:00 \(torque offset, 16 bits\), which"),
                       (wide, r"TPDO1 maps 0x6077:00 \(torque actual, 16 bits\), but .* gives it 32 bits")):
        toml.write_text(f'mode = "twin"\n[[drives.nodes]]\njoint = "hip_abduction"\nnode_id = 1\neds = "{eds.name}"\n'
                        '[[drives.nodes]]\njoint = "hip_flexion"\nnode_id = 2\n'
                        '[[drives.nodes]]\njoint = "knee"\nnode_id = 3\n')
        cfg = RigConfig.load(toml)
        chain = DriveChain(cfg.drives)
        if error is None:
            chain.connect()  # checks the EDS before the bus opens
            chain.disconnect()
        else:
            with pytest.raises(DriveError, match=error):
                chain.connect()
            assert chain.bus is None  # refused before any bus was opened
    toml.write_text(toml.read_text().replace(wide.name, "nowhere.eds"))
    with pytest.raises(ConfigError, match="no file"):
        RigConfig.load(toml)


def test_mapping_config_is_validated() -> None:
    PdoMapping()  # today's default compiles
    with pytest.raises(ValueError, match=r"the TPDOs do not map 0x6041 \(statusword\)"):
        PdoMapping(tpdo=[[0x60640020, 0x606C0020], [0x60770010]])
    with pytest.raises(ValueError, match="at most 8"):
        PdoMapping(rpdo=[[0x60400010, 0x60600008, 0x607A0020, 0x60710010, 0x60B20010], []])
    with pytest.raises(ValueError, match=r"0x6041:00 .* the object is 16 bits"):
        PdoMapping(tpdo=[[0x60410008, 0x60640020], [0x606C0020, 0x60770010]])
    with pytest.raises(ValueError, match="cannot be mapped into a TPDO"):
        PdoMapping(tpdo=[[0x60410010, 0x10000020], [0x60640020, 0x606C0020, 0x60770010]])
    cfg = RigConfig.model_validate({"drives": {"pdo": {"tpdo": [[0x60410010, 0x60640020], [0x606C0020, 0x60770010]]}}})
    assert cfg.drives.pdo.tpdo[0] == [0x60410010, 0x60640020]


@pytest.mark.parametrize("wire", [DrivesConfig(pdo=PdoMapping(tpdo=[[0x60410010, 0x60640020],
                                                                    [0x606C0020, 0x60770010]]))], indirect=True)
def test_a_configured_mapping_is_what_the_wire_carries(wire: Wire) -> None:
    wire.chain.configure(wire.wait)
    wire.q[1] = -0.3
    wire.tick(2)
    assert wire.chain.feedback[2].position == pytest.approx(-0.3, abs=1e-4)
    assert [ch.layout.size for ch in wire.net.drives[2].tpdo if ch.valid] == [6, 6]


# -- the independent client: the `canopen` package against the emulated drives --------------------------------
@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, DriveNetwork, Path]]:
    channel = f"t-{uuid.uuid4().hex[:6]}"
    net = DriveNetwork(FastVirtualBus(channel=channel), DrivesConfig())
    eds = tmp_path / "twin-drive.eds"
    canopen.export_od(object_dictionary(net.drives[2]), str(eds), doc_type="eds")
    stop = threading.Event()
    net.q = np.zeros(3)  # type: ignore[attr-defined]  # what the encoders see

    def serve() -> None:  # the drives answer in their own thread, as real ones would
        t0 = time.monotonic()
        while not stop.is_set():
            net.poll(time.monotonic() - t0, net.q, np.zeros(3))  # type: ignore[attr-defined]
            time.sleep(0.0005)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield channel, net, eds
    stop.set()
    thread.join()
    net.bus.shutdown()


def test_canopen_package_reads_identity_and_remaps_a_tpdo(served: tuple[str, DriveNetwork, Path]) -> None:
    channel, net, eds = served
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    sniffer = can.Bus(interface="virtual", channel=channel)
    try:
        node = network.add_node(2, str(eds))
        assert node.sdo[0x1018][1].raw == emulator.VENDOR_ID and node.sdo[0x1018][4].raw == 0x00010002
        assert node.sdo[0x6502].raw >> 7 & 1 and node.sdo[0x6502].raw >> 9 & 1  # CSP and CST
        node.tpdo.read()
        assert [v.index for v in node.tpdo[1].map] == [0x6041, 0x6061, 0x6077, 0x6078]  # dummies are not listed
        node.tpdo[1].clear()
        node.tpdo[1].add_variable(0x6064)
        node.tpdo[1].add_variable(0x6041)
        node.tpdo[1].trans_type = 1
        node.tpdo[1].enabled = True
        node.tpdo[1].save()
        net.q[1] = 0.125
        network.nmt.state = "OPERATIONAL"
        wait_until(lambda: net.drives[2].nmt == co.NmtState.OPERATIONAL, what="drive 2 in NMT Operational")
        while sniffer.recv(0.0) is not None:
            pass
        network.sync.transmit()
        deadline, frame = time.monotonic() + 1.0, None
        while frame is None and time.monotonic() < deadline:
            msg = sniffer.recv(0.1)
            if msg is not None and msg.arbitration_id == 0x182:
                frame = msg
        assert frame is not None, "no TPDO1 after the SYNC"
        position, statusword = np.frombuffer(bytes(frame.data), "<i4", 1)[0], int.from_bytes(frame.data[4:6], "little")
        assert len(frame.data) == 6
        assert position == round(0.125 * DrivesConfig().nodes[1].counts_per_rad)
        assert co.state_from_statusword(statusword) == co.State.SWITCH_ON_DISABLED
    finally:
        sniffer.shutdown()
        network.disconnect()


def test_bad_mappings_abort_with_the_standard_codes(served: tuple[str, DriveNetwork, Path]) -> None:
    channel, _, _ = served
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        node = network.add_node(1, canopen.ObjectDictionary())
        u32 = lambda v: v.to_bytes(4, "little")  # noqa: E731
        with pytest.raises(canopen.SdoAbortedError) as state:
            node.sdo.download(0x1A00, 1, u32(0x60640020))  # the PDO is still valid
        assert state.value.code == co.SDO_ABORT_STATE
        node.sdo.download(0x1800, 1, u32(0x80000181))
        node.sdo.download(0x1A00, 0, b"\x00")
        with pytest.raises(canopen.SdoAbortedError) as not_mappable:
            node.sdo.download(0x1A00, 1, u32(0x10000020))  # the device type is no process data
        assert not_mappable.value.code == 0x06040041
        for sub, value in ((1, 0x60640020), (2, 0x606C0020), (3, 0x60410010)):
            node.sdo.download(0x1A00, sub, u32(value))
        with pytest.raises(canopen.SdoAbortedError) as too_long:
            node.sdo.download(0x1A00, 0, b"\x03")  # 80 bits in a CAN frame of 64
        assert too_long.value.code == 0x06040042
        with pytest.raises(canopen.SdoAbortedError) as nothing:
            node.sdo.download(0x1800, 1, u32(0x181))  # validating an empty mapping
        assert nothing.value.code == co.SDO_ABORT_STATE
    finally:
        network.disconnect()


def test_start_up_over_socketcan_vcan0() -> None:
    """Where a vcan0 exists (``ip link add dev vcan0 type vcan && ip link set up vcan0``): the start-up and a few
    cycles over a real SocketCAN socket. This machine cannot create vcan, so here it skips."""
    if not Path("/sys/class/net/vcan0").exists():
        pytest.skip("no vcan0 interface (create it: ip link add dev vcan0 type vcan && ip link set up vcan0)")
    cfg = DrivesConfig(bus={"interface": "socketcan", "channel": "vcan0"})
    net = DriveNetwork(can.Bus(interface="socketcan", channel="vcan0"), cfg)
    chain = DriveChain(cfg)
    chain.connect()
    t = [0.0]

    def wait() -> None:
        time.sleep(0.001)
        t[0] += 0.001
        net.poll(t[0], np.zeros(3), np.zeros(3))

    try:
        chain.configure(wait)
        for _ in range(5):
            chain.send_commands()
            wait()
            chain.receive(int(t[0] * 1e9))
        assert all(fb.t_ns > 0 for fb in chain.feedback.values())
        assert len(chain.identities) == 3
    finally:
        chain.disconnect()
        net.bus.shutdown()
