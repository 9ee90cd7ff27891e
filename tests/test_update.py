"""The prober's compiled per-tick update (`rig.update`) against the per-object implementation it replaced in the
tick (`LegKinematics.contact_force`, the prober's `_within`, `FootController.torques` and `Drives.set_torques`),
bit for bit, on the joint states and F/T readings a recorded session logged, and on the edge cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from logformat.reader import Log
from rig.control import FootController
from rig.drives.base import COMMAND_MODE, TARGET_TORQUE, TORQUE_OFFSET
from rig.drives.config import DrivesConfig
from rig.kinematics import LegKinematics
from rig.probe import _NO_FORCE, _within
from rig.sim.devices import SimDrives
from rig.update import FORCE_OVER, JOINT_OUTSIDE, READING, READING_NEW, Bounds, force_command, sense


def recorded(log_path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, F/T force) per tick of a logged session: the drives' rows three at a time, the wrench beside."""
    with Log.open(log_path) as log:
        state, wrench = log.series("/drives/state"), log.series("/ft/wrench")
    q, qd = state["position"].reshape(-1, 3), state["velocity"].reshape(-1, 3)
    force = np.stack([wrench["fx"], wrench["fy"], wrench["fz"]], axis=1)
    n = min(len(q), len(force))
    return q[:n], qd[:n], force[:n]


@pytest.fixture(scope="module")
def leg() -> tuple[LegKinematics, np.ndarray, np.ndarray]:
    kin = LegKinematics()
    margin = 0.05
    return kin, kin.joint_ranges[:, 0] + margin, kin.joint_ranges[:, 1] - margin


def test_sense_gives_the_contact_force_and_bounds_of_the_per_object_calls(sample_log: Path, leg) -> None:
    kin, low, high = leg
    limit = 20.0  # below the session's 25 N peak: some readings break it
    bounds = Bounds(kin, low, high, limit)
    q, _, force = recorded(sample_log)
    reference = LegKinematics()
    broke = {JOINT_OUTSIDE: 0, FORCE_OVER: 0}
    for k in range(len(q)):
        new = k % 3 != 0  # a tick without a record of its own still has the latest one
        contact = np.empty(3)
        code = sense(q[k], force[k], READING | (READING_NEW if new else 0), bounds.table, bounds.values,
                     kin.workspace, contact)
        assert np.array_equal(contact, reference.contact_force(q[k], force[k]))
        kin.cached(q[k])
        for get in ("foot_position", "jacobian", "sensor_rotation", "gravity_torques"):
            assert np.array_equal(getattr(kin, get)(q[k]), getattr(reference, get)(q[k])), get
        inside = _within(q[k], low, high, force[k] if new else _NO_FORCE, limit ** 2)
        assert (code == 0) == inside
        for bit in broke:
            broke[bit] += bool(code & bit)
    assert broke[FORCE_OVER] > 0  # the comparison covered both answers


def test_sense_edge_cases(leg) -> None:
    kin, low, high = leg
    bounds = Bounds(kin, low, high, 10.0)
    contact = np.full(3, 7.0)
    mid = (low + high) / 2
    assert sense(mid, np.zeros(3), 0, bounds.table, bounds.values, kin.workspace, contact) == 0
    assert np.array_equal(contact, np.zeros(3))  # no reading yet: no contact force
    outside = mid.copy()
    outside[1] = high[1] + 1e-9
    over = np.array([0.0, 0.0, 10.0 + 1e-9])
    flags = READING | READING_NEW
    assert sense(outside, np.zeros(3), flags, bounds.table, bounds.values, kin.workspace, contact) == JOINT_OUTSIDE
    assert sense(mid, over, flags, bounds.table, bounds.values, kin.workspace, contact) == FORCE_OVER
    assert sense(mid, over, READING, bounds.table, bounds.values, kin.workspace, contact) == 0  # an old reading
    # as `_within`: a NaN force breaks the limit, a NaN angle is inside
    assert sense(mid, np.array([np.nan, 0, 0]), flags, bounds.table, bounds.values, kin.workspace, contact) \
        == FORCE_OVER
    nan_q = mid.copy()
    nan_q[0] = np.nan
    assert sense(nan_q, np.zeros(3), flags, bounds.table, bounds.values, kin.workspace, contact) == 0
    assert _within(nan_q, low, high, np.zeros(3), 100.0)


def test_force_command_gives_the_controllers_torques_and_the_drives_command(sample_log: Path, leg) -> None:
    kin, low, high = leg
    bounds = Bounds(kin, low, high, 1e3)
    q, qd, force = recorded(sample_log)
    ctl, reference = FootController(kin), FootController(LegKinematics())
    drives = SimDrives(DrivesConfig(), bench=None)  # type: ignore[arg-type]  # its command arrays only
    expected = SimDrives(DrivesConfig(), bench=None)  # type: ignore[arg-type]  # as above
    gains = ctl.gains(None, force=True, measured=True)
    contact = np.empty(3)
    for k in range(len(q)):
        target = np.array([0.0, 0.0, -min(25.0, 0.02 * k)])
        sense(q[k], force[k], READING | READING_NEW, bounds.table, bounds.values, kin.workspace, contact)
        kin.cached(q[k])
        force_command(qd[k], target, contact, ctl.state, gains, kin.workspace, drives.command, drives.command_words)
        measured = -reference.kin.contact_force(q[k], force[k])
        expected.set_torques(reference.torques(q[k], qd[k], reference.kin.foot_position(q[k]), target,
                                               (True, True, True), measured))
        assert np.array_equal(drives.command, expected.command), k
        assert np.array_equal(drives.command_words, expected.command_words)
        assert np.array_equal(ctl.state, reference.state)  # the integral and the latest foot force
    assert np.any(ctl.integral != 0)
    assert np.all(drives.command[TORQUE_OFFSET] == 0) and np.all(drives.command_words[COMMAND_MODE] != 0)
    assert np.any(drives.command[TARGET_TORQUE] != 0)


def test_a_probe_compiles_no_update_kernel_after_the_rig_loaded_them(tmp_path: Path) -> None:
    """In a fresh interpreter: after `rig.rig.load_kernels` (what a rig runs before it connects), a probe session
    calls both kernels with the types they were loaded for. A type they were not (the prober's read-only contact
    force) is a compile in the loop, 0.2-1 s without a tick: on the wall clock the drives' watchdog trips."""
    import subprocess
    import sys

    script = f"""
from pathlib import Path
from rig import update
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session
from rig.kinematics import LegKinematics
from rig.rig import load_kernels
load_kernels(LegKinematics())
before = [len(update.sense.signatures), len(update.force_command.signatures)]
probe_session(RigConfig(sim=SimConfig(terrain="flat")), parse_footholds("grid:1x1"), Path({str(tmp_path / "s.mcap")!r}),
              scan_frames=0, progress=False)
print(before, [len(update.sense.signatures), len(update.force_command.signatures)])
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    before, after = out.stdout.strip().splitlines()[-1].split("] [")
    assert before + "]" == "[" + after, out.stdout
