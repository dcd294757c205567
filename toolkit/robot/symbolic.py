"""The planar 2-link arm written symbolically in CasADi: the textbook Lagrangian equations.

An independent model to check Pinocchio against (the PyPI ``pin`` wheel has no ``pinocchio.casadi``),
and the source of symbolic Jacobians and linearisations::

    M11 = m1 lc1² + I1 + m2 (l1² + lc2² + 2 l1 lc2 cos q2) + I2
    M12 = m2 (lc2² + l1 lc2 cos q2) + I2,        M22 = m2 lc2² + I2
    h   = -m2 l1 lc2 sin q2,   C = [[h q̇2, h (q̇1 + q̇2)], [-h q̇1, 0]]
    g1  = (m1 lc1 + m2 l1) g0 cos q1 + m2 lc2 g0 cos(q1 + q2),   g2 = m2 lc2 g0 cos(q1 + q2)
    x   = l1 cos q1 + l2 cos(q1 + q2),   y = l1 sin q1 + l2 sin(q1 + q2)

(``g0`` the gravity along minus y of the plane; ``I1, I2`` about the centres of mass.)
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["ArmParameters", "PlanarArmSymbolic", "planar_arm_symbolic"]


@dataclass(frozen=True)
class ArmParameters:
    """Table I with the centre-of-mass distances ``lc1 = lc2 = 0.2 m`` (the URDF's choice)."""

    m1: float = 2.00
    m2: float = 0.85
    l1: float = 0.40
    l2: float = 0.40
    lc1: float = 0.20
    lc2: float = 0.20
    I1: float = 0.02
    I2: float = 0.02
    g0: float = 9.81


@dataclass(frozen=True)
class PlanarArmSymbolic:
    """CasADi functions: ``M(q)``, ``C(q, dq)``, ``g(q)``, ``fk(q)``, ``jacobian(q)``,
    ``forward_dynamics(q, dq, tau, F)`` (``F`` the plane force at the tip) and its linearisation
    ``linearised(q, dq, tau, F) -> (A, B)`` of the state ``(q, dq)`` with input ``tau``."""

    M: ca.Function
    C: ca.Function
    g: ca.Function
    fk: ca.Function
    jacobian: ca.Function
    forward_dynamics: ca.Function
    linearised: ca.Function


def planar_arm_symbolic(p: ArmParameters = ArmParameters()) -> PlanarArmSymbolic:
    q, dq, tau, F = ca.SX.sym("q", 2), ca.SX.sym("dq", 2), ca.SX.sym("tau", 2), ca.SX.sym("F", 2)
    c2, s2 = ca.cos(q[1]), ca.sin(q[1])
    M11 = p.m1 * p.lc1 ** 2 + p.I1 + p.m2 * (p.l1 ** 2 + p.lc2 ** 2 + 2 * p.l1 * p.lc2 * c2) + p.I2
    M12 = p.m2 * (p.lc2 ** 2 + p.l1 * p.lc2 * c2) + p.I2
    M22 = p.m2 * p.lc2 ** 2 + p.I2
    M = ca.vertcat(ca.horzcat(M11, M12), ca.horzcat(M12, M22))
    h = -p.m2 * p.l1 * p.lc2 * s2
    C = ca.vertcat(ca.horzcat(h * dq[1], h * (dq[0] + dq[1])), ca.horzcat(-h * dq[0], 0))
    g = ca.vertcat((p.m1 * p.lc1 + p.m2 * p.l1) * p.g0 * ca.cos(q[0]) + p.m2 * p.lc2 * p.g0 * ca.cos(q[0] + q[1]),
                   p.m2 * p.lc2 * p.g0 * ca.cos(q[0] + q[1]))
    x = ca.vertcat(p.l1 * ca.cos(q[0]) + p.l2 * ca.cos(q[0] + q[1]), p.l1 * ca.sin(q[0]) + p.l2 * ca.sin(q[0] + q[1]))
    J = ca.jacobian(x, q)
    ddq = ca.solve(M, tau + J.T @ F - C @ dq - g)  # M q̈ + C q̇ + g = τ + Jᵀ F
    state = ca.vertcat(q, dq)
    f = ca.vertcat(dq, ddq)
    return PlanarArmSymbolic(
        M=ca.Function("M", [q], [M]), C=ca.Function("C", [q, dq], [C]), g=ca.Function("g", [q], [g]),
        fk=ca.Function("fk", [q], [x]), jacobian=ca.Function("J", [q], [J]),
        forward_dynamics=ca.Function("fd", [q, dq, tau, F], [ddq]),
        linearised=ca.Function("lin", [q, dq, tau, F], [ca.jacobian(f, state), ca.jacobian(f, tau)]),
    )
