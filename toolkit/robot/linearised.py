"""The robot's closed loop linearised at the inner step, and its stability certificate over a whole profile.

With the exact model (``mass_scale = 1``, computed torque for the planar arms, task-space inverse
dynamics for the Panda) the inner loop cancels the arm's dynamics, and the contact direction's
Cartesian error obeys ``ë + k_d ė + k_p e = 0`` whichever the arm: the linearisation of arm + inner loop
+ admittance + contact at the inner step ``dt`` is :func:`toolkit.robot.contact.loop_matrix` (state
``z = (s, ṡ, x_r, v_r)``, the spring-damper of outer step k), driven by the force reference
``f_ref,i = f*(k-1) + h_i (f*(k) - f*(k-1))`` (:func:`toolkit.robot.contact.force_ramp`). The outer loop
closes it: at the start of step k the impedance law (50) sets ``f*(k) = -K1(k) s - K2(k) p(k) + e(k)``
(p and e are inputs: bounded, see :mod:`toolkit.truth.certificate`). On the state
``xi = (z, f*(k-1), f*(k))`` the inner step i of outer step k is

.. math::

    \\xi_{i+1} = M_i(k) \\xi_i, \\quad M_i = \\begin{bmatrix} A(k) & (1-h_i) b & h_i b \\\\ 0 & 1 & 0 \\\\ 0 & 0 & 1
    \\end{bmatrix}, \\qquad \\xi_0 \\leftarrow J_k \\xi:\\ f^*(k-1) \\leftarrow f^*(k-1)^+ = f^*,\\ f^* \\leftarrow -K_1(k) s

and the outer step is the exact lifted map ``L(k) = M_{n-1}(k) ... M_0(k) J_k``. The inner-rate loop is
uniformly exponentially stable exactly when the lifted one is (the steps inside one outer step are
finitely many and bounded): ``|Phi_inner(t, t0)| <= head * tail * |Phi_L|``, with ``head`` and ``tail``
the largest partial products inside a step (Frobenius norms, an upper bound of the spectral ones).

Not covered: the acceleration saturation (``accel_limit``: the certificate holds while it is not
active), a wrong model (``mass_scale != 1``) and the adaptive inner loop (both leave the arm's
configuration in the loop): they raise an :class:`toolkit.errors.InputError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..errors import InputError
from ..truth.certificate import Certificate, certify_schedule
from ..truth.products import product_into
from ..validation import _real_array, check_finite
from .contact import force_ramp, loop_input, loop_matrices, spring_damper

__all__ = ["RobotLoopCertificate", "lifted_loop", "certify_robot_loop"]


@njit(**JIT)
def _lift(A_in, b, h, K1, L, head, tail):
    """``L(k) = M_{n-1} ... M_0 J_k`` for every outer step, and the Frobenius norms of the largest head
    ``M_{i-1} ... M_0 J_k`` and tail ``M_{n-1} ... M_i`` products inside each step."""
    N = A_in.shape[0]
    n_inner = h.shape[0]
    M = np.zeros((6, 6))
    cur = np.empty((6, 6))
    nxt = np.empty((6, 6))
    for k in range(N):
        for a in range(6):  # cur = J_k
            for c in range(6):
                cur[a, c] = 0.0
        for a in range(4):
            cur[a, a] = 1.0
        cur[4, 5] = 1.0          # f*(k-1) <- the previous step's f*
        cur[5, 0] = -K1[k]       # f*(k) = -K1 s (+ the inputs -K2 p + e)
        head[k] = 0.0
        tail[k] = 0.0
        for i in range(n_inner):
            for a in range(4):
                for c in range(4):
                    M[a, c] = A_in[k, a, c]
                M[a, 4] = (1.0 - h[i]) * b[a]
                M[a, 5] = h[i] * b[a]
            M[4, 4] = 1.0
            M[5, 5] = 1.0
            ss = product_into(M, cur, nxt)
            cur[:, :] = nxt
            head[k] = max(head[k], np.sqrt(ss))
        L[k] = cur
        # tails M_{n-1} ... M_i, i = n-1 .. 0 (without J_k)
        for a in range(6):
            for c in range(6):
                cur[a, c] = 1.0 if a == c else 0.0
        for i in range(n_inner - 1, -1, -1):
            for a in range(4):
                for c in range(4):
                    M[a, c] = A_in[k, a, c]
                M[a, 4] = (1.0 - h[i]) * b[a]
                M[a, 5] = h[i] * b[a]
            ss = product_into(cur, M, nxt)
            cur[:, :] = nxt
            tail[k] = max(tail[k], np.sqrt(ss))


def lifted_loop(scenario, options, K1, n_inner: int):
    """The lifted outer-step maps ``L(k)`` (N, 6, 6), the inner matrices ``A(k)`` (N, 4, 4), and the
    head and tail growth per step, for the gains ``K1`` (N,) on the scenario's environment."""
    T = scenario.spec.sample_time
    dt = T / n_inner
    contact = spring_damper(scenario.env, T)
    A_in = loop_matrices(contact.damping, contact.stiffness, options.admittance_mass, options.kp, options.kd, dt)
    b = loop_input(options.admittance_mass, dt)
    h = np.ascontiguousarray(force_ramp(n_inner, dt, options.force_ramp_s), dtype=float)
    N = A_in.shape[0]
    L, head, tail = np.empty((N, 6, 6)), np.empty(N), np.empty(N)
    _lift(A_in, b, h, np.ascontiguousarray(K1, dtype=float), L, head, tail)
    return L, A_in, head, tail


@dataclass(frozen=True)
class RobotLoopCertificate:
    """The certificate of the lifted robot loop (``outer``, per outer step) and what it says at the inner
    step: ``|Phi_inner(t, t0)| <= constant_inner rate_inner^(t - t0)`` with ``rate_inner = rate^(1/n_inner)``
    and ``constant_inner = constant * head * tail``. ``inner_frozen_max_radius``: the largest spectral
    radius of the frozen inner matrices ``A(k)`` (today's frozen check of the admittance,
    :func:`toolkit.robot.contact.admittance_stability`)."""

    outer: Certificate
    n_inner: int
    head: float
    tail: float
    inner_frozen_max_radius: float

    @property
    def certified(self) -> bool:
        return self.outer.certified

    @property
    def rate_inner(self) -> float:
        return float(self.outer.rate ** (1.0 / self.n_inner))

    @property
    def constant_inner(self) -> float:
        return float(self.outer.constant * self.head * self.tail)

    def as_dict(self) -> dict:
        return {**self.outer.as_dict(), "n_inner": self.n_inner, "rate_inner": self.rate_inner,
                "constant_inner": self.constant_inner, "head_growth": self.head, "tail_growth": self.tail,
                "inner_frozen_max_spectral_radius": self.inner_frozen_max_radius}


def certify_robot_loop(scenario, robot, K1, options=None, max_window: int | None = None) -> RobotLoopCertificate:
    """Certify the robot's loop (arm + inner loop + admittance + contact) over the scenario's profile
    under the gains ``K1`` (N,) or (N, 1, 1) (or (N, 1, 1 + r): ``[K1 K2]`` as the critics apply it).

    ``options``: :class:`toolkit.robot.RobotOptions` (default: the defaults), completed for ``robot``.
    """
    from .loop import RobotOptions  # lazy: the robot loop imports Pinocchio (1 s)

    options = (RobotOptions() if options is None else options).for_robot(robot)
    options, n_inner = options.validated(scenario.spec.sample_time, robot)
    if options.mass_scale != 1.0 or options.inner_loop != "computed-torque":
        raise InputError("robot loop certificate: expected the exact model (mass_scale = 1) and inner_loop "
                         f"'computed-torque', got mass_scale = {options.mass_scale}, inner_loop = "
                         f"{options.inner_loop!r} (a wrong or adapting model leaves the arm's configuration in "
                         "the loop, which this linearisation does not hold)")
    K = _real_array("K1", K1, "an array of shape (N,), (N, 1, 1) or (N, 1, 1 + r)")
    N = scenario.steps
    if K.ndim == 3 and K.shape[:2] == (N, 1) and K.shape[2] >= 1:
        K = K[:, 0, 0]
    if K.shape != (N,):
        raise InputError(f"K1: expected one gain per step of the scenario, shape ({N},) or ({N}, 1, 1 + r), "
                         f"got {np.shape(K1)}")
    check_finite("K1", K)
    L, A_in, head, tail = lifted_loop(scenario, options, K, n_inner)
    radius = float(np.max(np.abs(np.linalg.eigvals(A_in))))
    U = scenario.ref.U
    return RobotLoopCertificate(outer=certify_schedule(L, max_window=max_window,
                                                       reference_radius=float(np.max(np.abs(np.linalg.eigvals(U))))),
                                n_inner=n_inner, head=float(head.max()), tail=float(tail.max()),
                                inner_frozen_max_radius=radius)
