"""The closed loop of Algorithm 2, written once for one run: the impedance law (50) with the
exploration (43), the environment (1), the augmented state (45)/(48), the utility (51), and the
tracking cost (44). The compiled loop of Algorithm 2 (:func:`toolkit.engine.fused.run_one`) calls these.

These functions index their arrays (``x[r, i]``, ``K[b, i, j]``) instead of taking views (``x[r]``):
a view is a new reference, and its reference counting costs more than the arithmetic at these sizes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import INLINE, JIT

__all__ = ["loop_one", "cost_one", "tracking_cost"]


@njit(**INLINE)
def loop_one(x, xr, P, UP, pk, K, kk, E, er, Ae, Be, ak, S, R, eta, f, eta_next, r):
    """One step of (50) and (1) for one run; returns the utility (51).

    The run's state is row ``xr`` of ``x``, ``p(k)`` and ``U p(k)`` rows ``pk`` of ``P`` and ``UP``, its
    gain ``K[kk]``, its noise row ``er`` of ``E``, the environment ``Ae[ak]``, ``Be[ak]``; it writes row
    ``r`` of ``eta``, ``f``, ``eta_next``.
    """
    n = x.shape[1]
    q = P.shape[1]
    m = E.shape[1]
    l = n + q
    for i in range(n):
        eta[r, i] = x[xr, i]  # (45) eta = [x; p]
    for i in range(q):
        eta[r, n + i] = P[pk, i]
    for i in range(m):
        s = E[er, i]  # (43) e(k)
        for j in range(l):
            s -= K[kk, i, j] * eta[r, j]  # (50) f = -K eta + e
        f[r, i] = s
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += Ae[ak, i, j] * x[xr, j]  # (1) x(k+1) = Ae x + Be f
        for j in range(m):
            s += Be[ak, i, j] * f[r, j]
        eta_next[r, i] = s
    for i in range(q):
        eta_next[r, n + i] = UP[pk, i]  # (46) p(k+1) = U p(k), so (48) eta(k+1) = A eta + B f
    s = 0.0
    for i in range(l):
        for j in range(l):
            s += eta[r, i] * S[i, j] * eta[r, j]  # (51) g = eta' S eta + f' R f
    for i in range(m):
        for j in range(m):
            s += f[r, i] * R[i, j] * f[r, j]
    return s


@njit(**INLINE)
def cost_one(x, xr, xd, k, f, r, S1, R1):
    """The summand of (44): ``(x - xd)' S1 (x - xd) + f' R1 f`` for row ``xr`` of x, ``xd[k]``, row ``r`` of f."""
    n = x.shape[1]
    m = f.shape[1]
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += (x[xr, i] - xd[k, i]) * S1[i, j] * (x[xr, j] - xd[k, j])  # (44)
    for i in range(m):
        for j in range(m):
            s += f[r, i] * R1[i, j] * f[r, j]  # (44)
    return s


@njit(**JIT)
def tracking_cost(x, xd, f, S1, R1):
    """(44) ``sum_k (x - xd)' S1 (x - xd) + f' R1 f`` per run; ``x`` (N, B, n), ``xd`` (N, n), ``f`` (N, B, m),
    summed step by step in the order the fused ensemble sums it."""
    N, B, n = x.shape
    x2 = x.reshape(N * B, n)
    f2 = f.reshape(N * B, f.shape[2])
    out = np.zeros(B)
    for b in range(B):
        s = 0.0
        for k in range(N):
            s += cost_one(x2, k * B + b, xd, k, f2, k * B + b, S1, R1)
        out[b] = s
    return out
