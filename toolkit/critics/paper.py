"""The paper's critic as it states it: Q-learning approximation (Algorithm 1) solved online by EWRLS (39)-(42)."""

from __future__ import annotations

import numpy as np

from ..validation import as_matrix, check_positive, check_symmetric_pd
from .base import GainGuard, Method
from .basis import QuadraticBasis
from .ewrls import EWRLS
from .. import kernels

__all__ = ["PaperCritic"]


class PaperCritic(Method):
    """Algorithm 2 with the critic of Section III-B, step by step as written.

    At each valid transition ``eta(k), f(k) -> eta(k+1)``:

    * the next action under the current policy, ``u(k+1) = -K eta(k+1)`` (``L_j(k+1)`` of (23));
    * the temporal-difference target ``d = g(k) + theta' phi(z(k+1))`` (38)-(39);
    * one EWRLS step (40)-(41) on the regressor ``phi(z(k))`` with the reset (42);
    * the impedance law (52) from the new estimate: ``K = H_ff^{-1} H_f_eta``.

    Choices the paper leaves open (documented in the README): the next action in the target uses
    the policy of the estimate before the update; ``H0`` defaults to the identity (positive
    definite, as Lemma 2 asks; its gain is 0, which is stabilising because the environment
    of (53) is open-loop stable); the defaults of ``forgetting``, ``rho0``, ``rho1`` are ours.
    """

    name = "paper"

    def __init__(self, l: int, m: int, batch: int = 1, forgetting: float = 0.99, rho0: float = 100.0,
                 rho1: float = 1e-3, H0=None, gain_limit: float = 1e3,
                 require_h_pd: bool = True, watchdog: float = 100.0, max_gain_step: float = float("inf")):
        self.basis = QuadraticBasis(l, m)
        self.batch, self.l = batch, l
        H0 = np.eye(l + m) if H0 is None else check_symmetric_pd("H0", as_matrix("H0", H0, (l + m, l + m)))
        theta0 = np.broadcast_to(self.basis.theta_from_h(H0), (batch, self.basis.size))
        self.estimator = EWRLS(theta0, forgetting=forgetting, rho0=rho0, rho1=rho1)
        self.gain_limit = check_positive("gain_limit", gain_limit)
        self.require_h_pd = bool(require_h_pd)
        self.max_gain_step = check_positive("max_gain_step", max_gain_step, allow_inf=True)
        K0 = np.linalg.solve(H0[l:, l:], H0[l:, :l])  # (52) for the initial model psi(0)
        self.K = np.broadcast_to(K0, (batch, m, l)).copy()
        self.guard = GainGuard(batch, l, self.gain_limit, self.max_gain_step, K0=self.K.copy(),
                               watchdog_factor=check_positive("watchdog", watchdog))
        est = self.estimator
        self.info_bound = np.full(batch, 1.0 / est.rho0)  # >= sigma_max(W^-1), see kernels._paper_one
        self.settings = kernels.critic_settings(est.forgetting, self.gain_limit, self.max_gain_step, self.require_h_pd,
                                                self.guard.watchdog_factor, rho0=est.rho0, rho1=est.rho1)

    def gain(self, k: int) -> np.ndarray:
        return self.K

    def observe(self, k, eta, f, g, eta_next, valid):
        if not valid:
            return
        self.check_measurement(k, eta, f, g, eta_next)
        est, guard = self.estimator, self.guard
        kernels.paper_observe(k, eta, f, g, eta_next, est.theta, est.W, self.K, self.settings, self.basis.rows,
                              self.basis.cols, est.resets, self.info_bound, guard.counters, guard.K0, guard.limit)

    def diagnostics(self):
        return [dict(self.guard.report(b), covariance_resets=int(self.estimator.resets[b]))
                for b in range(self.batch)]
