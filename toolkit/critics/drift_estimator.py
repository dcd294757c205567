"""The drift critic's estimator: the weighted moments of its samples aged by the binomial rule, policy
evaluation (21) of the drift model ``theta(t) = theta0 + tau(t) theta1`` in closed form, the Q-matrix
(35)/(37) at a point of the window and policy improvement (22)/(52) there
(:mod:`toolkit.critics.drift` has the equations)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..engine.config import INLINE
from ..engine.linalg import solve
from .basis import h_at
from .guard import improve_held

__all__ = ["age_moments", "evaluate", "improve_at"]


@njit(**INLINE)
def age_moments(theta, mom, cmom, gmom, mf, cf, gf, drift, lam, lam_fast, fast_on, p, r):
    """One step of time: the anchor of the drift model moves to the new step (``tau <- tau - delta``,
    binomial rule) and every sum is weighted by its forgetting (39)."""
    delta = 1.0 - lam
    if drift:
        for i in range(p):
            theta[i] += delta * theta[p + i]  # theta0(k) = theta0(k-1) + delta theta1
            for j in range(p):
                m0, m1 = mom[0, i, j], mom[1, i, j]
                mom[2, i, j] = lam * (mom[2, i, j] - 2.0 * delta * m1 + delta * delta * m0)  # sum w (tau - delta)^2 ...
                mom[1, i, j] = lam * (m1 - delta * m0)  # sum w (tau - delta) ...
                mom[0, i, j] = lam * m0  # (39) lambda^(k-i)
            for j in range(r):
                c0, c1 = cmom[0, i, j], cmom[1, i, j]
                cmom[2, i, j] = lam * (cmom[2, i, j] - 2.0 * delta * c1 + delta * delta * c0)
                cmom[1, i, j] = lam * (c1 - delta * c0)
                cmom[0, i, j] = lam * c0
            gmom[1, i] = lam * (gmom[1, i] - delta * gmom[0, i])
            gmom[0, i] = lam * gmom[0, i]
    else:
        for i in range(p):
            for j in range(p):
                mom[0, i, j] *= lam  # (39)
            for j in range(r):
                cmom[0, i, j] *= lam
            gmom[0, i] *= lam
    if fast_on:
        for i in range(p):
            for j in range(p):
                mf[0, i, j] *= lam_fast  # (39) for the fast estimator
            for j in range(r):
                cf[0, i, j] *= lam_fast
            gf[0, i] *= lam_fast


@njit(**INLINE)
def evaluate(mom, cmom, gmom, theta, drift, delta, mu0, mu1, p, r, T, A, rhs, M):
    """Policy evaluation (21) in closed form: the LSTD-Q fixed point with the instruments
    ``[phi; tau phi]``, regularised towards the previous ``theta`` (overwritten on success).

    ``sum w [phi; tau phi] [phi - psi; tau phi - (tau + delta) psi]' theta = sum w [phi; tau phi] g``, ``psi = T(K) chi``:
    ``A00 = M0 - C0 T'``, ``A01 = M1 - (C1 + delta C0) T'``, ``A10 = M1 - C1 T'``, ``A11 = M2 - (C2 + delta C1) T'``.
    """
    for a in range(p):
        for i in range(p):
            s00 = mom[0, a, i]
            for j in range(r):
                s00 -= cmom[0, a, j] * T[i, j]  # (21)/(38) sum w phi (phi - psi)'
            A[a, i] = s00
            if drift:
                s01 = mom[1, a, i]
                s10 = mom[1, a, i]
                s11 = mom[2, a, i]
                for j in range(r):
                    t = T[i, j]
                    s01 -= (cmom[1, a, j] + delta * cmom[0, a, j]) * t  # psi at tau + delta
                    s10 -= cmom[1, a, j] * t
                    s11 -= (cmom[2, a, j] + delta * cmom[1, a, j]) * t
                A[a, p + i] = s01
                A[p + a, i] = s10
                A[p + a, p + i] = s11
        A[a, a] += mu0  # Tikhonov towards the previous estimate (stabilised forgetting)
        rhs[a, 0] = gmom[0, a] + mu0 * theta[a]  # sum w phi g
        if drift:
            A[p + a, p + a] += mu1
            rhs[p + a, 0] = gmom[1, a] + mu1 * theta[p + a]  # sum w tau phi g
    if solve(A, rhs, rhs, M):  # (21)
        for a in range(A.shape[0]):
            theta[a] = rhs[a, 0]


@njit(**INLINE)
def improve_at(b, k, theta, tau, hold_from, l, K, se, guard, ws):
    """Policy improvement (22)/(52) at ``theta0 + tau theta1`` through the guard; returns the relative
    gain step ``|K_new - K| / |K|`` (0 when the guard kept the gain)."""
    gw, Kold = ws.gw, ws.Kold
    m = K.shape[1]
    h_at(theta, tau, ws.rows.shape[0], ws.rows, ws.cols, ws.H)
    old2 = 0.0
    for i in range(m):
        for j in range(l):
            Kold[i, j] = K[b, i, j]
            old2 += Kold[i, j] * Kold[i, j]
    improve_held(b, k, ws.H, l, hold_from, K, se.gain_limit, se.max_gain_step, se.require_h_pd, guard, gw.L, gw.Hff,
                 gw.Hfx, gw.Msolve)  # (22)/(52) K = H_ff^-1 H_f_eta
    step2 = 0.0
    for i in range(m):
        for j in range(l):
            dk = K[b, i, j] - Kold[i, j]
            step2 += dk * dk
    return np.sqrt(step2) / max(np.sqrt(old2), 1e-300)
