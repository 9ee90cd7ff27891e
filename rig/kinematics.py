"""The leg's kinematics and statics, for the rig side (real or virtual alike), from `contract.leg` alone.

The leg's constants (`contract.leg`: lengths, joint axes, masses) give a chain table: each body's place in its
parent, its centre of mass, mass and joint axis. A compiled kernel (`_chain`) answers the control loop's
questions from it (the foot position, its Jacobian, the F/T sensor's orientation and the gravity torques at
given joint angles) in one pass, ~1 µs. The simulator's MJCF is built from the same constants; a test holds the
kernel equal to MuJoCo's own functions on that model to 1e-12. No MuJoCo here: a hardware rig compiles no model.
The controller's law is compiled beside it (`foot_law`).
"""

from __future__ import annotations

import numba
import numpy as np

from contract.leg import (
    FOOT_MASS,
    FOOT_RADIUS,
    FT_BELOW_KNEE,
    GRAVITY,
    HIP_HEIGHT,
    HIP_MASS,
    JOINT_AXES,
    JOINT_RANGES,
    JOINTS,
    LOWER_SHANK_MASS,
    MARKERS,
    MASS_BELOW_SENSOR,
    SHANK,
    THIGH,
    THIGH_MASS,
    UPPER_SHANK_MASS,
    sensor_to_contact,
    weight_below_sensor,
)

# a row of the chain table: parent row (-1: the world), joint's index in q (-1: welded), position in the
# parent (3), centre of mass in the body (3), mass, joint axis in the body (3)
_PARENT, _JOINT, _POS, _COM, _MASS, _AXIS = 0, 1, 2, 5, 8, 9
CHAIN_BODIES = ("base", "hip", "thigh", "shank", "lower_shank", "foot")  # the MJCF's names (`rig.sim.world`)
FT_BODY = CHAIN_BODIES.index("lower_shank")  # the F/T site sits at this body's origin
# the layout of `LegKinematics.workspace`: foot position, Jacobian (row-major), the sensor's rotation (row-major),
# gravity torques
KIN_P, KIN_J, KIN_R, KIN_G = slice(0, 3), slice(3, 12), slice(12, 21), slice(21, 24)
KIN_SIZE = 24


def chain_table() -> np.ndarray:
    """The serial chain from the world to the foot (one row per `CHAIN_BODIES`), as the bench's MJCF builds it:
    each link's mass at the middle of its segment (a capsule from the body origin down its length)."""
    lower = SHANK - FT_BELOW_KNEE
    rows = (  # parent, joint, position in the parent, centre of mass, mass
        (-1, None, (0, 0, HIP_HEIGHT), (0, 0, 0), 0.0),
        (0, JOINTS[0], (0, 0, 0), (0, 0, 0), HIP_MASS),
        (1, JOINTS[1], (0, 0, 0), (0, 0, -THIGH / 2), THIGH_MASS),
        (2, JOINTS[2], (0, 0, -THIGH), (0, 0, -FT_BELOW_KNEE / 2), UPPER_SHANK_MASS),
        (3, None, (0, 0, -FT_BELOW_KNEE), (0, 0, -(lower - FOOT_RADIUS) / 2), LOWER_SHANK_MASS),
        (4, None, (0, 0, -lower), (0, 0, 0), FOOT_MASS),
    )
    table = np.zeros((len(rows), 12))
    for row, (parent, joint, pos, com, mass) in enumerate(rows):
        table[row, _PARENT] = parent
        table[row, _JOINT] = -1 if joint is None else JOINTS.index(joint)
        table[row, _POS:_POS + 3] = pos
        table[row, _COM:_COM + 3] = com
        table[row, _MASS] = mass
        if joint is not None:
            table[row, _AXIS:_AXIS + 3] = JOINT_AXES[joint]
    return table


@numba.njit(cache=True)
def _rotate(R: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = R v, written out: numba's `@` goes to BLAS, whose call costs more than a 3 x 3 product."""
    for i in range(3):
        out[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]


@numba.njit(cache=True)
def _turn(Rp: np.ndarray, axis: np.ndarray, angle: float, out: np.ndarray) -> None:
    """out = Rp A, A Rodrigues' rotation by `angle` about the unit `axis`."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    A = np.empty((3, 3))
    A[0, 0], A[0, 1], A[0, 2] = c + x * x * t, x * y * t - z * s, x * z * t + y * s
    A[1, 0], A[1, 1], A[1, 2] = y * x * t + z * s, c + y * y * t, y * z * t - x * s
    A[2, 0], A[2, 1], A[2, 2] = z * x * t - y * s, z * y * t + x * s, c + z * z * t
    for i in range(3):
        for k in range(3):
            out[i, k] = Rp[i, 0] * A[0, k] + Rp[i, 1] * A[1, k] + Rp[i, 2] * A[2, k]


@numba.njit(cache=True)
def _chain(q: np.ndarray, table: np.ndarray, leaf: int, site: int, gravity: float, p: np.ndarray, J: np.ndarray,
           R_site: np.ndarray, g: np.ndarray) -> None:
    """At joint angles `q`: the leaf body's origin `p` (3), its Jacobian `J` (3, 3), the site body's rotation
    `R_site` and the torques holding the chain against gravity `g` (3), written in place."""
    n = table.shape[0]
    R = np.empty((n, 3, 3))
    x = np.empty((n, 3))
    anchors = np.zeros((3, 3))
    axes = np.zeros((3, 3))
    offset = np.empty(3)
    for b in range(n):
        parent = int(table[b, _PARENT])
        j = int(table[b, _JOINT])
        if parent < 0:
            R[b] = np.eye(3)
            x[b] = table[b, _POS:_POS + 3]
        else:
            _rotate(R[parent], table[b, _POS:_POS + 3], offset)
            x[b] = x[parent] + offset
            R[b] = R[parent]
        if j >= 0:
            _rotate(R[b], table[b, _AXIS:_AXIS + 3], axes[j])
            anchors[j] = x[b]
            _turn(R[b].copy(), table[b, _AXIS:_AXIS + 3], q[j], R[b])
    p[:] = x[leaf]
    for j in range(3):
        a, r = axes[j], p - anchors[j]
        J[0, j], J[1, j], J[2, j] = a[1] * r[2] - a[2] * r[1], a[2] * r[0] - a[0] * r[2], a[0] * r[1] - a[1] * r[0]
    R_site[:, :] = R[site]
    g[:] = 0.0
    for b in range(n):  # each body's weight, through every joint above it
        m = table[b, _MASS]
        if m == 0.0:
            continue
        _rotate(R[b], table[b, _COM:_COM + 3], offset)
        com = x[b] + offset
        k = b
        while k >= 0:
            j = int(table[k, _JOINT])
            if j >= 0:
                a, r = axes[j], com - anchors[j]
                g[j] += m * gravity * (a[0] * r[1] - a[1] * r[0])  # (a x r) . (0, 0, m g)
            k = int(table[k, _PARENT])


@numba.njit(cache=True)
def foot_law(qd: np.ndarray, target: np.ndarray, force: np.ndarray, mask: np.ndarray, measured: np.ndarray,
             state: np.ndarray, gains: np.ndarray, p: np.ndarray, J: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The foot controller's law (`rig.control.FootController.torques`), compiled, at the kinematics `p`, `J`,
    `g` of the current joint angles. `state` holds the integral (0:3) and the last foot force (3:6), updated in
    place; `gains`: kp, kd, kd_force, ki_force, integral limit, force bound (inf: none), and whether `force`
    and `measured` are given (1.0 / 0.0). Returns the joint torques."""
    kp, kd, kd_force, ki, limit, bound = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]
    v, f, tau = np.empty(3), np.empty(3), np.empty(3)
    for i in range(3):  # written out, as in _rotate
        v[i] = J[i, 0] * qd[0] + J[i, 1] * qd[1] + J[i, 2] * qd[2]
        f[i] = kp * (target[i] - p[i]) - kd * v[i]
    if gains[6] != 0.0:
        if gains[7] != 0.0:
            for i in range(3):
                step = state[i] + ki * (force[i] - measured[i])
                state[i] = min(max(step, -limit), limit) if mask[i] != 0.0 else 0.0
        for i in range(3):
            if mask[i] != 0.0:
                f[i] = force[i] + state[i] - kd_force * v[i]
    norm = np.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    if norm > bound:
        f = f * (bound / norm)
    state[3:6] = f
    for i in range(3):
        tau[i] = g[i] + (J[0, i] * f[0] + J[1, i] * f[1] + J[2, i] * f[2])
    return tau


class LegKinematics:
    def __init__(self) -> None:
        self.mass_below_sensor = MASS_BELOW_SENSOR
        self.marker_model = np.asarray(MARKERS)
        self.joint_ranges = np.array([JOINT_RANGES[j] for j in JOINTS])
        self.table, self.leaf, self.site = chain_table(), len(CHAIN_BODIES) - 1, FT_BODY
        self.gravity = GRAVITY
        self._weight = weight_below_sensor(self.mass_below_sensor)
        self._q = b""
        # the kinematics at the cached q in one array (foot position, Jacobian, sensor rotation, gravity torques):
        # the per-tick update (`rig.update`) computes them in the same compiled call as the contact force
        self.workspace = np.zeros(KIN_SIZE)
        w = self.workspace
        self._p, self._J, self._R, self._g = w[KIN_P], w[KIN_J].reshape(3, 3), w[KIN_R].reshape(3, 3), w[KIN_G]
        self.update(np.zeros(3))  # compiles (or loads numba's cache) now, not in the first tick
        self.contact_force(np.zeros(3), np.zeros(3))  # its kernel too (it was compiled by the first tick)

    def update(self, q: np.ndarray) -> None:
        """Kinematics at q; the control loop asks several questions per tick at the same q: computed once."""
        q = np.asarray(q, dtype=float)
        key = q.tobytes()  # bytes compare: a tenth of np.array_equal's cost
        if key == self._q:
            return
        self._q = key
        _chain(q, self.table, self.leaf, self.site, self.gravity, self._p, self._J, self._R, self._g)

    def cached(self, q: np.ndarray) -> None:
        """`workspace` now holds the kinematics at q (computed there by a compiled call of `rig.update`)."""
        self._q = q.tobytes()

    def at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(foot position, Jacobian, gravity torques) at q: the cache itself, valid until the next question at
        another q (the controller's compiled law reads them without a copy)."""
        self.update(q)
        return self._p, self._J, self._g

    def foot_position(self, q: np.ndarray) -> np.ndarray:
        self.update(q)
        return self._p.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """3 x 3: d(foot centre)/dq."""
        self.update(q)
        return self._J.copy()

    def sensor_rotation(self, q: np.ndarray) -> np.ndarray:
        self.update(q)
        return self._R.copy()

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Joint torques that hold the leg against gravity at q (zero velocity)."""
        self.update(q)
        return self._g.copy()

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
        """Force the ground applies to the foot (world frame) from the sensor's force reading
        (`contract.leg.contact_force`, with this tick's sensor orientation and the weight computed once)."""
        self.update(q)
        return sensor_to_contact(self._R, np.asarray(force_sensor, dtype=float), self._weight)

    def expected_unloaded_reading(self, q: np.ndarray) -> np.ndarray:
        """What an ideal sensor reads in the air: only the weight below it."""
        R = self.sensor_rotation(q)
        return R.T @ np.array([0.0, 0.0, self.mass_below_sensor * GRAVITY])
