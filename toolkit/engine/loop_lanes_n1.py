"""A tile's closed loop for the scalar environment and reference (n = q = m = 1, Section IV's sizes): the
driver's per-step functions (``toolkit.engine.soa.command_lanes``, ``environment_lanes``,
``utility_lanes``, ``cost_lanes`` and the divergence test of :func:`toolkit.engine.soa.run_tiles`) fused into
one loop over the lanes, each lane's operations in their order, so the numbers are bitwise theirs
(tests/test_soa.py). In the general driver each of those is a loop of its own, with its alias checks and
remainder, about thirty per step; here it is one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import INLINE
from .simd import where

__all__ = ["closed_loop_n1", "reference_n1"]


@njit(**INLINE)
def closed_loop_n1(k, kc, lw, K, inputs, bound):
    """Step k of every lane of the tile's loop ``lw`` (a ``toolkit.engine.soa.LoopLanes``) under the gains
    ``K`` (1, 2, TILE): the divergence test on ``|x(k)|``, (45) ``eta = [x; p(k)]``, (43)/(50)
    ``f = -K eta + e``, (1)/(46) ``eta(k+1)``, (51) ``g``, the summand of (44) into the cost where the run
    is alive, the test of finiteness and the new ``x``. ``inputs`` the driver's
    ``toolkit.engine.fused.EngineInputs``, noise row ``kc`` of ``lw.E``."""
    x0_, P, UP, valid, Ae, Be, S, R, xd, S1, R1 = inputs
    x, eta, f, eta_next, g, cost, alive, diverged, E = lw.x, lw.eta, lw.f, lw.eta_next, lw.g, lw.cost, lw.alive, \
        lw.diverged, lw.E
    p0, u0, a, b = P[k, 0], UP[k, 0], Ae[k, 0, 0], Be[k, 0, 0]
    s00, s01, s10, s11, r00 = S[0, 0], S[0, 1], S[1, 0], S[1, 1], R[0, 0]
    q00, w00, d0 = S1[0, 0], R1[0, 0], xd[k, 0]
    k1 = k + 1
    for t in range(x.shape[1]):
        xt = x[0, t]
        fl = where(abs(xt) <= bound, 0, 1)
        on = alive[t]
        stop = (on != 0) & (fl != 0)
        diverged[t] = where(stop, k, diverged[t])
        on = where(stop, 0, on)
        xt = where(on != 0, xt, 0.0)  # a run that stopped computes on, unseen
        eta[0, t] = xt  # (45) eta = [x; p]
        eta[1, t] = p0
        ft = E[kc, 0, t]  # (43) e(k)
        ft -= K[0, 0, t] * xt  # (50) f = -K eta + e
        ft -= K[0, 1, t] * p0
        f[0, t] = ft
        en = 0.0
        en += a * xt  # (1)
        en += b * ft
        eta_next[0, t] = en
        eta_next[1, t] = u0  # (46)
        gt = 0.0
        gt += xt * s00 * xt  # (51)
        gt += xt * s01 * p0
        gt += p0 * s10 * xt
        gt += p0 * s11 * p0
        gt += ft * r00 * ft
        g[t] = gt
        c = 0.0
        c += (xt - d0) * q00 * (xt - d0)  # (44)
        c += ft * w00 * ft
        cost[t] = where(on != 0, cost[t] + c, cost[t])
        fl = where(np.isfinite(gt), 0, 1)
        fl = where(np.isfinite(en), fl, 1)
        fl = where(np.isfinite(u0), fl, 1)
        x[0, t] = en
        stop = (on != 0) & (fl != 0)
        diverged[t] = where(stop, k1, diverged[t])
        alive[t] = where(stop, 0, on)


@njit(**INLINE)
def reference_n1(k, kc, lw, K_ref, inputs):
    """Step k of the ``lqr`` reference in every lane: (50) with the gain ``K_ref[k]`` (1, 2), (1), (44)."""
    x0_, P, UP, valid, Ae, Be, S, R, xd, S1, R1 = inputs
    xr, cost_ref, E = lw.xr, lw.cost_ref, lw.E
    p0, a, b, k0, k1 = P[k, 0], Ae[k, 0, 0], Be[k, 0, 0], K_ref[k, 0, 0], K_ref[k, 0, 1]
    q00, w00, d0 = S1[0, 0], R1[0, 0], xd[k, 0]
    for t in range(xr.shape[1]):
        xt = xr[0, t]
        ft = E[kc, 0, t]
        ft -= k0 * xt
        ft -= k1 * p0
        en = 0.0
        en += a * xt
        en += b * ft
        c = 0.0
        c += (xt - d0) * q00 * (xt - d0)
        c += ft * w00 * ft
        cost_ref[t] += c
        xr[0, t] = en
