"""The LSTD-Q critic's step (``toolkit.critics.lstdq.step``) on a tile of TILE runs, structure of
arrays: every per-run array with the run (the lane) as its last axis, for the lanes' ensemble driver
(:func:`toolkit.engine.soa.run_block_lanes`).

How it maps to the per-run step, branch by branch (each a select per lane, so all fire alike):

* the watchdog (:func:`toolkit.critics.guard.watchdog`): :func:`toolkit.critics.guard_lanes.watchdog_lanes`,
  a lane that trips applies K0 and learns no more (``learn`` 0 for good);
* the weighted sums (39)/(21), :func:`toolkit.critics.lstdq.add_sample`: written only where ``learn``;
* policy evaluation (21), :func:`toolkit.critics.lstdq.evaluate`: the same system, solved by
  :func:`toolkit.engine.lanes.solve_lanes` (the pivoted elimination of :func:`toolkit.engine.linalg.solve`);
  a lane whose system is singular keeps its theta;
* the guarded improvement (22)/(52), :func:`toolkit.critics.guard.improve`:
  :func:`toolkit.critics.guard_lanes.improve_lanes`, with the same rejections (H or H_ff not positive
  definite, a singular H_ff, a gain not finite or over ``gain_limit``) and the gain-step limit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import INLINE, JIT
from .basis import dimensions, indices
from .guard_lanes import improve_lanes, load_guard, store_guard, watchdog_lanes
from ..engine.lanes import TILE, solve_lanes
from ..engine.soa import LaneKernel
from .lstdq_lanes_l2m1 import load_transitions, step_l2m1
from .lstdq_unroll import field_rows


class LSTDQLanes(NamedTuple):
    """A tile's state: ``K``, ``K0`` (m, l, TILE), ``theta`` (p, TILE), ``mom`` (p, p, TILE), ``cmom``
    (p, r, TILE), ``gmom`` (p, TILE), the guard's record per lane (the arrays of
    :data:`toolkit.critics.guard_lanes.GUARD_FIELDS`), all views of the one buffer ``u``
    (:data:`LANE_FIELDS`); and the step's workspace (``learn`` the lanes
    that learn this step, ``z``, ``phi``, ``chi``, ``Mp`` = ``[I; -K]``, ``Tm`` = ``T(K)``, the system
    ``A`` (p, p + 1, TILE), its solution ``X``, ``H``, ``mu``, and the improvement's: ``hold`` (l, no
    column held), ``rel``, ``Kold``)."""

    K: np.ndarray
    K0: np.ndarray
    theta: np.ndarray
    mom: np.ndarray
    cmom: np.ndarray
    gmom: np.ndarray
    rejected: np.ndarray
    clipped: np.ndarray
    h_not_pd_steps: np.ndarray
    first_step: np.ndarray
    first_reason: np.ndarray
    fell_back: np.ndarray
    limit: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    learn: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    chi: np.ndarray
    Mp: np.ndarray
    Tm: np.ndarray
    A: np.ndarray
    X: np.ndarray
    H: np.ndarray
    mu: np.ndarray
    L: np.ndarray
    Hff: np.ndarray
    Ms: np.ndarray
    Knew: np.ndarray
    okH: np.ndarray
    okF: np.ndarray
    okS: np.ndarray
    piv: np.ndarray
    reason: np.ndarray
    s: np.ndarray
    best: np.ndarray
    norm: np.ndarray
    step: np.ndarray
    old: np.ndarray
    u: np.ndarray
    hold: np.ndarray
    rel: np.ndarray
    Kold: np.ndarray


@njit(**JIT)
def lanes_workspace(l, m):
    """The lanes of a tile for ``eta`` of dimension l and ``f`` of m (:class:`LSTDQLanes`): the state in one
    buffer ``u``, every field a view of it (:data:`LANE_FIELDS`), so the unrolled step
    (:mod:`toolkit.critics.lstdq_lanes_l2m1`) reads and writes one array."""
    d, p, r = dimensions(l, m)
    rows, cols = indices(d)
    sizes = field_rows(l, m)
    total = 0
    for c in sizes:
        total += c
    u = np.zeros(total * TILE)
    o = 0
    K = u[o * TILE:(o + m * l) * TILE].reshape((m, l, TILE))
    o += m * l
    K0 = u[o * TILE:(o + m * l) * TILE].reshape((m, l, TILE))
    o += m * l
    theta = u[o * TILE:(o + p) * TILE].reshape((p, TILE))
    o += p
    mom = u[o * TILE:(o + p * p) * TILE].reshape((p, p, TILE))
    o += p * p
    cmom = u[o * TILE:(o + p * r) * TILE].reshape((p, r, TILE))
    o += p * r
    gmom = u[o * TILE:(o + p) * TILE].reshape((p, TILE))
    o += p
    g7 = u[o * TILE:(o + 7) * TILE].reshape((7, TILE))  # limit and the guard's counts, one row each
    Mp = np.zeros((d, l, TILE))
    for i in range(l):
        for t in range(TILE):
            Mp[i, i, t] = 1.0  # [I; -K]: the identity block
    i64 = np.int64
    z = np.zeros
    return LSTDQLanes(K, K0, theta, mom, cmom, gmom, g7[1], g7[2], g7[3], g7[4], g7[5], g7[6], g7[0],
                      rows, cols, z(TILE, i64), z((d, TILE)), z((p, TILE)), z((r, TILE)), Mp, z((p, r, TILE)),
                      z((p, p + 1, TILE)), z((p, 1, TILE)), z((d, d, TILE)), z(TILE),
                      z((d, d, TILE)), z((m, m, TILE)), z((m, m + l, TILE)), z((m, l, TILE)),
                      z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64),
                      z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), u, np.full(TILE, l, i64), z(TILE), z((m, l, TILE)))


@njit(**JIT)
def load_lanes(st, b0, count, w):
    """Runs ``b0 .. b0 + count - 1`` of the state ``st`` (a :class:`toolkit.critics.lstdq.LSTDQState`)
    into lanes 0 .. count - 1 of ``w``; the lanes after repeat the last run (computed, never stored)."""
    m, l = st.K.shape[1], st.K.shape[2]
    p, r = st.cmom.shape[2], st.cmom.shape[3]
    for t in range(TILE):
        b = b0 + min(t, count - 1)
        for i in range(m):
            for j in range(l):
                w.K[i, j, t] = st.K[b, i, j]
                w.K0[i, j, t] = st.K0[b, i, j]
        for a in range(p):
            w.theta[a, t] = st.theta[b, a]
            w.gmom[a, t] = st.gmom[b, 0, a]
            for j in range(p):
                w.mom[a, j, t] = st.mom[b, 0, a, j]
            for j in range(r):
                w.cmom[a, j, t] = st.cmom[b, 0, a, j]
    load_guard(st.guard, b0, count, w)


@njit(**JIT)
def store_lanes(st, b0, count, w):
    """Lanes 0 .. count - 1 of ``w`` back into runs ``b0 ..`` of the state ``st``."""
    m, l = st.K.shape[1], st.K.shape[2]
    p, r = st.cmom.shape[2], st.cmom.shape[3]
    for t in range(count):
        b = b0 + t
        for i in range(m):
            for j in range(l):
                st.K[b, i, j] = w.K[i, j, t]
        for a in range(p):
            st.theta[b, a] = w.theta[a, t]
            st.gmom[b, 0, a] = w.gmom[a, t]
            for j in range(p):
                st.mom[b, 0, a, j] = w.mom[a, j, t]
            for j in range(r):
                st.cmom[b, 0, a, j] = w.cmom[a, j, t]
    store_guard(st.guard, b0, count, w)


@njit(**JIT)
def policy_map_lanes(w):
    """(23) ``T(K)`` (p, r, TILE) of every lane's gain ``w.K`` into ``w.Tm``, through ``w.Mp`` = ``[I; -K]``
    (:func:`toolkit.critics.basis.policy_map`): for the lanes' workspace of any critic with those fields."""
    K, Mp, Tm, rows, cols = w.K, w.Mp, w.Tm, w.rows, w.cols
    m, l, T = K.shape[0], K.shape[1], K.shape[2]
    for i in range(m):
        for j in range(l):
            for t in range(T):
                Mp[l + i, j, t] = -K[i, j, t]  # (23) u(k+1) = -K eta(k+1)
    for i in range(rows.shape[0]):  # phi_i(M eta) = sum_(c<=e) T[i, ce] eta_c eta_e
        ri, ci = rows[i], cols[i]
        j = 0
        for c in range(l):
            for t in range(T):
                Tm[i, j, t] = Mp[ri, c, t] * Mp[ci, c, t]
            j += 1
            for e in range(c + 1, l):
                for t in range(T):
                    Tm[i, j, t] = Mp[ri, c, t] * Mp[ci, e, t] + Mp[ri, e, t] * Mp[ci, c, t]
                j += 1


@njit(**INLINE)
def step_lanes(k, eta, f, g, eta_next, go, se, w):
    """``toolkit.critics.lstdq.step`` in every lane where ``go`` (TILE,) is 1, on the lanes'
    transitions ``eta`` (l, TILE), ``f`` (m, TILE), ``g`` (TILE,), ``eta_next`` (l, TILE).

    The per-run step, lane by lane, in the same order of operations (so bitwise the same numbers):
    the watchdog (a lane that trips applies K0 and learns no more: :func:`watchdog_lanes`); the
    features (38) of ``z = [eta; f]`` and the monomials ``chi`` of ``eta(k+1)``; the weighted sums
    (39)/(21) (``mom = lambda mom + phi phi'``, ...) written only where the lane learns; ``T(K)`` of (23);
    the Tikhonov weight ``reg trace / p``; policy evaluation (21) ``(M0 - C0 T' + mu I) theta = g0 + mu
    theta`` by the pivoted solve (a lane whose solve is singular keeps its theta, as the per-run step
    does); ``H`` (37) of theta; the guarded improvement (22)/(52) (:func:`improve_lanes`: its rejections,
    the gain-step limit). For l = 2, m = 1 the same operations run unrolled
    (:func:`toolkit.critics.lstdq_lanes_l2m1.step_l2m1`)."""
    l = eta.shape[0]
    m = f.shape[0]
    T = eta.shape[1]  # the lanes: a length known at run time, so the loops over lanes vectorise
    if l == 2 and m == 1:  # Section IV's sizes: the step unrolled into one vectorised loop
        load_transitions(eta, f, g, eta_next, go, w.u, T)
        step_l2m1(k, w.u, T, se.forgetting, se.reg, se.watchdog, se.gain_limit, se.max_gain_step, se.require_h_pd)
        return
    mom, cmom, gmom, theta = w.mom, w.cmom, w.gmom, w.theta
    learn, phi, chi, Tm, A, X, H, mu = w.learn, w.phi, w.chi, w.Tm, w.A, w.X, w.H, w.mu
    rows, cols = w.rows, w.cols
    lam, reg = se.forgetting, se.reg
    p = rows.shape[0]
    r = chi.shape[0]
    watchdog_lanes(k, eta, eta_next, se.watchdog, go, w)
    z = w.z
    for i in range(l):
        for t in range(T):
            z[i, t] = eta[i, t]  # (23) z(k) = [xi(k); u(k)]
    for i in range(m):
        for t in range(T):
            z[l + i, t] = f[i, t]
    for a in range(p):  # (38) phi(k) = the monomials z_i z_j of z(k) = [xi(k); u(k)] (23)
        ra, ca = rows[a], cols[a]
        for t in range(T):
            phi[a, t] = z[ra, t] * z[ca, t]
    j = 0
    for c in range(l):
        for e in range(c, l):
            for t in range(T):
                chi[j, t] = eta_next[c, t] * eta_next[e, t]  # monomials of eta(k+1): psi = T(K) chi
            j += 1
    for a in range(p):  # (39) lambda^(k-i) weighting and the new sample: the sums of (21)
        for j in range(p):
            for t in range(T):
                v = mom[a, j, t] * lam + phi[a, t] * phi[j, t]
                mom[a, j, t] = v if learn[t] != 0 else mom[a, j, t]
        for j in range(r):
            for t in range(T):
                v = cmom[a, j, t] * lam + phi[a, t] * chi[j, t]
                cmom[a, j, t] = v if learn[t] != 0 else cmom[a, j, t]
        for t in range(T):
            v = gmom[a, t] * lam + phi[a, t] * g[t]
            gmom[a, t] = v if learn[t] != 0 else gmom[a, t]
    policy_map_lanes(w)  # (23) T(K)
    for t in range(T):
        mu[t] = 0.0
    for a in range(p):
        for t in range(T):
            mu[t] += mom[a, a, t]
    for t in range(T):
        mu[t] = reg * mu[t] / p + 1e-300  # Tikhonov towards the previous estimate, times trace / p
    for a in range(p):  # (21)/(38) sum w phi (phi - psi)' theta = sum w phi g, + mu (theta - theta_prev)
        for i in range(p):
            if r == 3:  # l = 2: the three monomials of eta(k+1) in one pass over the lanes, in the same order
                for t in range(T):
                    A[a, i, t] = mom[a, i, t] - cmom[a, 0, t] * Tm[i, 0, t] - cmom[a, 1, t] * Tm[i, 1, t] \
                        - cmom[a, 2, t] * Tm[i, 2, t]
                continue
            for t in range(T):
                A[a, i, t] = mom[a, i, t]
            for j in range(r):
                for t in range(T):
                    A[a, i, t] -= cmom[a, j, t] * Tm[i, j, t]
        for t in range(T):
            A[a, a, t] += mu[t]
            A[a, p, t] = gmom[a, t] + mu[t] * theta[a, t]
    solve_lanes(A, p, 1, X, w.okS, w.piv, w.best)  # (21) policy evaluation in closed form
    for a in range(p):
        for t in range(T):
            keep = learn[t] == 0 or w.okS[t] == 0  # a singular system keeps theta
            theta[a, t] = theta[a, t] if keep else X[a, 0, t]
    for i in range(p):  # (37) H from theta
        ri, ci = rows[i], cols[i]
        for t in range(T):
            v = theta[i, t]
            if ri == ci:
                H[ri, ri, t] = v
            else:
                H[ri, ci, t] = 0.5 * v
                H[ci, ri, t] = 0.5 * v
    improve_lanes(k, H, l, se, w)  # (22)/(52) K = H_ff^-1 H_f_eta


def min_batch(l: int, m: int) -> int:
    """The fewest runs of a block the lanes take: 8 at Section IV's sizes (l = 2, m = 1, the unrolled step),
    TILE / 2 at the others. ``python benchmarks/lanes_speed.py --method lstdq --batch 64``: a lane costs
    0.043 of the per-run step at l = 2, m = 1 (61 against 1 420 ns per seed-step), 0.28 at n = 2 and 0.39 at
    n = 3 (``--dimension 2``, ``3``: the general loops), so a tile of 64 costs about 3, 18 and 25 per-run
    runs, and the per-run driver shares a small block out over the threads."""
    return TILE // 8 if (l, m) == (2, 1) else TILE // 2


LANES = LaneKernel(lanes_workspace, load_lanes, step_lanes, store_lanes, min_batch=min_batch)
"""The LSTD-Q step on a tile of runs, registered with :data:`toolkit.critics.lstdq.KERNEL`."""
