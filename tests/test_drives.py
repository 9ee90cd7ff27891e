"""CANopen / CiA 402: codecs, the emulated drives, and an independent master (the `canopen` package)."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.drives import canopen as co
from rig.drives import pdo
from rig.drives.config import DrivesConfig
from rig.drives.master import DriveChain, FastVirtualBus
from rig.sim.canbus import DriveNetwork
from rig.sim.canopen import FaultInjection
from tests.conftest import wait_until

S = co.State


def test_state_machine_walk() -> None:
    s = S.SWITCH_ON_DISABLED
    for cw, expected in ((co.CW_SHUTDOWN, S.READY_TO_SWITCH_ON), (co.CW_SWITCH_ON, S.SWITCHED_ON),
                         (co.CW_ENABLE_OPERATION, S.OPERATION_ENABLED), (co.CW_QUICK_STOP, S.QUICK_STOP_ACTIVE),
                         (co.CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED)):
        s = co.next_state(s, cw, 0)
        assert s == expected
        assert co.state_from_statusword(co.statusword(s)) == s
    assert co.next_state(S.SWITCH_ON_DISABLED, co.CW_ENABLE_OPERATION, 0) == S.SWITCH_ON_DISABLED  # no skipping
    assert co.next_state(S.FAULT, co.CW_FAULT_RESET, co.CW_FAULT_RESET) == S.FAULT  # needs a rising edge
    assert co.next_state(S.FAULT, co.CW_FAULT_RESET, 0) == S.SWITCH_ON_DISABLED


frames = st.builds(lambda i, d: can.Message(arbitration_id=i, data=d, is_extended_id=False),
                   st.integers(0, 0x7FF), st.binary(max_size=8))


@settings(deadline=None)
@given(frames)
def test_codecs_reject_malformed_frames_clearly(msg: can.Message) -> None:
    net = DriveNetwork(FastVirtualBus(channel=f"t-{uuid.uuid4().hex[:6]}"), DrivesConfig())
    net.drives[1].nmt = co.NmtState.OPERATIONAL  # it takes PDOs

    def as_rpdo(cob: int) -> Callable[[can.Message], None]:  # the frame's bytes as drive 1's RPDO1 or RPDO2
        return lambda m: net._dispatch(can.Message(arbitration_id=cob, data=m.data, is_extended_id=False,
                                                   is_remote_frame=m.is_remote_frame, check=False), 0.0)

    master = DriveChain(DrivesConfig())  # decoding needs no bus
    master.started = True
    decoders = (as_rpdo(0x201), as_rpdo(0x301), lambda m: master._handle(m, 0), co.decode_emcy,
                co.decode_sdo_request, lambda m: co.decode_sdo_response(m, 0x6041, 0))
    try:
        for decode in decoders:
            try:
                decode(msg)
            except co.CanProtocolError as exc:
                assert str(exc)
    finally:
        net.bus.shutdown()


@settings(deadline=None)
@given(st.integers(0, 0xFFFF), st.sampled_from([8, 10]), st.integers(-32768, 32767), st.integers(-2**31, 2**31 - 1))
def test_pdo_round_trip(cw: int, mode: int, torque: int, position: int) -> None:
    values = {0x6040: cw, 0x6041: cw, 0x6060: mode, 0x6061: mode, 0x6071: torque, 0x6077: torque,
              0x6078: -torque // 2, 0x60B2: 0, 0x607A: position, 0x60B1: 0, 0x6064: position, 0x606C: position // 3}
    for maps, receive in ((pdo.DEFAULT_RPDOS, True), (pdo.DEFAULT_TPDOS, False)):
        for entries in maps:
            lay = pdo.layout(entries, receive)
            sent = tuple(values[i] for i in lay.objects)
            assert lay.codec.unpack(lay.codec.pack(*sent)) == sent and lay.size <= 8


_TPDO_CODES = {0x6041: "H", 0x6061: "b", 0x6077: "h", 0x6078: "h", 0x6064: "i", 0x606C: "i", 0x603F: "H",
               0x0002: "b", 0x0003: "h", 0x0005: "B", 0x0006: "H"}  # objects and dummies a TPDO may map
_BITS = {"b": 8, "B": 8, "h": 16, "H": 16, "i": 32}


@st.composite
def tpdo_mappings(draw: st.DrawFn) -> list[int]:
    """A TPDO mapping of up to 8 bytes: objects once each, dummies anywhere."""
    entries, size = [], 0
    for index in draw(st.lists(st.sampled_from(sorted(_TPDO_CODES)), min_size=1, max_size=6)):
        bits = _BITS[_TPDO_CODES[index]]
        if size + bits // 8 > 8 or (index not in pdo.DUMMIES and any(e >> 16 == index for e in entries)):
            continue
        entries.append(pdo.entry(index, 0, bits))
        size += bits // 8
    return entries


@settings(deadline=None, max_examples=200)
@given(st.lists(tpdo_mappings(), min_size=1, max_size=4), st.data())
def test_the_compiled_tpdo_decoder_reads_what_struct_reads(mappings: list[list[int]], data: st.DataObject) -> None:
    """`_decode_tpdos` against the per-object Python decode it replaced (commit fc22389, kept here): struct's
    little-endian fields, v * mul / div for the state (the same double operations), the status as received."""
    from rig.drives.base import CURRENT, MODE, POSITION, STATUSWORD, TORQUE, VELOCITY
    from rig.drives.master import FRAME_BYTES, _decode_table, _decode_tpdos

    nodes = DrivesConfig().nodes
    slots = [(0x180 + 0x100 * n + node.node_id, pdo.layout(m, receive=False), node)
             for n, m in enumerate(mappings) for node in nodes]
    frames = [(k, data.draw(st.binary(min_size=lay.size, max_size=lay.size)))
              for k in data.draw(st.lists(st.integers(0, len(slots) - 1), min_size=1, max_size=12))
              for lay in [slots[k][1]]]
    state, status = np.full((4, 3), -1.0), np.full((3, 3), -1, dtype=np.int64)
    feedback, answers = np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int64)
    buf = np.zeros(FRAME_BYTES * len(frames), dtype=np.uint8)
    for f, (k, raw) in enumerate(frames):
        buf[FRAME_BYTES * f] = k
        buf[FRAME_BYTES * f + 1:FRAME_BYTES * f + 1 + len(raw)] = np.frombuffer(raw, dtype=np.uint8)
    columns = np.array([k % 3 for k in range(len(slots))], dtype=np.int64)
    last = np.array([k >= len(slots) - 3 for k in range(len(slots))], dtype=np.bool_)
    _decode_tpdos(buf, len(frames), *_decode_table(slots), columns, last, state, status, feedback, answers, 7)

    want_state, want_status = np.full((4, 3), -1.0), np.full((3, 3), -1, dtype=np.int64)
    want_answers = np.zeros(3, dtype=np.int64)
    for k, raw in frames:
        _, lay, node = slots[k]
        fields = {0x6041: (want_status, STATUSWORD, 0, 1), 0x6064: (want_state, POSITION, 1, node.counts_per_rad),
                  0x606C: (want_state, VELOCITY, 1, node.counts_per_rad),
                  0x6077: (want_state, TORQUE, node.rated_torque, 1000),
                  0x6078: (want_state, CURRENT, node.rated_current, 1000), 0x6061: (want_status, MODE, 0, 1)}
        for index, v in zip(lay.objects, lay.codec.unpack(raw), strict=True):
            if index in fields:
                array, row, mul, div = fields[index]
                array[row, k % 3] = v * mul / div if mul else v
        want_answers[k % 3] += k >= len(slots) - 3
    assert np.array_equal(state, want_state) and np.array_equal(status, want_status)
    assert np.array_equal(answers, want_answers)
    assert all(feedback[k % 3] == 7 for k, _ in frames)


@pytest.fixture
def network() -> tuple[str, DriveNetwork]:
    channel = f"t-{uuid.uuid4().hex[:6]}"
    net = DriveNetwork(FastVirtualBus(channel=channel), DrivesConfig())
    stop = threading.Event()

    def serve() -> None:  # the drives answer in their own thread, as real ones would
        t0 = time.monotonic()
        while not stop.is_set():
            net.poll(time.monotonic() - t0, np.zeros(3), np.zeros(3))
            time.sleep(0.0005)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield channel, net
    stop.set()
    thread.join()
    net.bus.shutdown()


def test_canopen_package_walks_the_drive_to_operation_enabled(network: tuple[str, DriveNetwork]) -> None:
    canopen = pytest.importorskip("canopen")
    channel, net = network
    master = canopen.Network()
    master.connect(interface="virtual", channel=channel)
    try:
        node = canopen.RemoteNode(2, canopen.ObjectDictionary())
        master.add_node(node)
        master.nmt.send_command(0x01)  # NMT start all
        wait_until(lambda: net.drives[2].nmt == co.NmtState.OPERATIONAL, what="drive 2 in NMT Operational")
        read = lambda: int.from_bytes(node.sdo.upload(0x6041, 0), "little")  # noqa: E731
        assert co.state_from_statusword(read()) == S.SWITCH_ON_DISABLED
        for cw, state in ((co.CW_SHUTDOWN, S.READY_TO_SWITCH_ON), (co.CW_SWITCH_ON, S.SWITCHED_ON),
                          (co.CW_ENABLE_OPERATION, S.OPERATION_ENABLED)):
            node.sdo.download(0x6040, 0, cw.to_bytes(2, "little"))
            assert co.state_from_statusword(read()) == state
        assert int.from_bytes(node.sdo.upload(0x1000, 0), "little") == 0x00020192  # CiA 402 device
        with pytest.raises(canopen.SdoAbortedError):
            node.sdo.upload(0x2FFF, 0)  # no such object: a clean abort, not silence
        with pytest.raises(canopen.SdoAbortedError):
            node.sdo.download(0x6041, 0, b"\x00\x00")  # statusword is read-only
    finally:
        master.disconnect()


def test_emulator_survives_garbage(network: tuple[str, DriveNetwork]) -> None:
    channel, net = network
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        for data in (b"", b"\x01", b"\xff" * 8):
            bus.send(can.Message(arbitration_id=0x000, data=data, is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x601, data=data, is_extended_id=False))
        wait_until(lambda: net.protocol_errors >= 4, what="the emulator counting the malformed frames")
        bus.send(co.sdo_upload_request(1, 0x6041))
        deadline = time.monotonic() + 1
        while time.monotonic() < deadline:
            msg = bus.recv(0.1)
            if msg is not None and msg.arbitration_id == 0x581:
                assert co.decode_sdo_response(msg, 0x6041, 0)
                break
        else:
            pytest.fail("the drive stopped answering after malformed frames")
    finally:
        bus.shutdown()


def test_fault_injection_drops_and_corrupts() -> None:
    channel = f"t-{uuid.uuid4().hex[:6]}"
    faults = FaultInjection(corrupt_probability=1.0)
    net = DriveNetwork(FastVirtualBus(channel=channel), DrivesConfig(), faults)
    client = FastVirtualBus(channel=channel)
    try:
        client.send(co.nmt_frame(co.Nmt.START))
        client.send(co.sync_frame())
        net.poll(0.0, np.zeros(3), np.zeros(3))
        got = [m for m in iter(lambda: client.recv(0.0), None)]
        tpdos = [m for m in got if co.node_of(m.arbitration_id)[0] in (co.TPDO1_BASE, co.TPDO2_BASE)]
        assert len(tpdos) == 6
        master = DriveChain(DrivesConfig())
        for m in tpdos:  # each one byte short of its mapping: the master refuses it, naming the sizes
            with pytest.raises(co.CanProtocolError, match="has 7 bytes, its mapping 8"):
                master._handle(m, 0)
    finally:
        net.bus.shutdown()
        client.shutdown()


def test_the_master_counts_each_sync_a_drive_answered_whichever_tick_its_tpdos_arrive_in() -> None:
    """`Drives.answers`: a SYNC's TPDOs complete (its last TPDO in), two in one receive counted twice, a first
    TPDO alone not at all (what `footprobe check` reads as the drives' rate; counting the ticks with new
    feedback read a twin lagging by half a period as half the rate)."""
    channel = f"t-{uuid.uuid4().hex[:6]}"
    cfg = DrivesConfig()
    master_bus, drive = FastVirtualBus(channel=channel), FastVirtualBus(channel=channel)
    chain = DriveChain(cfg, master_bus)
    try:
        chain.connect()
        lays = [pdo.layout(p, receive=False) for p in cfg.pdo.tpdo]
        values = {0x6041: 0x0237, 0x6061: 10, 0x6064: 100, 0x606C: 0, 0x6077: 5, 0x6078: 3}

        def tpdo(k: int) -> can.Message:
            data = lays[k].codec.pack(*[values[i] for i in lays[k].objects])
            return can.Message(arbitration_id=pdo.TPDO_BASES[k] + 1, data=data, is_extended_id=False)

        for _ in range(2):  # two SYNCs' answers from drive 1, then the first TPDO of a third
            for k in range(len(lays)):
                drive.send(tpdo(k))
        drive.send(tpdo(0))
        chain.receive(1)
        assert chain.answers.tolist() == [2, 0, 0]
        fb = chain.feedback[1]
        assert fb.statusword == 0x0237 and fb.position == 100 / cfg.nodes[0].counts_per_rad
    finally:
        chain.disconnect()
        master_bus.shutdown()
        drive.shutdown()


def test_raw_frames_are_logged_as_the_schema_says() -> None:
    """/can/frames columns: every frame's bytes and flags as can.proto defines them (bit 0 extended id, bit 1
    remote, bit 2 error), read back from the message's wire bytes."""
    from logformat.messages.can_pb2 import CanFrameBatch
    from rig.rig import _can_batch, frame_row

    frames = [can.Message(arbitration_id=0x181, data=b"\x27\x06", is_extended_id=False),
              can.Message(arbitration_id=0x1ABCDE, data=bytes(range(8)), is_extended_id=True),
              can.Message(arbitration_id=0x281, is_remote_frame=True, dlc=8, is_extended_id=False),
              can.Message(arbitration_id=0x7FF, is_error_frame=True, is_extended_id=True, dlc=0)]
    rows = [frame_row(1_000 + k, m, sent=k % 2 == 0) for k, m in enumerate(frames)]
    batch = CanFrameBatch.FromString(_can_batch(rows, "can0").SerializeToString())
    assert batch.channel == "can0" and list(batch.t_ns) == [1_000, 1_001, 1_002, 1_003]
    assert list(batch.arbitration_id) == [0x181, 0x1ABCDE, 0x281, 0x7FF] and list(batch.dlc) == [2, 8, 8, 0]
    assert list(batch.data) == [b"\x27\x06", bytes(range(8)), b"", b""]
    assert list(batch.tx) == [True, False, True, False]
    assert list(batch.flags) == [0b000, 0b001, 0b010, 0b101]
