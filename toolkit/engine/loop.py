"""The closed loop of Algorithm 2, written once for one run, one equation a function: the augmented
state (45) with the impedance law (50) and the exploration (43) (:func:`impedance_force`), the
environment (1) and the reference (46) (:func:`environment_step`), the utility (51)
(:func:`utility`) and the tracking cost (44) (:func:`cost_one`). The compiled loop of Algorithm 2
(:func:`toolkit.engine.fused.run_range`) calls these; the loop around any plant
(:func:`toolkit.engine.stepwise.run_plant`) sums the same equations in the same order.

Row ``r`` of ``x``, ``eta``, ``f`` and ``eta_next`` is the run's; the scenario's arrays (``P``, ``UP``,
``Ae``, ``Be``) are read at step ``k``. These functions index their arrays (``x[r, i]``, ``K[b, i, j]``)
instead of taking views (``x[r]``): a view is a new reference, and its reference counting costs more
than the arithmetic at these sizes.
"""

from __future__ import annotations


import numpy as np
from numba import njit

from .config import INLINE, JIT

__all__ = ["impedance_force", "environment_step", "utility", "cost_one", "command_batch", "environment_batch",
           "utility_batch", "tracking_cost"]


@njit(**INLINE)
def impedance_force(x, P, k, K, kk, E, er, eta, f, r):
    """(45) ``eta = [x; p(k)]`` into row r of ``eta`` and (50) ``f = -K eta + e`` into row r of ``f``, with
    the gain ``K[kk]`` and the noise (43) row ``er`` of ``E``."""
    n = x.shape[1]
    q = P.shape[1]
    m = E.shape[1]
    l = n + q
    for i in range(n):
        eta[r, i] = x[r, i]  # (45) eta = [x; p]
    for i in range(q):
        eta[r, n + i] = P[k, i]
    for i in range(m):
        s = E[er, i]  # (43) e(k)
        for j in range(l):
            s -= K[kk, i, j] * eta[r, j]  # (50) f = -K eta + e
        f[r, i] = s


@njit(**INLINE)
def environment_step(x, f, Ae, Be, UP, k, eta_next, r):
    """(1) ``x(k+1) = Ae x + Be f`` and (46) ``p(k+1) = U p(k)`` into row r of ``eta_next``: (48)
    ``eta(k+1) = A eta + B f``."""
    n = x.shape[1]
    q = UP.shape[1]
    m = f.shape[1]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += Ae[k, i, j] * x[r, j]  # (1) x(k+1) = Ae x + Be f
        for j in range(m):
            s += Be[k, i, j] * f[r, j]
        eta_next[r, i] = s
    for i in range(q):
        eta_next[r, n + i] = UP[k, i]  # (46) p(k+1) = U p(k), so (48) eta(k+1) = A eta + B f


@njit(**INLINE)
def utility(eta, f, S, R, r):
    """(51) ``g = eta' S eta + f' R f`` of row r."""
    l = eta.shape[1]
    m = f.shape[1]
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
def command_batch(x, P, k, K, e_k, eta, f):
    """(45), (43), (50) for every run b of a batch (row b of ``x`` (B, n) and ``e_k`` (B, m)) with the gain
    ``K[b]`` (or ``K[0]`` for a gain of batch size 1): :func:`impedance_force`, for a loop stepped from
    Python (:func:`toolkit.engine.stepwise.run_plant`)."""
    for b in range(x.shape[0]):
        impedance_force(x, P, k, K, b if K.shape[0] > 1 else 0, e_k, b, eta, f, b)


@njit(**JIT)
def environment_batch(x, f, Ae, Be, UP, k, eta_next):
    """(1), (46) for every run b of a batch: :func:`environment_step` (the ideal plant's step)."""
    for b in range(x.shape[0]):
        environment_step(x, f, Ae, Be, UP, k, eta_next, b)


@njit(**JIT)
def utility_batch(eta, f, S, R, g):
    """(51) for every run b of a batch into ``g[b]``: :func:`utility`."""
    for b in range(eta.shape[0]):
        g[b] = utility(eta, f, S, R, b)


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
