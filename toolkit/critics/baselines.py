"""Baselines: the time-varying optimum (model known), fixed gains (Section IV-B), and indirect adaptive LQR."""

from __future__ import annotations

import numpy as np

from ..riccati import frozen_dare
from ..validation import check_in_open_closed, check_positive
from .base import Method

__all__ = ["LQRMethod", "TimeInvariantMethod", "IndirectMethod"]


class LQRMethod(Method):
    """``lqr``: the backward-Riccati gains (9), (16) of the true environment: the ground truth."""

    name = "lqr"

    def __init__(self, K_opt: np.ndarray, batch: int = 1):
        self.K_opt, self.batch = np.ascontiguousarray(K_opt[:, None]), batch  # batch axis of size 1

    def gain(self, k):
        return self.K_opt[k]


class TimeInvariantMethod(Method):
    """``time-invariant``: the DARE gain of the initial frozen environment, kept for the whole run (Section IV-B)."""

    name = "time-invariant"

    def __init__(self, A0: np.ndarray, B0: np.ndarray, S: np.ndarray, R: np.ndarray, batch: int = 1):
        self.K = np.ascontiguousarray(frozen_dare(A0, B0, S, R).K[None])  # batch axis of size 1
        self.batch = batch

    def gain(self, k):
        return self.K


class IndirectMethod(Method):
    """``indirect``: identify ``Ae``, ``Be`` by recursive least squares with forgetting, then certainty equivalence.

    The alternative the paper's introduction dismisses ([9]): at every valid transition the
    regression ``x(k+1) = [Ae Be] [x(k); f(k)]`` is updated by EWRLS (one covariance shared by the
    n outputs), and the gain is the frozen-time DARE gain of the estimated augmented system
    ``diag(Ae_hat, U)``, ``[Be_hat; 0]`` (the reference generator is known by design). Where the
    estimate has no stabilising DARE solution the previous gain is kept (counted in the summary).
    The initial estimate is ``Ae_hat = 0``, ``Be_hat = 0`` (gain 0).
    """

    name = "indirect"

    def __init__(self, n: int, m: int, U: np.ndarray, S: np.ndarray, R: np.ndarray, batch: int = 1,
                 forgetting: float = 0.9, rho0: float = 100.0, gain_limit: float = 1e3):
        self.n, self.m, self.batch = n, m, batch
        self.U, self.S, self.R = U, S, R
        self.forgetting = check_in_open_closed("forgetting", forgetting, 0.0, 1.0)
        self.gain_limit = check_positive("gain_limit", gain_limit)
        r = n + m
        self.Theta = np.zeros((batch, r, n))  # x(k+1)' = [x; f]' Theta
        self.W = np.broadcast_to(check_positive("rho0", rho0) * np.eye(r), (batch, r, r)).copy()
        l = n + U.shape[0]
        self.K = np.zeros((batch, m, l))
        self.rejected = np.zeros(batch, dtype=np.int64)
        self.first_rejection = np.full(batch, -1, dtype=np.int64)

    def gain(self, k):
        return self.K

    def observe(self, k, eta, f, g, eta_next, valid):
        if not valid:
            return
        self.check_measurement(k, eta, f, g, eta_next)
        n, lam = self.n, self.forgetting
        phi = np.concatenate([eta[:, :n], f], axis=-1)
        Wphi = np.einsum("bij,bj->bi", self.W, phi)
        F = Wphi / (lam + np.einsum("bi,bi->b", phi, Wphi))[:, None]
        residual = eta_next[:, :n] - np.einsum("bi,bij->bj", phi, self.Theta)
        self.Theta += F[:, :, None] * residual[:, None, :]
        W = (self.W - F[:, :, None] * Wphi[:, None, :]) / lam
        self.W = 0.5 * (W + np.swapaxes(W, -1, -2))
        Ae_hat = np.swapaxes(self.Theta[:, :n, :], -1, -2)
        Be_hat = np.swapaxes(self.Theta[:, n:, :], -1, -2)
        l, q = self.K.shape[-1], self.U.shape[0]
        A = np.zeros((self.batch, l, l))
        A[:, :n, :n] = Ae_hat
        A[:, n:, n:] = self.U
        B = np.zeros((self.batch, l, self.m))
        B[:, :n, :] = Be_hat
        K_new = frozen_dare(A, B, self.S, self.R, strict=False).K
        norm = np.sqrt(np.sum(K_new * K_new, axis=(-1, -2)))
        bad = ~np.isfinite(norm) | (norm > self.gain_limit)
        self.rejected += bad
        self.first_rejection[bad & (self.first_rejection < 0)] = k
        self.K = np.where(bad[:, None, None], self.K, K_new)

    def diagnostics(self):
        return [{"rejected_updates": int(self.rejected[b]),
                 "first_rejection_step": None if self.first_rejection[b] < 0 else int(self.first_rejection[b]),
                 "first_rejection_reason": None if self.first_rejection[b] < 0 else
                 "estimated model has no stabilising DARE solution or its gain exceeds gain_limit",
                 "safe_policy": "keep the last accepted gain"} for b in range(self.batch)]
