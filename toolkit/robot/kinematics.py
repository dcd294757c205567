"""Inverse kinematics ``q_r = φ⁻¹(x_r)`` of §II with a workspace check: closed form for the planar
2-link arm (documented elbow branch), damped least squares for any other robot."""

from __future__ import annotations

import math

import numpy as np

from .limits import JointLimitError, WorkspaceError
from .model import Robot

__all__ = ["WorkspaceError", "JointLimitError", "planar_ik", "inverse_kinematics", "planar_reference", "reference_motion"]


def planar_ik(target: np.ndarray, l1: float, l2: float, elbow: int = -1) -> np.ndarray:
    """Closed-form inverse kinematics ``q = φ⁻¹(x)`` of a planar 2-link arm (§II).

    ``elbow = -1`` takes ``q2 <= 0`` (the branch of the paper's ``q(0) = (π/3, -2π/3)``), ``+1`` the other.
    The caller checks reachability (:func:`inverse_kinematics`).
    """
    x, y = float(target[0]), float(target[1])
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    q2 = elbow * math.acos(c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return np.array([q1, q2])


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
        if not (abs(l1 - l2) + margin <= r <= l1 + l2 - margin):
            inverse_kinematics_planar_error(l1, l2, margin, target, step)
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


def planar_reference(l1: float, l2: float, elbow: int, margin: float, x: float, y: float, vx: float, vy: float,
                     ax: float, ay: float, step) -> tuple:
    """The joint reference of a planar 2R arm at the origin, in floats (the inner loop's hot path):
    ``q_r = φ⁻¹(x_r)`` (:func:`planar_ik`, the annulus check of :func:`inverse_kinematics`),
    ``q̇_r = J⁻¹ ẋ_r``, ``q̈_r = J⁻¹ (ẍ_r - J̇ q̇_r)``. Returns ``(q1, q2, dq1, dq2, ddq1, ddq2)``."""
    r2 = x * x + y * y
    lo, hi = abs(l1 - l2) + margin, l1 + l2 - margin
    if not (lo * lo <= r2 <= hi * hi):
        inverse_kinematics_planar_error(l1, l2, margin, (x, y), step)
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    q2 = elbow * math.acos(min(1.0, max(-1.0, c2)))
    s2 = math.sin(q2)
    q1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * math.cos(q2))
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    J00, J01, J10, J11 = -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12
    det = J00 * J11 - J01 * J10
    dq1, dq2 = (J11 * vx - J01 * vy) / det, (J00 * vy - J10 * vx) / det  # J⁻¹ ẋ_r (Cramer)
    w1, w12 = dq1, dq1 + dq2
    b0 = ax + l1 * c1 * w1 * w1 + l2 * c12 * w12 * w12  # ẍ_r - J̇ q̇_r
    b1 = ay + l1 * s1 * w1 * w1 + l2 * s12 * w12 * w12
    return q1, q2, dq1, dq2, (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det


def inverse_kinematics_planar_error(l1: float, l2: float, margin: float, target, step) -> None:
    """Raise the WorkspaceError :func:`inverse_kinematics` raises for a point outside the 2R annulus."""
    r = math.hypot(target[0], target[1])
    hi = l1 + l2 - margin
    if r > hi:
        raise WorkspaceError(step, target, f"is out of reach: radius {r:.4f} m > {hi:.4f} m "
                                           f"(l1 + l2 = {l1 + l2:.3f} m less the margin {margin} m)")
    raise WorkspaceError(step, target, f"is too close to the base (the folded singularity): radius {r:.4f} m "
                                       f"< {abs(l1 - l2) + margin:.4f} m (|l1 - l2| plus the margin {margin} m)")


def reference_motion(robot: Robot, kin: Robot, target: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                     q_guess: np.ndarray, elbow: int, margin: float, step) -> tuple:
    """Joint reference ``(q_r, q̇_r, q̈_r)`` of a plane-point reference and its derivatives:
    ``q_r = φ⁻¹(x_r)``, ``q̇_r = J⁻¹ ẋ_r``, ``q̈_r = J⁻¹ (ẍ_r - J̇ q̇_r)`` (``kin``: a robot copy whose
    data this may use). Closed form for the planar 2-link arm, Pinocchio otherwise."""
    if robot.closed_form_ik:
        l1, l2 = robot.lengths
        q1, q2, dq1, dq2, ddq1, ddq2 = planar_reference(l1, l2, elbow, margin, float(target[0]), float(target[1]),
                                                        float(velocity[0]), float(velocity[1]),
                                                        float(acceleration[0]), float(acceleration[1]), step)
        return np.array([q1, q2]), np.array([dq1, dq2]), np.array([ddq1, ddq2])
    qr = inverse_kinematics(kin, target, q_guess, elbow, margin, step)
    J = kin.jacobian(qr)
    dq = _solve2(J, velocity[0], velocity[1])
    drift = kin.drift(qr, dq)
    ddq = _solve2(J, acceleration[0] - drift[0], acceleration[1] - drift[1])
    return qr, dq, ddq


def _solve2(J: np.ndarray, b0: float, b1: float) -> np.ndarray:
    """``J⁻¹ b`` for a 2 x 2 ``J`` (Cramer's rule: a LAPACK call costs more than the arithmetic)."""
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    return np.array([(J[1, 1] * b0 - J[0, 1] * b1) / det, (J[0, 0] * b1 - J[1, 0] * b0) / det])
