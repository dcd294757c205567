"""The drift critic's step (``toolkit.critics.drift.step``) on a tile of TILE runs, structure of arrays:
every per-run array with the run (the lane) as its last axis, for the lanes' ensemble driver
(:func:`toolkit.engine.soa.run_block_lanes`).

Lane by lane it does the per-run step's operations in their order, so each lane's numbers are bitwise
the per-run step's (tests/test_soa.py). Where the per-run step branches, the lanes select or mask:

* the watchdog (:func:`toolkit.critics.guard_lanes.watchdog_lanes`): ``learn`` (TILE,) is 1 in the lanes
  that learn this step, and nothing of a lane that does not is written;
* the steps since the last sample (a re-trigger of (46) is not learned from, but its step passes): the
  window is aged as often as the most steps any lane missed, each lane only as often as it missed;
* the change detector and the reset it triggers (rare): lane by lane, scalar;
* policy iteration (21)-(22), up to ``sweeps`` sweeps that stop early once the gain moves by less than
  ``sweep_tol |K|``: a sweep runs while any lane still iterates, and writes only those lanes;
* the fast frozen-Q estimator, in the lanes where it drives;
* the exploration factor of the next step (43) (:func:`toolkit.critics.exploration.factor`), which the
  driver applies to the lanes' noise (:func:`toolkit.engine.soa.run_tiles`).

The estimator's operations on the lanes are :mod:`toolkit.critics.drift_estimator_lanes`'s; policy
evaluation (21) of the drift model is one 2p x 2p system per lane, solved by
:func:`toolkit.engine.lanes.solve_lanes` (the pivoted elimination of :func:`toolkit.engine.linalg.solve`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import INLINE, JIT
from ..engine.lanes import TILE
from ..engine.simd import where
from ..engine.soa import LaneKernel
from .basis import dimensions, indices
from .exploration import factor as exploration_factor
from .drift_estimator_lanes import add_lanes, age_lanes, evaluate_lanes, improve_at_lanes, reset_lane
from .lstdq_lanes import policy_map_lanes
from .guard_lanes import load_guard, store_guard, watchdog_lanes

__all__ = ["DriftLanes", "LANES"]

class DriftLanes(NamedTuple):
    """A tile's state: ``K``, ``K0`` (m, l, TILE), ``theta`` (2p, TILE), ``mom`` (3, p, p, TILE), ``cmom``
    (3, p, r, TILE), ``gmom`` (2, p, TILE), the fast estimator's ``thf`` (p, TILE), ``mf`` (1, p, p, TILE),
    ``cf`` (1, p, r, TILE), ``gf`` (1, p, TILE), ``theta_init`` (p, TILE), the record's fields
    (those of :data:`toolkit.critics.drift.TRACK`, each an array (TILE,)) and the guard's
    (:data:`toolkit.critics.guard_lanes.GUARD_FIELDS`); then the step's workspace: per lane ``learn``,
    ``gap``, ``fast`` (the fast estimator drives), ``act`` (the lane iterates), ``can`` (it may
    improve), ``nsw`` (its sweeps), ``hold`` (K2 held from this column), ``changed``, the sample's weight
    ``wt``, ``z2``, ``res``, ``mu0``, ``mu1``, ``tmp``; ``z``, ``phi``, ``chi``, ``Mp`` = ``[I; -K]``,
    ``Tm`` = ``T(K)``, the systems ``[A | b]`` of the drift model, ``A`` (2p, 2p + 1, TILE), and of the frozen
    Q, ``A1`` (p, p + 1, TILE), the solution ``X``, ``H``; the improvement's."""

    K: np.ndarray
    K0: np.ndarray
    theta: np.ndarray
    mom: np.ndarray
    cmom: np.ndarray
    gmom: np.ndarray
    thf: np.ndarray
    mf: np.ndarray
    cf: np.ndarray
    gf: np.ndarray
    theta_init: np.ndarray
    last_k: np.ndarray
    since: np.ndarray
    after_retrigger: np.ndarray
    scale_n: np.ndarray
    changes: np.ndarray
    first_change: np.ndarray
    last_change: np.ndarray
    ninfo: np.ndarray
    resid_scale: np.ndarray
    short: np.ndarray
    exc_p: np.ndarray
    exc_x: np.ndarray
    resid: np.ndarray
    explore: np.ndarray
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
    gap: np.ndarray
    fast: np.ndarray
    act: np.ndarray
    can: np.ndarray
    nsw: np.ndarray
    hold: np.ndarray
    changed: np.ndarray
    wt: np.ndarray
    z2: np.ndarray
    res: np.ndarray
    mu0: np.ndarray
    mu1: np.ndarray
    tmp: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    chi: np.ndarray
    Mp: np.ndarray
    Tm: np.ndarray
    A: np.ndarray
    A1: np.ndarray
    X: np.ndarray
    H: np.ndarray
    L: np.ndarray
    Hff: np.ndarray
    Ms: np.ndarray
    Knew: np.ndarray
    Kold: np.ndarray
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
    rel: np.ndarray


@njit(**JIT)
def lanes_workspace(l, m):
    """The lanes of a tile for ``eta`` of dimension l and ``f`` of m (:class:`DriftLanes`), zeroed."""
    d, p, r = dimensions(l, m)
    rows, cols = indices(d)
    Mp = np.zeros((d, l, TILE))
    for i in range(l):
        for t in range(TILE):
            Mp[i, i, t] = 1.0  # [I; -K]: the identity block
    i64 = np.int64
    z = np.zeros
    return DriftLanes(z((m, l, TILE)), z((m, l, TILE)), z((2 * p, TILE)), z((3, p, p, TILE)), z((3, p, r, TILE)),
                      z((2, p, TILE)), z((p, TILE)), z((1, p, p, TILE)), z((1, p, r, TILE)), z((1, p, TILE)),
                      z((p, TILE)),
                      z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64),
                      z(TILE, i64),
                      z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), z(TILE),
                      z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), z(TILE),
                      rows, cols,
                      z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64),
                      z(TILE, i64), z(TILE, i64),
                      z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), z(TILE),
                      z((d, TILE)), z((p, TILE)), z((r, TILE)), Mp, z((p, r, TILE)),
                      z((2 * p, 2 * p + 1, TILE)), z((p, p + 1, TILE)), z((2 * p, 1, TILE)),
                      z((d, d, TILE)),
                      z((d, d, TILE)), z((m, m, TILE)), z((m, m + l, TILE)), z((m, l, TILE)), z((m, l, TILE)),
                      z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64), z(TILE, i64),
                      z(TILE), z(TILE), z(TILE), z(TILE), z(TILE), z(TILE))


@njit(**JIT)
def load_lanes(st, b0, count, w):
    """Runs ``b0 .. b0 + count - 1`` of the state ``st`` (a :class:`toolkit.critics.drift.DriftState`) into
    lanes 0 .. count - 1 of ``w``; the lanes after repeat the last run (computed, never stored)."""
    m, l = st.K.shape[1], st.K.shape[2]
    p, r = st.cmom.shape[2], st.cmom.shape[3]
    for t in range(TILE):
        b = b0 + min(t, count - 1)
        for i in range(m):
            for j in range(l):
                w.K[i, j, t] = st.K[b, i, j]
                w.K0[i, j, t] = st.K0[b, i, j]
        for a in range(2 * p):
            w.theta[a, t] = st.theta[b, a]
        for a in range(p):
            w.thf[a, t] = st.thf[b, a]
            w.theta_init[a, t] = st.theta_init[b, a]
            w.gf[0, a, t] = st.gf[b, 0, a]
            for c in range(3):
                for j in range(p):
                    w.mom[c, a, j, t] = st.mom[b, c, a, j]
                for j in range(r):
                    w.cmom[c, a, j, t] = st.cmom[b, c, a, j]
            for c in range(2):
                w.gmom[c, a, t] = st.gmom[b, c, a]
            for j in range(p):
                w.mf[0, a, j, t] = st.mf[b, 0, a, j]
            for j in range(r):
                w.cf[0, a, j, t] = st.cf[b, 0, a, j]
        rec = st.track[b]
        w.last_k[t], w.since[t], w.after_retrigger[t] = rec.last_k, rec.since, rec.after_retrigger
        w.scale_n[t], w.changes[t] = rec.scale_n, rec.changes
        w.first_change[t], w.last_change[t] = rec.first_change, rec.last_change
        w.ninfo[t], w.resid_scale[t], w.short[t] = rec.ninfo, rec.resid_scale, rec.short
        w.exc_p[t], w.exc_x[t], w.resid[t], w.explore[t] = rec.exc_p, rec.exc_x, rec.resid, rec.explore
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
        for a in range(2 * p):
            st.theta[b, a] = w.theta[a, t]
        for a in range(p):
            st.thf[b, a] = w.thf[a, t]
            st.theta_init[b, a] = w.theta_init[a, t]
            st.gf[b, 0, a] = w.gf[0, a, t]
            for c in range(3):
                for j in range(p):
                    st.mom[b, c, a, j] = w.mom[c, a, j, t]
                for j in range(r):
                    st.cmom[b, c, a, j] = w.cmom[c, a, j, t]
            for c in range(2):
                st.gmom[b, c, a] = w.gmom[c, a, t]
            for j in range(p):
                st.mf[b, 0, a, j] = w.mf[0, a, j, t]
            for j in range(r):
                st.cf[b, 0, a, j] = w.cf[0, a, j, t]
        rec = st.track[b]
        rec.last_k, rec.since, rec.after_retrigger = w.last_k[t], w.since[t], w.after_retrigger[t]
        rec.scale_n, rec.changes = w.scale_n[t], w.changes[t]
        rec.first_change, rec.last_change = w.first_change[t], w.last_change[t]
        rec.ninfo, rec.resid_scale, rec.short = w.ninfo[t], w.resid_scale[t], w.short[t]
        rec.exc_p, rec.exc_x, rec.resid, rec.explore = w.exc_p[t], w.exc_x[t], w.resid[t], w.explore[t]
    store_guard(st.guard, b0, count, w)


@njit(**JIT)
def detect_lanes(w, se):
    """The change detector (:func:`toolkit.critics.drift_detector.detect_change`) in the lanes that learn,
    lane by lane on the normalised residual ``w.resid``: ``w.changed`` 1 where it signals a change."""
    # the arrays out of the tuple once: inside a loop, each access of a tuple's array costs a reference count
    learn, resid, after_retrigger, scale_n, since, changed = w.learn, w.resid, w.after_retrigger, w.scale_n, w.since, \
        w.changed
    short, resid_scale = w.short, w.resid_scale
    for t in range(w.learn.shape[0]):
        fire = False
        if learn[t] != 0:
            rn2 = resid[t]
            if after_retrigger[t] >= se.cd_skip:
                if scale_n[t] == 0:
                    short[t] = rn2
                    resid_scale[t] = rn2
                else:
                    short[t] = se.cd_short * short[t] + (1.0 - se.cd_short) * rn2
                    fire = since[t] >= se.cd_warm and short[t] > se.cd_ratio * resid_scale[t]
                    if since[t] < se.cd_warm:
                        resid_scale[t] = se.cd_short * resid_scale[t] + (1.0 - se.cd_short) * rn2
                    elif not fire:
                        resid_scale[t] = (se.cd_forgetting * resid_scale[t] + (1.0 - se.cd_forgetting)
                                            * min(rn2, se.cd_clip * resid_scale[t]))
                scale_n[t] += 1
            after_retrigger[t] += 1
        changed[t] = 1 if fire else 0


@njit(**JIT)
def step_lanes(k, eta, f, g, eta_next, go, se, w):
    """``toolkit.critics.drift.step`` in every lane where ``go`` (TILE,) is 1, on the lanes' transitions
    ``eta`` (l, TILE), ``f`` (m, TILE), ``g`` (TILE,), ``eta_next`` (l, TILE), in the per-run step's order
    (the module docstring)."""
    # the arrays out of the tuple once: inside a loop, each access of a tuple's array costs a reference count
    last_k, after_retrigger, gap, since, z2, wt, resid, changed = w.last_k, w.after_retrigger, w.gap, w.since, w.z2, \
        w.wt, w.resid, w.changed
    exc_p, exc_x, ninfo, mu0, mu1, rel, explore, changes = w.exc_p, w.exc_x, w.ninfo, w.mu0, w.mu1, w.rel, w.explore, \
        w.changes
    mom, mf = w.mom, w.mf
    l, T = eta.shape[0], eta.shape[1]
    m = f.shape[0]
    n = se.n
    rows, cols, z, phi, chi, Tm = w.rows, w.cols, w.z, w.phi, w.chi, w.Tm
    p = rows.shape[0]
    r = chi.shape[0]
    lam = se.forgetting
    delta = 1.0 - lam
    drift = se.drift
    learn, fast, act, can, nsw, hold, tmp = w.learn, w.fast, w.act, w.can, w.nsw, w.hold, w.tmp
    theta, thf = w.theta, w.thf
    watchdog_lanes(k, eta, eta_next, se.watchdog, go, w)
    # --- time: every step since the last sample ages the window ----------------------------------------
    gmax = 0
    for t in range(T):
        missed = 1 if last_k[t] < 0 else k - last_k[t]
        missed = missed if learn[t] != 0 else 0
        if missed > 1:
            after_retrigger[t] = 0
        last_k[t] = k if learn[t] != 0 else last_k[t]
        gap[t] = missed
        gmax = max(gmax, missed)
    for it in range(gmax):
        for t in range(T):
            act[t] = 1 if gap[t] > it else 0
            fast[t] = 1 if (act[t] != 0 and since[t] < se.fast_steps) else 0
        age_lanes(w, act, lam, drift, se.forgetting_fast)
    for t in range(T):
        fast[t] = 1 if (learn[t] != 0 and since[t] < se.fast_steps) else 0
    # --- the sample ------------------------------------------------------------------------------------
    for t in range(T):
        z2[t] = 0.0
    for i in range(l):
        for t in range(T):
            z[i, t] = eta[i, t]  # (23) z(k) = [eta(k); f(k)]
    for i in range(m):
        for t in range(T):
            z[l + i, t] = f[i, t]
    for i in range(l + m):
        for t in range(T):
            z2[t] += z[i, t] * z[i, t]
    for a in range(p):
        ra, ca = rows[a], cols[a]
        for t in range(T):
            phi[a, t] = z[ra, t] * z[ca, t]  # (38) phi(k)
    j = 0
    for c in range(l):
        for e in range(c, l):
            for t in range(T):
                chi[j, t] = eta_next[c, t] * eta_next[e, t]  # monomials of eta(k+1): psi = T(K) chi
            j += 1
    for t in range(T):
        wt[t] = (z2[t] + se.w_eps) ** (-se.w_pow)  # per-sample weight: a sample counts by its direction
    # --- a-priori TD residual under the current model, for the change detector --------------------------
    policy_map_lanes(w)
    res = w.res
    for t in range(T):
        res[t] = -g[t]
    for i in range(p):
        for t in range(T):
            tmp[t] = 0.0
        for jj in range(r):
            for t in range(T):
                tmp[t] += Tm[i, jj, t] * chi[jj, t]  # psi_i
        for t in range(T):
            th_next = theta[i, t] + (delta * theta[p + i, t] if drift else 0.0)
            res[t] += phi[i, t] * theta[i, t] - tmp[t] * th_next  # (38): phi' theta(k) - g - psi' theta(k+1)
    for t in range(T):
        rn2 = res[t] * res[t] / (z2[t] + se.w_eps) ** 2  # normalised residual^2
        resid[t] = where(learn[t] != 0, rn2, resid[t])
    # --- change detection (toolkit.critics.drift_detector), and the reset it triggers ------------------
    detect_lanes(w, se)
    for t in range(T):
        if changed[t] != 0:
            reset_lane(t, k, se, w)
    # --- the sums: the sample enters at tau = 0 ---------------------------------------------------------
    add_lanes(w.mom, w.cmom, w.gmom, learn, w, g)
    add_lanes(w.mf, w.cf, w.gf, fast, w, g)
    for t in range(T):
        ex_p = 0.0
        ex_x = 0.0
        for i in range(n, l):
            ex_p += eta[i, t] * eta[i, t]
        for i in range(n):
            ex_x += eta[i, t] * eta[i, t]
        on = learn[t] != 0
        exc_p[t] = where(on, lam * exc_p[t] + wt[t] * ex_p, exc_p[t])  # the window's excitation of p ...
        exc_x[t] = where(on, lam * exc_x[t] + wt[t] * ex_x, exc_x[t])  # ... against that of x
        hold[t] = n if exc_p[t] < se.k2_hold * exc_x[t] else l  # K2 held while p is unexcited
        ninfo[t] = where(on, ninfo[t] + 1.0, ninfo[t])
        since[t] = where(on, since[t] + 1, since[t])
    # --- policy iteration (21)-(22) ---------------------------------------------------------------------
    for t in range(T):
        mu0[t] = 0.0
    for a in range(p):
        for t in range(T):
            mu0[t] += mom[0, a, a, t]
    for t in range(T):
        trace = mu0[t]
        mu0[t] = se.reg * trace / p + 1e-300
        mu1[t] = se.reg_drift * trace / p + 1e-300
    tau = delta if drift else 0.0  # the gain is applied at step k+1: theta(k+1) = theta0 + delta theta1
    between = not (se.solve_every <= 1 or k % se.solve_every == 0)
    most = 0
    for t in range(T):
        on = learn[t] != 0
        can[t] = 1 if (on and since[t] >= se.first_improve) else 0
        sweeps = 1 if fast[t] != 0 else se.sweeps  # the drift estimator is evaluated always, ready to take over
        sweeps = 0 if (between and fast[t] == 0) else sweeps
        nsw[t] = sweeps if on else 0
        act[t] = 1 if (on and sweeps == 0 and can[t] != 0) else 0  # between evaluations: (52) at theta(k+1) only
        most = max(most, nsw[t])
    if between:
        improve_at_lanes(k, theta, tau, act, l, se, w)
    for sw in range(most):
        for t in range(T):
            act[t] = 1 if nsw[t] > sw else 0
        if sw > 0:
            policy_map_lanes(w)
        evaluate_lanes(w.mom, w.cmom, w.gmom, theta, 2 * p if drift else p, delta, w.mu0, w.mu1, act, w)  # (21)
        for t in range(T):
            stop = act[t] != 0 and (can[t] == 0 or fast[t] != 0)
            act[t] = 0 if stop else act[t]
            nsw[t] = sw + 1 if stop else nsw[t]
        improve_at_lanes(k, theta, tau, act, l, se, w)  # (22)/(52)
        for t in range(T):
            stop = act[t] != 0 and rel[t] < se.sweep_tol  # converged (or the guard kept the gain)
            nsw[t] = sw + 1 if stop else nsw[t]
    # --- the fast estimator, where it drives ------------------------------------------------------------
    anyfast = 0
    for t in range(T):
        anyfast += fast[t]
        tracef = 0.0
        for a in range(p):
            tracef += mf[0, a, a, t]
        mu0[t] = (se.reg_fast if since[t] > se.reg_start_steps else se.reg_start) * tracef / p + 1e-300
        mu1[t] = 0.0
        act[t] = 1 if (fast[t] != 0 and can[t] != 0) else 0
    for sw in range(se.sweeps_fast if anyfast > 0 else 0):
        policy_map_lanes(w)
        evaluate_lanes(w.mf, w.cf, w.gf, thf, p, delta, w.mu0, w.mu1, fast, w)  # (21), frozen Q
        improve_at_lanes(k, thf, 0.0, act, l, se, w)  # (22)/(52)
    # --- the exploration factor of step k+1 (43) --------------------------------------------------------
    for t in range(T):
        if learn[t] != 0:
            explore[t] = exploration_factor(since[t], ninfo[t], changes[t] > 0, se)


@njit(**INLINE)
def explore_lanes(w):
    """The factor of each lane's next exploration noise (43) (TILE,)."""
    return w.explore


def min_batch(l: int, m: int) -> int:
    """The fewest runs of a block the lanes take: TILE / 2. A lane costs about 0.3 of the per-run step
    (``python benchmarks/lanes_speed.py --method drift``: 1.2 against 4.2 µs per seed-step at TILE = 64),
    so a tile of 64 lanes costs about 19 per-run runs, and the per-run driver shares a block's runs out over
    the threads: below TILE / 2 runs the per-run driver is as fast."""
    return TILE // 2


LANES = LaneKernel(lanes_workspace, load_lanes, step_lanes, store_lanes, explore_lanes, min_batch=min_batch)
"""The drift critic's step on a tile of runs, registered with :data:`toolkit.critics.drift.KERNEL`."""
