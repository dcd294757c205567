"""The improved critic: exponentially weighted LSTD-Q with policy iteration at every step."""

from __future__ import annotations

import numpy as np

from ..validation import as_matrix, check_in_open_closed, check_nonnegative, check_positive, check_symmetric_pd
from .base import GainGuard, Method
from .basis import QuadraticBasis
from .. import kernels

__all__ = ["LSTDQCritic"]


class LSTDQCritic(Method):
    """Exponentially weighted least-squares temporal-difference Q-learning (LSTD-Q) with policy iteration.

    The paper's critic fits ``theta`` to targets that contain its own previous estimate, so each
    sample moves it one value-iteration step at most. LSTD-Q (Bradtke & Barto 1996; Lagoudakis &
    Parr 2003; for LQR Tu & Recht 2018, Krauth, Tu & Recht 2019) instead solves policy evaluation
    (21) in closed form: the exponentially weighted least-squares fixed point

    .. math::
        \\sum_i \\lambda^{k-i} \\phi_i (\\phi_i - \\psi_i(K))^T \\theta = \\sum_i \\lambda^{k-i} \\phi_i g_i,
        \\qquad \\psi_i(K) = \\phi([\\eta_{i+1}; -K \\eta_{i+1}])

    The next-step features are linear in the monomials ``chi`` of ``eta(i+1)`` (its ``l(l+1)/2``
    products ``eta_c eta_e``, c <= e) for any policy K (``psi_i = T(K) chi_i``), so three running sums
    (``sum phi phi'``, ``sum phi chi'``, ``sum phi g``) re-evaluate *all* the weighted past data under the current policy at every step.
    Each step then does one policy evaluation (a (size x size) solve) and one improvement (52):
    policy iteration with one iteration per sample, which converges quadratically where the
    paper's scheme converges linearly. Tikhonov regularisation ``reg * trace/size`` pulls the
    solution towards the previous estimate in directions the data do not excite (``p -> 0``).

    ``forgetting`` sets the memory (about ``1/(1 - lambda)`` samples); there is no measurement noise in
    (1), so the estimate of a frozen system is exact once the data excite every monomial, and the
    memory trades lag behind a changing environment against excitation of ``p``.
    """

    name = "lstdq"

    def __init__(self, l: int, m: int, batch: int = 1, forgetting: float = 0.9, reg: float = 1e-6,
                 H0=None, gain_limit: float = 1e3,
                 require_h_pd: bool = True, watchdog: float = 100.0, max_gain_step: float = 0.5):
        self.basis = QuadraticBasis(l, m)
        self.batch, self.l, self.m = batch, l, m
        self.forgetting = check_in_open_closed("forgetting", forgetting, 0.0, 1.0)
        self.reg = check_nonnegative("reg", reg)
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        p = self.basis.size
        self.theta = np.broadcast_to(self.basis.theta_from_h(H0), (batch, p)).copy()
        self.stats = np.zeros((batch, p, p + l * (l + 1) // 2 + 1))  # [sum phi phi' | sum phi chi(eta+)' | sum phi g]
        self.gain_limit = check_positive("gain_limit", gain_limit)
        self.require_h_pd = bool(require_h_pd)
        self.max_gain_step = check_positive("max_gain_step", max_gain_step, allow_inf=True)
        K0 = np.linalg.solve(H0[l:, l:], H0[l:, :l])
        self.K = np.broadcast_to(K0, (batch, m, l)).copy()
        self.guard = GainGuard(batch, l, self.gain_limit, self.max_gain_step, K0=self.K.copy(),
                               watchdog_factor=check_positive("watchdog", watchdog))
        self.settings = kernels.critic_settings(self.forgetting, self.gain_limit, self.max_gain_step, self.require_h_pd,
                                                self.guard.watchdog_factor, reg=self.reg)

    def gain(self, k: int) -> np.ndarray:
        return self.K

    def observe(self, k, eta, f, g, eta_next, valid):
        if not valid:
            return
        self.check_measurement(k, eta, f, g, eta_next)
        guard = self.guard
        kernels.lstdq_observe(k, eta, f, g, eta_next, self.stats, self.theta, self.K, self.settings, self.basis.rows,
                              self.basis.cols, guard.counters, guard.K0, guard.limit)

    def diagnostics(self):
        return [self.guard.report(b) for b in range(self.batch)]
