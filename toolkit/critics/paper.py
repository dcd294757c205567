"""The paper's critic as it states it: Q-learning approximation (Algorithm 1) solved online by EWRLS
(39)-(42), the exploration (43), and the impedance law (52)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.protocol import CriticKernel, register
from ..jit import records
from ..validation import (as_matrix, check_in_open_closed, check_nonnegative, check_nonnegative_int, check_positive,
                          check_symmetric_pd)
from . import ewrls
from .base import CompiledMethod
from .basis import QuadraticBasis, dimensions, h_from_theta_into, indices
from .exploration import factor as exploration_factor, initial_factor
from .guard import (GainWorkspace, fallback, fallback_report, fallback_settings, gain_workspace, holding, improve,
                    initial_gain, new_guard, report, safe_gains, watchdog)

__all__ = ["PaperState", "PaperSettings", "PaperCritic", "KERNEL"]


SCHEDULE = np.dtype([("since", np.int64), ("explore", np.float64)], align=True)
"""Per run: samples since the start or the last reset (42), and the factor of the next exploration
noise (:mod:`toolkit.critics.exploration`)."""


class PaperState(NamedTuple):
    """Per run b: the gain ``K[b]`` (m, l), the parameters ``theta[b]`` (p,) of (37), the covariance
    ``W[b]`` (p, p) of (41), the resets of (42) and the bound ``info_bound[b] >= sigma_max(W^-1)``
    (:func:`toolkit.critics.ewrls.reset`), the initial gain ``K0[b]`` and the guard's record."""

    K: np.ndarray
    theta: np.ndarray
    W: np.ndarray
    resets: np.ndarray
    info_bound: np.ndarray
    K0: np.ndarray
    guard: np.ndarray
    schedule: np.ndarray  # (B,) of SCHEDULE: samples since the start or the last reset (42), the next noise factor
    Ksafe: np.ndarray  # (B, 2, m, l): the gain known to contract and the candidate (toolkit.critics.guard.fallback)


class PaperSettings(NamedTuple):
    forgetting: float  # lambda of (39)
    rho0: float  # the reset value of (42)
    rho1: float  # the reset threshold of (42)
    gain_limit: float
    max_gain_step: float
    require_h_pd: bool
    watchdog: float
    explore_start: float  # the exploration schedule (43) of toolkit.critics.exploration: the factor in the
    explore_start_steps: int  # first explore_start_steps samples,
    explore_info: float  # at n = 0 of sqrt(1 + (info^2 - 1) / sqrt(1 + n / half)),
    explore_half: float
    explore_change: float  # in the first explore_change_steps samples after a reset (42)
    explore_change_steps: int
    fallback: bool  # the guard's fallback to a gain known to contract (toolkit.critics.guard.fallback)
    growth: float
    grow_steps: int
    fallback_hold: int
    fallback_mean: float


class PaperWorkspace(NamedTuple):
    rows: np.ndarray
    cols: np.ndarray
    z: np.ndarray
    zn: np.ndarray
    phi: np.ndarray
    Wphi: np.ndarray
    H: np.ndarray
    Wb: np.ndarray
    Lw: np.ndarray
    gw: GainWorkspace


@njit(**JIT)
def workspace(state, settings, l, m):
    d, p, _ = dimensions(l, m)
    rows, cols = indices(d)
    return PaperWorkspace(rows, cols, np.empty(d), np.empty(d), np.empty(p), np.empty(p), np.empty((d, d)),
                          np.empty((p, p)), np.empty((p, p)), gain_workspace(l, m))


@njit(**JIT)
def step(b, r0, k, eta, f, g, eta_next, st, se, ws):
    """One step of the paper's critic for run b, whose data are row ``r0`` of ``eta``, ``f``, ``eta_next``:
    the next action under the current policy, the temporal-difference target (38)-(39), one EWRLS
    step (40)-(41) on ``phi(z(k))`` with the reset (42), and the impedance law (52)."""
    if watchdog(b, k, eta, r0, eta_next, st.K, st.K0, se.watchdog, st.guard):
        return
    fallback(b, k, eta_next, r0, st.K, st.Ksafe, se, st.guard)  # a growing loop returns to a contracting gain
    lam = se.forgetting
    theta, K = st.theta, st.K
    rows, cols, z, zn, phi, Wphi = ws.rows, ws.cols, ws.z, ws.zn, ws.phi, ws.Wphi
    l = eta.shape[1]
    m = f.shape[1]
    p = rows.shape[0]
    for i in range(l):
        z[i] = eta[r0, i]  # (23) z(k) = [xi(k); u(k)]
        zn[i] = eta_next[r0, i]
    for i in range(m):
        z[l + i] = f[r0, i]
        s = 0.0
        for j in range(l):
            s -= K[b, i, j] * eta_next[r0, j]
        zn[l + i] = s  # (21)/(23) u(k+1) = v_j(xi(k+1)) = -K eta(k+1)
    target = g
    pred = 0.0
    for i in range(p):
        phi[i] = z[rows[i]] * z[cols[i]]  # (38) phi(k) = z(k) (x) z(k), distinct monomials
        target += theta[b, i] * zn[rows[i]] * zn[cols[i]]  # (39) d(k) = g + h_j(k+1)' (z(k+1) (x) z(k+1))
        pred += theta[b, i] * phi[i]
    denom = ewrls.gain(st.W, b, phi, lam, Wphi)  # (41) F = W phi / (lambda + phi' W phi)
    resid = target - pred  # (40) d - phi' theta
    phi2 = 0.0
    for i in range(p):
        theta[b, i] += Wphi[i] / denom * resid  # (40) theta += F (d - phi' theta)
        phi2 += phi[i] * phi[i]
    st.info_bound[b] = lam * st.info_bound[b] + phi2  # >= sigma_max(W^-1) after (41)
    ewrls.covariance(st.W, b, Wphi, denom, lam, ws.Wb)  # (41)
    resets = st.resets[b]
    ewrls.reset(st.W, b, ws.Wb, se.rho0, se.rho1, st.info_bound, st.resets, ws.Lw)  # (42)
    rec = st.schedule[b]
    rec.since = 0 if st.resets[b] != resets else rec.since + 1
    rec.explore = exploration_factor(rec.since, rec.since, st.resets[b] > 0, se)  # (43) the next step's factor
    h_from_theta_into(theta, b, rows, cols, ws.H)  # (37) H(k) from theta
    if not holding(st.guard, b):
        improve(b, k, ws.H, l, K, se, st.guard, ws.gw)  # (52) K = H_ff^-1 H_f_eta


@njit(**JIT)
def exploration(state, b):
    """The factor of run b's next exploration noise (:mod:`toolkit.engine.protocol`)."""
    return state.schedule[b].explore


KERNEL = register(CriticKernel("paper", PaperState, PaperSettings, step, workspace, exploration=exploration,
                               inline=False))  # called, as every other critic: inlined, its loop and per-step entry took
# 78 + 37 s to compile, called 25 + 5 s (benchmarks/compile_cost.py); the step costs 1.36 against 0.91 µs per seed-step
# (benchmarks/critic_step_cost.py paper). The paper's critic is a baseline: every new installation pays the compile.


class PaperCritic(CompiledMethod):
    """Algorithm 2 with the critic of Section III-B, step by step as written.

    At each valid transition ``eta(k), f(k) -> eta(k+1)``: the next action under the current policy,
    ``u(k+1) = -K eta(k+1)`` (``L_j(k+1)`` of (23)); the temporal-difference target
    ``d = g(k) + theta' phi(z(k+1))`` (38)-(39); one EWRLS step (40)-(41) on the regressor ``phi(z(k))``
    with the reset (42); the impedance law (52) from the new estimate: ``K = H_ff^{-1} H_f_eta``.

    Choices the paper leaves open (documented in the README): the next action in the target uses
    the policy of the estimate before the update; ``H0`` defaults to the identity (positive
    definite, as Lemma 2 asks; its gain is 0, which is stabilising because the environment
    of (53) is open-loop stable); the defaults of ``forgetting``, ``rho0``, ``rho1`` are ours.

    Parameters
    ----------
    l : int
        The dimension of ``eta = [x; p]``.
    m : int
        The dimension of the force ``f``.
    batch : int, optional
        The number of runs stepped together (1).
    forgetting : float, optional
        The forgetting factor lambda of (39)-(41), in (0, 1] (0.99).
    rho0 : float, optional
        The covariance ``W(0) = rho0 I`` and its reset value in (42) (100).
    rho1 : float, optional
        The reset threshold of (42): ``W`` is reset when its smallest singular value falls to ``rho1``
        (1e-3).
    H0 : (l+m, l+m) array_like, optional
        The initial Q-matrix ``H0`` of (37), symmetric positive definite (identity).
    gain_limit : float, optional
        The largest norm of an accepted gain (1e3); a larger one keeps the previous gain.
    require_h_pd : bool, optional
        Accept a gain only from an estimated ``H`` that is positive definite (Lemma 2) (True).
    watchdog : float, optional
        Once ``|eta|`` exceeds ``watchdog * |eta(0)|`` the run stops learning and applies ``K0`` (100).
    max_gain_step : float, optional
        The largest step of the gain towards an accepted one, relative to ``max(|K|, 1)`` (inf).
    explore_start, explore_start_steps, explore_info, explore_half, explore_change, explore_change_steps : optional
        The exploration schedule of (43) (:mod:`toolkit.critics.exploration`): the factor
        ``explore_start`` in the first ``explore_start_steps`` samples, then
        ``sqrt(1 + (explore_info^2 - 1) / sqrt(1 + n / explore_half))``, and ``explore_change`` in the
        first ``explore_change_steps`` samples after a reset (42). The defaults keep the noise as drawn.
    fallback, growth, grow_steps : optional
        The guard's fallback (:func:`toolkit.critics.guard.fallback`; off: the numbers as tuned): a state
        grown by ``growth`` over ``grow_steps`` rising steps returns the gain to the last one measured not
        to grow, held for a memory ``1 / (1 - forgetting)`` (4, 5).

    Raises
    ------
    InputError
        If a setting is out of its domain or ``H0`` is not symmetric positive definite.

    References
    ----------
    The temporal-difference target (38)-(39), the EWRLS update (40)-(41), the covariance reset (42)
    and the impedance law (52) of the paper (Section III-B, Algorithm 2).

    Examples
    --------
    >>> from toolkit import PaperCritic
    >>> critic = PaperCritic(l=2, m=1)
    >>> critic.K, critic.state.W.shape, float(critic.state.W[0, 0, 0])
    (array([[[0., 0.]]]), (1, 6, 6), 100.0)
    """

    name = "paper"
    kernel = KERNEL

    def __init__(self, l: int, m: int, batch: int = 1, *, forgetting: float = 0.99, rho0: float = 100.0,
                 rho1: float = 1e-3, H0=None, gain_limit: float = 1e3,
                 require_h_pd: bool = True, watchdog: float = 100.0, max_gain_step: float = float("inf"),
                 explore_start: float = 1.0, explore_start_steps: int = 0, explore_info: float = 1.0,
                 explore_half: float = 100.0, explore_change: float = 1.0, explore_change_steps: int = 0,
                 fallback: bool = False, growth: float = 4.0, grow_steps: int = 5):
        # the exploration schedule (43) of toolkit.critics.exploration; these defaults keep the noise as drawn
        self.basis = QuadraticBasis(l, m)
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        settings = PaperSettings(forgetting=check_in_open_closed("forgetting", forgetting, 0.0, 1.0),
                                 rho0=check_positive("rho0", rho0), rho1=check_positive("rho1", rho1),
                                 gain_limit=check_positive("gain_limit", gain_limit),
                                 max_gain_step=check_positive("max_gain_step", max_gain_step, allow_inf=True),
                                 require_h_pd=bool(require_h_pd), watchdog=check_positive("watchdog", watchdog),
                                 explore_start=check_nonnegative("explore_start", explore_start),
                                 explore_start_steps=check_nonnegative_int("explore_start_steps", explore_start_steps),
                                 explore_info=check_nonnegative("explore_info", explore_info),
                                 explore_half=check_positive("explore_half", explore_half),
                                 explore_change=check_nonnegative("explore_change", explore_change),
                                 explore_change_steps=check_nonnegative_int("explore_change_steps",
                                                                            explore_change_steps),
                                 **fallback_settings(fallback, growth, grow_steps, 1.0 / max(1.0 - forgetting, 1e-9)))
        p = self.basis.size
        K0 = initial_gain(H0, l)  # (52) for the initial model psi(0)
        schedule = records(batch, SCHEDULE)
        schedule["explore"] = initial_factor(settings)
        state = PaperState(
            K=np.broadcast_to(K0, (batch, m, l)).copy(),
            theta=np.broadcast_to(self.basis.theta_from_h(H0), (batch, p)).copy(),  # (37) theta(0) from H0
            W=np.broadcast_to(settings.rho0 * np.eye(p), (batch, p, p)).copy(),  # (42) W(0) = rho0 I
            resets=np.zeros(batch, dtype=np.int64),
            info_bound=np.full(batch, 1.0 / settings.rho0),
            K0=np.broadcast_to(K0, (batch, m, l)).copy(),
            guard=new_guard(batch),
            schedule=schedule, Ksafe=safe_gains(np.broadcast_to(K0, (batch, m, l))))
        super().__init__(state, settings, batch)

    def diagnostics(self):
        return [dict(report(self.state.guard, b, self.settings.watchdog), covariance_resets=int(self.state.resets[b]),
                     **(fallback_report(self.state.guard, b) if self.settings.fallback else {}))
                for b in range(self.batch)]
