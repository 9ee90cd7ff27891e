"""The prober's per-tick maths as compiled calls over arrays: ros2_control's update() between read() and write().

After each tick, `sense` answers what every phase asks of it in one call: the leg's kinematics at the new joint
angles (into `LegKinematics.workspace`, which the controller reads next), the contact force from the latest F/T
reading, and the tick's bounds (joint limits, the force limit). In the force-controlled phases `force_command`
then turns the next force target into the drives' torque command, in one call too. The phase logic (the ramps,
the slip test on each tracker frame, the retract) stays readable Python that calls them once per tick.

Before these, a tick made five compiled calls through as many Python wrappers (the kinematics, the contact force,
the foot law, the joint and force bounds, the drives' command rows); the values are the same bits.
"""

from __future__ import annotations

import numba
import numpy as np

from rig.drives.base import _CST, COMMAND_MODE, TARGET_TORQUE, TORQUE_OFFSET
from rig.kinematics import KIN_G, KIN_J, KIN_P, KIN_R, KIN_SIZE, LegKinematics, _chain, foot_law

__all__ = ["FORCE_OVER", "JOINT_OUTSIDE", "READING", "READING_NEW", "Bounds", "force_command", "load", "sense"]

# `sense`'s flags: an F/T reading exists (else the contact force is zero), and it arrived this tick (the force
# limit is checked on new readings only)
READING, READING_NEW = 1, 2
# `sense`'s result, a bit each: a joint outside its limits, the new reading over the force limit
JOINT_OUTSIDE, FORCE_OVER = 1, 2

# the layout of `Bounds.values`: the joints' lower and upper limits, the weight below the sensor (world), the
# force limit squared, the chain's leaf and site body and gravity
_LOW, _HIGH, _WEIGHT, _LIMIT_SQ, _LEAF, _SITE, _GRAVITY = slice(0, 3), slice(3, 6), slice(6, 9), 9, 10, 11, 12
_MASK = np.ones(3)  # force control on every axis: the ramps' and the settle's law


class Bounds:
    """What `sense` checks a tick against, and the constants of the chain it computes, as one array."""

    def __init__(self, kinematics: LegKinematics, low: np.ndarray, high: np.ndarray, force_limit_n: float) -> None:
        self.values = np.zeros(13)
        v = self.values
        v[_LOW], v[_HIGH], v[_WEIGHT] = low, high, kinematics._weight
        v[_LIMIT_SQ] = force_limit_n ** 2
        v[_LEAF], v[_SITE], v[_GRAVITY] = kinematics.leaf, kinematics.site, kinematics.gravity
        self.table = kinematics.table


def load(kinematics: LegKinematics) -> None:
    """Both kernels compiled, or loaded from numba's cache, with the types the tick passes (`rig.rig.load_kernels`:
    before the rig connects, not in the loop)."""
    bounds = Bounds(kinematics, np.full(3, -np.inf), np.full(3, np.inf), 1.0)
    kin, contact, gains = np.zeros(KIN_SIZE), np.zeros(3), np.zeros(8)
    sense(np.zeros(3), np.zeros(3), READING | READING_NEW, bounds.table, bounds.values, kin, contact)
    contact.flags.writeable = False  # as the prober hands it on (its memo is read-only): another type to numba
    force_command(np.zeros(3), np.zeros(3), contact, np.zeros(6), gains, kin, np.zeros((5, 3)),
                  np.zeros((2, 3), dtype=np.int64))


@numba.njit(cache=True)
def sense(q: np.ndarray, reading: np.ndarray, flags: int, table: np.ndarray, bounds: np.ndarray,
          kin: np.ndarray, contact: np.ndarray) -> int:
    """At the tick's joint angles `q`: the kinematics into `kin` (`LegKinematics.workspace`); the force the ground
    applies to the foot from the sensor's `reading` into `contact` (`contract.leg.contact_force`: -R F - m g; zero
    without a reading); and the bounds broken, as `JOINT_OUTSIDE | FORCE_OVER` bits (the probe's `_within`: a NaN
    angle is inside, a NaN force over)."""
    p, J, R, g = kin[KIN_P], kin[KIN_J].reshape((3, 3)), kin[KIN_R].reshape((3, 3)), kin[KIN_G]
    _chain(q, table, int(bounds[_LEAF]), int(bounds[_SITE]), bounds[_GRAVITY], p, J, R, g)
    broken = 0
    if flags & READING:
        w = bounds[_WEIGHT]
        for i in range(3):
            contact[i] = -(R[i, 0] * reading[0] + R[i, 1] * reading[1] + R[i, 2] * reading[2]) - w[i]
        if flags & READING_NEW and not (reading[0] * reading[0] + reading[1] * reading[1]
                                        + reading[2] * reading[2] <= bounds[_LIMIT_SQ]):
            broken |= FORCE_OVER
    else:
        contact[:] = 0.0
    low, high = bounds[_LOW], bounds[_HIGH]
    for i in range(len(q)):
        if q[i] < low[i] or q[i] > high[i]:
            broken |= JOINT_OUTSIDE
            break
    return broken


@numba.njit(cache=True)
def force_command(qd: np.ndarray, force: np.ndarray, contact: np.ndarray, state: np.ndarray, gains: np.ndarray,
                  kin: np.ndarray, command: np.ndarray, words: np.ndarray) -> None:
    """The foot controller's law with every axis on force (`rig.control.FootController.torques` with `force`,
    `measured` = -`contact` and the foot's own position as the target), at the kinematics in `kin`; the torques
    into the drives' `command` and `words` as `Drives.set_torques` writes them."""
    p, J, g = kin[KIN_P], kin[KIN_J].reshape((3, 3)), kin[KIN_G]
    measured = -contact
    tau = foot_law(qd, p, force, _MASK, measured, state, gains, p, J, g)
    command[TARGET_TORQUE, :] = tau
    command[TORQUE_OFFSET, :] = 0.0
    words[COMMAND_MODE, :] = _CST
