"""Exponentially weighted recursive least squares (39)-(41) with the covariance reset (42), compiled,
for one estimator (run b) at a time: the paper's critic and the ``indirect`` baseline both call it.

EWRLS minimises ``E(theta, k) = 1/2 sum_i lambda^(k-i) (d(i) - theta' phi(i))^2`` (39) recursively;
from ``W(0) = rho0 I`` and without resets it equals the batch solution of the regularised problem
``lambda^k/rho0 |theta - theta0|^2 + sum_i lambda^(k-i) (...)^2`` (tests/reference.py has a NumPy
version the tests compare with). The update is split where its users differ: :func:`gain` (41),
then the caller's parameter step (40) (a scalar target for the critic, one target per output for
the identification of ``[Ae Be]``), then :func:`covariance` (41) and :func:`reset` (42).
"""

from __future__ import annotations

from numba import njit

from ..engine.config import INLINE
from ..engine.linalg import is_pd

__all__ = ["gain", "covariance", "reset"]


@njit(**INLINE)
def gain(W, b, phi, lam, Wphi):
    """(41) ``F = W phi (lambda + phi' W phi)^-1``: writes ``Wphi = W[b] phi`` and returns the
    denominator ``lambda + phi' W phi``, so that ``F = Wphi / denominator``."""
    p = phi.shape[0]
    denom = lam
    for i in range(p):
        s = 0.0
        for j in range(p):
            s += W[b, i, j] * phi[j]  # W phi
        Wphi[i] = s
        denom += phi[i] * s  # lambda + phi' W phi
    return denom


@njit(**INLINE)
def covariance(W, b, Wphi, denom, lam, Wcopy):
    """(41) ``W = (I - F phi') W / lambda = (W - Wphi Wphi' / denominator) / lambda``, kept exactly
    symmetric (the upper triangle is computed and mirrored); a copy goes into ``Wcopy`` (p, p)."""
    p = Wphi.shape[0]
    for i in range(p):
        for j in range(i, p):
            w = (W[b, i, j] - Wphi[i] * Wphi[j] / denom) / lam  # (41)
            W[b, i, j] = w
            W[b, j, i] = w
            Wcopy[i, j] = w
            Wcopy[j, i] = w


@njit(**INLINE)
def reset(W, b, Wcopy, rho0, rho1, info_bound, resets, L):
    """(42) ``W = rho0 I if sigma_min(W) <= rho1``, tested exactly (a Cholesky factorisation of
    ``W - rho1 I`` in ``Wcopy``'s workspace ``L``, O(p^3)) only when it can fire: (41) is
    ``W^-1 <- lambda W^-1 + phi phi'``, so by Weyl's inequality ``sigma_max(W^-1) <= info_bound[b]``
    (the caller updates it to ``lambda * bound + |phi|^2``); while ``info_bound[b] < 1/rho1``,
    ``sigma_min(W) > rho1`` for certain and the factorisation is skipped (a step then costs O(p^2),
    as (41) does). Returns True when it reset."""
    if info_bound[b] * rho1 >= 1.0 and not is_pd(Wcopy, rho1, L):  # (42): sigma_min(W) <= rho1
        p = Wcopy.shape[0]
        for i in range(p):
            for j in range(p):
                W[b, i, j] = rho0 if i == j else 0.0  # (42) W = rho0 I
        resets[b] += 1
        info_bound[b] = 1.0 / rho0
        return True
    return False
