"""The drift critic's estimator: the weighted moments of its samples aged by the binomial rule and
policy improvement (22)/(52) at a point of the window (:mod:`toolkit.critics.drift` has the
equations; policy evaluation (21) of the drift model is :func:`toolkit.critics.lstdq.evaluate`)."""

from __future__ import annotations

from numba import njit

from ..engine.config import INLINE
from .basis import h_at
from .guard import improve_held

__all__ = ["age_window", "age_moments", "held_from", "restart_window", "improve_at"]


@njit(**INLINE)
def age_window(theta, mom, cmom, gmom, b, lam, drift):
    """One step of time for run b's window (moments ``mom`` (B, 3, p, p), ``cmom`` (B, 3, p, r), ``gmom``
    (B, 2, p) and ``theta`` (B, 2p) of the drift model ``[theta0; theta1]``): the anchor moves to the new
    step (``tau <- tau - delta``, binomial rule) and every sum is weighted by its forgetting ``lam`` (39);
    without the drift model (``drift`` False) only the moments a = 0 are weighted."""
    p = mom.shape[2]
    r = cmom.shape[3]
    delta = 1.0 - lam
    if drift:
        for i in range(p):
            theta[b, i] += delta * theta[b, p + i]  # theta0(k) = theta0(k-1) + delta theta1
            for j in range(p):
                m0, m1 = mom[b, 0, i, j], mom[b, 1, i, j]
                mom[b, 2, i, j] = lam * (mom[b, 2, i, j] - 2.0 * delta * m1 + delta * delta * m0)  # sum w (tau - delta)^2 ...
                mom[b, 1, i, j] = lam * (m1 - delta * m0)  # sum w (tau - delta) ...
                mom[b, 0, i, j] = lam * m0  # (39) lambda^(k-i)
            for j in range(r):
                c0, c1 = cmom[b, 0, i, j], cmom[b, 1, i, j]
                cmom[b, 2, i, j] = lam * (cmom[b, 2, i, j] - 2.0 * delta * c1 + delta * delta * c0)
                cmom[b, 1, i, j] = lam * (c1 - delta * c0)
                cmom[b, 0, i, j] = lam * c0
            gmom[b, 1, i] = lam * (gmom[b, 1, i] - delta * gmom[b, 0, i])
            gmom[b, 0, i] = lam * gmom[b, 0, i]
    else:
        for i in range(p):
            for j in range(p):
                mom[b, 0, i, j] *= lam  # (39)
            for j in range(r):
                cmom[b, 0, i, j] *= lam
            gmom[b, 0, i] *= lam


@njit(**INLINE)
def restart_window(theta, mom, cmom, gmom, theta_init, b):
    """Run b's window emptied (every sum of :func:`age_window` to 0), theta0 from ``theta_init`` (37) and
    theta1 0: the estimator restarted, as on a detected change."""
    p = mom.shape[2]
    r = cmom.shape[3]
    for a in range(p):
        for j in range(p):
            for q in range(3):
                mom[b, q, a, j] = 0.0
        for j in range(r):
            for q in range(3):
                cmom[b, q, a, j] = 0.0
        gmom[b, 0, a] = 0.0
        gmom[b, 1, a] = 0.0
        theta[b, a] = theta_init[b, a]
        theta[b, p + a] = 0.0


@njit(**INLINE)
def held_from(rec, eta, r0, n, lam, w, k2_hold):
    """The window's excitation of p (``rec.exc_p``) and of x (``rec.exc_x``), forgotten by ``lam`` (39), with
    row ``r0`` of ``eta = [x; p]`` at weight ``w`` added; returns the first column of K the gain step holds:
    ``n`` (K2 held) while p's excitation is below ``k2_hold`` times x's, else ``l`` (none)."""
    l = eta.shape[1]
    ex_p = 0.0
    ex_x = 0.0
    for i in range(n, l):
        ex_p += eta[r0, i] * eta[r0, i]
    for i in range(n):
        ex_x += eta[r0, i] * eta[r0, i]
    rec.exc_p = lam * rec.exc_p + w * ex_p  # the window's excitation of p ...
    rec.exc_x = lam * rec.exc_x + w * ex_x  # ... against that of x
    return n if rec.exc_p < k2_hold * rec.exc_x else l  # K2 held while p is unexcited


@njit(**INLINE)
def age_moments(st, b, se, fast_on):
    """One step of time for run b of the drift critic's state ``st`` (settings ``se``): its window aged
    (:func:`age_window`), and the fast estimator's sums too while it drives (``fast_on``)."""
    age_window(st.theta, st.mom, st.cmom, st.gmom, b, se.forgetting, se.drift)
    if fast_on:
        mf, cf, gf, lam_fast = st.mf, st.cf, st.gf, se.forgetting_fast
        p = mf.shape[2]
        r = cf.shape[3]
        for i in range(p):
            for j in range(p):
                mf[b, 0, i, j] *= lam_fast  # (39) for the fast estimator
            for j in range(r):
                cf[b, 0, i, j] *= lam_fast
            gf[b, 0, i] *= lam_fast


@njit(**INLINE)
def improve_at(b, k, theta, tau, hold_from, l, K, se, guard, ws):
    """Policy improvement (22)/(52) at ``theta0 + tau theta1`` through the guard; returns the relative
    gain step ``|K_new - K| / |K|`` (0 when the guard kept the gain)."""
    h_at(theta, tau, ws.rows.shape[0], ws.rows, ws.cols, ws.H)  # (35)/(37) H of theta(t)
    return improve_held(b, k, ws.H, l, hold_from, K, se, guard, ws.gw)  # (22)/(52) K = H_ff^-1 H_f_eta
