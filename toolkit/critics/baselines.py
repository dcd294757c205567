"""Baselines: the time-varying optimum (model known), fixed gains (Section IV-B), and indirect adaptive LQR."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.linalg import all_finite
from ..engine.protocol import CriticKernel, register
from ..truth.riccati import frozen_dare
from ..validation import check_in_open_closed, check_positive
from . import ewrls
from .base import CompiledMethod, Method, refuse_measurement

__all__ = ["ScheduleState", "LQRMethod", "TimeInvariantMethod", "IndirectMethod"]


class ScheduleState(NamedTuple):
    """A gain schedule: every run applies ``K[k]`` (m, l) at step k, and learns nothing."""

    K: np.ndarray


class ScheduleSettings(NamedTuple):
    pass


@njit(**JIT)
def _no_workspace(state, settings, l, m):
    return 0


@njit(**JIT)
def _no_step(b, r, k, eta, f, g, eta_next, state, settings, ws):
    return


SCHEDULE = register(CriticKernel("schedule", ScheduleState, ScheduleSettings, _no_step, _no_workspace, None,
                                 schedule=True))


class _Schedule(CompiledMethod):
    kernel = SCHEDULE

    def __init__(self, K: np.ndarray, batch: int):
        super().__init__(ScheduleState(K=np.array(K, dtype=float, order="C")), ScheduleSettings(), batch)  # a copy

    def gain(self, k):
        return self.state.K[k:k + 1]  # batch axis of size 1: every run applies the same gain

    def observe(self, k, eta, f, g, eta_next, valid):
        """Model-based: the data are not used."""


class LQRMethod(_Schedule):
    """``lqr``: the backward-Riccati gains (9), (16) of the true environment: the ground truth."""

    name = "lqr"

    def __init__(self, K_opt: np.ndarray, batch: int = 1):
        super().__init__(K_opt, batch)


class TimeInvariantMethod(_Schedule):
    """``time-invariant``: the DARE gain of the initial frozen environment, kept for the whole run (Section IV-B)."""

    name = "time-invariant"

    def __init__(self, A0: np.ndarray, B0: np.ndarray, S: np.ndarray, R: np.ndarray, steps: int, batch: int = 1):
        K = frozen_dare(A0, B0, S, R).K
        super().__init__(np.broadcast_to(K, (steps,) + K.shape), batch)
        self._K = np.ascontiguousarray(K[None])

    def gain(self, k):
        return self._K  # the same gain at every step

@njit(**JIT)
def _identify(eta, f, g, eta_next, n, lam, Theta, W, Wphi, Wcopy, phi):
    """One EWRLS step (40)-(41) of ``x(k+1)' = [x(k); f(k)]' Theta`` for every run of the batch (the n
    outputs share the covariance); False (and no step) when a measurement is not finite."""
    if not all_finite(eta, f, g, eta_next):
        return False
    B = eta.shape[0]
    m = f.shape[1]
    for b in range(B):
        for i in range(n):
            phi[i] = eta[b, i]  # the regressor [x(k); f(k)]
        for i in range(m):
            phi[n + i] = f[b, i]
        denom = ewrls.gain(W, b, phi, lam, Wphi)  # (41)
        for j in range(n):
            pred = 0.0
            for i in range(n + m):
                pred += phi[i] * Theta[b, i, j]
            resid = eta_next[b, j] - pred  # x(k+1) - [x; f]' Theta
            for i in range(n + m):
                Theta[b, i, j] += Wphi[i] / denom * resid  # (40)
        ewrls.covariance(W, b, Wphi, denom, lam, Wcopy)  # (41)
    return True


class IndirectMethod(Method):
    """``indirect``: identify ``Ae``, ``Be`` by recursive least squares with forgetting, then certainty equivalence.

    The alternative the paper's introduction dismisses ([9]): at every valid transition the
    regression ``x(k+1) = [Ae Be] [x(k); f(k)]`` is updated by EWRLS (40)-(41) (one covariance shared
    by the n outputs; the same compiled step as the paper's critic, :mod:`toolkit.critics.ewrls`), and
    the gain is the frozen-time DARE gain of the estimated augmented system ``diag(Ae_hat, U)``,
    ``[Be_hat; 0]`` (the reference generator is known by design). Where the estimate has no
    stabilising DARE solution the previous gain is kept (counted in the summary). The initial
    estimate is ``Ae_hat = 0``, ``Be_hat = 0`` (gain 0).
    """

    name = "indirect"

    def __init__(self, n: int, m: int, U: np.ndarray, S: np.ndarray, R: np.ndarray, batch: int = 1,
                 forgetting: float = 0.9, rho0: float = 100.0, gain_limit: float = 1e3):
        self.n, self.m, self.batch = n, m, batch
        self.U, self.S, self.R = (np.array(a, dtype=float) for a in (U, S, R))  # copies: the caller's stay theirs
        self.forgetting = check_in_open_closed("forgetting", forgetting, 0.0, 1.0)
        self.gain_limit = check_positive("gain_limit", gain_limit)
        r = n + m
        self.Theta = np.zeros((batch, r, n))  # x(k+1)' = [x; f]' Theta
        self.W = np.broadcast_to(check_positive("rho0", rho0) * np.eye(r), (batch, r, r)).copy()
        self._work = (np.empty(r), np.empty((r, r)), np.empty(r))
        l = n + U.shape[0]
        self.K = np.zeros((batch, m, l))
        self.rejected = np.zeros(batch, dtype=np.int64)
        self.first_rejection = np.full(batch, -1, dtype=np.int64)

    def gain(self, k):
        return self.K

    def observe(self, k, eta, f, g, eta_next, valid):
        if not valid:
            return
        if not _identify(eta, f, g, eta_next, self.n, self.forgetting, self.Theta, self.W, *self._work):
            refuse_measurement(k, eta, f, g, eta_next)
        n = self.n
        Ae_hat = np.swapaxes(self.Theta[:, :n, :], -1, -2)
        Be_hat = np.swapaxes(self.Theta[:, n:, :], -1, -2)
        l = self.K.shape[-1]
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
