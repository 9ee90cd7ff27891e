"""The leg itself: dimensions, joints, markers, and its kinematics in closed form (numpy, and numba for the
Kabsch fit the tick runs).

The bench's MJCF (`rig.sim.world`) is built from these constants, and `rig.kinematics.LegKinematics` answers
the control loop's questions (Jacobian, gravity torques) from that model. The offline analysis needs only where
the foot and the sensor are: this module answers that without MuJoCo, vectorised over many joint states, and a
test holds it equal to the MuJoCo model.

Chain: base at (0, 0, HIP_HEIGHT); hip abduction about x; hip flexion about y; thigh down THIGH; knee about y;
the F/T sensor FT_BELOW_KNEE below the knee; the foot centre SHANK below the knee.
"""

from __future__ import annotations

from typing import cast

import numba
import numpy as np

HIP_HEIGHT = 0.45
THIGH = 0.25
SHANK = 0.25
FT_BELOW_KNEE = 0.08
FOOT_RADIUS = 0.02
JOINTS = ("hip_abduction", "hip_flexion", "knee")
MARKERS = ((0.018, 0.0, 0.05), (-0.009, 0.0156, 0.05), (-0.009, -0.0156, 0.05))  # in the foot frame
HOME = np.array([0.0, 0.8, -1.6])  # foot 0.1 m above the datum, below the hip
LOWER_SHANK_MASS = 0.15  # kg, the shank below the sensor
FOOT_MASS = 0.05  # kg, the rubber ball
MASS_BELOW_SENSOR = LOWER_SHANK_MASS + FOOT_MASS
HIP_MASS, THIGH_MASS, UPPER_SHANK_MASS = 0.5, 0.8, 0.3  # kg: the hip drive, the thigh, the shank above the sensor
JOINT_RANGES = {"hip_abduction": (-0.8, 0.8), "hip_flexion": (-2.2, 2.2), "knee": (-2.6, 0.05)}  # rad
JOINT_AXES = {"hip_abduction": (1, 0, 0), "hip_flexion": (0, 1, 0), "knee": (0, 1, 0)}
GRAVITY = 9.81


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([one, zero, zero], -1), np.stack([zero, c, -s], -1), np.stack([zero, s, c], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2)


def _down(R: np.ndarray, length: float) -> np.ndarray:
    return cast(np.ndarray, -length * R[..., :, 2])


def shank_rotation(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3): the lower shank's (and the sensor's, and the foot's) orientation in the world."""
    q = np.asarray(q, dtype=float)
    return cast(np.ndarray, _rx(q[..., 0]) @ _ry(q[..., 1] + q[..., 2]))  # both pitch joints turn about the same y axis


def foot_position(q: np.ndarray) -> np.ndarray:
    """(..., 3): the foot centre in the world."""
    q = np.asarray(q, dtype=float)
    thigh = _rx(q[..., 0]) @ _ry(q[..., 1])
    knee = np.array([0.0, 0.0, HIP_HEIGHT]) + _down(thigh, THIGH)
    return cast(np.ndarray, knee + _down(shank_rotation(q), SHANK))


def chain_points(q: np.ndarray) -> np.ndarray:
    """(..., 5, 3): hip, knee, F/T sensor and foot centre (the hip twice: the base and the hip joint coincide),
    for drawing the leg."""
    q = np.asarray(q, dtype=float)
    thigh = _rx(q[..., 0]) @ _ry(q[..., 1])
    hip = np.broadcast_to(np.array([0.0, 0.0, HIP_HEIGHT]), q.shape)
    knee = hip + _down(thigh, THIGH)
    shank = shank_rotation(q)
    return np.stack([hip, hip, knee, knee + _down(shank, FT_BELOW_KNEE), knee + _down(shank, SHANK)], axis=-2)


def marker_positions(q: np.ndarray) -> np.ndarray:
    """(..., n, 3): the tracking markers in the world."""
    R = shank_rotation(q)
    return cast(np.ndarray, foot_position(q)[..., None, :] + np.einsum("...ij,nj->...ni", R, np.asarray(MARKERS)))


def contact_force(q: np.ndarray, force_sensor: np.ndarray, mass_below_sensor: float = MASS_BELOW_SENSOR,
                  R: np.ndarray | None = None) -> np.ndarray:
    """(..., 3): the force the ground applies to the foot (world frame) from the sensor's force reading.

    The sensor carries the lower shank and the foot (`mass_below_sensor`, another rig's in an imported log):
    F_sensor = R^T (-F_contact - m g). `R`: the sensor's orientation when it is known already, else from the joint
    angles `q`."""
    R = shank_rotation(q) if R is None else R
    return sensor_to_contact(R, np.asarray(force_sensor, dtype=float), weight_below_sensor(mass_below_sensor))


def weight_below_sensor(mass_below_sensor: float = MASS_BELOW_SENSOR) -> np.ndarray:
    """m g of what the sensor carries, in the world (z up)."""
    return np.array([0.0, 0.0, -mass_below_sensor * GRAVITY])


def sensor_to_contact(R: np.ndarray, force_sensor: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """F_contact = -R F_sensor - m g (`contact_force`), for the control tick's one reading (compiled: numpy's
    3 x 3 product and the subtractions cost the tick ~5 us) or many."""
    if R.ndim == 2 and force_sensor.ndim == 1:
        out = np.empty(3)
        _one_contact(R, force_sensor, weight, out)
        return out
    return cast(np.ndarray, -np.einsum("...ij,...j->...i", R, force_sensor) - weight)


@numba.njit(cache=True)
def _one_contact(R: np.ndarray, f: np.ndarray, weight: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        out[i] = -(R[i, 0] * f[0] + R[i, 1] * f[1] + R[i, 2] * f[2]) - weight[i]


def marker_centroid(positions: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tracked foot point of each frame, the centroid of its markers, and whether every marker was seen.

    Slip is a translation: the centroid carries it with 1/sqrt(3) of one marker's noise, where the full rigid
    fit projects their noise 5 cm down to the ball (~1 mm here). The prober (per frame) and the offline labels
    (per log) both use it. `positions` (..., M, 3), `visible` (..., M) -> ((..., 3), (...,) bool)."""
    positions = np.asarray(positions, dtype=float)
    return positions.sum(axis=-2) / positions.shape[-2], np.asarray(np.asarray(visible, dtype=bool).all(axis=-1))


def foot_from_markers(observed: np.ndarray, visible: np.ndarray, model: np.ndarray) -> np.ndarray | None:
    """Foot centre from >= 3 visible markers by a rigid (Kabsch) fit of their known foot-frame positions."""
    pose = foot_pose_from_markers(observed, visible, model)
    return None if pose is None else pose[0]


def foot_pose_from_markers(observed: np.ndarray, visible: np.ndarray,
                           model: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The foot frame's pose from >= 3 visible markers (a rigid, Kabsch, fit of their known foot-frame
    positions): its origin, the foot centre, and its rotation R (world = origin + R foot), what a motion-capture
    rigid body publishes."""
    out, rot = np.empty(3), np.empty((3, 3))
    return (out, rot) if _kabsch(np.asarray(observed, dtype=float), np.asarray(visible, dtype=np.bool_),
                                 np.asarray(model, dtype=float), out, rot) else None


@numba.njit(cache=True)
def _kabsch(observed: np.ndarray, visible: np.ndarray, model: np.ndarray, out: np.ndarray, rot: np.ndarray) -> bool:
    """`foot_pose_from_markers` into `out` and `rot`; False with fewer than 3 markers. Compiled: at the tracker's
    200 Hz, numpy's SVD wrapper alone cost the loop 8 us a tick."""
    idx = np.flatnonzero(visible)
    n = len(idx)
    if n < 3:
        return False
    P, Q = model[idx], observed[idx]
    pc, qc = np.zeros(3), np.zeros(3)
    for k in range(n):
        pc += P[k]
        qc += Q[k]
    pc /= n
    qc /= n
    H = np.zeros((3, 3))
    for k in range(n):
        for i in range(3):
            for j in range(3):
                H[i, j] += (P[k, i] - pc[i]) * (Q[k, j] - qc[j])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = Vt.T.copy(), U.T.copy()
    d = np.sign(np.linalg.det(V @ Ut))
    for i in range(3):
        V[i, 2] *= d  # V diag(1, 1, d)
    R = V @ Ut
    for i in range(3):
        out[i] = qc[i] - (R[i, 0] * pc[0] + R[i, 1] * pc[1] + R[i, 2] * pc[2])  # the foot frame's origin
    rot[:] = R
    return True
