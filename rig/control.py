"""Foot-level control through the leg Jacobian: position (stiffness) and force per axis.

    τ = g(q) + Jᵀ f,   f_i = F_desired_i on force axes,   f_i = Kp (p*_i - p_i) - Kd v_i on position axes

f is the force the foot applies to the ground (the ground pushes back with -f). Joint angles come from
the motor encoders, so the foot position here carries the gear backlash; the probe's slip detection
uses the tracked markers instead.
"""

from __future__ import annotations

import numpy as np

from rig.kinematics import LegKinematics, foot_law

_NONE = np.zeros(3)


def _floats(v: np.ndarray) -> np.ndarray:
    """`v` as float64 (no copy when it is already)."""
    return v if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=float)


class FootController:
    """Hybrid position/force control of the foot. On force axes the command is closed on the F/T: an
    integral term removes what the open-loop Jᵀf misses (model error, backlash, torque quantisation).
    The law runs compiled (`rig.kinematics.foot_law`): it is on every tick of a probe."""

    def __init__(self, kinematics: LegKinematics, kp: float = 800.0, kd: float = 40.0, ki_force: float = 0.02,
                 kd_force: float = 30.0, period: float = 0.001) -> None:
        self.kin = kinematics
        self.kp = kp
        self.kd = kd
        self.kd_force = kd_force  # damping on force axes: a bouncing or sliding foot is braked, a still one is not
        self.ki_force = ki_force
        self.period = period
        self.integral_limit = 8.0  # N
        self._state = np.zeros(6)  # the integral (N) and the foot force of the latest command (N)
        self._masks: dict[tuple[bool, bool, bool], np.ndarray] = {}
        self._gains: dict[tuple[float | None, bool, bool], np.ndarray] = {}  # by (force_bound, force, measured)
        self.torques(np.zeros(3), np.zeros(3), np.zeros(3))  # foot_law compiled (or loaded) now, not in a loop
        self._state[:] = 0.0

    @property
    def integral(self) -> np.ndarray:
        return self._state[0:3]

    @property
    def last_force(self) -> np.ndarray:
        """The foot force of the latest command, N."""
        return self._state[3:6].copy()

    def reset(self) -> None:
        self._state[0:3] = 0.0

    def gains(self, force_bound: float | None = None, force: bool = False, measured: bool = False) -> np.ndarray:
        """The law's gains (`rig.kinematics.foot_law`) for a command with or without a force target and a measured
        force: the constructor's (nothing changes them after)."""
        key = (force_bound, force, measured)
        g = self._gains.get(key)
        if g is None:
            g = self._gains[key] = np.array([self.kp, self.kd, self.kd_force, self.ki_force, self.integral_limit,
                                             np.inf if force_bound is None else force_bound, force, measured],
                                            dtype=float)
        return g

    @property
    def state(self) -> np.ndarray:
        """The law's state, updated in place by each command: the integral (N, 0:3), the latest foot force (N, 3:6)."""
        return self._state

    def torques(self, q: np.ndarray, qd: np.ndarray, position: np.ndarray, force: np.ndarray | None = None,
                force_axes: tuple[bool, bool, bool] = (False, False, False),
                measured: np.ndarray | None = None, force_bound: float | None = None) -> np.ndarray:
        """`force` is what the foot should apply to the ground; `measured` the F/T's estimate of the same.
        `force_bound` caps |f|: a foot that meets resistance pushes with at most that much."""
        p, J, gravity = self.kin.at(q)
        mask = self._masks.get(force_axes)
        if mask is None:
            mask = self._masks[force_axes] = np.asarray(force_axes, dtype=float)
        key = (force_bound, force is not None, measured is not None)
        g = self._gains.get(key)
        if g is None:
            g = self.gains(*key)
        return foot_law(_floats(qd), _floats(position), _NONE if force is None else _floats(force), mask,
                        _NONE if measured is None else _floats(measured), self._state, g, p, J, gravity)
