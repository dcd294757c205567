"""The drift critic: LSTD-Q with a drift model of the Q-parameters, a change detector and its own
exploration schedule, so that it learns the optimal impedance at almost no exploration cost.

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
* exploration (43): the critic returns the factor of its next noise (``exploration``), the run's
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

from ..engine.config import JIT
from ..engine.protocol import CriticKernel, register
from ..errors import InputError
from ..jit import records
from ..validation import as_matrix, check_flag, check_in_open_closed, check_nonnegative_int, check_positive, check_range, \
    check_symmetric_pd
from .base import CompiledMethod
from .basis import QuadraticBasis, dimensions, indices, policy_map
from .exploration import factor as exploration_factor, initial_factor
from .drift_detector import detect_change, record_change
from .drift_estimator import age_moments, held_from, improve_at
from .drift_lanes import LANES
from .guard import GainWorkspace, gain_workspace, initial_gain, new_guard, report, watchdog
from .lstdq import SolveWorkspace, add_sample, evaluate, solve_workspace

__all__ = ["TRACK", "DriftState", "DriftSettings", "DriftCritic", "KERNEL"]

TRACK = np.dtype([("last_k", np.int64), ("since", np.int64), ("after_retrigger", np.int64), ("scale_n", np.int64),
                  ("changes", np.int64), ("first_change", np.int64), ("last_change", np.int64), ("ninfo", np.float64), ("resid_scale", np.float64), ("short", np.float64),
                  ("exc_p", np.float64), ("exc_x", np.float64), ("resid", np.float64), ("explore", np.float64)],
                 align=True)
"""Per run: the last step learned from, the samples since the start or the last detected change
(``since``; ``ninfo`` the same as a float, for the schedule), the samples since a re-trigger of (46),
the detector's sample count, its detections (their number, the first's and the last's step), its long-term scale and short mean of the normalised
TD residual (and the last one), the window's excitation of p and of x (for holding K2), and the
exploration factor of the next step (:mod:`toolkit.critics.exploration`)."""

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
    solve2: SolveWorkspace  # policy evaluation (21) of the drift model: 2p unknowns
    solve1: SolveWorkspace  # ... of a frozen Q (drift False, the fast estimator): p unknowns
    H: np.ndarray
    gw: GainWorkspace


@njit(**JIT)
def workspace(state, settings, l, m):
    d, p, r = dimensions(l, m)
    rows, cols = indices(d)
    return DriftWorkspace(rows, cols, np.empty(d), np.empty(p), np.empty(r), np.empty((p, r)), np.zeros((d, l)),
                          solve_workspace(2 * p), solve_workspace(p), np.empty((d, d)), gain_workspace(l, m))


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
        age_moments(st, b, se, rec.since < se.fast_steps)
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
    policy_map(K, b, rows, cols, ws.Mp, T)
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
    changed = detect_change(rec, rn2, se)  # toolkit.critics.drift_detector
    if changed:
        record_change(rec, k)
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
    add_sample(st.mom, st.cmom, st.gmom, b, phi, chi, g, w)
    if fast_on:
        add_sample(st.mf, st.cf, st.gf, b, phi, chi, g, w)
    hold_from = held_from(rec, eta, r0, n, lam, w, se.k2_hold)  # K2 held while p is unexcited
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
    system = ws.solve2 if drift else ws.solve1
    sweeps = 1 if fast_on else se.sweeps  # the drift estimator is evaluated always, ready to take over
    if not (fast_on or se.solve_every <= 1 or k % se.solve_every == 0):
        sweeps = 0  # between evaluations the drift model carries theta forward: (52) at theta(k+1) only
        if can_improve:
            improve_at(b, k, theta, tau, hold_from, l, K, se, st.guard, ws)
    for sw in range(sweeps):
        if sw > 0:
            policy_map(K, b, rows, cols, ws.Mp, T)
        evaluate(st.mom, st.cmom, st.gmom, st.theta, b, T, drift, delta, (mu0, mu1), system)  # (21)
        if not can_improve or fast_on:
            break
        if improve_at(b, k, theta, tau, hold_from, l, K, se, st.guard, ws) < se.sweep_tol:  # (22)/(52)
            break  # converged (or the guard kept the gain)
    if fast_on:
        tracef = 0.0
        for a in range(p):
            tracef += mf[0, a, a]
        muf = (se.reg_fast if rec.since > se.reg_start_steps else se.reg_start) * tracef / p + 1e-300
        for sw in range(se.sweeps_fast):
            policy_map(K, b, rows, cols, ws.Mp, T)
            evaluate(st.mf, st.cf, st.gf, st.thf, b, T, False, 0.0, (muf, 0.0), ws.solve1)  # (21), frozen Q
            if can_improve:
                improve_at(b, k, thf, 0.0, hold_from, l, K, se, st.guard, ws)  # (22)/(52)
    # --- the exploration factor of step k+1 (43) -----------------------------------------------------
    rec.explore = exploration_factor(rec.since, rec.ninfo, rec.changes > 0, se)  # toolkit.critics.exploration


@njit(**JIT)
def exploration(state, b):
    """The factor of run b's next exploration noise (:mod:`toolkit.engine.protocol`)."""
    return state.track[b].explore


KERNEL = register(CriticKernel("drift", DriftState, DriftSettings, step, workspace, exploration=exploration,
                               inline=False, soa=LANES))  # called, not inlined: inlined, the fused driver took 8-13 min to compile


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
    whole schedule). Where each default comes from: *calibrated*, by ``benchmarks/robust_calibration.py``
    for every gated case at once (``benchmarks/calibration/drift_gates``: the three weight cases of
    Section IV, ``episodic``, ``paper --steps 2600``, ``envs/abrupt.csv``; tuning seeds 1000-1019);
    *studied*, by the side study ``docs/studies/critic11.md`` on profile (53).

    Parameters
    ----------
    l, m, n : int
        The dimensions of ``eta = [x; p]``, of ``f`` and of ``x`` (the columns ``n ..`` of K are K2).
    batch : int, optional
        The number of runs stepped together (1).
    forgetting, drift, w_eps, w_pow : optional
        lambda of (39) (calibrated 0.9341); theta linear in time over the window (studied: without it
        episodic K1 p95 9.05 %); the sample weight ``(|z|^2 + w_eps)^-w_pow`` (w_pow calibrated).
    reg, reg_drift, reg_fast, reg_start, reg_start_steps : optional
        Tikhonov weights towards the previous theta0, theta1 and the fast estimate (calibrated), and in
        the first ``reg_start_steps`` samples (studied: the identity H0 is no information).
    solve_every, sweeps, sweep_tol, first_improve : optional
        Policy evaluation (21) every ``solve_every`` steps; up to ``sweeps`` policy-iteration sweeps while
        the last moved K by more than ``sweep_tol |K|``; samples before the first improvement (52).
    fast_steps, forgetting_fast, sweeps_fast, k2_hold : optional
        The fast frozen-Q estimator drives K for ``fast_steps`` samples after the start or a change
        (calibrated); K2 is held while ``sum w |p|^2 < k2_hold sum w |x|^2`` (studied).
    explore_start, explore_start_steps, explore_info, explore_half, explore_change, explore_change_steps : optional
        The exploration schedule (43): a factor at the start, a decay from ``explore_info`` over
        ``explore_half`` samples (calibrated), and a factor after a detected change (studied).
    cd_skip, cd_clip, cd_ratio, cd_short, cd_forgetting, cd_keep, cd_prior, cd_warm : optional
        The change detector: a change when the short mean of the clipped residual exceeds ``cd_ratio``
        (calibrated) times its long-term scale; then the sums are scaled by ``cd_keep`` and theta restarts
        from H0 when ``cd_prior`` (studied).
    H0 : ndarray, optional
        The prior of the Q-function (37) (identity: no information), also the restart after a change.
    gain_limit, require_h_pd, watchdog, max_gain_step : optional
        The guard of the gain step (52), as ``lstdq``'s (Lemma 2 asks ``H_ff`` positive definite).

    Raises
    ------
    InputError
        A setting outside its domain, ``n >= l``, or an ``H0`` that is not symmetric positive definite.

    References
    ----------
    Policy evaluation (21), the exploration noise (43), the impedance law (52).

    Examples
    --------
    >>> from toolkit import DriftCritic
    >>> critic = DriftCritic(3, 1, 1, batch=2)
    >>> critic.K.shape, critic.settings.forgetting
    ((2, 1, 3), 0.9341)
    """

    name = "drift"
    kernel = KERNEL

    def __init__(self, l: int, m: int, n: int, batch: int = 1, *,
                 forgetting: float = 0.9341, drift: bool = True, w_eps: float = 1e-3, w_pow: float = 0.9204,
                 reg: float = 1.436e-8, reg_drift: float = 5.912e-4, reg_fast: float = 2.230e-6,
                 reg_start: float = 1e-10, reg_start_steps: int = 20,
                 solve_every: int = 1, sweeps: int = 2, sweep_tol: float = 1e-3, first_improve: int = 11,
                 fast_steps: int = 254, forgetting_fast: float = 0.9058, sweeps_fast: int = 3, k2_hold: float = 1e-3,
                 explore_start: float = 5.793, explore_start_steps: int = 2, explore_info: float = 1.19,
                 explore_half: float = 105.2, explore_change: float = 8.0, explore_change_steps: int = 20,
                 cd_skip: int = 2, cd_clip: float = 10.0, cd_ratio: float = 133.1, cd_short: float = 0.7,
                 cd_forgetting: float = 0.99, cd_keep: float = 0.0, cd_prior: bool = True, cd_warm: int = 50,
                 H0=None, gain_limit: float = 1e3, require_h_pd: bool = True, watchdog: float = 100.0,
                 max_gain_step: float = 0.5):
        self.basis = QuadraticBasis(l, m)
        n = check_nonnegative_int("n", n, minimum=1)
        if n >= l:
            raise InputError(f"n: the dimension of x must be below l = {l} (eta = [x; p]), got {n}")
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        big = 10 ** 9
        settings = DriftSettings(
            n=n,
            forgetting=check_in_open_closed("forgetting", forgetting, 0.0, 1.0),
            drift=check_flag("drift", drift),
            w_eps=check_range("w_eps", w_eps, 0.0, 1e3), w_pow=check_range("w_pow", w_pow, 0.0, 3.0),
            reg=check_range("reg", reg, 0.0, 1.0), reg_drift=check_range("reg_drift", reg_drift, 0.0, 1e3),
            reg_fast=check_range("reg_fast", reg_fast, 0.0, 1.0), reg_start=check_range("reg_start", reg_start, 0.0, 1.0),
            reg_start_steps=check_range("reg_start_steps", reg_start_steps, 0, big, True),
            solve_every=check_range("solve_every", solve_every, 1, 100, True),
            sweeps=check_range("sweeps", sweeps, 1, 10, True), sweep_tol=check_range("sweep_tol", sweep_tol, 0.0, 1.0),
            first_improve=check_range("first_improve", first_improve, 1, big, True),
            fast_steps=check_range("fast_steps", fast_steps, 0, big, True),
            forgetting_fast=check_in_open_closed("forgetting_fast", forgetting_fast, 0.0, 1.0),
            sweeps_fast=check_range("sweeps_fast", sweeps_fast, 1, 10, True),
            k2_hold=check_range("k2_hold", k2_hold, 0.0, 1.0),
            explore_start=check_range("explore_start", explore_start, 0.0, 1e3),
            explore_start_steps=check_range("explore_start_steps", explore_start_steps, 0, big, True),
            explore_info=check_range("explore_info", explore_info, 0.0, 1e3),
            explore_half=check_positive("explore_half", explore_half),
            explore_change=check_range("explore_change", explore_change, 0.0, 1e3),
            explore_change_steps=check_range("explore_change_steps", explore_change_steps, 0, big, True),
            cd_skip=check_range("cd_skip", cd_skip, 0, big, True), cd_clip=check_range("cd_clip", cd_clip, 1.0, 1e12),
            cd_ratio=check_range("cd_ratio", cd_ratio, 1.0, np.inf),
            cd_short=check_range("cd_short", cd_short, 0.0, 0.999999),
            cd_forgetting=check_in_open_closed("cd_forgetting", cd_forgetting, 0.0, 1.0),
            cd_keep=check_range("cd_keep", cd_keep, 0.0, 1.0), cd_prior=check_flag("cd_prior", cd_prior),
            cd_warm=check_range("cd_warm", cd_warm, 0, big, True),
            gain_limit=check_positive("gain_limit", gain_limit),
            max_gain_step=check_positive("max_gain_step", max_gain_step, allow_inf=True),
            require_h_pd=check_flag("require_h_pd", require_h_pd), watchdog=check_positive("watchdog", watchdog))
        p = self.basis.size
        r = l * (l + 1) // 2
        K0 = initial_gain(H0, l)  # (52) for the initial model
        theta0 = self.basis.theta_from_h(H0)  # (37) theta(0) from H0
        track = records(batch, TRACK)
        track["last_k"] = -1
        track["after_retrigger"] = 1 << 40
        track["first_change"] = track["last_change"] = -1
        track["explore"] = initial_factor(settings)
        state = DriftState(
            K=np.broadcast_to(K0, (batch, m, l)).copy(),
            theta=np.concatenate([np.broadcast_to(theta0, (batch, p)), np.zeros((batch, p))], axis=1),
            mom=np.zeros((batch, 3, p, p)), cmom=np.zeros((batch, 3, p, r)), gmom=np.zeros((batch, 2, p)),
            thf=np.broadcast_to(theta0, (batch, p)).copy(), mf=np.zeros((batch, 1, p, p)),
            cf=np.zeros((batch, 1, p, r)), gf=np.zeros((batch, 1, p)), theta_init=np.broadcast_to(theta0, (batch, p)).copy(),
            track=track,
            K0=np.broadcast_to(K0, (batch, m, l)).copy(), guard=new_guard(batch))
        super().__init__(state, settings, batch)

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
