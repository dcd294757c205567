"""Baselines: the time-varying optimum (model known), fixed gains (Section IV-B), and indirect adaptive LQR."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.dare import DareWorkspace, dare_gain, dare_workspace
from ..engine.protocol import CriticKernel, register
from ..jit import records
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
    """``lqr``: the backward-Riccati gains (9), (16) of the true environment: the ground truth.

    Parameters
    ----------
    K_opt : (N, m, l) array_like
        The gain of each step (:attr:`toolkit.truth.ground_truth.GroundTruth.K_opt`).
    batch : int, optional
        The number of runs stepped together (1).

    References
    ----------
    The backward recursion (9) and the optimal policy (16) of the paper (Section III-A).

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import LQRMethod, build_scenario, ground_truth
    >>> truth = ground_truth(build_scenario("paper", steps=50).problem)
    >>> method = LQRMethod(truth.K_opt)
    >>> bool(np.array_equal(method.gain(7)[0], truth.K_opt[7]))
    True
    """

    name = "lqr"

    def __init__(self, K_opt: np.ndarray, batch: int = 1):
        super().__init__(K_opt, batch)


class TimeInvariantMethod(_Schedule):
    """``time-invariant``: the DARE gain of the initial frozen environment, kept for the whole run (Section IV-B).

    Parameters
    ----------
    A0 : (l, l) array_like
        The augmented state matrix of step 0.
    B0 : (l, m) array_like
        The augmented input matrix of step 0.
    S : (l, l) array_like
        The state weight of (49).
    R : (m, m) array_like
        The input weight of (49).
    steps : int
        The number of steps of the run.
    batch : int, optional
        The number of runs stepped together (1).

    Raises
    ------
    InputError
        If the frozen system of step 0 has no stabilising DARE solution.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import TimeInvariantMethod, build_scenario, frozen_dare
    >>> p = build_scenario("paper", steps=50).problem
    >>> method = TimeInvariantMethod(p.A[0], p.B[0], p.S, p.R, steps=50)
    >>> bool(np.allclose(method.gain(49)[0], frozen_dare(p.A[0], p.B[0], p.S, p.R).K))
    True
    """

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

    Parameters
    ----------
    n : int
        The dimension of x.
    m : int
        The dimension of f.
    U : (q, q) array_like
        The reference generator (46), known by design.
    S : (l, l) array_like
        The state weight of (49).
    R : (m, m) array_like
        The input weight of (49).
    batch : int, optional
        The number of runs stepped together (1).
    forgetting : float, optional
        The forgetting factor of (40)-(41), in (0, 1] (0.9).
    rho0 : float, optional
        The initial covariance ``rho0 I`` (100).
    gain_limit : float, optional
        The largest norm of an accepted gain (1e3).

    Raises
    ------
    InputError
        If ``forgetting``, ``rho0`` or ``gain_limit`` is out of its domain.

    References
    ----------
    The EWRLS update (40)-(41) of the paper, applied to the model's regression; the frozen-time DARE
    (Remark 2).

    Examples
    --------
    >>> from toolkit import IndirectMethod, build_scenario
    >>> p = build_scenario("paper", steps=50).problem
    >>> method = IndirectMethod(n=1, m=1, U=[[0.99]], S=p.S, R=p.R)
    >>> method.K, method.Theta.shape
    (array([[[0., 0.]]]), (1, 2, 1))
    """

    name = "indirect"
    kernel = INDIRECT

    def __init__(self, n: int, m: int, U: np.ndarray, S: np.ndarray, R: np.ndarray, batch: int = 1, *,
                 forgetting: float = 0.9, rho0: float = 100.0, gain_limit: float = 1e3):
        U, S, R = (np.array(a, dtype=float, order="C") for a in (U, S, R))  # copies: the caller's stay theirs
        r = n + m
        l = n + U.shape[0]
        track = records(batch, INDIRECT_TRACK)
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
