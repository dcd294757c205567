"""The plant the critic really sees: the environment (1) with the admittance and the inner loop in
between, composed over one outer step, and its optimal gains.

The inner-rate loop (``contact.loop_matrix``, state ``z = (s, ṡ, x_r, v_r)``) driven by the force
reference ``f_ref,i = f*(k-1) + h_i (f*(k) - f*(k-1))`` (``contact.force_ramp``) is linear, so one outer
step is the exact linear map

.. math::

    z(k+1) = Φ z(k) + G_p f^*(k-1) + G_* f^*(k),\\qquad
    \\bar f(k) = C_z z(k) + d_p f^*(k-1) + d_* f^*(k),

``f̄`` the mean of the force sensor's samples over the step, the force the critic learns from. At the
start of a step the fast states are slaved to ``(s, f*(k-1))``: the force has reached the previous
target (the admittance's lag ``m_v/c`` is 1-2 ms of the 100 ms step on ``paper``) and the inner loop
tracks (``x_r = s``), so ``z = W (s, f*(k-1))`` with ``W = [[1, 0], [-k/c, -1/c], [1, 0], [-k/c, -1/c]]``
(``ṡ = -(f + k s)/c``). On these coordinates the plant in the loop is

.. math:: s(k+1) = a\\, s(k) + b_* f^*(k) + b_p f^*(k-1),\\qquad \\bar f(k) = c_s s(k) + d_* f^*(k) + d_p f^*(k-1)

(:class:`OuterPlant`; ``residual`` is how far ``z(k+1)`` is from ``W (s(k+1), f*(k))``). The ideal inner
loop of the paper is ``a = Ae``, ``b_* = Be``, ``b_p = c_s = d_p = 0``, ``d_* = 1``.

Its optimal gain (:func:`loop_lqr`) is the LQR of the state ``(s, f*(k-1), p)`` with input ``f*``
and the cost (49) written in what the critic measures, ``(s - G p)ᵀ S1 (s - G p) + f̄ᵀ R1 f̄``: a
cross term between state and input, solved by the DARE with cross weight. It has three gains
``f* = -K_s s - K_f f*(k-1) - K_p p``: the critic can learn ``K_s`` and ``K_p`` (its ``K1``, ``K2``), not
``K_f``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from ..model.environment import Environment
from .contact import force_ramp, loop_input, loop_matrices, loop_matrix

__all__ = ["OuterPlant", "outer_plant", "outer_plant_profile", "seen_environment", "LoopLQR", "loop_lqr",
           "loop_lqr_profile"]


@dataclass(frozen=True)
class OuterPlant:
    """One outer step of the loop on the coordinates ``(s, f*(k-1))``, input ``f*(k)``:
    ``s+ = a s + b_star f* + b_prev f*(k-1)``, ``f̄ = c_s s + d_star f* + d_prev f*(k-1)``; ``full_*``
    the exact map of the inner state ``z`` (:func:`outer_plant` docstring); ``residual`` the largest
    gap between the exact ``z(k+1)`` and its slaved value ``W (s(k+1), f*(k))`` per unit ``s``, ``f*``."""

    a: float
    b_star: float
    b_prev: float
    c_s: float
    d_star: float
    d_prev: float
    full_Phi: np.ndarray
    full_G_prev: np.ndarray
    full_G_star: np.ndarray
    residual: float

    @property
    def a_seen(self) -> float:
        """``s+ = a_seen s + b_seen f̄ + memory f*(k-1)``: the plant in the critic's coordinates (``f*``
        eliminated through ``f̄``): ``a_seen = a - b_* c_s / d_*``."""
        return self.a - self.b_star * self.c_s / self.d_star

    @property
    def b_seen(self) -> float:
        """``b_* / d_*``."""
        return self.b_star / self.d_star

    @property
    def memory(self) -> float:
        """What the critic's first-order model cannot hold: ``b_p - b_* d_p / d_*``."""
        return self.b_prev - self.b_star * self.d_prev / self.d_star


def _slaving(damping: float, stiffness: float) -> np.ndarray:
    """``W`` (4, 2): the inner state at the start of a step from ``(s, f*(k-1))``."""
    c, k = damping, stiffness
    return np.array([[1.0, 0.0], [-k / c, -1.0 / c], [1.0, 0.0], [-k / c, -1.0 / c]])


def outer_plant(damping: float, stiffness: float, admittance_mass: float, kp: float, kd: float, dt: float,
                n_inner: int, ramp_s: float = 0.0) -> OuterPlant:
    """The loop at one frozen environment ``(c, k)`` composed over ``n_inner`` inner steps of ``dt``."""
    A = loop_matrix(damping, stiffness, admittance_mass, kp, kd, dt)
    b = loop_input(admittance_mass, dt)
    h = force_ramp(n_inner, dt, ramp_s)
    sensor = np.array([-stiffness, -damping, 0.0, 0.0])  # f = -k s - c ṡ, sampled after each inner step
    Phi, Gp, Gs = np.eye(4), np.zeros(4), np.zeros(4)
    Cz, dp, ds = np.zeros(4), 0.0, 0.0
    for i in range(n_inner):
        # z_{i+1} = A z_i + b f_ref,i,  f_ref,i = (1 - h_i) f*(k-1) + h_i f*(k)
        Phi, Gp, Gs = A @ Phi, A @ Gp + b * (1.0 - h[i]), A @ Gs + b * h[i]
        Cz, dp, ds = Cz + sensor @ Phi, dp + sensor @ Gp, ds + sensor @ Gs
    Cz, dp, ds = Cz / n_inner, dp / n_inner, ds / n_inner  # f̄: the mean of the samples
    W = _slaving(damping, stiffness)
    # on the slaved coordinates: z(k) = W (s, f*(k-1))
    s_row = Phi[0] @ W
    a, b_prev_from_z = s_row[0], s_row[1]
    c_row = Cz @ W
    # the exact next inner state against its slaved value, per unit of (s, f*(k-1), f*(k))
    nxt = np.column_stack([Phi @ W[:, 0], Phi @ W[:, 1] + Gp, Gs])  # z(k+1) from (s, f*(k-1), f*(k))
    s_next = nxt[0]
    slaved = W @ np.vstack([s_next, [0.0, 0.0, 1.0]])
    residual = float(np.max(np.abs(nxt - slaved)))
    return OuterPlant(a=float(a), b_star=float(Gs[0]), b_prev=float(b_prev_from_z + Gp[0]), c_s=float(c_row[0]),
                      d_star=float(ds), d_prev=float(c_row[1] + dp), full_Phi=Phi, full_G_prev=Gp, full_G_star=Gs,
                      residual=residual)


def outer_plant_profile(contact, admittance_mass: float, kp: float, kd: float, dt: float, n_inner: int,
                        ramp_s: float = 0.0, steps=None) -> list[OuterPlant]:
    """:func:`outer_plant` at each outer step of a ``contact.SpringDamper`` profile (or at ``steps``), all
    steps composed at once (batched 4 x 4 products; the tests check it against :func:`outer_plant`)."""
    idx = np.arange(len(contact.damping)) if steps is None else np.asarray(list(steps), dtype=int)
    c, k = np.asarray(contact.damping, dtype=float)[idx], np.asarray(contact.stiffness, dtype=float)[idx]
    N = idx.size
    A = loop_matrices(c, k, admittance_mass, kp, kd, dt)
    b = loop_input(admittance_mass, dt)
    h = force_ramp(n_inner, dt, ramp_s)
    sensor = np.zeros((N, 4))
    sensor[:, 0], sensor[:, 1] = -k, -c
    Phi = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
    Gp, Gs = np.zeros((N, 4)), np.zeros((N, 4))
    Cz, dp, ds = np.zeros((N, 4)), np.zeros(N), np.zeros(N)
    for i in range(n_inner):
        Phi = A @ Phi
        Gp = np.einsum("nij,nj->ni", A, Gp) + b * (1.0 - h[i])
        Gs = np.einsum("nij,nj->ni", A, Gs) + b * h[i]
        Cz += np.einsum("ni,nij->nj", sensor, Phi)
        dp += np.einsum("ni,ni->n", sensor, Gp)
        ds += np.einsum("ni,ni->n", sensor, Gs)
    Cz, dp, ds = Cz / n_inner, dp / n_inner, ds / n_inner
    out = []
    for n in range(N):
        W = _slaving(c[n], k[n])
        s_row, c_row = Phi[n, 0] @ W, Cz[n] @ W
        nxt = np.column_stack([Phi[n] @ W[:, 0], Phi[n] @ W[:, 1] + Gp[n], Gs[n]])
        slaved = W @ np.vstack([nxt[0], [0.0, 0.0, 1.0]])
        out.append(OuterPlant(a=float(s_row[0]), b_star=float(Gs[n, 0]), b_prev=float(s_row[1] + Gp[n, 0]),
                              c_s=float(c_row[0]), d_star=float(ds[n]), d_prev=float(c_row[1] + dp[n]),
                              full_Phi=Phi[n], full_G_prev=Gp[n], full_G_star=Gs[n],
                              residual=float(np.max(np.abs(nxt - slaved)))))
    return out


def seen_environment(plants: list[OuterPlant], name: str = "plant in the loop") -> Environment:
    """The environment ``(a_seen(k), b_seen(k))`` per step: (1) as the critic sees it through the loop."""
    return Environment(Ae=np.array([p.a_seen for p in plants]), Be=np.array([p.b_seen for p in plants]), name=name)


@dataclass(frozen=True)
class LoopLQR:
    """``f* = -K_s s - K_f f*(k-1) - K_p p``: the optimal gains of the plant in the loop; ``P`` the DARE's
    solution on the state ``(s, f*(k-1), p)``."""

    K_s: float
    K_f: float
    K_p: np.ndarray
    P: np.ndarray


def loop_lqr(plant: OuterPlant, U: np.ndarray, G: np.ndarray, S1: float, R1: float) -> LoopLQR:
    """The LQR of the plant in the loop with the cost (49) in the measured ``s`` and ``f̄``.

    State ``ξ = (s, f*(k-1), p)``, input ``u = f*(k)``::

        ξ+ = A ξ + B u,  A = [[a, b_p, 0], [0, 0, 0], [0, 0, U]],  B = [b_*, 1, 0]
        g  = (s - G p)ᵀ S1 (s - G p) + f̄ᵀ R1 f̄,  f̄ = C ξ + d_* u,  C = [c_s, d_p, 0]

    i.e. ``Q = S̄ + Cᵀ R1 C``, cross weight ``N = Cᵀ R1 d_*``, ``R = d_*ᵀ R1 d_*``; the DARE with cross
    term (SciPy's ``solve_discrete_are(..., s=N)``), ``K = (R + BᵀPB)⁻¹ (BᵀPA + Nᵀ)``.
    """
    U, G = np.atleast_2d(np.asarray(U, dtype=float)), np.atleast_2d(np.asarray(G, dtype=float))
    q = U.shape[0]
    n = 2 + q
    A = np.zeros((n, n))
    A[0, 0], A[0, 1] = plant.a, plant.b_prev
    A[2:, 2:] = U
    B = np.zeros((n, 1))
    B[0, 0], B[1, 0] = plant.b_star, 1.0
    E = np.zeros((1, n))  # s - G p
    E[0, 0], E[0, 2:] = 1.0, -G[0]
    C = np.zeros((1, n))
    C[0, 0], C[0, 1] = plant.c_s, plant.d_prev
    d = np.array([[plant.d_star]])
    S1, R1 = float(np.asarray(S1, dtype=float).reshape(-1)[0]), float(np.asarray(R1, dtype=float).reshape(-1)[0])  # scalar loop
    Q = S1 * E.T @ E + R1 * C.T @ C
    N = R1 * C.T @ d
    R = R1 * d.T @ d
    P = solve_discrete_are(A, B, Q, R, s=N)
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + N.T)
    return LoopLQR(K_s=float(K[0, 0]), K_f=float(K[0, 1]), K_p=K[0, 2:].copy(), P=P)


def loop_lqr_profile(plants: list[OuterPlant], U, G, S1, R1) -> np.ndarray:
    """``(K_s, K_f, K_p...)`` of :func:`loop_lqr` per step: an array (N, 2 + q)."""
    rows = []
    for pl in plants:
        r = loop_lqr(pl, U, G, S1, R1)
        rows.append(np.concatenate([[r.K_s, r.K_f], r.K_p]))
    return np.array(rows)
