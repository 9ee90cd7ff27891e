"""The simulated devices' compiled kernels against the per-object models they replaced: the drives
(`rig.sim.motor`) on inputs recorded from the old model, the gauge (`rig.sim.gauge`) against the old per-sample
code, kept here as the reference.

`data/drive_model_recorded.npz` was recorded from the per-object implementation (`EmulatedDrive.compute_torque`,
`latch` and `tpdo_values` called drive by drive, commit ba5410a) in a sim session on `blocks` (the first 4 s of
`grid:1x2`: enable, home, tare on the position loops, swing, approach and force control to the current limit):
every SYNC's commands, joint state and the TPDO values it latched, and every physics step's applied torque,
current and backlash gap. The kernels replayed on the same inputs give the same numbers, bit for bit.

`data/drive_network_recorded*.npz` were recorded from the twin's CAN bus when each node still ran its own cyclic
exchange (`EmulatedDrive.on_rpdo`, `on_sync` and `tpdos`, commit fc22389), in lock-step twin sessions on `blocks`
(`grid:1x2`): with footprobe's mapping, 4200 polls (start-up SDOs, enable, home, tare, swing, approach, the normal
and tangential ramps; a drive fault injected on node 2 at poll 3900, then the rig's disable), and with the
alternate mapping the master remaps, 1500 polls (its TPDOs event-driven, silent until remapped). Per poll: its time, the
joints' state, the frames the bus delivered, the physics steps after it; and every frame the network sent. The
network on the bank's arrays (`DriveNetwork`, `motor.sync_received`) sends the same frames, byte for byte.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.drives import canopen as co
from rig.drives.config import DrivesConfig
from rig.drives.master import FastVirtualBus
from rig.forcetorque.config import ForceTorqueConfig
from rig.sim import motor
from rig.sim.canbus import DriveNetwork
from rig.sim.canopen import emulated_drives
from rig.sim.gauge import GaugeModel

RECORDED = Path(__file__).parent / "data" / "drive_model_recorded.npz"


def replay() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The recorded session's inputs through a fresh bank: (TPDO values, torques, currents, gaps) per tick."""
    data = np.load(RECORDED)
    syncs, n = data["syncs"], 3
    cfg = DrivesConfig()
    bank = motor.DriveBank(list(cfg.nodes))
    latched, applied = [], []
    for row in syncs:
        t, q, qd = row[0], row[1:4], row[4:7]
        words = row[7:13].reshape(2, n).astype(np.int64)  # controlword, mode
        torque, offset, position = row[13:16], row[16:19], row[19:22]
        command = np.array([position, np.zeros(n), torque, np.zeros(n), offset])
        bank.sync(command, words, float(t), q, qd)
        latched.append(bank.latched.T.ravel().copy())
        for k in bank.watchdog_expired(float(t), cfg.watchdog_s):  # never, in this session
            raise AssertionError(f"drive {k}'s watchdog fired in the replay")
        applied.append(np.concatenate([bank.torques(q, qd), bank.f[motor.CURRENT], bank.f[motor.GAP]]))
    return np.array(latched), np.array(applied), syncs[:, 22:], data["steps"]


def test_the_drive_kernels_give_the_per_object_models_numbers_bit_for_bit() -> None:
    latched, applied, recorded_latched, recorded_steps = replay()
    assert len(latched) == 4000
    assert np.array_equal(latched, recorded_latched)  # statusword, mode, torque, current, position, velocity
    assert np.array_equal(applied, recorded_steps)  # applied torque, current, backlash gap: the same bits
    # the comparison can fail: what was recorded moves (the current limit clips 23 steps; the loops hold the leg)
    assert np.abs(recorded_steps[:, 3:6]).max() == pytest.approx(0.832)
    assert len(np.unique(recorded_latched[:, 4])) > 100


def replay_network(path: Path, mapping: str, channel: str) -> tuple[int, list[list[tuple[int, bytes]]]]:
    """The recorded frames through a fresh network on a real virtual bus: per poll, the frames it sent."""
    with np.load(path) as npz:  # each array read once: an NpzFile reads an array anew at every access
        data = {name: npz[name] for name in npz.files}
    polls = data["polls"]  # t, q (3), qd (3), the node a fault was injected on (-1: none), physics steps after it
    ins = np.searchsorted(data["in_poll"], np.arange(len(polls) + 1))
    master = FastVirtualBus(channel=channel)
    net = DriveNetwork(FastVirtualBus(channel=channel), DrivesConfig(emulated_mapping=mapping))
    sent = []
    try:
        for k, row in enumerate(polls):
            for j in range(ins[k], ins[k + 1]):
                f = int(data["in_flags"][j])
                master.send(can.Message(arbitration_id=int(data["in_id"][j]), is_extended_id=bool(f & 2),
                                        is_remote_frame=bool(f & 1), is_error_frame=bool(f & 4),
                                        data=bytes(data["in_data"][j][:data["in_dlc"][j]])))
            if row[7] >= 0:
                net.faults.fault_node = int(row[7])
            net.poll(float(row[0]), row[1:4], row[4:7])
            for _ in range(int(row[8])):
                net._bank.torques(row[1:4], row[4:7])
            out = []
            while (msg := master.recv(0.0)) is not None:
                out.append((msg.arbitration_id, bytes(msg.data)))
            sent.append(out)
    finally:
        master.shutdown()
        net.bus.shutdown()
    return net.protocol_errors, sent


def recorded_output(path: Path) -> list[list[tuple[int, bytes]]]:
    with np.load(path) as npz:
        data = {name: npz[name] for name in npz.files}
    out: list[list[tuple[int, bytes]]] = [[] for _ in data["polls"]]
    for k, cob, dlc, raw in zip(data["out_poll"], data["out_id"], data["out_dlc"], data["out_data"], strict=True):
        out[k].append((int(cob), bytes(raw[:dlc])))
    return out


@pytest.mark.parametrize("mapping", ["footprobe", "alternate"])
def test_the_twins_bus_on_the_bank_sends_the_per_node_emulations_frames(mapping: str, tmp_path: Path) -> None:
    path = RECORDED.parent / ("drive_network_recorded.npz" if mapping == "footprobe"
                              else "drive_network_recorded_alternate.npz")
    errors, sent = replay_network(path, mapping, f"replay-{tmp_path.name}")
    want = recorded_output(path)
    assert errors == 0
    first = next((k for k, (a, b) in enumerate(zip(sent, want, strict=True)) if a != b), None)
    assert first is None, (first, sent[first], want[first])
    # the comparison can fail: what was recorded covers the start-up, the cyclic exchange and, with footprobe's
    # mapping, a fault and its report
    frames = [f for poll in want for f in poll]
    cobs = {cob & 0x780 for cob, _ in frames}
    assert {0x580, 0x700, 0x180, 0x280} <= cobs  # SDO responses, heartbeats, TPDO1, TPDO2
    assert len({data for cob, data in frames if cob == 0x282}) > 500  # node 2's position and velocity move
    if mapping == "footprobe":
        assert (0x82, bytes([0x00, 0x10, 0x01, 0, 0, 0, 0, 0])) in frames  # node 2's EMCY 0x1000 (the fault)


def test_the_state_machine_table_is_cia402s_walk() -> None:
    for state in co.State:
        for cw in (0x00, 0x02, 0x06, 0x07, 0x0F, 0x80, 0x86, 0x8F, 0xFF, 0x1006, 0xFF0F):
            for previous in (0x00, 0x80):
                assert motor.NEXT_STATE[int(state), cw & 0xFF, previous >> 7] == co.next_state(state, cw, previous)


@settings(deadline=None, max_examples=300)
@given(st.one_of(st.floats(-1e12, 1e12), st.integers(-40000, 40000).map(lambda k: k + 0.5)))
def test_the_kernels_quantise_as_the_pdos_do(v: float) -> None:
    """Python's round (half to even) and the fields' saturation, as `co.i16` / `co.i32` compute them."""
    assert motor._i16(v) == co.i16(v)
    assert motor._i32(v) == co.i32(v)


def test_a_target_no_pdo_can_carry_is_refused_by_name() -> None:
    bank = motor.DriveBank(list(DrivesConfig().nodes))
    command, words = np.zeros((5, 3)), np.array([[15, 15, 15], [10, 10, 10]], dtype=np.int64)
    command[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"drive 2 \(hip_flexion\): a non-finite target"):
        bank.sync(command, words, 0.0, np.zeros(3), np.zeros(3))


def test_the_twins_protocol_objects_read_and_write_the_bank() -> None:
    drives = emulated_drives(DrivesConfig())
    bank = drives[2].bank
    assert all(d.bank is bank for d in drives.values())
    drives[2].target_torque = 1.5
    assert bank.f[motor.TARGET_TORQUE].tolist() == [0.0, 1.5, 0.0]
    answer = drives[3].on_sdo(co.sdo_download_request(3, 0x6040, 0, co.CW_SHUTDOWN.to_bytes(2, "little")))
    assert answer.arbitration_id == 0x583 and answer.data[0] == 0x60  # the download taken
    assert drives[3].state == co.State.READY_TO_SWITCH_ON and bank.i[motor.STATE, 2] == int(co.State.READY_TO_SWITCH_ON)
    assert drives[3].last_rpdo_t is None


class _GaugeBefore:
    """`rig.sim.gauge.GaugeModel.sample` as it was (commit ba5410a), per sample in Python lists."""

    def __init__(self, cfg: ForceTorqueConfig, seed: int) -> None:
        self.cfg, self.rng, self.ft_sequence, self.force_saturation = cfg, np.random.default_rng(seed), 0, False
        self.device_bias, self._noise_block = [0.0] * 6, []
        self._offset = [*cfg.offset_force, 0.0, 0.0, 0.0]
        self._limits = [cfg.range_force] * 3 + [cfg.range_torque] * 3
        cpf, cpt = cfg.gauge_counts
        self._scale = [cpf] * 3 + [cpt] * 3

    def sample(self, force: np.ndarray, torque: np.ndarray) -> tuple[int, int, list[int]]:
        self.ft_sequence += 1
        if not self._noise_block:
            cfg = self.cfg
            block = self.rng.normal(size=(4096, 6)) * np.array([cfg.noise_force] * 3 + [cfg.noise_torque] * 3)
            self._noise_block = block.tolist()[::-1]
        raw = [v + n + o for v, n, o in zip(force.tolist() + torque.tolist(), self._noise_block.pop(), self._offset,
                                            strict=True)]
        counts, saturated = [], self.force_saturation
        for v, b, lim, scale in zip(raw, self.device_bias, self._limits, self._scale, strict=True):
            v -= b
            if v > lim or v < -lim:
                saturated, v = True, max(-lim, min(lim, v))
            counts.append(round(v * scale))
        return self.ft_sequence, 0x00020000 if saturated else 0, counts


def test_the_gauge_kernel_gives_the_per_sample_codes_counts() -> None:
    """10,000 samples past two noise blocks, loads from rest to beyond the sensor's range (saturation), and
    exact half-count ties (Python's round: half to even)."""
    cfg = ForceTorqueConfig(noise_force=0.0, noise_torque=0.0, offset_force=(0.0, 0.0, 0.0))  # ties stay ties
    rng = np.random.default_rng(3)
    for config in (ForceTorqueConfig(), cfg):
        before, after = _GaugeBefore(config, 5), GaugeModel(config, 5)
        saturated = 0
        for k in range(10_000):
            w = rng.normal(0.0, 200.0 if k % 7 == 0 else 10.0, 6)
            if config is cfg and k % 3 == 0:
                w = (np.round(w * 2e6) + 1) / 2e6  # x.5 counts at 1e6 counts per N
            old, new = before.sample(w[:3], w[3:]), after.sample(w)
            assert old == new, (k, old, new)
            saturated += bool(new[1])
        assert saturated > 100


def test_a_non_finite_wrench_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="non-finite wrench"):
        GaugeModel(ForceTorqueConfig()).sample(np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]))


def test_the_simulated_markers_as_arrays_observe_what_their_frames_do() -> None:
    """The in-process tracker takes the marker model's frames as arrays (`MarkerModel.draw`); the twin's NatNet
    server sends them as objects (`frame_of`). Two models of one seed, one read each way, with occlusions and
    skipped frame numbers: the same positions (the last known where occluded), visibility and frames lost."""
    from rig.sim.devices import SimTracker
    from rig.sim.markers import MarkerModel
    from rig.tracker.config import TrackerConfig

    cfg = TrackerConfig(dropout_probability=0.3)
    by_arrays, by_frames = SimTracker(cfg, None), SimTracker(cfg, None)  # type: ignore[arg-type]  # no bench
    a, b = MarkerModel(cfg, seed=4), MarkerModel(cfg, seed=4)
    rng = np.random.default_rng(0)
    hidden = 0
    for k in range(300):
        markers = rng.normal(0, 0.1, (3, 3))
        if k % 37 == 5:  # a frame lost on the way
            a.draw(markers), b.frame_of(0.0, markers)
            continue
        got = by_arrays._observe_arrays(*a.draw(markers), 1_000_000 * k)
        want = by_frames._observe(b.frame_of(0.0, markers), 1_000_000 * k)
        np.testing.assert_array_equal(got.positions, want.positions)
        assert got.visible.tolist() == want.visible.tolist() and got.frame_number == want.frame_number
        assert got.t_ns == want.t_ns
        hidden += int((~got.visible).sum())
    assert by_arrays.frames_lost == by_frames.frames_lost == 8
    assert 200 < hidden < 400  # about 0.3 of 3 markers in 292 frames


def test_setup_compiles_every_kernel_a_session_and_its_analysis_run(tmp_path: Path) -> None:
    """After `python -m rig.kernels`'s three parts, a sim session, its labels, its DEM, the forward models' fit and
    the log's columns compile nothing more: a kernel with a type setup did not compile (a read-only array, one it
    never called) was compiled by the first session of a fresh clone, in its first tick or the demo's prediction."""
    import sys

    from numba.core.registry import CPUDispatcher

    from analysis.dem import dem_from_log
    from analysis.forward import foothold_contacts, forward_mu_f, forward_table
    from analysis.labels import label_log
    from contract.probemaths import ProbeProtocol
    from logformat.reader import Log
    from rig.config import RigConfig, SimConfig
    from rig.experiment import parse_footholds, probe_session
    from rig.kernels import compile_contacts, compile_reader, compile_tick

    for compile_part in (compile_contacts, compile_reader, compile_tick):
        compile_part()

    def signatures() -> dict[str, int]:
        return {f"{name}.{k}": len(v.signatures) for name, mod in list(sys.modules.items())
                if name.split(".")[0] in ("rig", "contract", "analysis", "logformat", "footprobe")
                for k, v in list(vars(mod).items()) if isinstance(v, CPUDispatcher)}

    before = signatures()
    log = tmp_path / "s.mcap"
    probe_session(RigConfig(sim=SimConfig(terrain="blocks")), parse_footholds("grid:1x2"), log, scan_frames=2,
                  progress=False)
    label_log(log)
    contacts = foothold_contacts(dem_from_log(log), np.array([[0.0, 0.0], [0.02, 0.01], [-0.03, 0.02]]))
    forward_table(contacts, np.linspace(0.3, 1.2, 7)[None], ProbeProtocol())  # the forward model's fit
    forward_mu_f(contacts, 0.8, ProbeProtocol())  # its prediction
    with Log.open(log) as reader:
        reader.series("/drives/state", ["position", "stamp_ns"])
    after = signatures()
    assert {k: (before.get(k, 0), n) for k, n in after.items() if n > before.get(k, 0)} == {}
