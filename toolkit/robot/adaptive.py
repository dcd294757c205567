"""Adaptive computed torque (§IV: "Adaptive control in [32] is adopted to guarantee the inner-loop
control performance"), after Slotine and Li, with Pinocchio's joint-torque regressor.

The inertial parameters ``θ`` (10 per body: ``m, m c, I`` about the body origin, Pinocchio's
``toDynamicParameters``) enter the dynamics linearly, ``RNEA(q, q̇, a) = Y(q, q̇, a) θ``
(``pinocchio.computeJointTorqueRegressor``). With the joint reference ``(q_r, q̇_r, q̈_r)`` of the
inverse kinematics, ``e = q - q_r``:

.. math::

    σ = \\dot e + Λ e,\\qquad a_ref = \\ddot q_r - Λ \\dot e,\\qquad
    τ = Y(q, \\dot q, a_ref)\\,\\hat θ - K_D σ,\\qquad
    \\dot{\\hat θ} = Π\\big(-Γ\\, Y^T σ\\big)

and the closed loop is ``M σ̇ = Y θ̃ - K_D σ`` (``θ̃ = θ̂ - θ``). Slotine and Li's regressor carries
``C(q, q̇) q̇_ref``; Pinocchio's carries ``C(q, q̇) q̇`` (RNEA's), so along ``V = ½ σᵀMσ + ½ θ̃ᵀΓ⁻¹θ̃``

.. math:: \\dot V = -σ^T (K_D - \\tfrac12 \\dot M(q, \\dot q)) σ, \\qquad \\dot M = C + C^T,

negative while ``K_D ≻ Ṁ/2``: the loop records the smallest eigenvalue of ``K_D - Ṁ/2`` it saw
(``lyapunov_margin_min``; 1.21 for planar2 on ``paper`` against ``K_D``'s smallest eigenvalue, 1.22).

Gains. ``Λ`` and ``k_σ`` are the two roots of ``s² + k_d s + k_p`` (``k_p = Λ k_σ``, ``k_d = Λ + k_σ``), so
with the true parameters and ``K_D = k_σ M`` the error obeys computed torque's ``ë + k_d ė + k_p e = 0``;
``K_D = k_σ M̂₀(q_start)`` (the initial estimate's mass matrix at the start, constant).

Metric and projection (Wensing, Kim, Slotine 2017). A body's parameters are physically consistent
when its pseudo-inertia ``J(π) = [[Σ, h], [hᵀ, m]]`` (``Σ = ½ tr(I) 1 - I``, ``h = m c``) is positive
definite: the mass is positive and the inertia obeys the triangle inequalities of some density.
``J_ℓ = D J D`` with ``D = diag(1/ℓ, 1/ℓ, 1/ℓ, 1)`` (ℓ the arm's mean link length) makes the entries
commensurate (kg). The adaptation gain is ``Γ = γ W⁻¹`` with ``W = Lᵀ L`` and ``vec(J_ℓ(π)) = L π``: the
law is the gradient in the Frobenius metric of ``J_ℓ``, and ``Π`` is the Euclidean projection in that
same metric onto ``J_ℓ ⪰ ε 1`` (clip the eigenvalues of ``J_ℓ`` at ``ε`` = 1e-6 kg), so the projection
never increases ``V``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numba import njit

from ..engine.linalg import is_pd
from ..errors import InputError

__all__ = ["pseudo_inertia", "pseudo_inertia_map", "dynamic_parameters", "project_physical", "adapt_step",
           "identifiable_basis", "AdaptiveComputedTorque"]

EPS_PSEUDO = 1e-6
"""The smallest eigenvalue (kg) the projection keeps in the scaled pseudo-inertia."""


def pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    """The (4, 4) pseudo-inertia ``J = [[Σ, h], [hᵀ, m]]`` of one body's 10 dynamic parameters
    ``π = [m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` (``I`` about the body origin),
    ``Σ = ½ tr(I) 1 - I`` the second moment of the mass distribution."""
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = (float(v) for v in pi)
    I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = (hx, hy, hz)
    J[3, 3] = m
    return J


def pseudo_inertia_map(length: float) -> np.ndarray:
    """``L`` (16, 10) with ``vec(D J(π) D) = L π``, ``D = diag(1/ℓ, 1/ℓ, 1/ℓ, 1)`` (``J`` is linear in ``π``)."""
    D = np.diag([1.0 / length] * 3 + [1.0])
    return np.column_stack([(D @ pseudo_inertia(e) @ D).ravel() for e in np.eye(10)])


def dynamic_parameters(model: pin.Model) -> np.ndarray:
    """All bodies' parameters, in the column order of ``computeJointTorqueRegressor`` (joint 1 first)."""
    return np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])


@njit(cache=True)
def _scaled_pseudo_inertia(theta: np.ndarray, b: int, inv_len: float, J: np.ndarray) -> None:
    """``J ← D J(π_b) D`` for body ``b`` of ``theta`` (:func:`pseudo_inertia`, written out)."""
    o = 10 * b
    m, hx, hy, hz = theta[o], theta[o + 1], theta[o + 2], theta[o + 3]
    ixx, ixy, iyy, ixz, iyz, izz = theta[o + 4], theta[o + 5], theta[o + 6], theta[o + 7], theta[o + 8], theta[o + 9]
    half = 0.5 * (ixx + iyy + izz)
    s2, s1 = inv_len * inv_len, inv_len
    J[0, 0], J[1, 1], J[2, 2] = (half - ixx) * s2, (half - iyy) * s2, (half - izz) * s2  # Σ = ½ tr(I) 1 - I
    J[0, 1] = J[1, 0] = -ixy * s2
    J[0, 2] = J[2, 0] = -ixz * s2
    J[1, 2] = J[2, 1] = -iyz * s2
    J[0, 3] = J[3, 0] = hx * s1
    J[1, 3] = J[3, 1] = hy * s1
    J[2, 3] = J[3, 2] = hz * s1
    J[3, 3] = m


@njit(cache=True)
def project_physical(theta: np.ndarray, length: float, eps: float) -> int:
    """Π, in place: for each body whose scaled pseudo-inertia ``J_ℓ`` is not ``⪰ eps``, clip the eigenvalues
    of ``J_ℓ`` at ``eps`` (the Frobenius-nearest such matrix) and map back to ``π`` (``m = J₃₃``,
    ``h = ℓ J[:3, 3]``, ``Σ = ℓ² J[:3, :3]``, ``I = tr(Σ) 1 - Σ``). Returns how many bodies moved."""
    J, work = np.empty((4, 4)), np.zeros((4, 4))
    inv_len = 1.0 / length
    moved = 0
    for b in range(theta.shape[0] // 10):
        _scaled_pseudo_inertia(theta, b, inv_len, J)
        if is_pd(J, eps, work):  # J_ℓ - eps 1 ≻ 0: a Cholesky factorisation into work
            continue
        w, V = np.linalg.eigh(J)
        Jp = (V * np.maximum(w, eps)) @ V.T
        S = Jp[:3, :3] * (length * length)
        tr = S[0, 0] + S[1, 1] + S[2, 2]
        o = 10 * b
        theta[o] = Jp[3, 3]
        theta[o + 1], theta[o + 2], theta[o + 3] = Jp[0, 3] * length, Jp[1, 3] * length, Jp[2, 3] * length
        theta[o + 4], theta[o + 5], theta[o + 6] = tr - S[0, 0], -S[0, 1], tr - S[1, 1]
        theta[o + 7], theta[o + 8], theta[o + 9] = -S[0, 2], -S[1, 2], tr - S[2, 2]
        moved += 1
    return moved


@njit(cache=True)
def adapt_step(theta: np.ndarray, Y: np.ndarray, sigma: np.ndarray, Gamma: np.ndarray, dt: float,
               length: float, eps: float) -> int:
    """One Euler step of the law with its projection, in place: ``θ̂ ← Π(θ̂ - dt Γ Yᵀ σ)``; ``Gamma``
    (nb, 10, 10) the per-body blocks of Γ. Returns how many bodies the projection moved."""
    nv = Y.shape[0]
    g = np.empty(10)
    for b in range(Gamma.shape[0]):
        for j in range(10):
            acc = 0.0
            for i in range(nv):
                acc += Y[i, 10 * b + j] * sigma[i]  # (Yᵀ σ)_j
            g[j] = acc
        for j in range(10):
            acc = 0.0
            for i in range(10):
                acc += Gamma[b, j, i] * g[i]
            theta[10 * b + j] -= dt * acc  # θ̂' = -Γ Yᵀ σ
    return project_physical(theta, length, eps)  # Π


def identifiable_basis(model: pin.Model, rng: np.random.Generator, samples: int = 60, speed: float = 2.0) -> np.ndarray:
    """An orthonormal basis (P, r) of the regressor's row space: the parameter combinations that change
    a torque (the rest cannot be learned from any motion). From ``samples`` random states of ``rng``."""
    data = model.createData()
    rows = []
    lo = np.array(model.lowerPositionLimit, dtype=float)
    hi = np.array(model.upperPositionLimit, dtype=float)
    free = ~(lo < hi)  # a joint without limits reads [0, 0]
    lo, hi = np.where(free, -math.pi, np.maximum(lo, -math.pi)), np.where(free, math.pi, np.minimum(hi, math.pi))
    for _ in range(samples):
        q = rng.uniform(lo, hi)
        v, a = speed * rng.standard_normal(model.nv), speed * rng.standard_normal(model.nv)
        rows.append(np.array(pin.computeJointTorqueRegressor(model, data, q, v, a)))
    Y = np.vstack(rows)
    _, sv, Vt = np.linalg.svd(Y, full_matrices=False)
    r = int(np.sum(sv > sv[0] * 1e-10))
    return Vt[:r].T


class AdaptiveComputedTorque:
    """The adaptive inner loop of one run (state: ``θ̂``); ``torque`` once per inner step, after which
    ``θ̂`` has taken one Euler step of the adaptation law and the projection.

    ``robot``: the true arm (for the reported errors and the Lyapunov margin only, never in the law);
    ``initial``: the model whose parameters are the initial estimate (``Robot.scaled(mass_scale)``).
    """

    def __init__(self, robot, initial, kp: float, kd: float, gamma: float, q_start=None):
        if not gamma > 0:
            raise InputError(f"adaptation_gain: expected a positive number, got {gamma!r}")
        disc = kd * kd / 4.0 - kp
        if kp <= 0 or disc < -1e-12 * max(1.0, kd * kd):
            raise InputError(f"kp, kd: the adaptive loop needs real roots of s² + kd s + kp (kd² >= 4 kp > 0), "
                             f"got kp = {kp:g}, kd = {kd:g}")
        root = math.sqrt(max(disc, 0.0))
        self.lam, self.k_sigma = kd / 2.0 - root, kd / 2.0 + root  # kp = Λ kσ, kd = Λ + kσ
        self.model, self.data = initial.model, initial.model.createData()
        self.true_model, self.true_data = robot.model, robot.model.createData()
        self.theta_true = dynamic_parameters(robot.model)
        self.theta = dynamic_parameters(initial.model).copy()
        self.length = _mean_link_length(robot.model)
        L = pseudo_inertia_map(self.length)
        nb = self.theta.size // 10
        self.Gamma = np.repeat((gamma * np.linalg.inv(L.T @ L))[None], nb, axis=0)  # Γ = γ W⁻¹ per body
        self.gamma = gamma
        q0 = np.zeros(robot.nv) if q_start is None else np.asarray(q_start, dtype=float)
        self.K_D = self.k_sigma * _mass_matrix(self.model, self.data, q0)
        self.K_D_min = float(np.linalg.eigvalsh(self.K_D)[0])
        self.margin_min = math.inf
        self.projections = 0
        self.basis = identifiable_basis(robot.model, np.random.default_rng(0))
        self.theta_initial = self.theta.copy()

    def set_start(self, q0: np.ndarray) -> None:
        """``K_D = k_σ M̂₀(q_start)`` at the run's actual start configuration."""
        self.K_D = self.k_sigma * _mass_matrix(self.model, self.data, np.asarray(q0, dtype=float))
        self.K_D_min = float(np.linalg.eigvalsh(self.K_D)[0])

    def torque(self, q: np.ndarray, v: np.ndarray, qr, dqr, ddqr, dt: float) -> np.ndarray:
        """``τ = Y(q, q̇, a_ref) θ̂ - K_D σ`` (the measured force is compensated by the caller), then
        ``θ̂ ← Π(θ̂ - dt Γ Yᵀ σ)``."""
        lam = self.lam
        e = q - qr
        ed = v - dqr
        sigma = ed + lam * e                      # σ = ė + Λ e
        a_ref = np.asarray(ddqr) - lam * ed       # a_ref = q̈_r - Λ ė
        Y = pin.computeJointTorqueRegressor(self.model, self.data, q, v, a_ref)
        tau = Y @ self.theta - self.K_D @ sigma   # τ = Y θ̂ - K_D σ
        self.projections += adapt_step(self.theta, Y, sigma, self.Gamma, dt, self.length, EPS_PSEUDO)  # θ̂ ← Π(θ̂ - dt Γ Yᵀ σ)
        return tau

    def outer_check(self, q: np.ndarray, v: np.ndarray) -> None:
        """Once per outer step: the smallest eigenvalue of ``K_D - Ṁ/2`` on the true arm, ``Ṁ = C + Cᵀ``."""
        C = pin.computeCoriolisMatrix(self.true_model, self.true_data, q, v)
        self.margin_min = min(self.margin_min, float(np.linalg.eigvalsh(self.K_D - 0.5 * (C + C.T))[0]))

    def errors(self, theta: np.ndarray) -> tuple[float, float]:
        """``|θ̂ - θ| / |θ|`` over all parameters, and over their identifiable part."""
        d = theta - self.theta_true
        P = self.basis
        return (float(np.linalg.norm(d) / np.linalg.norm(self.theta_true)),
                float(np.linalg.norm(P.T @ d) / np.linalg.norm(P.T @ self.theta_true)))

    def report(self) -> dict:
        e0, b0 = self.errors(self.theta_initial)
        e1, b1 = self.errors(self.theta)
        return {"param_error_initial": e0, "param_error_final": e1, "base_param_error_initial": b0,
                "base_param_error_final": b1, "lyapunov_margin_min": self.margin_min}


def _mass_matrix(model: pin.Model, data, q: np.ndarray) -> np.ndarray:
    M = pin.crba(model, data, q).copy()
    return np.triu(M) + np.triu(M, 1).T


def _mean_link_length(model: pin.Model) -> float:
    """ℓ of the metric: the mean distance between successive joints (and to the last body's centre of mass)."""
    lengths = [float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(2, model.njoints)]
    lengths.append(float(np.linalg.norm(model.inertias[model.njoints - 1].lever)))
    lengths = [x for x in lengths if x > 1e-6]
    return float(np.mean(lengths)) if lengths else 1.0
