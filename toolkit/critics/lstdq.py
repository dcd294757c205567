"""The improved critic: exponentially weighted LSTD-Q with policy iteration at every step."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import INLINE, JIT
from ..engine.linalg import solve
from ..engine.protocol import CriticKernel, register
from ..validation import as_matrix, check_in_open_closed, check_nonnegative, check_positive, check_symmetric_pd
from .base import CompiledMethod
from .basis import QuadraticBasis, dimensions, h_from_theta_into, indices, policy_map
from .guard import (GainWorkspace, fallback, fallback_report, fallback_settings, gain_workspace, holding, improve,
                    initial_gain, new_guard, report, safe_gains, watchdog)
from .lstdq_lanes import LANES

__all__ = ["LSTDQState", "LSTDQSettings", "SolveWorkspace", "solve_workspace", "add_sample", "evaluate", "LSTDQCritic", "KERNEL"]


class LSTDQState(NamedTuple):
    """Per run b: the gain ``K[b]`` (m, l), the parameters ``theta[b]`` (p,) of (37), the weighted sums
    ``mom[b]`` (1, p, p) = ``sum_i lambda^(k-i) phi_i phi_i'``, ``cmom[b]`` (1, p, r) = ``sum_i lambda^(k-i)
    phi_i chi_i'`` and ``gmom[b]`` (1, p) = ``sum_i lambda^(k-i) phi_i g_i`` (the moments a = 0 of
    :func:`evaluate`), the initial gain ``K0[b]`` and the guard's record."""

    K: np.ndarray
    theta: np.ndarray
    mom: np.ndarray
    cmom: np.ndarray
    gmom: np.ndarray
    K0: np.ndarray
    guard: np.ndarray
    Ksafe: np.ndarray  # (B, 2, m, l): the gain known to contract and the candidate (toolkit.critics.guard.fallback)


class LSTDQSettings(NamedTuple):
    forgetting: float  # lambda of (39): the memory is about 1 / (1 - lambda) samples
    reg: float  # Tikhonov weight towards the previous estimate, times trace / p
    gain_limit: float
    max_gain_step: float
    require_h_pd: bool
    watchdog: float
    fallback: bool  # the guard's fallback to a gain known to contract (toolkit.critics.guard.fallback)
    growth: float
    grow_steps: int
    fallback_hold: int
    fallback_mean: float


class SolveWorkspace(NamedTuple):
    """The linear system of :func:`evaluate`: ``A`` (s, s), ``rhs`` (s, 1) and the solve's ``M`` (s, s + 1)."""

    A: np.ndarray
    rhs: np.ndarray
    M: np.ndarray


@njit(**JIT)
def solve_workspace(size):
    return SolveWorkspace(np.empty((size, size)), np.empty((size, 1)), np.empty((size, size + 1)))


@njit(**INLINE)
def evaluate(mom, cmom, gmom, theta, b, T, drift, delta, mu, system):
    """Policy evaluation (21) in closed form for run b: the LSTD-Q fixed point of its weighted sums,
    regularised towards its previous ``theta[b]`` (overwritten on success; kept where the system is
    singular). ``mu = (mu0, mu1)`` are the Tikhonov weights of ``theta0`` and ``theta1``.

    Without the drift model (``drift`` False) it reads the moments a = 0 only, ``M0 = sum w phi phi'``
    (``mom[b, 0]`` (p, p)), ``C0 = sum w phi chi'`` (``cmom[b, 0]`` (p, r)), ``g0 = sum w phi g``
    (``gmom[b, 0]`` (p,)), and solves

    ``(M0 - C0 T' + mu0 I) theta = g0 + mu0 theta_prev``,

    ``psi = T(K) chi`` of (23) with ``T`` (p, r) of :func:`toolkit.critics.basis.policy_map`.

    With the drift model ``theta(t) = theta0 + tau(t) theta1`` (``theta[b]`` (2p,) = ``[theta0; theta1]``,
    ``tau`` in units of ``delta``; :mod:`toolkit.critics.drift`) the instruments are ``[phi; tau phi]``
    and the moments ``M_a = sum w tau^a phi phi'``, ``C_a``, ``g_a`` (a = 0, 1, 2):
    ``sum w [phi; tau phi] [phi - psi; tau phi - (tau + delta) psi]' theta = sum w [phi; tau phi] g``, so
    ``A00 = M0 - C0 T'``, ``A01 = M1 - (C1 + delta C0) T'``, ``A10 = M1 - C1 T'``, ``A11 = M2 - (C2 + delta C1) T'``.
    ``system`` is a :class:`SolveWorkspace` of size p (2p with the drift model).
    """
    A, rhs = system.A, system.rhs
    mu0, mu1 = mu
    p = mom.shape[2]
    r = cmom.shape[3]
    for a in range(p):
        for i in range(p):
            s00 = mom[b, 0, a, i]
            for j in range(r):
                s00 -= cmom[b, 0, a, j] * T[i, j]  # (21)/(38) sum w phi (phi - psi)'
            A[a, i] = s00
            if drift:
                s01 = mom[b, 1, a, i]
                s10 = mom[b, 1, a, i]
                s11 = mom[b, 2, a, i]
                for j in range(r):
                    t = T[i, j]
                    s01 -= (cmom[b, 1, a, j] + delta * cmom[b, 0, a, j]) * t  # psi at tau + delta
                    s10 -= cmom[b, 1, a, j] * t
                    s11 -= (cmom[b, 2, a, j] + delta * cmom[b, 1, a, j]) * t
                A[a, p + i] = s01
                A[p + a, i] = s10
                A[p + a, p + i] = s11
        A[a, a] += mu0  # Tikhonov towards the previous estimate (stabilised forgetting)
        rhs[a, 0] = gmom[b, 0, a] + mu0 * theta[b, a]  # sum w phi g
        if drift:
            A[p + a, p + a] += mu1
            rhs[p + a, 0] = gmom[b, 1, a] + mu1 * theta[b, p + a]  # sum w tau phi g
    if solve(A, rhs, rhs, system.M):  # (21)
        for a in range(A.shape[0]):
            theta[b, a] = rhs[a, 0]


@njit(**INLINE)
def add_sample(mom, cmom, gmom, b, phi, chi, g, w):
    """The sample ``(phi(z(k)), chi(eta(k+1)), g(k))`` enters run b's sums of :func:`evaluate` at weight
    ``w`` (at ``tau = 0``: the moments a = 0): ``M0 += w phi phi'``, ``C0 += w phi chi'``, ``g0 += w phi g``."""
    p = phi.shape[0]
    r = chi.shape[0]
    for a in range(p):
        wa = w * phi[a]
        for j in range(p):
            mom[b, 0, a, j] += wa * phi[j]  # sum w phi phi'
        for j in range(r):
            cmom[b, 0, a, j] += wa * chi[j]  # sum w phi chi(eta(k+1))'
        gmom[b, 0, a] += wa * g  # sum w phi g, g of (51)


class LSTDQWorkspace(NamedTuple):
    rows: np.ndarray
    cols: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    chi: np.ndarray
    system: SolveWorkspace
    M: np.ndarray
    H: np.ndarray
    T: np.ndarray
    gw: GainWorkspace


@njit(**JIT)
def workspace(state, settings, l, m):
    d, p, r = dimensions(l, m)
    rows, cols = indices(d)
    return LSTDQWorkspace(rows, cols, np.empty(d), np.empty(p), np.empty(r), solve_workspace(p), np.zeros((d, l)),
                          np.empty((d, d)), np.empty((p, r)), gain_workspace(l, m))


@njit(**JIT)
def step(b, r0, k, eta, f, g, eta_next, st, se, ws):
    """One step of the exponentially weighted LSTD-Q critic for run b, whose data are row ``r0`` of
    ``eta``, ``f``, ``eta_next``: the weighted sums, policy evaluation (21) in closed form
    (:func:`evaluate`), and policy improvement (22)/(52)."""
    if watchdog(b, k, eta, r0, eta_next, st.K, st.K0, se.watchdog, st.guard):
        return
    fallback(b, k, eta_next, r0, st.K, st.Ksafe, se, st.guard)  # a growing loop returns to a contracting gain
    lam, reg = se.forgetting, se.reg
    mom, cmom, gmom, K = st.mom, st.cmom, st.gmom, st.K
    rows, cols, z, phi, chi, T = ws.rows, ws.cols, ws.z, ws.phi, ws.chi, ws.T
    l = eta.shape[1]
    m = f.shape[1]
    p = rows.shape[0]
    r = T.shape[1]
    for i in range(l):
        z[i] = eta[r0, i]  # (23) z(k) = [xi(k); u(k)]
    for i in range(m):
        z[l + i] = f[r0, i]
    for i in range(p):
        phi[i] = z[rows[i]] * z[cols[i]]  # (38) phi(k), distinct monomials
    j = 0
    for c in range(l):
        for e in range(c, l):
            chi[j] = eta_next[r0, c] * eta_next[r0, e]  # monomials of eta(k+1): psi = T(K) chi
            j += 1
    for a in range(p):
        for j in range(p):
            mom[b, 0, a, j] *= lam  # (39) exponential weighting lambda^(k-i)
        for j in range(r):
            cmom[b, 0, a, j] *= lam
        gmom[b, 0, a] *= lam
    add_sample(mom, cmom, gmom, b, phi, chi, g, 1.0)  # the sums of (21)
    policy_map(K, b, rows, cols, ws.M, T)  # (23) T(K), M = [I; -K]: z(k+1) = M eta(k+1)
    trace = 0.0
    for a in range(p):
        trace += mom[b, 0, a, a]
    mu = reg * trace / p + 1e-300
    evaluate(mom, cmom, gmom, st.theta, b, T, False, 0.0, (mu, 0.0), ws.system)  # (21) policy evaluation in closed form
    h_from_theta_into(st.theta, b, rows, cols, ws.H)  # (37) H from theta
    if not holding(st.guard, b):
        improve(b, k, ws.H, l, K, se, st.guard, ws.gw)  # (22)/(52) K = H_ff^-1 H_f_eta


KERNEL = register(CriticKernel("lstdq", LSTDQState, LSTDQSettings, step, workspace, soa=LANES,
                               inline=False))  # called, not inlined (its ensemble runs in lanes): 72 s less compile
# for the per-run drivers (the traced loop, the fallback's ensemble, the per-step entry), which pay 10-30 % per step


class LSTDQCritic(CompiledMethod):
    r"""Exponentially weighted least-squares temporal-difference Q-learning (LSTD-Q) with policy iteration.

    The paper's critic fits ``theta`` to targets that contain its own previous estimate, so each
    sample moves it one value-iteration step at most. LSTD-Q (Bradtke & Barto 1996; Lagoudakis &
    Parr 2003; for LQR Tu & Recht 2018, Krauth, Tu & Recht 2019) instead solves policy evaluation
    (21) in closed form: the exponentially weighted least-squares fixed point

    .. math::
        \sum_i \lambda^{k-i} \phi_i (\phi_i - \psi_i(K))^T \theta = \sum_i \lambda^{k-i} \phi_i g_i,
        \qquad \psi_i(K) = \phi([\eta_{i+1}; -K \eta_{i+1}])

    The next-step features are linear in the monomials ``chi`` of ``eta(i+1)`` (its ``l(l+1)/2``
    products ``eta_c eta_e``, c <= e) for any policy K (``psi_i = T(K) chi_i``), so three running sums
    (``sum phi phi'``, ``sum phi chi'``, ``sum phi g``) re-evaluate *all* the weighted past data under the
    current policy at every step. Each step then does one policy evaluation (a (size x size) solve)
    and one improvement (52): policy iteration with one iteration per sample, which converges
    quadratically where the paper's scheme converges linearly. Tikhonov regularisation
    ``reg * trace/size`` pulls the solution towards the previous estimate in directions the data do
    not excite (``p -> 0``).

    Parameters
    ----------
    l : int
        The dimension of ``eta = [x; p]``.
    m : int
        The dimension of the force ``f``.
    batch : int, optional
        The number of runs stepped together (1).
    forgetting : float, optional
        The forgetting factor lambda of (39) (0.9): the memory is about ``1/(1 - lambda)`` samples;
        there is no measurement noise in (1), so the estimate of a frozen system is exact once the
        data excite every monomial, and the memory trades lag behind a changing environment against
        excitation of ``p``.
    reg : float, optional
        The Tikhonov weight towards the previous estimate, times ``trace / size`` (1e-6).
    H0 : (l+m, l+m) array_like, optional
        The initial Q-matrix of (37) (identity).
    gain_limit : float, optional
        The largest norm of an accepted gain (1e3); a larger one keeps the previous gain.
    require_h_pd : bool, optional
        Accept a gain only from an estimated ``H`` that is positive definite (Lemma 2) (True).
    watchdog : float, optional
        Once ``|eta|`` exceeds ``watchdog * |eta(0)|`` the run stops learning and applies ``K0`` (100).
    max_gain_step : float, optional
        The largest step of the gain towards an accepted one, relative to ``max(|K|, 1)`` (0.5).
    fallback, growth, grow_steps : optional
        The guard's fallback (:func:`toolkit.critics.guard.fallback`; off: the numbers of the critic as
        calibrated): a state grown by ``growth`` over ``grow_steps`` rising steps returns the gain to the
        last one measured not to grow, held for a memory (4, 5).

    Raises
    ------
    InputError
        If a setting is out of its domain or ``H0`` is not symmetric positive definite.

    References
    ----------
    Policy evaluation (21) and improvement (22) with the impedance law (52) of the paper (Section
    III-B); the weights lambda of (39).

    Examples
    --------
    >>> from toolkit import LSTDQCritic
    >>> critic = LSTDQCritic(l=2, m=1, batch=3, forgetting=0.95)
    >>> critic.K.shape, critic.settings.forgetting
    ((3, 1, 2), 0.95)
    """

    name = "lstdq"
    kernel = KERNEL

    def __init__(self, l: int, m: int, batch: int = 1, *, forgetting: float = 0.9, reg: float = 1e-6,
                 H0=None, gain_limit: float = 1e3,
                 require_h_pd: bool = True, watchdog: float = 100.0, max_gain_step: float = 0.5,
                 fallback: bool = False, growth: float = 4.0, grow_steps: int = 5):
        self.basis = QuadraticBasis(l, m)
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        settings = LSTDQSettings(forgetting=check_in_open_closed("forgetting", forgetting, 0.0, 1.0),
                                 reg=check_nonnegative("reg", reg), gain_limit=check_positive("gain_limit", gain_limit),
                                 max_gain_step=check_positive("max_gain_step", max_gain_step, allow_inf=True),
                                 require_h_pd=bool(require_h_pd), watchdog=check_positive("watchdog", watchdog),
                                 **fallback_settings(fallback, growth, grow_steps, 1.0 / max(1.0 - forgetting, 1e-9)))
        p = self.basis.size
        K0 = initial_gain(H0, l)  # (52) for the initial model
        state = LSTDQState(
            K=np.broadcast_to(K0, (batch, m, l)).copy(),
            theta=np.broadcast_to(self.basis.theta_from_h(H0), (batch, p)).copy(),  # (37) theta(0) from H0
            mom=np.zeros((batch, 1, p, p)), cmom=np.zeros((batch, 1, p, l * (l + 1) // 2)),
            gmom=np.zeros((batch, 1, p)),
            K0=np.broadcast_to(K0, (batch, m, l)).copy(),
            guard=new_guard(batch), Ksafe=safe_gains(np.broadcast_to(K0, (batch, m, l))))
        super().__init__(state, settings, batch)

    @property
    def theta(self) -> np.ndarray:
        return self.state.theta

    def diagnostics(self):
        return [dict(report(self.state.guard, b, self.settings.watchdog),
                     **(fallback_report(self.state.guard, b) if self.settings.fallback else {}))
                for b in range(self.batch)]
