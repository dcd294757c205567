"""The torque budget behind the admittance's acceleration limit (``RobotOptions.accel_limit``).

Along the environment's axis the inner loop asks for the Cartesian acceleration ``ẍ_r`` of the
admittance; with the contact force compensated, the joint torque is about

.. math:: τ(s) ≈ g(q(s)) + M(q(s))\\, J^{+}(q(s))\\, e_x\\, \\ddot x_r

(``J⁺ = J⁻¹`` for a planar 2R arm, ``Jᵀ(JJᵀ)⁻¹`` for the Panda's 6-D task), so a torque budget ``τ_max``
per joint allows ``|ẍ_r| <= a_max = min_s min_j (τ_max,j - |g_j|) / |(M J⁺ e_x)_j|`` over the path
``s`` of the environment's axis. The defaults keep about half of that: planar2, budget 30 N m on
``s`` in [-0.05, 0.45] m: ``a_max`` = 38 m/s², default 20 (predicted peak 18.0 N m, measured 18.2); Panda, its
torque limits: ``a_max`` = 13.9 m/s² (joint 2), default 8 (predicted 66.7 of 87 N m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .kinematics import inverse_kinematics
from .panda import PANDA_READY, task_inverse_kinematics

__all__ = ["AccelerationBudget", "acceleration_budget"]


@dataclass(frozen=True)
class AccelerationBudget:
    """``gravity`` and ``per_accel`` (P, nv): ``|g(q(s))|`` and ``|M J⁺ e_x|`` at the path points ``s`` (P,);
    ``a_max`` the largest acceleration within ``budget`` (nv,) everywhere, ``joint`` the joint that binds;
    ``peak(a)`` the predicted peak torque at acceleration ``a``."""

    s: np.ndarray
    gravity: np.ndarray
    per_accel: np.ndarray
    budget: np.ndarray
    a_max: float
    joint: str

    def peak(self, a: float) -> float:
        return float(np.max(self.gravity + self.per_accel * a))


def acceleration_budget(robot, torque_budget, offset=None, s_range=(-0.05, 0.45), points: int = 11) -> AccelerationBudget:
    """:class:`AccelerationBudget` of ``robot`` along the environment's axis at ``offset`` (default: the robot's)."""
    off = np.asarray(robot.default_offset if offset is None else offset, dtype=float)
    budget = np.broadcast_to(np.asarray(torque_budget, dtype=float), (robot.nv,)).copy()
    s = np.linspace(s_range[0], s_range[1], points)
    grav, sens = [], []
    if robot.joint_space_control:
        q = np.zeros(robot.nv)
        for si in s:
            q = inverse_kinematics(robot, off + [si, 0.0], q)
            M, J = robot.mass_matrix(q), robot.jacobian(q)
            grav.append(np.abs(robot.gravity(q)))
            sens.append(np.abs(M @ np.linalg.solve(J, [1.0, 0.0])))
    else:
        q = np.array(PANDA_READY)
        R = robot.tcp(q).rotation.copy()
        for si in s:
            q = task_inverse_kinematics(robot, off + [si, 0.0, 0.0], R, q)
            J = pin.computeFrameJacobian(robot.model, robot.data, q, robot.fid, pin.LOCAL_WORLD_ALIGNED)
            grav.append(np.abs(robot.gravity(q)))
            sens.append(np.abs(robot.mass_matrix(q) @ (J.T @ np.linalg.solve(J @ J.T, np.eye(6)[:, 0]))))
    grav, sens = np.array(grav), np.array(sens)
    with np.errstate(divide="ignore"):
        room = np.where(sens > 0, (budget - grav) / sens, np.inf)
    j = int(np.unravel_index(np.argmin(room), room.shape)[1])
    return AccelerationBudget(s=s, gravity=grav, per_accel=sens, budget=budget, a_max=float(room.min()),
                              joint=robot.joint_names[j])
