"""Desoer's slow-variation condition: when the frozen-time check is enough.

Desoer (1970) showed that a schedule whose frozen matrices are all Schur stable, with a common bound on
their eigenvalues and norms, is uniformly exponentially stable when it varies slowly enough,
``|A(k+1) - A(k)| <= eps``. The proof uses the frozen Lyapunov matrices

.. math::

    P_k = A(k)^T P_k A(k) + I

as a time-varying Lyapunov function: ``V(k+1) - V(k) = z'(A_k' P_{k+1} A_k - P_k) z
<= -(1 - \\delta_k) |z|^2`` with ``\\delta_k = |A(k)|^2 |P_{k+1} - P_k|``. Here that step is
evaluated on the run, not bounded in the abstract: when every frozen loop is stable and
``delta = max_k delta_k < 1`` the schedule is uniformly exponentially stable with
``|Phi(k, j)| <= sqrt(p2/p1) (1 - (1 - delta)/p2)^((k-j)/2)`` (``p1 I <= P_k <= p2 I``), and the frozen
check suffices. When it fails, the frozen check says nothing about the time-varying loop.

Reference: C. A. Desoer, "Slowly varying discrete system x_{i+1} = A_i x_i", Electronics Letters 6(11), 1970.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..jit import JIT
from .products import product_into
from .transition import check_schedule, norm2_squared, spectral_radii, sym_eig_extremes

__all__ = ["SlowVariation", "slow_variation", "frozen_lyapunov"]


@njit(**JIT)
def frozen_lyapunov(A, stable, P):
    """``P_k = A(k)' P_k A(k) + I`` for every step where ``stable[k]`` (the Stein equation by doubling:
    ``P <- P + A' P A``, ``A <- A^2``, until ``A^(2^i)`` is below 1e-9 in norm or 64 doublings: the
    remainder is below 1e-18 relative); NaN elsewhere."""
    N, n = A.shape[0], A.shape[1]
    Ak = np.empty((n, n))
    T = np.empty((n, n))
    nxt = np.empty((n, n))
    for k in range(N):
        if not stable[k]:
            P[k, :, :] = np.nan
            continue
        Ak[:, :] = A[k]
        Pk = P[k]
        for i in range(n):
            for j in range(n):
                Pk[i, j] = 1.0 if i == j else 0.0
        for it in range(64):
            product_into(Pk, Ak, T)  # T = P Ak
            product_into(Ak.T, T, nxt)  # P <- P + Ak' P Ak, symmetrised
            for i in range(n):
                for j in range(n):
                    Pk[i, j] += 0.5 * (nxt[i, j] + nxt[j, i])
            ss = product_into(Ak, Ak, T)  # Ak <- Ak Ak
            Ak[:, :] = T
            if ss < 1e-18:
                break


@njit(**JIT)
def _deltas(A, P, delta, variation, p_min, p_max):
    """``delta_k = |A(k)|^2 |P_{k+1} - P_k|``, ``|A(k+1) - A(k)|`` (k < N-1) and each P_k's eigenvalue range."""
    N, n = A.shape[0], A.shape[1]
    gram = np.empty((n, n))
    work = np.empty((n, n))
    D = np.empty((n, n))
    for k in range(N):
        p_min[k], p_max[k] = sym_eig_extremes(P[k], work)
        if k == N - 1:
            break
        for i in range(n):
            for j in range(n):
                D[i, j] = P[k + 1, i, j] - P[k, i, j]
        lo, hi = sym_eig_extremes(D, work)
        delta[k] = norm2_squared(A[k], gram, work) * max(abs(lo), abs(hi))
        for i in range(n):
            for j in range(n):
                D[i, j] = A[k + 1, i, j] - A[k, i, j]
        variation[k] = np.sqrt(norm2_squared(D, gram, work))


@dataclass(frozen=True)
class SlowVariation:
    """Desoer's condition on the run. ``frozen_stable``: every frozen loop Schur stable;
    ``variation``: ``max_k |A(k+1) - A(k)|``; ``delta``: ``max_k |A(k)|^2 |P_{k+1} - P_k|`` (inf when a
    frozen loop is unstable); ``holds``: frozen stable and ``delta < 1`` (then the frozen check
    suffices); ``constant`` and ``rate`` the bound it proves (inf when it does not hold)."""

    frozen_stable: bool
    variation: float
    delta: float
    p1: float
    p2: float

    @property
    def holds(self) -> bool:
        return bool(self.frozen_stable and self.delta < 1.0)

    @property
    def constant(self) -> float:
        return float(np.sqrt(self.p2 / self.p1)) if self.holds else float("inf")

    @property
    def rate(self) -> float:
        return float(np.sqrt(1.0 - (1.0 - self.delta) / self.p2)) if self.holds else float("inf")


def slow_variation(A, radius=None) -> SlowVariation:
    """:class:`SlowVariation` of the schedule ``A`` (N, n, n); ``radius``: its frozen spectral radii
    when already computed (N,)."""
    A = check_schedule(A)
    N, n = A.shape[:2]
    if radius is None:
        radius = np.empty(N)
        spectral_radii(A, radius)
    rho = np.asarray(radius, dtype=float)
    stable = np.ascontiguousarray(rho < 1.0)
    P = np.empty((N, n, n))
    frozen_lyapunov(A, stable, P)  # NaN where a frozen loop is unstable
    delta, variation = np.zeros(max(N - 1, 1)), np.zeros(max(N - 1, 1))
    p_min, p_max = np.empty(N), np.empty(N)
    _deltas(A, P, delta, variation, p_min, p_max)
    if not np.all(stable):
        return SlowVariation(frozen_stable=False, variation=float(np.max(variation)), delta=float("inf"),
                             p1=float("nan"), p2=float("inf"))
    return SlowVariation(frozen_stable=True, variation=float(np.max(variation)), delta=float(np.max(delta)),
                         p1=float(np.min(p_min)), p2=float(np.max(p_max)))
