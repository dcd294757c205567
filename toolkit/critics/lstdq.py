"""The improved critic: exponentially weighted LSTD-Q with policy iteration at every step."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.linalg import solve
from ..engine.protocol import CriticKernel, register
from ..validation import as_matrix, check_in_open_closed, check_nonnegative, check_positive, check_symmetric_pd
from .base import CompiledMethod
from .basis import QuadraticBasis, h_from_theta_into, indices, policy_map
from .guard import GainWorkspace, gain_workspace, improve, new_guard, report, watchdog

__all__ = ["LSTDQState", "LSTDQSettings", "LSTDQCritic", "KERNEL"]


class LSTDQState(NamedTuple):
    """Per run b: the gain ``K[b]`` (m, l), the parameters ``theta[b]`` (p,) of (37), the weighted sums
    ``stats[b]`` (p, p + r + 1) = ``sum_i lambda^(k-i) phi_i [phi_i', chi_i', g_i]``, the initial gain
    ``K0[b]`` and the guard's record."""

    K: np.ndarray
    theta: np.ndarray
    stats: np.ndarray
    K0: np.ndarray
    guard: np.ndarray


class LSTDQSettings(NamedTuple):
    forgetting: float  # lambda of (39): the memory is about 1 / (1 - lambda) samples
    reg: float  # Tikhonov weight towards the previous estimate, times trace / p
    gain_limit: float
    max_gain_step: float
    require_h_pd: bool
    watchdog: float


class LSTDQWorkspace(NamedTuple):
    rows: np.ndarray
    cols: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    lhs: np.ndarray
    rhs: np.ndarray
    M: np.ndarray
    H: np.ndarray
    Msolve: np.ndarray
    T: np.ndarray
    gw: GainWorkspace


@njit(**JIT)
def workspace(state, settings, l, m):
    d = l + m
    p = d * (d + 1) // 2
    r = l * (l + 1) // 2
    rows, cols = indices(d)
    return LSTDQWorkspace(rows, cols, np.empty(d), np.empty(p), np.empty((p, p)), np.empty((p, 1)), np.zeros((d, l)),
                          np.empty((d, d)), np.empty((p, p + l)), np.empty((p, r)), gain_workspace(l, m))


@njit(**JIT)
def step(b, r0, k, eta, f, g, eta_next, st, se, ws):
    """One step of the exponentially weighted LSTD-Q critic for run b, whose data are row ``r0`` of
    ``eta``, ``f``, ``eta_next``: the weighted sums, policy evaluation (21) in closed form
    ``(sum phi (phi - T(K) chi)' + mu I) theta = sum phi g + mu theta_prev`` (``psi = phi([eta+; -K eta+])
    = T(K) chi``), and policy improvement (22)/(52)."""
    if watchdog(b, k, eta, r0, eta_next, st.K, st.K0, se.watchdog, st.guard):
        return
    lam, reg = se.forgetting, se.reg
    stats, theta, K = st.stats, st.theta, st.K
    rows, cols, z, phi, lhs, rhs, M, T = ws.rows, ws.cols, ws.z, ws.phi, ws.lhs, ws.rhs, ws.M, ws.T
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
    for a in range(p):
        pa = phi[a]
        for j in range(p + r + 1):
            stats[b, a, j] *= lam  # (39) exponential weighting lambda^(k-i)
        for j in range(p):
            stats[b, a, j] += pa * phi[j]  # sum phi phi'
        j = p
        for c in range(l):
            for e in range(c, l):
                stats[b, a, j] += pa * (eta_next[r0, c] * eta_next[r0, e])  # sum phi chi(eta(k+1))'
                j += 1
        stats[b, a, p + r] += pa * g  # sum phi g, g of (51)
    policy_map(K, b, rows, cols, M, T)  # (23) T(K), M = [I; -K]: z(k+1) = M eta(k+1)
    trace = 0.0
    for a in range(p):
        trace += stats[b, a, a]
    mu = reg * trace / p + 1e-300
    for a in range(p):
        for i in range(p):
            s = stats[b, a, i]
            for j in range(r):
                s -= stats[b, a, p + j] * T[i, j]  # sum phi (phi - T(K) chi)'
            lhs[a, i] = s
        lhs[a, a] += mu
        rhs[a, 0] = stats[b, a, p + r] + mu * theta[b, a]
    if solve(lhs, rhs, rhs, ws.Msolve):  # (21) policy evaluation in closed form
        for a in range(p):
            theta[b, a] = rhs[a, 0]
    h_from_theta_into(theta, b, rows, cols, ws.H)  # (37) H from theta
    gw = ws.gw
    improve(b, k, ws.H, l, K, se.gain_limit, se.max_gain_step, se.require_h_pd, st.guard, gw.L, gw.Hff, gw.Hfx,
            ws.Msolve)  # (22)/(52) K = H_ff^-1 H_f_eta


KERNEL = register(CriticKernel("lstdq", LSTDQState, LSTDQSettings, step, workspace))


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
                 require_h_pd: bool = True, watchdog: float = 100.0, max_gain_step: float = 0.5):
        self.basis = QuadraticBasis(l, m)
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        settings = LSTDQSettings(forgetting=check_in_open_closed("forgetting", forgetting, 0.0, 1.0),
                                 reg=check_nonnegative("reg", reg), gain_limit=check_positive("gain_limit", gain_limit),
                                 max_gain_step=check_positive("max_gain_step", max_gain_step, allow_inf=True),
                                 require_h_pd=bool(require_h_pd), watchdog=check_positive("watchdog", watchdog))
        p = self.basis.size
        K0 = np.linalg.solve(H0[l:, l:], H0[l:, :l])  # (52) for the initial model
        state = LSTDQState(
            K=np.broadcast_to(K0, (batch, m, l)).copy(),
            theta=np.broadcast_to(self.basis.theta_from_h(H0), (batch, p)).copy(),  # (37) theta(0) from H0
            stats=np.zeros((batch, p, p + l * (l + 1) // 2 + 1)),
            K0=np.broadcast_to(K0, (batch, m, l)).copy(),
            guard=new_guard(batch))
        super().__init__(state, settings, batch)

    @property
    def theta(self) -> np.ndarray:
        return self.state.theta

    def diagnostics(self):
        return [report(self.state.guard, b, self.settings.watchdog) for b in range(self.batch)]
