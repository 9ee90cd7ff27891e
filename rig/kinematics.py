"""The leg's kinematics and statics from its model, for the rig side (real or virtual alike).

Uses the bench's MJCF on flat ground purely as a robot description: forward kinematics, the foot
Jacobian, the F/T sensor's orientation and the gravity torques at given joint angles.
"""

from __future__ import annotations

import mujoco
import numpy as np

from contract.leg import GRAVITY, JOINTS, MARKERS
from contract.terrain import Terrain
from rig.config import DepthConfig, SimConfig
from rig.sim.world import bench_xml


class LegKinematics:
    def __init__(self) -> None:
        flat = Terrain("flat", np.zeros((16, 16)), 0.02)
        self.model = mujoco.MjModel.from_xml_string(bench_xml(flat, SimConfig(collision_cell_m=0.02), DepthConfig()))
        self.data = mujoco.MjData(self.model)
        self._qpos = [self.model.joint(j).qposadr[0] for j in JOINTS]
        self._dof = [self.model.joint(j).dofadr[0] for j in JOINTS]
        self._foot = self.model.body("foot").id
        self._site = self.model.site("ft").id
        below = [self.model.body(b).id for b in ("lower_shank", "foot")]
        self.mass_below_sensor = float(sum(self.model.body_mass[b] for b in below))
        self.marker_model = np.asarray(MARKERS)
        self._q = b""
        self._bias = np.zeros(self.model.nv)
        self._jacp = np.zeros((3, self.model.nv))
        self._weight = np.array([0.0, 0.0, -self.mass_below_sensor * GRAVITY])

    def update(self, q: np.ndarray) -> None:
        """Kinematics at q; the control loop asks several questions per tick at the same q: computed once."""
        key = np.asarray(q, dtype=float).tobytes()  # bytes compare: a tenth of np.array_equal's cost
        if key == self._q:
            return
        self._q = key
        self.data.qpos[self._qpos] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def foot_position(self, q: np.ndarray) -> np.ndarray:
        self.update(q)
        return self.data.xpos[self._foot].copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """3 x 3: d(foot centre)/dq."""
        self.update(q)
        mujoco.mj_jac(self.model, self.data, self._jacp, None, self.data.xpos[self._foot], self._foot)
        return self._jacp[:, self._dof]  # a copy (fancy index): the buffer is reused

    def sensor_rotation(self, q: np.ndarray) -> np.ndarray:
        self.update(q)
        return self.data.site_xmat[self._site].reshape(3, 3).copy()

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Joint torques that hold the leg against gravity at q (recursive Newton-Euler, zero velocity)."""
        self.update(q)
        mujoco.mj_rne(self.model, self.data, 0, self._bias)  # qvel stays 0 in this model
        return self._bias[self._dof].copy()

    def inverse(self, target: np.ndarray, q0: np.ndarray, iterations: int = 50) -> np.ndarray:
        """Joint angles putting the foot centre at `target` (damped least squares from q0)."""
        q = np.array(q0, dtype=float)
        for _ in range(iterations):
            err = target - self.foot_position(q)
            if np.linalg.norm(err) < 1e-6:
                break
            J = self.jacobian(q)
            q += J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), err)
        return q

    def contact_force(self, q: np.ndarray, force_sensor: np.ndarray) -> np.ndarray:
        """Force the ground applies to the foot (world frame) from the sensor's force reading.

        The sensor carries the lower shank and the foot: F_sensor = R^T (-F_contact - m g)."""
        self.update(q)
        R = self.data.site_xmat[self._site].reshape(3, 3)
        return -(R @ force_sensor) - self._weight

    def expected_unloaded_reading(self, q: np.ndarray) -> np.ndarray:
        """What an ideal sensor reads in the air: only the weight below it."""
        R = self.sensor_rotation(q)
        return R.T @ np.array([0.0, 0.0, self.mass_below_sensor * GRAVITY])
