"""The drives' compiled kernels (`rig.sim.motor`) against the per-object model they replaced.

`data/drive_model_recorded.npz` was recorded from the per-object implementation (`EmulatedDrive.compute_torque`,
`latch` and `tpdo_values` called drive by drive, commit ba5410a) in a sim session on `blocks` (the first 4 s of
`grid:1x2`: enable, home, tare on the position loops, swing, approach and force control to the current limit):
every SYNC's commands, joint state and the TPDO values it latched, and every physics step's applied torque,
current and backlash gap. The kernels replayed on the same inputs give the same numbers, bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.drives import canopen as co
from rig.drives.config import DrivesConfig
from rig.sim import motor
from rig.sim.canopen import emulated_drives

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
    assert drives[3].latch(co.CW_SHUTDOWN, int(co.Mode.CST), 100, 0) is False
    assert drives[3].state == co.State.READY_TO_SWITCH_ON and bank.i[motor.STATE, 2] == int(co.State.READY_TO_SWITCH_ON)
    assert drives[3].last_rpdo_t is None
