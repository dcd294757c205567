"""The drift critic: LSTD-Q with a drift model of the Q-parameters, a change detector and its own
exploration schedule, so that it learns the optimal impedance at almost no exploration cost (issue 11).

The design and its calibration are the side study ``docs/studies/critic11.md`` (REPORT.md there: the
ablation that shows what each ingredient buys, and what failed). The equations, each marked in the code:

* (35)-(38) the quadratic Q-function ``Q(z) = phi(z)' theta``, ``z = [eta; f]`` (:mod:`toolkit.critics.basis`);
* a drift model of the Q-parameters over the memory: ``theta(t) = theta0 + tau(t) theta1``,
  ``tau(t) = (t - k) delta``, ``delta = 1 - lambda``, so that (21)/(38) for sample i reads
  ``phi_i' theta(t_i) - psi_i(K)' theta(t_i + 1) = g_i`` with ``psi_i(K) = phi([eta(i+1); -K eta(i+1)]) = T(K) chi_i``;
* exponentially weighted (39) LSTD-Q (Bradtke & Barto 1996; Lagoudakis & Parr 2003) with the
  instruments ``[phi_i; tau_i phi_i]``, from the weighted moments ``M_a = sum w tau^a phi phi'``,
  ``C_a = sum w tau^a phi chi'`` (a = 0, 1, 2) and ``g_a = sum w tau^a phi g`` (a = 0, 1), moved to
  the new anchor every step by the binomial rule: all past samples are re-evaluated under the current
  policy in closed form (policy evaluation (21), one 2p x 2p solve);
* per-sample weights ``w_i = (|z_i|^2 + w_eps)^-w_pow``: a sample counts by its direction, not its size;
* Tikhonov regularisation towards the previous estimate (stabilised forgetting, Kulhavy & Zarrop
  1993): a direction the window does not excite keeps its estimate;
* a short-memory frozen-Q estimator that drives the gain for the first ``fast_steps`` samples and
  again after a detected change, ``sweeps_fast`` policy-iteration sweeps (21)-(22) per step;
* policy improvement (22)/(52) ``K = H_ff^-1 H_f_eta`` at ``theta(k+1) = theta0 + delta theta1`` (the
  gain is applied at step k+1) through the shared guard (:mod:`toolkit.critics.guard`), the columns of
  K2 held while ``p`` is unexcited;
* exploration (43): the critic returns the factor of its next noise (:func:`exploration`), the run's
  sigma times ``sqrt(1 + (explore_info^2 - 1) / sqrt(1 + n / explore_half))`` with n the samples since the
  start or the last detected change (Simchowitz & Foster 2020: sigma^2 ~ 1/sqrt(n); the run's sigma is
  the floor, because the environment drifts), ``explore_start`` for the first steps and
  ``explore_change`` after a detected change;
* change detection: the a-priori TD residual normalised by ``(|z|^2 + w_eps)^2``, its short mean
  against its long-term (clipped) scale; on a change the sums are reset (covariance resetting, as
  (42) does for EWRLS) and the fast estimator, the exploration schedule and the first-improvement
  delay restart.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import INLINE, JIT
from ..engine.linalg import all_finite, solve
from ..engine.protocol import CriticKernel, register
from ..errors import InputError
from ..validation import as_matrix, check_in_open_closed, check_nonnegative, check_nonnegative_int, check_positive, \
    check_symmetric_pd
from .base import CompiledMethod
from .basis import QuadraticBasis, indices
from .guard import GainWorkspace, gain_workspace, improve_held, new_guard, report, watchdog

__all__ = ["TRACK", "DriftState", "DriftSettings", "DriftCritic", "KERNEL"]

TRACK = np.dtype([("last_k", np.int64), ("since", np.int64), ("after_retrigger", np.int64), ("scale_n", np.int64),
                  ("changes", np.int64), ("first_change", np.int64), ("last_change", np.int64), ("ninfo", np.float64), ("resid_scale", np.float64), ("short", np.float64),
                  ("exc_p", np.float64), ("exc_x", np.float64), ("resid", np.float64), ("explore", np.float64)],
                 align=True)
"""Per run: the last step learned from, the samples since the start or the last detected change
(``since``; ``ninfo`` the same as a float, for the schedule), the samples since a re-trigger of (46),
the detector's sample count, its detections (their number, the first's and the last's step), its long-term scale and short mean of the normalised
TD residual (and the last one), the window's excitation of p and of x (for holding K2), and the
exploration factor of the next step. (They are kept in a record: (B,) and (B, 8) arrays written inside
the fused driver's parallel loop were seen to lose their writes there, where the record's stay. That was
while the package's cache stamp was not installed (numba 0.68, :mod:`toolkit.engine.config`), when the fused
driver could run an older step: the same symptom a new ``indirect`` step showed; not re-checked since.)"""

class DriftState(NamedTuple):
    """Per run b: the gain ``K[b]`` (m, l); ``theta[b]`` (2p,) = ``[theta0; theta1]`` of the drift model;
    the moments ``mom[b]`` (3, p, p) = ``M_a``, ``cmom[b]`` (3, p, r) = ``C_a``, ``gmom[b]`` (2, p) = ``g_a``;
    the fast estimator's ``thf[b]`` (p,) and sums ``mf`` (1, p, p), ``cf`` (1, p, r), ``gf`` (1, p) (its a = 0 moments); ``theta_init``
    (p,) (37) of H0; ``track[b]`` (:data:`TRACK`, with the exploration factor of the next step);
    the initial gain ``K0`` and the guard."""

    K: np.ndarray
    theta: np.ndarray
    mom: np.ndarray
    cmom: np.ndarray
    gmom: np.ndarray
    thf: np.ndarray
    mf: np.ndarray
    cf: np.ndarray
    gf: np.ndarray
    theta_init: np.ndarray
    track: np.ndarray
    K0: np.ndarray
    guard: np.ndarray


class DriftSettings(NamedTuple):
    n: int  # the dimension of x (eta = [x; p]): the columns from n on are K2 (from the problem, not a parameter)
    forgetting: float  # lambda of (39) for the drift estimator; delta = 1 - lambda is the drift model's time unit
    drift: bool  # theta linear in time over the window (False: frozen Q)
    w_eps: float  # per-sample weight (|z|^2 + w_eps)^-w_pow
    w_pow: float
    reg: float  # Tikhonov weight towards the previous theta0, times trace(M0) / p
    reg_drift: float  # the same for theta1
    reg_fast: float  # the same for the fast estimator
    reg_start: float  # ... in its first reg_start_steps samples
    reg_start_steps: int
    solve_every: int  # policy evaluation of the drift estimator every solve_every steps
    sweeps: int  # largest number of policy-iteration sweeps per step (drift estimator)
    sweep_tol: float  # another sweep only while the last moved K by more than sweep_tol |K|
    first_improve: int  # samples (from the start / a change) before the first improvement
    fast_steps: int  # samples (from the start / a change) the fast estimator drives K
    forgetting_fast: float  # lambda of (39) for the fast estimator
    sweeps_fast: int
    k2_hold: float  # hold K2 while sum w |p|^2 < k2_hold sum w |x|^2 over the window
    explore_start: float  # exploration factor in the first explore_start_steps samples
    explore_start_steps: int
    explore_info: float  # factor at n = 0 of the decaying schedule
    explore_half: float  # its sample scale
    explore_change: float  # factor in the first explore_change_steps samples after a detected change
    explore_change_steps: int
    cd_skip: int  # detector: samples after a re-trigger of (46) left out
    cd_clip: float  # each sample enters the running scale clipped at cd_clip times it
    cd_ratio: float  # a change: short mean > cd_ratio * long-term scale
    cd_short: float  # forgetting of the short mean
    cd_forgetting: float  # forgetting of the long-term scale
    cd_keep: float  # after a change the sums are scaled by cd_keep
    cd_prior: bool  # after a change restart from H0 (True) or from the old theta (False)
    cd_warm: int  # samples after the start / a change before the detector may fire
    gain_limit: float
    max_gain_step: float
    require_h_pd: bool
    watchdog: float


class DriftWorkspace(NamedTuple):
    rows: np.ndarray
    cols: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    chi: np.ndarray
    T: np.ndarray
    Mp: np.ndarray
    A2: np.ndarray
    b2: np.ndarray
    M2: np.ndarray
    A1: np.ndarray
    b1: np.ndarray
    M1: np.ndarray
    H: np.ndarray
    Kold: np.ndarray
    gw: GainWorkspace


@njit(**JIT)
def workspace(state, settings, l, m):
    d = l + m
    p = d * (d + 1) // 2
    r = l * (l + 1) // 2
    rows, cols = indices(d)
    return DriftWorkspace(rows, cols, np.empty(d), np.empty(p), np.empty(r), np.empty((p, r)), np.zeros((d, l)),
                          np.empty((2 * p, 2 * p)), np.empty((2 * p, 1)), np.empty((2 * p, 2 * p + 1)),
                          np.empty((p, p)), np.empty((p, 1)), np.empty((p, p + 1)), np.empty((d, d)),
                          np.empty((m, l)), gain_workspace(l, m))


@njit(**INLINE)
def _policy_map(K, b, l, m, rows, cols, Mp, T):
    """``T(K)``: ``phi([eta; -K eta]) = T(K) chi(eta)`` (23), ``chi`` the monomials ``eta_c eta_e`` (c <= e)."""
    for i in range(l):
        for j in range(l):
            Mp[i, j] = 1.0 if i == j else 0.0
    for i in range(m):
        for j in range(l):
            Mp[l + i, j] = -K[b, i, j]  # (23) u(k+1) = -K eta(k+1)
    for i in range(rows.shape[0]):
        ri, ci = rows[i], cols[i]
        j = 0
        for c in range(l):
            T[i, j] = Mp[ri, c] * Mp[ci, c]
            j += 1
            for e in range(c + 1, l):
                T[i, j] = Mp[ri, c] * Mp[ci, e] + Mp[ri, e] * Mp[ci, c]
                j += 1


@njit(**INLINE)
def _age(theta, mom, cmom, gmom, mf, cf, gf, drift, lam, lam_fast, fast_on, p, r):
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
def _evaluate(mom, cmom, gmom, theta, drift, delta, mu0, mu1, p, r, T, A, rhs, M):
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
def _h_at(theta, tau, p, rows, cols, H):
    """(35)/(37): the symmetric H of ``theta0 + tau theta1`` (``tau = 0``: theta0 alone)."""
    for i in range(p):
        v = theta[i]
        if tau != 0.0:
            v += tau * theta[p + i]  # theta(t) = theta0 + tau theta1
        r, c = rows[i], cols[i]
        if r == c:
            H[r, r] = v
        else:
            H[r, c] = 0.5 * v
            H[c, r] = 0.5 * v


@njit(**INLINE)
def _improve(b, k, theta, tau, hold_from, l, K, se, guard, ws):
    """Policy improvement (22)/(52) at ``theta0 + tau theta1`` through the guard; returns the relative
    gain step ``|K_new - K| / |K|`` (0 when the guard kept the gain)."""
    gw, Kold = ws.gw, ws.Kold
    m = K.shape[1]
    _h_at(theta, tau, ws.rows.shape[0], ws.rows, ws.cols, ws.H)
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


@njit(**JIT)
def step(b, r0, k, eta, f, g, eta_next, st, se, ws):
    """One step of the drift critic for run b, whose data are row ``r0`` of ``eta``, ``f``, ``eta_next``:
    the window moved to step k, the change test of the new sample, the sample added, policy iteration
    (21)-(22) on the drift model (and the fast estimator while it drives), and the exploration factor of
    step k+1 into ``st.track[b].explore``."""
    if watchdog(b, k, eta, r0, eta_next, st.K, st.K0, se.watchdog, st.guard):
        return
    l = eta.shape[1]
    m = f.shape[1]
    n = se.n
    rows, cols, z, phi, chi, T = ws.rows, ws.cols, ws.z, ws.phi, ws.chi, ws.T
    p = rows.shape[0]
    r = chi.shape[0]
    lam = se.forgetting
    delta = 1.0 - lam
    drift = se.drift
    K = st.K
    theta, mom, cmom, gmom = st.theta[b], st.mom[b], st.cmom[b], st.gmom[b]
    thf, mf, cf, gf = st.thf[b], st.mf[b], st.cf[b], st.gf[b]
    theta_init = st.theta_init[b]
    rec = st.track[b]
    # --- time: every step since the last sample ages the window (a re-trigger of (46) is not learned
    # from, but its step passes) ---------------------------------------------------------------------
    gap = 1 if rec.last_k < 0 else k - rec.last_k
    if gap > 1:
        rec.after_retrigger = 0
    rec.last_k = k
    for _ in range(gap):
        _age(theta, mom, cmom, gmom, mf, cf, gf, drift, lam, se.forgetting_fast, rec.since < se.fast_steps, p, r)
    fast_on = rec.since < se.fast_steps
    # --- the sample ---------------------------------------------------------------------------------
    z2 = 0.0
    for i in range(l):
        z[i] = eta[r0, i]  # (23) z(k) = [eta(k); f(k)]
    for i in range(m):
        z[l + i] = f[r0, i]
    for i in range(l + m):
        z2 += z[i] * z[i]
    for i in range(p):
        phi[i] = z[rows[i]] * z[cols[i]]  # (38) phi(k)
    j = 0
    for c in range(l):
        for e in range(c, l):
            chi[j] = eta_next[r0, c] * eta_next[r0, e]  # monomials of eta(k+1): psi = T(K) chi
            j += 1
    w = (z2 + se.w_eps) ** (-se.w_pow)  # per-sample weight: a sample counts by its direction
    # --- a-priori TD residual under the current model, for the change detector -----------------------
    _policy_map(K, b, l, m, rows, cols, ws.Mp, T)
    res = -g
    for i in range(p):
        psi_i = 0.0
        for jj in range(r):
            psi_i += T[i, jj] * chi[jj]
        th_next = theta[i] + (delta * theta[p + i] if drift else 0.0)
        res += phi[i] * theta[i] - psi_i * th_next  # (38): phi' theta(k) - g - psi' theta(k+1)
    rn2 = res * res / (z2 + se.w_eps) ** 2  # normalised residual^2
    rec.resid = rn2
    # --- change detection: the short mean of rn2 against its long-term scale (before this sample) -----
    changed = False
    if rec.after_retrigger >= se.cd_skip:  # just after a re-trigger the sample points where the window has no data
        if rec.scale_n == 0:
            rec.short = rn2
            rec.resid_scale = rn2
        else:
            rec.short = se.cd_short * rec.short + (1.0 - se.cd_short) * rn2
            changed = rec.since >= se.cd_warm and rec.short > se.cd_ratio * rec.resid_scale
            if rec.since < se.cd_warm:  # the scale re-learnt quickly after the start / a change
                rec.resid_scale = se.cd_short * rec.resid_scale + (1.0 - se.cd_short) * rn2
            elif not changed:  # the running scale, each sample clipped at cd_clip times it (robust)
                rec.resid_scale = (se.cd_forgetting * rec.resid_scale
                                   + (1.0 - se.cd_forgetting) * min(rn2, se.cd_clip * rec.resid_scale))
        rec.scale_n += 1
    rec.after_retrigger += 1
    if changed:
        if rec.changes == 0:
            rec.first_change = k
        rec.last_change = k
        rec.changes += 1
        rec.since = 0
        rec.ninfo = 0.0
        keep = se.cd_keep
        for a in range(p):  # covariance resetting, as (42) does for EWRLS: keep cd_keep of the information
            for jj in range(p):
                mom[0, a, jj] *= keep
                mom[1, a, jj] *= keep
                mom[2, a, jj] *= keep
                mf[0, a, jj] *= keep
            for jj in range(r):
                cmom[0, a, jj] *= keep
                cmom[1, a, jj] *= keep
                cmom[2, a, jj] *= keep
                cf[0, a, jj] *= keep
            gmom[0, a] *= keep
            gmom[1, a] *= keep
            gf[0, a] *= keep
            theta[p + a] = 0.0
            if se.cd_prior:  # restart from H0: the old theta is another system's
                theta[a] = theta_init[a]
            thf[a] = theta[a]
        fast_on = se.fast_steps > 0
    # --- the sums: the sample enters at tau = 0 ------------------------------------------------------
    for a in range(p):
        wa = w * phi[a]
        for jj in range(p):
            mom[0, a, jj] += wa * phi[jj]  # sum w phi phi'
        for jj in range(r):
            cmom[0, a, jj] += wa * chi[jj]  # sum w phi chi(eta(k+1))'
        gmom[0, a] += wa * g  # sum w phi g, g of (51)
        if fast_on:
            for jj in range(p):
                mf[0, a, jj] += wa * phi[jj]
            for jj in range(r):
                cf[0, a, jj] += wa * chi[jj]
            gf[0, a] += wa * g
    ex_p = 0.0
    ex_x = 0.0
    for i in range(n, l):
        ex_p += eta[r0, i] * eta[r0, i]
    for i in range(n):
        ex_x += eta[r0, i] * eta[r0, i]
    rec.exc_p = lam * rec.exc_p + w * ex_p  # the window's excitation of p ...
    rec.exc_x = lam * rec.exc_x + w * ex_x  # ... against that of x
    hold_from = n if rec.exc_p < se.k2_hold * rec.exc_x else l  # K2 held while p is unexcited
    rec.ninfo += 1.0
    rec.since += 1
    # --- policy iteration (21)-(22) ------------------------------------------------------------------
    trace = 0.0
    for a in range(p):
        trace += mom[0, a, a]
    mu0 = se.reg * trace / p + 1e-300
    mu1 = se.reg_drift * trace / p + 1e-300
    tau = delta if drift else 0.0  # the gain is applied at step k+1: theta(k+1) = theta0 + delta theta1
    can_improve = rec.since >= se.first_improve
    A, rhs, M = (ws.A2, ws.b2, ws.M2) if drift else (ws.A1, ws.b1, ws.M1)
    sweeps = 1 if fast_on else se.sweeps  # the drift estimator is evaluated always, ready to take over
    if not (fast_on or se.solve_every <= 1 or k % se.solve_every == 0):
        sweeps = 0  # between evaluations the drift model carries theta forward: (52) at theta(k+1) only
        if can_improve:
            _improve(b, k, theta, tau, hold_from, l, K, se, st.guard, ws)
    for sw in range(sweeps):
        if sw > 0:
            _policy_map(K, b, l, m, rows, cols, ws.Mp, T)
        _evaluate(mom, cmom, gmom, theta, drift, delta, mu0, mu1, p, r, T, A, rhs, M)  # (21)
        if not can_improve or fast_on:
            break
        if _improve(b, k, theta, tau, hold_from, l, K, se, st.guard, ws) < se.sweep_tol:  # (22)/(52)
            break  # converged (or the guard kept the gain)
    if fast_on:
        tracef = 0.0
        for a in range(p):
            tracef += mf[0, a, a]
        muf = (se.reg_fast if rec.since > se.reg_start_steps else se.reg_start) * tracef / p + 1e-300
        for sw in range(se.sweeps_fast):
            _policy_map(K, b, l, m, rows, cols, ws.Mp, T)
            _evaluate(mf, cf, gf, thf, False, 0.0, muf, 0.0, p, r, T, ws.A1, ws.b1, ws.M1)  # (21), frozen Q
            if can_improve:
                _improve(b, k, thf, 0.0, hold_from, l, K, se, st.guard, ws)  # (22)/(52)
    # --- the exploration factor of step k+1 (43) -----------------------------------------------------
    if rec.changes > 0 and rec.since < se.explore_change_steps:
        scale = se.explore_change  # re-excite after a detected change
    elif rec.since < se.explore_start_steps:
        scale = se.explore_start
    else:  # Simchowitz & Foster 2020: sigma^2 ~ 1/sqrt(information), above the run's sigma (the drift's floor)
        scale = np.sqrt(1.0 + (se.explore_info * se.explore_info - 1.0) / np.sqrt(1.0 + rec.ninfo / se.explore_half))
    rec.explore = scale


@njit(**JIT)
def exploration(state, b):
    """The factor of run b's next exploration noise (:mod:`toolkit.engine.protocol`)."""
    return state.track[b].explore


@njit(**JIT)
def observe(k, eta, f, g, eta_next, state, settings):
    """The per-step entry (:mod:`toolkit.engine.protocol`): :func:`step` for every run of the batch;
    False (and no step) when a measurement is not finite."""
    if not all_finite(eta, f, g, eta_next):
        return False
    st, se = DriftState(*state), DriftSettings(*settings)
    ws = workspace(st, se, eta.shape[1], f.shape[1])
    for b in range(eta.shape[0]):
        step(b, b, k, eta, f, g[b], eta_next, st, se, ws)
    return True


KERNEL = register(CriticKernel("drift", DriftState, DriftSettings, step, workspace, observe, exploration=exploration,
                               inline=False))  # called, not inlined: inlined, the fused driver took 8-13 min to compile


def _range(name, value, low, high, integer=False):
    """``low <= value <= high`` (an integer where ``integer``), or an InputError naming the setting."""
    if integer:
        v = check_nonnegative_int(name, value, minimum=low)
        if v > high:
            raise InputError(f"{name}: expected an integer in [{low}, {high}], got {value!r}")
        return v
    v = check_nonnegative(name, value) if low >= 0 else float(value)
    if not (low <= v <= high):
        raise InputError(f"{name}: expected a number in [{low:g}, {high:g}], got {value!r}")
    return v


def _flag(name, value):
    if value in (0, 1, True, False) and not isinstance(value, float):
        return bool(value)
    raise InputError(f"{name}: expected true/false (or 1/0), got {value!r}")


class DriftCritic(CompiledMethod):
    """Drift LSTD-Q: exponentially weighted LSTD-Q (:class:`toolkit.critics.lstdq.LSTDQCritic`) whose
    Q-parameters are linear in time over the memory window, with a fast frozen-Q start, a change
    detector and an exploration schedule of its own.

    Policy evaluation (21) solves, at every step and for all the weighted past samples at once,

    .. math::
        \\sum_i w_i \\lambda^{k-i} \\begin{bmatrix} \\phi_i \\\\ \\tau_i \\phi_i \\end{bmatrix}
        \\left( \\phi_i' \\theta(t_i) - \\psi_i(K)' \\theta(t_i + 1) - g_i \\right) = 0, \\qquad
        \\theta(t) = \\theta_0 + \\tau(t) \\theta_1

    so an environment that drifts over the window costs no lag, and the memory can be long enough to
    learn at a small exploration. The run's noise sigma (43) is the floor of the critic's schedule:
    the noise applied at step k is ``explore(k) * sigma * xi(k)`` (``occ simulate --noise`` scales the
    whole schedule). Defaults: the 15 settings (and the noise) searched by
    ``benchmarks/robust_calibration.py`` for every gated case at once (``benchmarks/calibration/drift_gates``:
    the three weight cases of Section IV, ``episodic``, ``paper --steps 2600`` and ``envs/abrupt.csv``, tuning
    seeds 1000-1019); the others from the side study ``docs/studies/critic11.md`` on profile (53).

    ``n`` is the dimension of x (the columns ``n ..`` of K are K2, held while ``p`` is unexcited).
    ``H0`` is the prior of the Q-function (37) (identity: no information), also the restart after a
    detected change when ``cd_prior``.
    """

    name = "drift"
    kernel = KERNEL

    def __init__(self, l: int, m: int, n: int, batch: int = 1, *,
                 forgetting: float = 0.9341,  # benchmarks/calibration/drift_gates (was 0.97)
                 drift: bool = True,  # docs/studies/critic11.md ablation: without it episodic K1 p95 9.05 %
                 w_eps: float = 1e-3,  # docs/studies/critic11.md (the prototype: 1/(|z|^2 + 1e-3)^2)
                 w_pow: float = 0.9204,  # benchmarks/calibration/drift_gates (was 2.0)
                 reg: float = 1.436e-8,  # benchmarks/calibration/drift_gates (was 1e-6)
                 reg_drift: float = 5.912e-4,  # benchmarks/calibration/drift_gates (was 1e-4)
                 reg_fast: float = 2.230e-6,  # benchmarks/calibration/drift_gates (was 1e-6)
                 reg_start: float = 1e-10,  # docs/studies/critic11.md: the identity H0 is no information
                 reg_start_steps: int = 20,  # docs/studies/critic11.md
                 solve_every: int = 1,  # docs/studies/critic11.md (2: K1 p95 0.92 % on episodic, 20 % faster)
                 sweeps: int = 2,  # benchmarks/calibration/drift_gates (was 1)
                 sweep_tol: float = 1e-3,  # docs/studies/critic11.md
                 first_improve: int = 11,  # benchmarks/calibration/drift_gates (was 6)
                 fast_steps: int = 254,  # benchmarks/calibration/drift_gates (was 300)
                 forgetting_fast: float = 0.9058,  # benchmarks/calibration/drift_gates (was 0.9)
                 sweeps_fast: int = 3,  # benchmarks/calibration/drift_gates (was 3)
                 k2_hold: float = 1e-3,  # docs/studies/critic11.md (without: paper 2600 K2 late 4.3 %)
                 explore_start: float = 5.793,  # benchmarks/calibration/drift_gates (was 4.0)
                 explore_start_steps: int = 2,  # benchmarks/calibration/drift_gates (was 10)
                 explore_info: float = 1.19,  # benchmarks/calibration/drift_gates (was 1.6)
                 explore_half: float = 105.2,  # benchmarks/calibration/drift_gates (was 100.0)
                 explore_change: float = 8.0,  # docs/studies/critic11.md: 0.1 N = 8 x 0.0125 after a change
                 explore_change_steps: int = 20,  # docs/studies/critic11.md
                 cd_skip: int = 2,  # docs/studies/critic11.md
                 cd_clip: float = 10.0,  # docs/studies/critic11.md
                 cd_ratio: float = 133.1,  # benchmarks/calibration/drift_gates (was 400.0)
                 cd_short: float = 0.7,  # docs/studies/critic11.md
                 cd_forgetting: float = 0.99,  # docs/studies/critic11.md
                 cd_keep: float = 0.0,  # docs/studies/critic11.md (0.02: re-learning 506 steps)
                 cd_prior: bool = True,  # docs/studies/critic11.md
                 cd_warm: int = 50,  # docs/studies/critic11.md
                 H0=None,  # the paper's §IV-A prior; identity (no information) by default
                 gain_limit: float = 1e3,  # as lstdq (ours)
                 require_h_pd: bool = True,  # Lemma 2
                 watchdog: float = 100.0,  # as lstdq (ours)
                 max_gain_step: float = 0.5):  # as lstdq (ours)
        self.basis = QuadraticBasis(l, m)
        n = check_nonnegative_int("n", n, minimum=1)
        if n >= l:
            raise InputError(f"n: the dimension of x must be below l = {l} (eta = [x; p]), got {n}")
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        big = 10 ** 9
        settings = DriftSettings(
            n=n,
            forgetting=check_in_open_closed("forgetting", forgetting, 0.0, 1.0),
            drift=_flag("drift", drift),
            w_eps=_range("w_eps", w_eps, 0.0, 1e3), w_pow=_range("w_pow", w_pow, 0.0, 3.0),
            reg=_range("reg", reg, 0.0, 1.0), reg_drift=_range("reg_drift", reg_drift, 0.0, 1e3),
            reg_fast=_range("reg_fast", reg_fast, 0.0, 1.0), reg_start=_range("reg_start", reg_start, 0.0, 1.0),
            reg_start_steps=_range("reg_start_steps", reg_start_steps, 0, big, True),
            solve_every=_range("solve_every", solve_every, 1, 100, True),
            sweeps=_range("sweeps", sweeps, 1, 10, True), sweep_tol=_range("sweep_tol", sweep_tol, 0.0, 1.0),
            first_improve=_range("first_improve", first_improve, 1, big, True),
            fast_steps=_range("fast_steps", fast_steps, 0, big, True),
            forgetting_fast=check_in_open_closed("forgetting_fast", forgetting_fast, 0.0, 1.0),
            sweeps_fast=_range("sweeps_fast", sweeps_fast, 1, 10, True),
            k2_hold=_range("k2_hold", k2_hold, 0.0, 1.0),
            explore_start=_range("explore_start", explore_start, 0.0, 1e3),
            explore_start_steps=_range("explore_start_steps", explore_start_steps, 0, big, True),
            explore_info=_range("explore_info", explore_info, 0.0, 1e3),
            explore_half=check_positive("explore_half", explore_half),
            explore_change=_range("explore_change", explore_change, 0.0, 1e3),
            explore_change_steps=_range("explore_change_steps", explore_change_steps, 0, big, True),
            cd_skip=_range("cd_skip", cd_skip, 0, big, True), cd_clip=_range("cd_clip", cd_clip, 1.0, 1e12),
            cd_ratio=_range("cd_ratio", cd_ratio, 1.0, np.inf),
            cd_short=_range("cd_short", cd_short, 0.0, 0.999999),
            cd_forgetting=check_in_open_closed("cd_forgetting", cd_forgetting, 0.0, 1.0),
            cd_keep=_range("cd_keep", cd_keep, 0.0, 1.0), cd_prior=_flag("cd_prior", cd_prior),
            cd_warm=_range("cd_warm", cd_warm, 0, big, True),
            gain_limit=check_positive("gain_limit", gain_limit),
            max_gain_step=check_positive("max_gain_step", max_gain_step, allow_inf=True),
            require_h_pd=_flag("require_h_pd", require_h_pd), watchdog=check_positive("watchdog", watchdog))
        p = self.basis.size
        r = l * (l + 1) // 2
        K0 = np.linalg.solve(H0[l:, l:], H0[l:, :l])  # (52) for the initial model
        theta0 = self.basis.theta_from_h(H0)  # (37) theta(0) from H0
        track = np.zeros(batch, dtype=TRACK)
        track["last_k"] = -1
        track["after_retrigger"] = 1 << 40
        track["first_change"] = track["last_change"] = -1
        track["explore"] = settings.explore_start if settings.explore_start_steps > 0 else 1.0
        state = DriftState(
            K=np.broadcast_to(K0, (batch, m, l)).copy(),
            theta=np.concatenate([np.broadcast_to(theta0, (batch, p)), np.zeros((batch, p))], axis=1),
            mom=np.zeros((batch, 3, p, p)), cmom=np.zeros((batch, 3, p, r)), gmom=np.zeros((batch, 2, p)),
            thf=np.broadcast_to(theta0, (batch, p)).copy(), mf=np.zeros((batch, 1, p, p)),
            cf=np.zeros((batch, 1, p, r)), gf=np.zeros((batch, 1, p)), theta_init=np.broadcast_to(theta0, (batch, p)).copy(),
            track=track,
            K0=np.broadcast_to(K0, (batch, m, l)).copy(), guard=new_guard(batch))
        super().__init__(state, settings, batch)

    def exploration_scale(self) -> np.ndarray:
        return self.state.track["explore"]

    @property
    def theta(self) -> np.ndarray:
        """``[theta0; theta1]`` (B, 2p) of the drift model at the last step."""
        return self.state.theta

    def diagnostics(self):
        out = []
        for b in range(self.batch):
            rec = self.state.track[b]
            steps = sorted({int(s) for s in (rec["first_change"], rec["last_change"]) if s >= 0})
            out.append(dict(report(self.state.guard, b, self.settings.watchdog),
                            changes_detected=int(rec["changes"]), first_and_last_change_steps=steps,
                            exploration_factor_last=float(rec["explore"])))
        return out
