"""Inverse kinematics ``q_r = φ⁻¹(x_r)`` of §II with a workspace check: closed form for the planar
2-link arm (documented elbow branch), damped least squares for any other robot."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .model import Robot, planar_ik

__all__ = ["WorkspaceError", "inverse_kinematics"]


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
    target = np.asarray(target, dtype=float)
    if robot.closed_form_ik:
        l1, l2 = robot.lengths
        r = float(np.hypot(target[0], target[1]))
        lo, hi = abs(l1 - l2) + margin, l1 + l2 - margin
        if r > hi:
            raise WorkspaceError(step, target, f"is out of reach: radius {r:.4f} m > {hi:.4f} m "
                                               f"(l1 + l2 = {l1 + l2:.3f} m less the margin {margin} m)")
        if r < lo:
            raise WorkspaceError(step, target, f"is too close to the base (the folded singularity): radius {r:.4f} m "
                                               f"< {lo:.4f} m (|l1 - l2| plus the margin {margin} m)")
        return planar_ik(target, l1, l2, elbow)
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
