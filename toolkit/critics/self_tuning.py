"""The self-tuning critic: drift LSTD-Q whose settings are a memory, a target accuracy, an exploration
budget and a false-alarm rate; everything else is derived from the data and the weights.

The estimator is the drift critic's (:mod:`toolkit.critics.drift_estimator`): the Q-parameters linear in
time over the memory, ``theta(t) = theta0 + tau(t) theta1``, exponentially weighted (39) LSTD-Q
policy evaluation (21) in closed form and the gain (22)/(52) through the shared guard
(:mod:`toolkit.critics.guard`). What is new is how it decides:

* memory: ``lambda = 1 - 1/memory`` of (39), ``memory`` in samples: the time over which the environment
  may be taken as linear in time (the drift model), the same on one axis and on two (the lag of the window
  is a matter of time, not of the regressor's size: docs/studies/self-tuning.md, section 17);
* per-sample weight ``w = (|z|^2 + w_eps)^-2``: the residual of a quadratic form scales with ``|z|^2``,
  so ``w res^2`` is the squared residual per unit of excitation, the same size for every sample
  (homoscedastic least squares);
* exploration from what the critic does not know, the relative standard error ``se_rel`` of its gain K1
  (:func:`toolkit.critics.self_tuning_checks.relative_gain_error`): the information of (21) grows with the
  excitation's power, so the factor that brings ``se_rel`` to ``accuracy`` is the present one times
  ``se_rel / accuracy``; the critic moves its factor halfway (geometrically) there each time it
  re-estimates, between 1 (the run's sigma, the floor) and ``explore_max`` (the budget);
* a change test with a chosen false-alarm rate, a one-sided CUSUM of the standardised log TD residual
  (:mod:`toolkit.critics.self_tuning_checks` has its threshold); on an alarm the sums are reset
  (covariance resetting, as (42) does for EWRLS), theta restarts from H0 and the exploration from its budget;
* a fallback that never keeps a destabilising gain, the guard's (:func:`toolkit.critics.guard.fallback`,
  whose module has the rule), its hold ``memory`` samples; the critic explores at its budget after every
  trip, and the guard's watchdog (``K0`` for good) stays as the last resort;
* the first gain after p samples, not 2p: until the window holds the drift model's 2p unknowns, theta1 is
  held at 0 (the frozen model's p unknowns; a Tikhonov weight :data:`FROZEN_WEIGHT`), so a learner that
  starts from ``K0`` (or restarts after a change) waits as few steps as the frozen Q-function allows;
* discount annealing (Perdomo et al., 2021; :mod:`toolkit.critics.discount`) where no gain is known to
  contract: after a fallback trip with no gain known to contract, or a gain step refused by ``h_test``
  while the loop's energy grows, (21) evaluates the gain discounted so that the measured loop contracts,
  and undiscounted again once the fallback certifies a gain that contracts;
* prequential model selection (``select``): the frozen model (theta1 = 0, p unknowns) is evaluated on the
  same window beside the drift model, each model's a-priori TD residual of every sample (before the sample
  enters the sums) is scored by a running mean of ``w res^2`` over the memory, and the gain step (52),
  its Lemma 2 test and the standard error follow the model with the smaller score (the frozen one until
  the window holds the drift model's 2p samples). Where the environment varies slowly the drift model's p
  extra unknowns only add noise; where it varies fast the frozen model lags: the data say which;
* an option, off: a gain the data cannot vouch for is withdrawn (``withdraw``): when ``h_test`` has refused
  every gain step for ``memory`` samples under a gain the guard has not certified to contract, the gain
  returns to the one it certified, if within five memories (the growth monitor's horizon). A loop that diverges by a percent a
  step is too slow for the growth monitor, and a refused estimate cannot correct the gain;
* Lemma 2 where the gain and the data determine H (``h_test``): the ``[x; f]`` block of H positive
  definite (the invariant subspace p = 0, whose gain K1 alone decides stability) and H positive definite
  on the directions of z the window excites; the p rows, excited only while the decaying reference is,
  leave the whole H indefinite on most steps of two coupled axes while the gain is right.

Every quantity compared with another is a ratio of the same units (``w res^2`` against its own
running scale, ``se_rel`` relative to ``|K1|``), so multiplying S and R by one factor scales theta
and leaves every decision, hence K, unchanged: only S1/R1 matters.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.protocol import CriticKernel, register
from ..errors import InputError
from ..jit import records
from ..validation import as_matrix, check_in_open_closed, check_nonnegative_int, check_positive, check_range, \
    check_symmetric_pd
from .base import CompiledMethod
from .basis import QuadraticBasis, dimensions, h_at, indices, policy_map
from .discount import anneal, discount_map, discount_to_growth
from .drift_estimator import age_window, held_from, improve_at, restart_window
from .guard import (GainWorkspace, fallback, fallback_report, fallback_settings, gain_workspace, holding, initial_gain,
                    new_guard, report, safe_gains, watchdog)
from .lstdq import SolveWorkspace, add_sample, evaluate, solve_workspace
from .self_tuning_checks import (H_EXCITED, H_FULL, H_INPUTS, H_TESTS, change_test, cusum_threshold, excited_basis,
                                 excited_definite, refuse_gain, regulator_definite, relative_gain_error, withdraw_gain)

__all__ = ["TRACK", "FROZEN_WEIGHT", "SelfTuningState", "SelfTuningSettings", "SelfTuningCritic", "KERNEL"]

TRACK = np.dtype([("last_k", np.int64), ("since", np.int64), ("after_retrigger", np.int64), ("changes", np.int64),
                  ("first_change", np.int64), ("last_change", np.int64), ("cd_n", np.int64),
                  ("cusum", np.float64), ("lmean", np.float64), ("lvar", np.float64), ("s2", np.float64),
                  ("explore", np.float64), ("se_rel", np.float64), ("exc_p", np.float64), ("exc_x", np.float64),
                  ("h_rejected", np.int64), ("lgrow", np.float64), ("gamma", np.float64),
                  ("certified_seen", np.int64), ("discounted", np.int64),
                  ("score_drift", np.float64), ("score_frozen", np.float64), ("drift_steps", np.int64),
                  ("first_gain", np.int64), ("refused_streak", np.int64), ("withdrawn", np.int64)],
                 align=True)
"""Per run: the last step learned from, samples since the start or the last change, since the last
re-trigger of (46); the change test's alarms (count, first, last step), its sample count, statistic,
running mean and variance of the log residual; the residual variance ``s2``; the exploration factor
of the next step, the gain's relative standard error; the window's excitation of p and of x (K2 is
held while p is unexcited); the gain steps refused by ``h_test``; the measured growth of ``log |eta|^2``
per step (mean over ``grow_steps``), the discount of policy evaluation (1 but after a fallback trip with no
gain known to contract or a refused gain step while the loop grows), the guard's certifications seen,
the steps evaluated with a discount; the prequential scores of the drift and the frozen model (the running
mean of ``w res^2``, each model's a-priori TD residual) and the steps whose gain followed the drift model;
the step of the first gain step taken (-1: none yet); the gain steps refused in a row and the gains withdrawn.
The fallback's record is the guard's."""

class SelfTuningState(NamedTuple):
    """Per run b: the gain ``K[b]``, ``theta[b]`` (2p,) = ``[theta0; theta1]``, the moments ``mom`` (3, p, p),
    ``cmom`` (3, p, r), ``gmom`` (2, p) of the drift estimator, ``theta_init`` (37) of H0, ``track``
    (:data:`TRACK`), the initial gain ``K0``, the guard and the fallback's gains ``Ksafe`` (2, m, l) (the gain
    known to contract and the candidate, :func:`toolkit.critics.guard.fallback`)."""

    K: np.ndarray
    theta: np.ndarray
    mom: np.ndarray
    cmom: np.ndarray
    gmom: np.ndarray
    theta_init: np.ndarray
    track: np.ndarray
    K0: np.ndarray
    guard: np.ndarray
    Ksafe: np.ndarray
    zmom: np.ndarray  # (B, d, d): sum lambda^i w z z' over the window, the directions the data excite
    theta_f: np.ndarray  # (B, 2p): the frozen model's theta0 (theta1 = 0) on the same window, for the selection


class SelfTuningSettings(NamedTuple):
    n: int  # the dimension of x: columns n.. of K are K2 (from the problem)
    forgetting: float  # lambda = 1 - 1/memory of (39)
    accuracy: float  # target relative standard error of K1
    explore_max: float  # the exploration budget: the largest factor of the run's sigma
    explore_min: float  # the smallest factor of the run's sigma
    cd_threshold: float  # CUSUM threshold h for the chosen false-alarm rate
    cd_reference: float  # CUSUM reference k (standard deviations)
    cd_forgetting: float  # forgetting of the log residual's running mean and variance
    cd_warm: int  # samples after the start / a change before the test may fire
    cd_skip: int  # samples after a re-trigger of (46) left out of the test
    first_improve: int  # samples before the first improvement: p (the frozen model's unknowns) or 2p
    drift_from: int  # samples before theta1 is estimated (2p, the drift model's unknowns); held at 0 before
    se_every: int  # samples between two estimates of the standard error
    w_eps: float
    reg: float
    reg_drift: float
    k2_hold: float
    gain_limit: float
    max_gain_step: float
    require_h_pd: bool
    watchdog: float
    fallback: bool  # the guard's fallback (toolkit.critics.guard.fallback): on
    growth: float  # the factor of a rise of |eta| that counts as geometric growth
    grow_steps: int  # ... over at least this many consecutive rising steps
    fallback_hold: int  # samples the fallback holds the safe gain (memory)
    fallback_mean: float  # forgetting of the monitor's reference mean (five memories)
    h_test: int  # what (52) requires positive definite: an index of H_TESTS
    excited_tol: float  # the relative eigenvalue of zmom below which a direction of z is unexcited
    discount: bool  # discount annealing: a trip with no gain known to contract, or a refusal while the loop grows
    select: bool  # the gain from the model (drift or frozen) whose a-priori residuals are smaller
    select_forgetting: float  # forgetting of the two models' prequential scores
    withdraw: bool  # a gain never certified to contract, under which every step is refused for a memory, withdrawn


class SelfTuningWorkspace(NamedTuple):
    rows: np.ndarray
    cols: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    chi: np.ndarray
    T: np.ndarray
    Mp: np.ndarray
    system: SolveWorkspace  # policy evaluation (21) of the drift model: 2p unknowns
    A1: np.ndarray  # the standard error of K1: A = M0 - C0 T(K)' (p, p)
    Y: np.ndarray
    Z: np.ndarray
    Ms: np.ndarray
    G: np.ndarray
    Hinv: np.ndarray
    H: np.ndarray
    gw: GainWorkspace
    Hs: np.ndarray  # (d, d): the block of H that h_test checks, its Cholesky factor, the excited directions
    Ls: np.ndarray
    U: np.ndarray
    frozen: SolveWorkspace  # policy evaluation (21) of the frozen model: p unknowns


FROZEN_WEIGHT = 1e8
"""The Tikhonov weight of theta1 (relative to ``trace(M0)/p``) while the window holds fewer samples than the
drift model's 2p unknowns: theta1 stays at 0 (its value from the start or the restart), the frozen model."""


@njit(**JIT)
def workspace(state, settings, l, m):
    d, p, r = dimensions(l, m)
    rows, cols = indices(d)
    return SelfTuningWorkspace(rows, cols, np.empty(d), np.empty(p), np.empty(r), np.empty((p, r)), np.zeros((d, l)),
                               solve_workspace(2 * p), np.empty((p, p)), np.empty((p, p)), np.empty((p, p)),
                               np.empty((p, 2 * p)), np.empty((p, m, l)), np.empty((m, m)), np.empty((d, d)),
                               gain_workspace(l, m), np.empty((d, d)), np.empty((d, d)),
                               np.empty((d, d)), solve_workspace(p))


@njit(**JIT)
def step(b, r0, k, eta, f, g, eta_next, st, se, ws):
    """One step of the self-tuning critic for run b (row ``r0`` of the data): the window moved to step k,
    the growth monitor and its fallback, the change test, the sample added, policy iteration (21)-(22)
    on the drift model, the gain's standard error and the exploration factor of step k+1."""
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
    K = st.K
    theta, mom, cmom = st.theta[b], st.mom[b], st.cmom[b]
    rec = st.track[b]
    # --- time: every step since the last sample ages the window (39) ---------------------------------
    gap = 1 if rec.last_k < 0 else k - rec.last_k
    if gap > 1 or rec.last_k < 0:  # a re-trigger of (46) (or the start)
        rec.after_retrigger = 0
    rec.last_k = k
    for _ in range(gap):
        age_window(st.theta, st.mom, st.cmom, st.gmom, b, lam, True)  # (39) and the drift model's anchor
        st.zmom[b] *= lam
    # --- the fallback: geometric growth returns to the last gain known to contract ---------------------
    tripped = fallback(b, k, eta_next, r0, K, st.Ksafe, se, st.guard)
    if tripped > 0:
        rec.explore = se.explore_max
    if se.discount:  # discount annealing: a loop that grows with no gain known to contract
        anneal(rec, eta, eta_next, r0, gap, tripped, st.guard[b].certified, se.grow_steps)
    # --- the sample ----------------------------------------------------------------------------------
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
    w = 1.0 / ((z2 + se.w_eps) * (z2 + se.w_eps))  # the residual per unit of excitation
    # --- the a-priori TD residual (38) and the change test ---------------------------------------------
    policy_map(K, b, rows, cols, ws.Mp, T)
    theta_f = st.theta_f[b]
    res = -g
    res_f = -g
    for i in range(p):
        psi_i = 0.0
        for jj in range(r):
            psi_i += T[i, jj] * chi[jj]
        res += phi[i] * theta[i] - psi_i * (theta[i] + delta * theta[p + i])  # phi' theta(k) - g - psi' theta(k+1)
        res_f += (phi[i] - psi_i) * theta_f[i]  # the frozen model: theta(k+1) = theta(k)
    rn2 = w * res * res
    rn2_g = rn2  # the residual of the model the gain follows
    if se.select:  # prequential: each model's a-priori residual, before the sample enters its sums
        cs = se.select_forgetting
        rn2_f = w * res_f * res_f
        rec.score_drift = rn2 if rec.since == 0 else cs * rec.score_drift + (1.0 - cs) * rn2
        rec.score_frozen = rn2_f if rec.since == 0 else cs * rec.score_frozen + (1.0 - cs) * rn2_f
        if not (rec.since > se.drift_from and rec.score_drift < rec.score_frozen):
            rn2_g = rn2_f
    if change_test(rec, rn2, k, se):  # covariance resetting: the sums emptied, theta0 from H0, no drift
        restart_window(st.theta, st.mom, st.cmom, st.gmom, st.theta_init, b)
        st.zmom[b, :, :] = 0.0
        for i in range(p):
            theta_f[i] = st.theta_init[b, i]
    rec.s2 = rn2_g if rec.since == 0 else lam * rec.s2 + delta * rn2_g  # the residual variance over the memory
    # --- the sums: the sample enters at tau = 0 ------------------------------------------------------
    add_sample(st.mom, st.cmom, st.gmom, b, phi, chi, g, w)  # the sums of (21)
    zmom = st.zmom[b]
    for i in range(l + m):
        for j in range(l + m):
            zmom[i, j] += w * z[i] * z[j]  # the excited directions of z
    hold_from = held_from(rec, eta, r0, n, lam, w, se.k2_hold)  # K2 held while p is unexcited
    rec.since += 1
    # --- policy iteration (21)-(22) on the drift model --------------------------------------------------
    trace = 0.0
    for a in range(p):
        trace += mom[0, a, a]
    mu0 = se.reg * trace / p + 1e-300
    mu1 = se.reg_drift * trace / p + 1e-300
    if rec.since < se.drift_from:  # too few samples for 2p unknowns: the frozen model, theta1 held at 0
        mu1 = FROZEN_WEIGHT * trace / p + 1e-300
    held = holding(st.guard, b)
    can_improve = rec.since >= se.first_improve and not held
    excited = -1  # the excited directions of this step's window, once needed
    if rec.gamma < 1.0:
        rec.discounted += 1
    # the model the gain follows: the drift model once it is estimated, unless the frozen one predicts better
    use_drift = not se.select or (rec.since > se.drift_from and rec.score_drift < rec.score_frozen)
    theta_g = theta if use_drift else theta_f
    tau_g = delta if use_drift else 0.0
    if use_drift and can_improve:
        rec.drift_steps += 1
    for sw in range(2):
        if sw > 0:
            policy_map(K, b, rows, cols, ws.Mp, T)
        if rec.gamma < 1.0:  # the discounted Q-function of K: psi = gamma T(K) chi
            discount_map(T, rec.gamma)
        evaluate(st.mom, st.cmom, st.gmom, st.theta, b, T, True, delta, (mu0, mu1), ws.system)  # (21)
        if se.select:  # (21) of the frozen model on the same window
            evaluate(st.mom, st.cmom, st.gmom, st.theta_f, b, T, False, delta, (mu0, 0.0), ws.frozen)
        if not can_improve:
            break
        if se.h_test > H_INPUTS:  # Lemma 2 on the part of H the gain and the data determine
            h_at(theta_g, tau_g, p, rows, cols, ws.H)
            definite = se.h_test == H_EXCITED or regulator_definite(ws.H, l, n, ws.Hs, ws.Ls)
            if definite and se.h_test >= H_EXCITED:
                if excited < 0:
                    excited = excited_basis(zmom, se.excited_tol, ws.U)
                definite = excited_definite(ws.H, ws.U, excited, ws.Hs, ws.Ls)
            if not definite:
                refuse_gain(st.guard, b, k)
                rec.h_rejected += 1
                rec.refused_streak += 1
                if se.withdraw:
                    withdraw_gain(rec, st.guard, b, k, K, st.Ksafe, se.fallback_hold)
                if se.discount and rec.lgrow > 0.0:  # refused while the loop grows: K's Q-function may not exist
                    discount_to_growth(rec)
                break
        rec.refused_streak = 0
        dk = improve_at(b, k, theta_g, tau_g, hold_from, l, K, se, st.guard, ws)  # (22)/(52) at theta(k+1)
        if dk > 0.0 and rec.first_gain < 0:  # the first gain step taken (a diagnostic)
            rec.first_gain = k
        if dk < 1e-3:
            break
    # --- exploration (43) from the gain's standard error -----------------------------------------------
    if rec.since >= se.first_improve and rec.since % se.se_every == 0:
        policy_map(K, b, rows, cols, ws.Mp, T)
        se_rel = relative_gain_error(b, theta_g, mom, cmom, K, n, l, lam, rec.s2, ws)
        rec.se_rel = se_rel
        if not held:
            target = se.explore_max if not np.isfinite(se_rel) else rec.explore * se_rel / se.accuracy
            rec.explore = min(se.explore_max, max(se.explore_min, math.sqrt(rec.explore * min(target, se.explore_max))))


@njit(**JIT)
def exploration(state, b):
    """The factor of run b's next exploration noise (:mod:`toolkit.engine.protocol`)."""
    return state.track[b].explore


KERNEL = register(CriticKernel("self-tuning", SelfTuningState, SelfTuningSettings, step, workspace,
                               exploration=exploration, inline=False))  # called: a short compile of the driver


class SelfTuningCritic(CompiledMethod):
    """Drift LSTD-Q (:class:`toolkit.critics.drift.DriftCritic`'s estimator) whose settings a user can reason
    about; the module docstring has the equations.

    Derived, not set (``M = memory`` samples): ``first_improve = p`` (the unknowns of the
    frozen model of (21); theta1 is estimated from ``2p`` samples on), the fallback's hold ``M``, the change test's running scale over ``5 M``
    samples, its warm-up ``max(5 M, 4p)`` (the initial learning transient), the samples it leaves out
    after a re-trigger of (46) ``M`` (the window has to see the new reference first), the standard error
    re-estimated every ``p`` samples.

    Parameters
    ----------
    l, m, n : int
        The dimensions of ``eta = [x; p]``, of ``f`` and of ``x`` (the columns ``n ..`` of K are K2).
    batch : int, optional
        The number of runs stepped together (1).
    memory : float, optional
        The window of (39) in samples, ``lambda = 1 - 1/memory`` (6: ablation on tuning family seeds 12-17,
        one axis and two coupled axes, and Section IV tuning seeds; docs/studies/self-tuning.md, section 17).
        Until the ninth version it was in units of the regressor's size ``p = d(d+1)/2``: 6 samples on
        one axis, 21 on two.
    accuracy : float, optional
        The relative standard error of K1 the exploration aims at (0.005: half the K1 median gate).
    explore_max : float, optional
        The exploration budget: the largest factor of the run's noise sigma (5).
    explore_min : float, optional
        The floor of that factor (1: the run's sigma; lower floors passed fewer tuning tasks,
        docs/studies/self-tuning.md, section 11).
    false_alarm : float, optional
        The change test's nominal false-alarm rate per sample; the CUSUM threshold follows (1e-10). The
        residual is not the Gaussian of Siegmund's approximation: at a nominal 1e-6 the change test fired
        on (53), which has no abrupt change, about 27 times as often (docs/studies/self-tuning.md,
        section 14).
    growth, grow_steps : optional
        A rise of ``|eta|`` by ``growth`` over ``grow_steps`` rising steps sends the loop back to its last
        contracting gain (4, 5: false trips against detection delay).
    w_eps, reg, reg_drift, k2_hold : float, optional
        The sample weight ``(|z|^2 + w_eps)^-2``, the Tikhonov weights of theta0 and theta1 relative to
        ``trace(M0)/p``, and the excitation ratio under which K2 is held (as ``drift``'s). ``reg_drift``
        (1e-6) only makes the drift model's solve well posed where the window does not determine theta1:
        drift's calibrated 5.912e-4 carried theta1 from the past and made the estimate lag a fast
        environment (docs/studies/self-tuning.md, section 12).
    H0 : (l+m, l+m) array_like, optional
        The prior of the Q-function (37) (identity), also the restart after a detected change.
    gain_limit, require_h_pd, watchdog, max_gain_step : optional
        The guard of the gain step (52), as every critic's; the watchdog (1e4) is the last resort only.
        ``require_h_pd=False`` asks only H_ff positive definite (``h_test`` 1).
    h_test : int, optional
        What (52) requires positive definite, an index of ``H_TESTS`` (``full``, ``inputs``, ``regulator``,
        ``excited``, ``regulator-excited``): 4, the last (docs/studies/self-tuning.md, section 10).
    excited_tol : float, optional
        The eigenvalue of ``sum lambda^i w z z'``, relative to its largest, below which a direction of z
        counts as unexcited (1e-4).
    frozen_start : bool, optional
        The first gain after p samples with theta1 held at 0 until 2p (True); False waits for 2p samples
        (the second and third versions of the study).
    discount : bool, optional
        Discount annealing after a fallback trip with no gain known to contract, or a gain step refused
        by ``h_test`` while the measured loop grows (True).
    select : bool, optional
        The gain from the model, drift or frozen, whose a-priori TD residuals are the smaller (prequential
        model selection; True). The frozen model (theta1 = 0, p unknowns) is evaluated on the same window;
        False follows the drift model always (the seventh version of the study).
    select_memory : float, optional
        The memory of the two models' scores (running means of ``w res^2``) in units of ``memory`` (1: the
        estimator's own; docs/studies/self-tuning.md, section 15).
    withdraw : bool, optional
        A gain never certified to contract, under which ``h_test`` refuses every step for a memory of
        samples, is withdrawn: the gain returns to the guard's gain known to contract, when that was
        certified within five memories (False: on family seed 210 it leaves no task unstable for more than 20
        steps, against 2, but one Section IV judging seed at S1 = 0.5 then fails its K1 p95 gate;
        docs/studies/self-tuning.md, section 18).

    Raises
    ------
    InputError
        A setting outside its domain, ``n >= l``, or an ``H0`` that is not symmetric positive definite.

    References
    ----------
    Policy evaluation (21), the exploration noise (43), the impedance law (52); the forgetting of (39).

    Examples
    --------
    >>> from toolkit.critics.self_tuning import SelfTuningCritic
    >>> critic = SelfTuningCritic(3, 1, 1, batch=2)
    >>> critic.K.shape, round(critic.settings.forgetting, 4)  # a memory of 6 samples
    ((2, 1, 3), 0.8333)
    """

    name = "self-tuning"
    kernel = KERNEL

    def __init__(self, l: int, m: int, n: int, batch: int = 1, *,
                 memory: float = 6.0,  # samples: docs/studies/self-tuning.md, section 17 (tuning seeds and tasks)
                 accuracy: float = 0.005,  # half the K1 median gate: docs/studies/self-tuning.md
                 explore_max: float = 5.0,  # docs/studies/self-tuning.md: ablation on family seeds 0-99
                 explore_min: float = 1.0,  # docs/studies/self-tuning.md, section 11
                 false_alarm: float = 1e-10,  # docs/studies/self-tuning.md, section 14: the nominal rate, not the realised one
                 growth: float = 4.0,  # docs/studies/self-tuning.md: false trips against detection delay
                 grow_steps: int = 5,  # docs/studies/self-tuning.md
                 w_eps: float = 1e-3,  # as drift: the prototype's 1/(|z|^2 + 1e-3)^2
                 reg: float = 1e-8,  # Tikhonov towards the previous theta0, relative to trace(M0)/p
                 reg_drift: float = 1e-6,  # docs/studies/self-tuning.md, section 12: flat from 1e-8 to 1e-5
                 k2_hold: float = 1e-3,  # as drift (docs/studies/critic11.md)
                 H0=None, gain_limit: float = 1e3, require_h_pd: bool = True, watchdog: float = 1e4,
                 max_gain_step: float = 0.5,  # the guard as every critic's; the watchdog the last resort only
                 h_test: int = 4,  # regulator-excited: docs/studies/self-tuning.md, section 10 (two coupled axes)
                 excited_tol: float = 1e-4,  # docs/studies/self-tuning.md, section 10: flat from 1e-6 to 1e-2
                 frozen_start: bool = True,  # docs/studies/self-tuning.md, section 11: the first gain after p samples
                 discount: bool = True,  # docs/studies/self-tuning.md, section 11: discount annealing
                 select: bool = True,  # docs/studies/self-tuning.md, section 15: the drift or the frozen model
                 select_memory: float = 1.0,  # in memories: docs/studies/self-tuning.md, section 15
                 withdraw: bool = False):  # docs/studies/self-tuning.md, section 18: off, a Section IV seed fails
        self.basis = QuadraticBasis(l, m)
        n = check_nonnegative_int("n", n, minimum=1)
        if n >= l:
            raise InputError(f"n: the dimension of x must be below l = {l} (eta = [x; p]), got {n}")
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        p = self.basis.size
        memory = check_range("memory", memory, 2.0, 1e8)  # in samples: at least 2
        false_alarm = check_in_open_closed("false_alarm", false_alarm, 0.0, 0.5)
        r = l * (l + 1) // 2
        settings = SelfTuningSettings(
            n=n, forgetting=1.0 - 1.0 / memory, accuracy=check_positive("accuracy", accuracy),
            explore_max=check_range("explore_max", explore_max, 1.0, 1e4),
            explore_min=check_range("explore_min", explore_min, 0.0, 1.0),
            cd_threshold=cusum_threshold(false_alarm, 1.0), cd_reference=1.0, cd_forgetting=1.0 - 1.0 / (5.0 * memory),
            cd_warm=int(max(5 * memory, 4 * p)), cd_skip=int(memory),
            first_improve=p if frozen_start else 2 * p, drift_from=2 * p if frozen_start else 0, se_every=p, w_eps=check_range("w_eps", w_eps, 0.0, 1e3),
            reg=check_range("reg", reg, 0.0, 1.0), reg_drift=check_range("reg_drift", reg_drift, 0.0, 1e3),
            k2_hold=check_range("k2_hold", k2_hold, 0.0, 1.0), gain_limit=check_positive("gain_limit", gain_limit),
            max_gain_step=check_positive("max_gain_step", max_gain_step, allow_inf=True),
            require_h_pd=bool(require_h_pd) and h_test == H_FULL, watchdog=check_positive("watchdog", watchdog),
            **fallback_settings(True, growth, grow_steps, memory),
            h_test=int(check_range("h_test", h_test, 0, len(H_TESTS) - 1, True)) if require_h_pd else H_INPUTS,
            excited_tol=check_range("excited_tol", excited_tol, 0.0, 1.0), discount=bool(discount),
            select=bool(select), select_forgetting=1.0 - 1.0 / (check_range("select_memory", select_memory, 0.5, 1e8) * memory),
            withdraw=bool(withdraw))
        K0 = initial_gain(H0, l)  # (52) for the initial model
        theta0 = self.basis.theta_from_h(H0)  # (37)
        track = records(batch, TRACK)
        track["last_k"] = -1
        track["first_change"] = track["last_change"] = -1
        track["gamma"] = 1.0
        track["first_gain"] = -1
        track["explore"] = settings.explore_max  # nothing known yet: the budget
        state = SelfTuningState(
            K=np.broadcast_to(K0, (batch, m, l)).copy(),
            theta=np.concatenate([np.broadcast_to(theta0, (batch, p)), np.zeros((batch, p))], axis=1),
            mom=np.zeros((batch, 3, p, p)), cmom=np.zeros((batch, 3, p, r)), gmom=np.zeros((batch, 2, p)),
            theta_init=np.broadcast_to(theta0, (batch, p)).copy(), track=track,
            K0=np.broadcast_to(K0, (batch, m, l)).copy(), guard=new_guard(batch),
            Ksafe=safe_gains(np.broadcast_to(K0, (batch, m, l))), zmom=np.zeros((batch, l + m, l + m)),
            theta_f=np.concatenate([np.broadcast_to(theta0, (batch, p)), np.zeros((batch, p))], axis=1))
        super().__init__(state, settings, batch)

    @property
    def theta(self) -> np.ndarray:
        """``[theta0; theta1]`` (B, 2p) of the drift model at the last step."""
        return self.state.theta

    def diagnostics(self):
        out = []
        for b in range(self.batch):
            rec = self.state.track[b]
            out.append(dict(report(self.state.guard, b, self.settings.watchdog),
                            **fallback_report(self.state.guard, b),
                            changes_detected=int(rec["changes"]),
                            first_change_step=None if rec["first_change"] < 0 else int(rec["first_change"]),
                            gain_relative_se_last=float(rec["se_rel"]),
                            h_test=H_TESTS[self.settings.h_test], h_test_rejections=int(rec["h_rejected"]),
                            exploration_factor_last=float(rec["explore"]),
                            discounted_steps=int(rec["discounted"]), drift_model_steps=int(rec["drift_steps"]),
                            first_gain_step=None if rec["first_gain"] < 0 else int(rec["first_gain"]),
                            gains_withdrawn=int(rec["withdrawn"])))
        return out
