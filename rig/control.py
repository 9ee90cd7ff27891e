"""Foot-level control through the leg Jacobian: position (stiffness) and force per axis.

    τ = g(q) + Jᵀ f,   f_i = F_desired_i on force axes,   f_i = Kp (p*_i - p_i) - Kd v_i on position axes

f is the force the foot applies to the ground (the ground pushes back with -f). Joint angles come from
the motor encoders, so the foot position here carries the gear backlash; the probe's slip detection
uses the tracked markers instead.
"""

from __future__ import annotations

import numpy as np

from rig.kinematics import LegKinematics


class FootController:
    """Hybrid position/force control of the foot. On force axes the command is closed on the F/T: an
    integral term removes what the open-loop Jᵀf misses (model error, backlash, torque quantisation)."""

    def __init__(self, kinematics: LegKinematics, kp: float = 800.0, kd: float = 40.0, ki_force: float = 0.02,
                 kd_force: float = 30.0, period: float = 0.001) -> None:
        self.kin = kinematics
        self.kp = kp
        self.kd = kd
        self.kd_force = kd_force  # damping on force axes: a bouncing or sliding foot is braked, a still one is not
        self.ki_force = ki_force
        self.period = period
        self.integral = np.zeros(3)
        self.integral_limit = 8.0  # N
        self.last_force = np.zeros(3)  # the foot force of the latest command, N

    def reset(self) -> None:
        self.integral[:] = 0.0

    def torques(self, q: np.ndarray, qd: np.ndarray, position: np.ndarray, force: np.ndarray | None = None,
                force_axes: tuple[bool, bool, bool] = (False, False, False),
                measured: np.ndarray | None = None, force_bound: float | None = None) -> np.ndarray:
        """`force` is what the foot should apply to the ground; `measured` the F/T's estimate of the same.
        `force_bound` caps |f|: a foot that meets resistance pushes with at most that much."""
        J = self.kin.jacobian(q)
        p = self.kin.foot_position(q)  # same q as the Jacobian: no second kinematics pass
        v = J @ qd
        f = self.kp * (position - p) - self.kd * v
        if force is not None:
            mask = np.asarray(force_axes)
            if measured is not None:
                step = self.integral + self.ki_force * (force - measured)
                # anti-windup: a sliding foot stops feeding the error back, the integral must not grow with it
                self.integral = np.where(mask, np.clip(step, -self.integral_limit, self.integral_limit), 0.0)
            f = np.where(mask, force + self.integral - self.kd_force * v, f)
        if force_bound is not None:
            norm = float(np.sqrt(f @ f))
            if norm > force_bound:
                f = f * (force_bound / norm)
        self.last_force = f
        return self.kin.gravity_torques(q) + J.T @ f
