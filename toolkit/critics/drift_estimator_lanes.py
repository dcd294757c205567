"""The drift critic's estimator (:mod:`toolkit.critics.drift_estimator`) on a tile of runs, structure of
arrays (the run, the lane, the last axis of every array): the window aged, the sample added, policy
evaluation (21) of the drift model and improvement (22)/(52), each in the lanes where ``on`` (TILE,) is
1, and one lane's covariance resetting on a detected change. Lane by lane in the per-run functions'
order, so each lane's numbers are bitwise theirs (tests/test_soa.py). ``w`` is the drift critic's lanes
workspace (:class:`toolkit.critics.drift_lanes.DriftLanes`).
"""

from __future__ import annotations

from numba import njit

from ..engine.config import JIT
from ..engine.lanes import solve_lanes
from ..engine.simd import where
from .guard_lanes import improve_held_lanes

__all__ = ["age_lanes", "add_lanes", "evaluate_lanes", "improve_at_lanes", "reset_lane"]


@njit(**JIT)
def age_lanes(w, on, lam, drift, lam_fast):
    """One step of time in the lanes where ``on`` (TILE,) is 1 (:func:`toolkit.critics.drift_estimator.age_moments`):
    the window's anchor moved by the binomial rule and its sums weighted by ``lam`` (39), and the fast
    estimator's by ``lam_fast`` where it drives (``w.fast``)."""
    theta, mom, cmom, gmom, mf, cf, gf, fast = w.theta, w.mom, w.cmom, w.gmom, w.mf, w.cf, w.gf, w.fast
    p = mom.shape[1]
    r = cmom.shape[2]
    T = theta.shape[1]
    delta = 1.0 - lam
    for i in range(p):
        if drift:
            for t in range(T):
                theta[i, t] = where(on[t] != 0, theta[i, t] + delta * theta[p + i, t], theta[i, t])  # theta0(k)
            for j in range(p):
                for t in range(T):
                    m0, m1, m2 = mom[0, i, j, t], mom[1, i, j, t], mom[2, i, j, t]
                    go = on[t] != 0
                    mom[2, i, j, t] = where(go, lam * (m2 - 2.0 * delta * m1 + delta * delta * m0), m2)
                    mom[1, i, j, t] = where(go, lam * (m1 - delta * m0), m1)  # sum w (tau - delta) ...
                    mom[0, i, j, t] = where(go, lam * m0, m0)  # (39) lambda^(k-i)
            for j in range(r):
                for t in range(T):
                    c0, c1, c2 = cmom[0, i, j, t], cmom[1, i, j, t], cmom[2, i, j, t]
                    go = on[t] != 0
                    cmom[2, i, j, t] = where(go, lam * (c2 - 2.0 * delta * c1 + delta * delta * c0), c2)
                    cmom[1, i, j, t] = where(go, lam * (c1 - delta * c0), c1)
                    cmom[0, i, j, t] = where(go, lam * c0, c0)
            for t in range(T):
                g0, g1 = gmom[0, i, t], gmom[1, i, t]
                go = on[t] != 0
                gmom[1, i, t] = where(go, lam * (g1 - delta * g0), g1)
                gmom[0, i, t] = where(go, lam * g0, g0)
        else:
            for j in range(p):
                for t in range(T):
                    mom[0, i, j, t] = where(on[t] != 0, mom[0, i, j, t] * lam, mom[0, i, j, t])  # (39)
            for j in range(r):
                for t in range(T):
                    cmom[0, i, j, t] = where(on[t] != 0, cmom[0, i, j, t] * lam, cmom[0, i, j, t])
            for t in range(T):
                gmom[0, i, t] = where(on[t] != 0, gmom[0, i, t] * lam, gmom[0, i, t])
        for j in range(p):
            for t in range(T):
                mf[0, i, j, t] = where(fast[t] != 0, mf[0, i, j, t] * lam_fast, mf[0, i, j, t])  # (39), fast
        for j in range(r):
            for t in range(T):
                cf[0, i, j, t] = where(fast[t] != 0, cf[0, i, j, t] * lam_fast, cf[0, i, j, t])
        for t in range(T):
            gf[0, i, t] = where(fast[t] != 0, gf[0, i, t] * lam_fast, gf[0, i, t])


@njit(**JIT)
def add_lanes(mom, cmom, gmom, on, w, g):
    """The sample enters the sums a = 0 (:func:`toolkit.critics.lstdq.add_sample`) where ``on`` is 1, at the
    weight ``w.wt``."""
    phi, chi, wt = w.phi, w.chi, w.wt
    p, r, T = phi.shape[0], chi.shape[0], phi.shape[1]
    for a in range(p):
        for j in range(p):
            for t in range(T):
                mom[0, a, j, t] = where(on[t] != 0, mom[0, a, j, t] + wt[t] * phi[a, t] * phi[j, t], mom[0, a, j, t])
        for j in range(r):
            for t in range(T):
                cmom[0, a, j, t] = where(on[t] != 0, cmom[0, a, j, t] + wt[t] * phi[a, t] * chi[j, t],
                                         cmom[0, a, j, t])
        for t in range(T):
            gmom[0, a, t] = where(on[t] != 0, gmom[0, a, t] + wt[t] * phi[a, t] * g[t], gmom[0, a, t])


@njit(**JIT)
def evaluate_lanes(mom, cmom, gmom, theta, P, delta, mu0, mu1, on, w):
    """Policy evaluation (21) in the lanes where ``on`` is 1 (:func:`toolkit.critics.lstdq.evaluate`): the
    system of the moments ``mom`` (a, p, p, TILE), ``cmom``, ``gmom`` under ``T(K)`` (``w.Tm``), regularised
    by ``mu0``, ``mu1`` (TILE,) towards ``theta`` (overwritten where the system is regular). ``P`` unknowns:
    2p for the drift model, p for a frozen Q (the right-hand side in column P; one compiled variant)."""
    # the arrays out of the tuple once: inside a loop, each access of a tuple's array costs a reference count
    okS, Tm, X = w.okS, w.Tm, w.X
    p = mom.shape[1]
    r = cmom.shape[2]
    T = mom.shape[3]
    drift = P > p
    A = w.A if drift else w.A1  # [A | b] (P, P + 1, TILE)
    for a in range(p):
        for i in range(p):
            if r == 3:  # l = 2: the three monomials of eta(k+1) in one pass over the lanes, in the same order
                for t in range(T):
                    t0, t1, t2 = Tm[i, 0, t], Tm[i, 1, t], Tm[i, 2, t]
                    A[a, i, t] = mom[0, a, i, t] - cmom[0, a, 0, t] * t0 - cmom[0, a, 1, t] * t1 \
                        - cmom[0, a, 2, t] * t2  # (21)/(38) sum w phi (phi - psi)'
                    if drift:
                        A[a, p + i, t] = mom[1, a, i, t] - (cmom[1, a, 0, t] + delta * cmom[0, a, 0, t]) * t0 \
                            - (cmom[1, a, 1, t] + delta * cmom[0, a, 1, t]) * t1 \
                            - (cmom[1, a, 2, t] + delta * cmom[0, a, 2, t]) * t2  # psi at tau + delta
                        A[p + a, i, t] = mom[1, a, i, t] - cmom[1, a, 0, t] * t0 - cmom[1, a, 1, t] * t1 \
                            - cmom[1, a, 2, t] * t2
                        A[p + a, p + i, t] = mom[2, a, i, t] - (cmom[2, a, 0, t] + delta * cmom[1, a, 0, t]) * t0 \
                            - (cmom[2, a, 1, t] + delta * cmom[1, a, 1, t]) * t1 \
                            - (cmom[2, a, 2, t] + delta * cmom[1, a, 2, t]) * t2
                continue
            for t in range(T):
                A[a, i, t] = mom[0, a, i, t]
            for j in range(r):  # one loop per monomial, each lane's sums in the per-run order
                for t in range(T):
                    A[a, i, t] -= cmom[0, a, j, t] * Tm[i, j, t]  # (21)/(38) sum w phi (phi - psi)'
            if drift:
                for t in range(T):
                    A[a, p + i, t] = mom[1, a, i, t]
                    A[p + a, i, t] = mom[1, a, i, t]
                    A[p + a, p + i, t] = mom[2, a, i, t]
                for j in range(r):
                    for t in range(T):
                        tt = Tm[i, j, t]
                        A[a, p + i, t] -= (cmom[1, a, j, t] + delta * cmom[0, a, j, t]) * tt  # psi at tau + delta
                        A[p + a, i, t] -= cmom[1, a, j, t] * tt
                        A[p + a, p + i, t] -= (cmom[2, a, j, t] + delta * cmom[1, a, j, t]) * tt
        for t in range(T):
            A[a, a, t] += mu0[t]  # Tikhonov towards the previous estimate (stabilised forgetting)
            A[a, P, t] = gmom[0, a, t] + mu0[t] * theta[a, t]  # sum w phi g
        if drift:
            for t in range(T):
                A[p + a, p + a, t] += mu1[t]
                A[p + a, P, t] = gmom[1, a, t] + mu1[t] * theta[p + a, t]  # sum w tau phi g
    solve_lanes(A, P, 1, X, okS, w.piv, w.best)  # (21)
    for a in range(P):
        for t in range(T):
            theta[a, t] = where((on[t] != 0) & (okS[t] != 0), X[a, 0, t], theta[a, t])


@njit(**JIT)
def improve_at_lanes(k, theta, tau, on, l, se, w):
    """Policy improvement (22)/(52) at ``theta0 + tau theta1`` in the lanes where ``on`` is 1, K2 held from
    ``w.hold`` (:func:`toolkit.critics.drift_estimator.improve_at`); the relative steps into ``w.rel``."""
    rows, cols, H = w.rows, w.cols, w.H
    p = rows.shape[0]
    T = H.shape[2]
    for i in range(p):
        ri, ci = rows[i], cols[i]
        for t in range(T):
            v = theta[i, t]
            if tau != 0.0:
                v += tau * theta[p + i, t]  # theta(t) = theta0 + tau theta1
            if ri == ci:
                H[ri, ri, t] = v
            else:
                H[ri, ci, t] = 0.5 * v
                H[ci, ri, t] = 0.5 * v
    improve_held_lanes(k, H, l, w.hold, on, se, w)  # (22)/(52) K = H_ff^-1 H_f_eta


@njit(**JIT)
def reset_lane(t, k, se, w):
    """A detected change in lane t: covariance resetting, as (42) does for EWRLS (the sums scaled by
    ``cd_keep``), theta restarted (from H0 where ``cd_prior``), the fast estimator, the schedule restarted."""
    if w.changes[t] == 0:
        w.first_change[t] = k
    w.last_change[t] = k
    w.changes[t] += 1
    w.since[t] = 0
    w.ninfo[t] = 0.0
    keep = se.cd_keep
    p = w.thf.shape[0]
    r = w.chi.shape[0]
    for a in range(p):
        for j in range(p):
            w.mom[0, a, j, t] *= keep
            w.mom[1, a, j, t] *= keep
            w.mom[2, a, j, t] *= keep
            w.mf[0, a, j, t] *= keep
        for j in range(r):
            w.cmom[0, a, j, t] *= keep
            w.cmom[1, a, j, t] *= keep
            w.cmom[2, a, j, t] *= keep
            w.cf[0, a, j, t] *= keep
        w.gmom[0, a, t] *= keep
        w.gmom[1, a, t] *= keep
        w.gf[0, a, t] *= keep
        w.theta[p + a, t] = 0.0
        if se.cd_prior:  # restart from H0: the old theta is another system's
            w.theta[a, t] = w.theta_init[a, t]
        w.thf[a, t] = w.theta[a, t]
    w.fast[t] = 1 if se.fast_steps > 0 else 0
