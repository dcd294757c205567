"""Baselines: the time-varying optimum (model known), fixed gains (Section IV-B), and indirect adaptive LQR."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.dare import DareWorkspace, dare_gain, dare_workspace
from ..engine.protocol import CriticKernel, register
from ..truth.riccati import frozen_dare
from ..validation import check_in_open_closed, check_positive
from . import ewrls
from .base import CompiledMethod

__all__ = ["ScheduleState", "IndirectState", "LQRMethod", "TimeInvariantMethod", "IndirectMethod"]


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


SCHEDULE = register(CriticKernel("schedule", ScheduleState, ScheduleSettings, _no_step, _no_workspace,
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

INDIRECT_TRACK = np.dtype([("rejected", np.int64), ("first_rejection", np.int64)], align=True)
"""Per run: the estimates whose DARE had no stabilising solution or a gain above ``gain_limit``, and
the first such step (-1: none)."""


class IndirectState(NamedTuple):
    """Per run b: the gain ``K[b]`` (m, l); the estimate ``Theta[b]`` (n + m, n) of
    ``x(k+1)' = [x(k); f(k)]' Theta`` and its covariance ``W[b]`` (n + m, n + m) (41); ``track[b]``
    (:data:`INDIRECT_TRACK`). Shared by the batch: the reference generator ``U`` (q, q) and the weights
    ``S`` (l, l), ``R`` (m, m) of (49)."""

    K: np.ndarray
    Theta: np.ndarray
    W: np.ndarray
    track: np.ndarray
    U: np.ndarray
    S: np.ndarray
    R: np.ndarray


class IndirectSettings(NamedTuple):
    n: int  # the dimension of x
    forgetting: float  # lambda of (39)-(41)
    gain_limit: float
    dare_tol: float  # the doubling's convergence test, as frozen_dare's
    dare_iter: int


class IndirectWorkspace(NamedTuple):
    phi: np.ndarray
    Wphi: np.ndarray
    Wcopy: np.ndarray
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    dare: DareWorkspace


@njit(**JIT)
def _indirect_workspace(state, settings, l, m):
    r = settings.n + m
    return IndirectWorkspace(np.empty(r), np.empty(r), np.empty((r, r)), np.zeros((l, l)), np.zeros((l, m)),
                             np.empty((m, l)), dare_workspace(l, m))


@njit(**JIT)
def _indirect_step(b, r0, k, eta, f, g, eta_next, st, se, ws):
    """One step of ``indirect`` for run b (row ``r0`` of the data): EWRLS (40)-(41) of ``[Ae Be]``
    (the n outputs share the covariance), then the DARE gain of the estimated augmented system
    ``diag(Ae_hat, U)``, ``[Be_hat; 0]``, kept unless it has no stabilising solution or exceeds
    ``gain_limit``."""
    n = se.n
    m = f.shape[1]
    l = eta.shape[1]
    phi, Wphi, Theta = ws.phi, ws.Wphi, st.Theta
    for i in range(n):
        phi[i] = eta[r0, i]  # the regressor [x(k); f(k)]
    for i in range(m):
        phi[n + i] = f[r0, i]
    denom = ewrls.gain(st.W, b, phi, se.forgetting, Wphi)  # (41)
    for j in range(n):
        pred = 0.0
        for i in range(n + m):
            pred += phi[i] * Theta[b, i, j]
        resid = eta_next[r0, j] - pred  # x(k+1) - [x; f]' Theta
        for i in range(n + m):
            Theta[b, i, j] += Wphi[i] / denom * resid  # (40)
    ewrls.covariance(st.W, b, Wphi, denom, se.forgetting, ws.Wcopy)  # (41)
    A, B, U = ws.A, ws.B, st.U
    for i in range(n):
        for j in range(n):
            A[i, j] = Theta[b, j, i]  # Ae_hat
        for c in range(m):
            B[i, c] = Theta[b, n + c, i]  # Be_hat
    for i in range(l - n):
        for j in range(l - n):
            A[n + i, n + j] = U[i, j]  # the reference generator, known by design
    ok = dare_gain(A, B, st.S, st.R, se.dare_tol, se.dare_iter, ws.K, ws.dare)
    norm = 0.0
    for i in range(m):
        for j in range(l):
            norm += ws.K[i, j] * ws.K[i, j]
    norm = np.sqrt(norm)
    rec = st.track[b]
    if not ok or not np.isfinite(norm) or norm > se.gain_limit:
        rec.rejected += 1
        if rec.first_rejection < 0:
            rec.first_rejection = k
        return
    K, K_new = st.K, ws.K
    for i in range(m):
        for j in range(l):
            K[b, i, j] = K_new[i, j]


INDIRECT = register(CriticKernel("indirect", IndirectState, IndirectSettings, _indirect_step, _indirect_workspace,
                                 inline=False))


class IndirectMethod(CompiledMethod):
    """``indirect``: identify ``Ae``, ``Be`` by recursive least squares with forgetting, then certainty equivalence.

    The alternative the paper's introduction dismisses ([9]): at every valid transition the
    regression ``x(k+1) = [Ae Be] [x(k); f(k)]`` is updated by EWRLS (40)-(41) (one covariance shared
    by the n outputs; the same compiled step as the paper's critic, :mod:`toolkit.critics.ewrls`), and
    the gain is the frozen-time DARE gain of the estimated augmented system ``diag(Ae_hat, U)``,
    ``[Be_hat; 0]`` (the reference generator is known by design), solved by the doubling of
    :func:`toolkit.truth.riccati.frozen_dare`, compiled (:mod:`toolkit.engine.dare`). Where the estimate has no
    stabilising DARE solution the previous gain is kept (counted in the summary). The initial
    estimate is ``Ae_hat = 0``, ``Be_hat = 0`` (gain 0).
    """

    name = "indirect"
    kernel = INDIRECT

    def __init__(self, n: int, m: int, U: np.ndarray, S: np.ndarray, R: np.ndarray, batch: int = 1, *,
                 forgetting: float = 0.9, rho0: float = 100.0, gain_limit: float = 1e3):
        U, S, R = (np.array(a, dtype=float, order="C") for a in (U, S, R))  # copies: the caller's stay theirs
        r = n + m
        l = n + U.shape[0]
        track = np.zeros(batch, dtype=INDIRECT_TRACK)
        track["first_rejection"] = -1
        state = IndirectState(K=np.zeros((batch, m, l)), Theta=np.zeros((batch, r, n)),
                              W=np.broadcast_to(check_positive("rho0", rho0) * np.eye(r), (batch, r, r)).copy(),
                              track=track, U=U, S=S, R=R)
        settings = IndirectSettings(n=n, forgetting=check_in_open_closed("forgetting", forgetting, 0.0, 1.0),
                                    gain_limit=check_positive("gain_limit", gain_limit), dare_tol=1e-13, dare_iter=100)
        super().__init__(state, settings, batch)

    @property
    def Theta(self) -> np.ndarray:
        return self.state.Theta

    @property
    def U(self) -> np.ndarray:
        return self.state.U

    @property
    def S(self) -> np.ndarray:
        return self.state.S

    @property
    def R(self) -> np.ndarray:
        return self.state.R

    @property
    def W(self) -> np.ndarray:
        return self.state.W

    def diagnostics(self):
        out = []
        for b in range(self.batch):
            rec = self.state.track[b]
            first = int(rec["first_rejection"])
            out.append({"rejected_updates": int(rec["rejected"]),
                        "first_rejection_step": None if first < 0 else first,
                        "first_rejection_reason": None if first < 0 else
                        "estimated model has no stabilising DARE solution or its gain exceeds gain_limit",
                        "safe_policy": "keep the last accepted gain"})
        return out
