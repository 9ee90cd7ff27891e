"""The rig's compiled kinematics, built from `contract.leg` alone, are the simulator's MuJoCo model: the chain
table, the foot, its Jacobian, the sensor's orientation and the gravity torques, to 1e-12; and the closed form the
analysis uses is the same leg."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from contract import leg
from contract.terrain import Terrain
from rig.camera.config import DepthConfig
from rig.config import SimConfig
from rig.kinematics import _AXIS, _COM, _JOINT, _MASS, _PARENT, _POS, CHAIN_BODIES, LegKinematics, chain_table
from rig.sim.world import bench_xml

Q_LOW, Q_HIGH = [-0.8, -2.2, -2.6], [0.8, 2.2, 0.05]


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    flat = Terrain("flat", np.zeros((16, 16)), 0.02)
    return mujoco.MjModel.from_xml_string(bench_xml(flat, SimConfig(collision_cell_m=0.02), DepthConfig()))


def _table_of(model: mujoco.MjModel) -> np.ndarray:
    """The chain table as MuJoCo compiled the MJCF: positions, centres of mass (from the geoms), masses, axes."""
    ids = [model.body(name).id for name in CHAIN_BODIES]
    table = np.zeros((len(ids), 12))
    for row, b in enumerate(ids):
        assert np.allclose(model.body_quat[b], [1, 0, 0, 0])  # what the kernel assumes: no rotated bodies
        parent = int(model.body_parentid[b])
        table[row, _PARENT] = ids.index(parent) if parent else -1
        table[row, _JOINT] = -1
        if model.body_jntnum[b]:
            j = model.body_jntadr[b]
            assert model.body_jntnum[b] == 1 and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
            assert not np.any(model.jnt_pos[j])
            table[row, _JOINT] = model.jnt_qposadr[j]
            table[row, _AXIS:_AXIS + 3] = model.jnt_axis[j]
        table[row, _POS:_POS + 3] = model.body_pos[b]
        table[row, _COM:_COM + 3] = model.body_ipos[b]
        table[row, _MASS] = model.body_mass[b]
    return table


def test_the_chain_table_is_the_compiled_mjcf(model) -> None:
    compiled = _table_of(model)
    compiled[0, _MASS] = 0.0  # the base's box: welded to the world, under no joint, it bears on no torque
    np.testing.assert_allclose(chain_table(), compiled, atol=1e-12)
    kin = LegKinematics()
    site = model.site("ft")
    assert model.body(int(site.bodyid[0])).name == CHAIN_BODIES[kin.site] and not np.any(site.pos)
    np.testing.assert_array_equal(kin.joint_ranges, [model.joint(j).range for j in leg.JOINTS])
    assert kin.gravity == -model.opt.gravity[2]
    below = sum(model.body(b).mass[0] for b in ("lower_shank", "foot"))
    assert kin.mass_below_sensor == pytest.approx(below, abs=1e-15)


def test_a_changed_leg_is_seen(model) -> None:
    """The comparison can fail: a chain table with the thigh's mass moved is not the model's."""
    table, compiled = chain_table(), _table_of(model)
    compiled[0, _MASS] = 0.0
    assert np.allclose(table, compiled, atol=1e-12)
    table[2, _COM + 2] *= 0.9
    assert not np.allclose(table, compiled, atol=1e-6)


def test_the_compiled_leg_kinematics_are_mujocos(model) -> None:
    """The control loop's compiled kinematics answer what MuJoCo's own functions answer on the bench model."""
    kin = LegKinematics()
    m = model
    d = mujoco.MjData(m)
    foot, site = m.body("foot").id, m.site("ft").id
    jac, bias = np.zeros((3, m.nv)), np.zeros(m.nv)
    for q in np.random.default_rng(1).uniform(Q_LOW, Q_HIGH, size=(200, 3)):
        d.qpos[:3] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jac(m, d, jac, None, d.xpos[foot], foot)
        mujoco.mj_rne(m, d, 0, bias)
        np.testing.assert_allclose(kin.foot_position(q), d.xpos[foot], atol=1e-12)
        np.testing.assert_allclose(kin.jacobian(q), jac[:, :3], atol=1e-12)
        np.testing.assert_allclose(kin.sensor_rotation(q), d.site_xmat[site].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(kin.gravity_torques(q), bias[:3], atol=1e-12)


def test_the_closed_form_leg_is_the_compiled_one() -> None:
    kin = LegKinematics()
    rng = np.random.default_rng(0)
    q = rng.uniform(Q_LOW, Q_HIGH, size=(200, 3))
    f = rng.normal(0, 20, size=(200, 3))
    np.testing.assert_allclose(leg.foot_position(q), [kin.foot_position(qi) for qi in q], atol=1e-12)
    np.testing.assert_allclose(leg.shank_rotation(q), [kin.sensor_rotation(qi) for qi in q], atol=1e-12)
    expected = [kin.contact_force(qi, fi) for qi, fi in zip(q, f, strict=True)]
    np.testing.assert_allclose(leg.contact_force(q, f), expected, atol=1e-9)
    assert kin.mass_below_sensor == leg.MASS_BELOW_SENSOR


def test_a_hardware_rig_loads_no_simulator() -> None:
    """The rig side's kinematics and hardware clients import neither MuJoCo nor a sim module."""
    import json
    import subprocess
    import sys

    from tests.conftest import REPO

    code = ("import sys, json, rig.kinematics, rig.drives.master, rig.forcetorque.rdt, rig.tracker.natnet, "
            "rig.camera.realsense, rig.registry, rig.rig\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'mujoco' or "
            "m.startswith('rig.sim') or m == 'rig.twin')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert json.loads(out.stdout) == []
