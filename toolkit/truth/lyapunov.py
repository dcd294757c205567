"""A time-varying Lyapunov certificate of a closed-loop schedule ``z(k+1) = A(k) z(k)``.

.. math::

    P(k) = A(k)^T P(k+1) A(k) + Q, \\quad P(N) = P_N, \\qquad c_1 I \\preceq P(k) \\preceq c_2 I

Along the loop ``V(k) = z' P(k) z`` falls by ``z' Q z >= q |z|^2`` each step, so
``V(k+1) <= (1 - q / c2) V(k)`` and

.. math::

    |\\Phi(k, j)| \\le \\sqrt{c_2 / c_1} \\, (1 - q / c_2)^{(k-j)/2}

(the discrete-time Lyapunov criterion for uniform exponential stability, Rugh, *Linear System
Theory*, 2nd ed. 1996, the chapter on discrete-time Lyapunov stability criteria, with ``Q = q I``). ``P(k) = sum_i Phi(i, k)' Q Phi(i, k)`` is the least solution of the per-step LMIs
``A(k)' P(k+1) A(k) - P(k) <= -Q`` with ``P(N) >= P_N``, so ``c2`` here is the smallest a Lyapunov
certificate of this form can have (the tests check it against cvxpy).

The terminal ``P_N`` is the frozen Lyapunov solution of the last closed loop when it is Schur stable
(the run continued with its last gain held), else ``Q``. On a finite run every bound is finite; the
certificate is worth something when it contracts within a window much shorter than the run, and
``certified`` asks that the bound fall below 1 within ``max_window`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..jit import JIT
from ..validation import check_nonnegative_int, check_positive
from .transition import check_schedule, default_window, sym_eig_extremes

__all__ = ["LyapunovCertificate", "lyapunov_certificate", "lyapunov_sequence", "terminal_weight"]

OVERFLOW = 1e200
"""``lambda_max(P(k))`` beyond this ends the recursion: the loop grows by more than 1e100 over the
rest of the run, ``c2`` is reported as ``inf`` and nothing is certified."""


@njit(**JIT)
def _backward(A, q, P_N, lam_min, lam_max, P_out):
    """``P(k) = A(k)' P(k+1) A(k) + q I`` from ``P(N) = P_N``; the eigenvalue extremes of
    every P(k) into ``lam_min``, ``lam_max`` (N + 1); P itself into ``P_out`` when it has N + 1 rows.
    Returns the step at which ``lambda_max`` passed ``OVERFLOW`` (-1: never)."""
    N, n = A.shape[0], A.shape[1]
    P = P_N.copy()
    T = np.empty((n, n))
    nxt = np.empty((n, n))
    work = np.empty((n, n))
    keep = P_out.shape[0] == N + 1
    lam_min[N], lam_max[N] = sym_eig_extremes(P, work)
    if keep:
        P_out[N] = P
    for k in range(N - 1, -1, -1):
        Ak = A[k]
        for i in range(n):  # T = P(k+1) A(k)
            for j in range(n):
                acc = 0.0
                for r in range(n):
                    acc += P[i, r] * Ak[r, j]
                T[i, j] = acc
        for i in range(n):  # P(k) = A(k)' T + q I, symmetrised
            for j in range(i, n):
                acc = 0.0
                for r in range(n):
                    acc += Ak[r, i] * T[r, j]
                nxt[i, j] = acc
                nxt[j, i] = acc
            nxt[i, i] += q
        P[:, :] = nxt
        lam_min[k], lam_max[k] = sym_eig_extremes(P, work)
        if keep:
            P_out[k] = P
        if not lam_max[k] <= OVERFLOW:
            return k
    return -1


def terminal_weight(A_last: np.ndarray, q: float) -> np.ndarray:
    """``P_N``: the frozen Lyapunov solution ``P = A' P A + q I`` of the last closed loop when it is
    Schur stable (Kronecker form ``(I - A' (x) A') vec P = q vec I``), else ``q I``."""
    n = A_last.shape[0]
    if np.max(np.abs(np.linalg.eigvals(A_last))) < 1.0:
        vecP = np.linalg.solve(np.eye(n * n) - np.kron(A_last.T, A_last.T), q * np.eye(n).reshape(-1))
        P = vecP.reshape(n, n)
        P = 0.5 * (P + P.T)
        if np.all(np.isfinite(P)) and np.linalg.eigvalsh(P)[0] >= q * (1 - 1e-9):
            return P
    return q * np.eye(n)


def lyapunov_sequence(A, q: float = 1.0, P_N=None) -> np.ndarray:
    """Every ``P(k)``, k = 0..N (N + 1, n, n), of the recursion of :func:`lyapunov_certificate` (for a
    reader or a test: the certificate itself keeps only the eigenvalue extremes)."""
    A = check_schedule(A)
    q = check_positive("q", q)
    N, n = A.shape[:2]
    P_N = terminal_weight(A[-1], q) if P_N is None else np.ascontiguousarray(P_N, dtype=float)
    P = np.full((N + 1, n, n), np.inf)
    _backward(A, q, P_N, np.empty(N + 1), np.empty(N + 1), P)
    return P


@dataclass(frozen=True)
class LyapunovCertificate:
    """``c1 I <= P(k) <= c2 I`` over the run, hence ``|Phi(k, j)| <= constant rate^(k-j)`` with
    ``constant = sqrt(c2 / c1)`` and ``rate = sqrt(1 - q / c2)`` (per step, of the state's norm).

    ``decay_steps``: the fewest steps after which the bound is below 1 (every state shrinks);
    ``worst_step``: the k of ``c2``; ``overflow_step``: where the recursion passed ``OVERFLOW``
    (then ``c2 = inf``), else None; ``certified``: ``decay_steps <= max_window``.
    """

    c1: float
    c2: float
    q: float
    worst_step: int
    overflow_step: int | None
    max_window: int

    @property
    def constant(self) -> float:
        return float(np.sqrt(self.c2 / self.c1))

    @property
    def rate(self) -> float:
        return float(np.sqrt(1.0 - self.q / self.c2))

    @property
    def decay_steps(self) -> float:
        if not np.isfinite(self.c2):
            return float("inf")
        # sqrt(c2/c1) (1 - q/c2)^(T/2) < 1  <=>  T > log(c2/c1) / -log(1 - q/c2)
        return float(np.floor(np.log(self.c2 / self.c1) / -np.log1p(-self.q / self.c2)) + 1)

    @property
    def certified(self) -> bool:
        return bool(self.decay_steps <= self.max_window)

    def bound(self, steps) -> np.ndarray:
        """The certified bound on ``|Phi(j + steps, j)|``."""
        return self.constant * self.rate ** np.asarray(steps, dtype=float)


def lyapunov_certificate(A, q: float = 1.0, max_window: int | None = None) -> LyapunovCertificate:
    """The certificate of the schedule ``A`` (N, n, n) with ``Q = q I``; ``max_window`` as in
    :func:`toolkit.truth.transition.transition_growth` (default: the largest power of two at most N/2)."""
    A = check_schedule(A)
    q = check_positive("q", q)
    N, n = A.shape[:2]
    W = default_window(N) if max_window is None else check_nonnegative_int("max_window", max_window, minimum=1)
    W = 1 << int(np.floor(np.log2(min(W, N))))
    lam_min, lam_max = np.full(N + 1, np.inf), np.full(N + 1, -np.inf)
    over = int(_backward(A, q, terminal_weight(A[-1], q), lam_min, lam_max, np.empty((0, n, n))))
    # P(k) >= q I holds exactly (P(N) >= q I, and each step adds q I to a PSD term); a computed eigenvalue
    # below q is rounding, which is large beside a huge lambda_max (a growing loop)
    if over >= 0:
        return LyapunovCertificate(c1=max(float(np.min(lam_min[over:])), q), c2=float("inf"), q=q, worst_step=over,
                                   overflow_step=over, max_window=W)
    worst = int(np.argmax(lam_max))
    return LyapunovCertificate(c1=max(float(np.min(lam_min)), q), c2=float(lam_max[worst]), q=q, worst_step=worst,
                               overflow_step=None, max_window=W)
