"""Exponentially weighted recursive least squares (39)-(41) with the covariance reset (42)."""

from __future__ import annotations

import numpy as np

from ..validation import check_in_open_closed, check_positive

__all__ = ["EWRLS"]


class EWRLS:
    """Batched EWRLS: ``theta`` (B, p) and ``W`` (B, p, p) for B independent estimators.

    Minimises ``E(theta, k) = 1/2 sum_i lambda^(k-i) (d(i) - theta' phi(i))^2`` (39) recursively.
    Starting from ``W(0) = rho0 I`` and ``theta(0) = theta0``, without resets it equals the batch
    solution of the regularised problem ``lambda^k/rho0 |theta - theta0|^2 + sum_i lambda^(k-i) (...)^2``.
    ``resets`` counts, per estimator, how often (42) fired.
    """

    def __init__(self, theta0: np.ndarray, forgetting: float, rho0: float, rho1: float | None = None):
        self.forgetting = check_in_open_closed("forgetting", forgetting, 0.0, 1.0)
        self.rho0 = check_positive("rho0", rho0)
        self.rho1 = None if rho1 is None else check_positive("rho1", rho1)
        theta0 = np.atleast_2d(np.asarray(theta0, dtype=float))
        self.theta = theta0.copy()
        B, p = theta0.shape
        self._eye = np.eye(p)
        self.W = np.broadcast_to(self.rho0 * self._eye, (B, p, p)).copy()
        self.resets = np.zeros(B, dtype=np.int64)

    def update(self, phi: np.ndarray, d: np.ndarray) -> None:
        """One step of (40)-(41) for regressors ``phi`` (B, p) and targets ``d`` (B,), then (42)."""
        lam = self.forgetting
        Wphi = np.einsum("bij,bj->bi", self.W, phi)
        F = Wphi / (lam + np.einsum("bi,bi->b", phi, Wphi))[:, None]  # (41) F = W phi (lambda + phi' W phi)^-1
        residual = d - np.einsum("bi,bi->b", phi, self.theta)
        self.theta += F * residual[:, None]  # (40)
        W = (self.W - F[:, :, None] * Wphi[:, None, :]) / lam  # (41) W = (I - F phi') W / lambda
        self.W = 0.5 * (W + np.swapaxes(W, -1, -2))
        if self.rho1 is not None:
            low = np.linalg.eigvalsh(self.W)[:, 0] <= self.rho1  # (42) sigma_min(W) <= rho1
            if np.any(low):
                self.W[low] = self.rho0 * self._eye  # (42) W = rho0 I
                self.resets += low
