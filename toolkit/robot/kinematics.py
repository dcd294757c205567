"""Inverse kinematics ``q_r = φ⁻¹(x_r)`` of §II with a workspace check: closed form for the planar
2-link arm (documented elbow branch), damped least squares for any other robot."""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .model import Robot, planar_ik

__all__ = ["WorkspaceError", "inverse_kinematics", "reference_motion"]


class WorkspaceError(InputError):
    """A Cartesian reference the arm cannot reach, or one too close to a singularity."""

    def __init__(self, step, point, reason: str):
        self.step, self.point = step, np.asarray(point, dtype=float)
        where = "" if step is None else f" at step {step}"
        super().__init__(f"workspace{where}: the point {self.point.round(6).tolist()} m {reason}")


def inverse_kinematics(robot: Robot, target: np.ndarray, q_guess: np.ndarray, elbow: int = -1,
                       margin: float = 0.02, step=None, tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """Joint angles that put the end-effector at ``target`` (a plane point).

    For a 2-link planar arm the closed form of :func:`planar_ik`; the point must lie in the annulus
    ``|l1 - l2| + margin <= r <= l1 + l2 - margin`` (``margin`` keeps the arm off the stretched and the
    folded singularity). For any other robot, damped least squares from ``q_guess``; a point it
    cannot reach to ``1e-9`` m, or where the Jacobian's smallest singular value falls below
    ``margin``, raises :class:`WorkspaceError`.
    """
    if robot.closed_form_ik:
        l1, l2 = robot.lengths
        r = math.hypot(target[0], target[1])
        lo, hi = abs(l1 - l2) + margin, l1 + l2 - margin
        if r > hi:
            raise WorkspaceError(step, target, f"is out of reach: radius {r:.4f} m > {hi:.4f} m "
                                               f"(l1 + l2 = {l1 + l2:.3f} m less the margin {margin} m)")
        if r < lo:
            raise WorkspaceError(step, target, f"is too close to the base (the folded singularity): radius {r:.4f} m "
                                               f"< {lo:.4f} m (|l1 - l2| plus the margin {margin} m)")
        return planar_ik(target, l1, l2, elbow)
    target = np.asarray(target, dtype=float)
    q = np.array(q_guess, dtype=float)
    damping = 1e-6
    for _ in range(max_iter):
        err = target - robot.fk(q)
        if np.linalg.norm(err) < tol:
            break
        J = robot.jacobian(q)
        q = q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(2), err)
    err = float(np.linalg.norm(target - robot.fk(q)))
    if err > 1e-9:
        raise WorkspaceError(step, target, f"is out of reach: damped least squares ends {err:.3g} m away")
    smin = float(np.linalg.svd(robot.jacobian(q), compute_uv=False)[-1])
    if smin < margin:
        raise WorkspaceError(step, target, f"is within the singularity margin: the Jacobian's smallest singular "
                                           f"value is {smin:.4f} m < {margin} m")
    return q


def reference_motion(robot: Robot, kin: Robot, target: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                     q_guess: np.ndarray, elbow: int, margin: float, step) -> tuple:
    """Joint reference ``(q_r, q̇_r, q̈_r)`` of a plane-point reference and its derivatives:
    ``q_r = φ⁻¹(x_r)``, ``q̇_r = J⁻¹ ẋ_r``, ``q̈_r = J⁻¹ (ẍ_r - J̇ q̇_r)`` (``kin``: a robot copy whose
    data this may use). Closed form for the planar 2-link arm, Pinocchio otherwise."""
    qr = inverse_kinematics(kin, target, q_guess, elbow, margin, step)
    if robot.closed_form_ik:
        l1, l2 = robot.lengths
        s1, c1 = math.sin(qr[0]), math.cos(qr[0])
        s12, c12 = math.sin(qr[0] + qr[1]), math.cos(qr[0] + qr[1])
        J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
        dq = _solve2(J, velocity[0], velocity[1])
        w1, w12 = dq[0], dq[0] + dq[1]
        drift = (-l1 * c1 * w1 * w1 - l2 * c12 * w12 * w12, -l1 * s1 * w1 * w1 - l2 * s12 * w12 * w12)
    else:
        J = kin.jacobian(qr)
        dq = _solve2(J, velocity[0], velocity[1])
        drift = kin.drift(qr, dq)
    ddq = _solve2(J, acceleration[0] - drift[0], acceleration[1] - drift[1])
    return qr, dq, ddq


def _solve2(J: np.ndarray, b0: float, b1: float) -> np.ndarray:
    """``J⁻¹ b`` for a 2 x 2 ``J`` (Cramer's rule: a LAPACK call costs more than the arithmetic)."""
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    return np.array([(J[1, 1] * b0 - J[0, 1] * b1) / det, (J[0, 0] * b1 - J[1, 0] * b0) / det])
