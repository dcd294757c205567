"""A time-varying Lyapunov certificate of a closed-loop schedule ``z(k+1) = A(k) z(k)``.

.. math::

    P(k) = A(k)^T P(k+1) A(k) + Q, \\quad P(N) = P_N, \\qquad c_1 I \\preceq P(k) \\preceq c_2 I

Along the loop ``V(k) = z' P(k) z`` falls by exactly ``z' Q z = q |z|^2`` each step (``Q = q I``), and
``|z|^2 >= V(k) / lambda_max(P(k))``, so every step contracts V by its own factor

.. math::

    V(k+1) \\le \\left(1 - \\frac{q}{\\lambda_{max}(P(k))}\\right) V(k), \\qquad
    |\\Phi(k, j)| \\le B(j, k) = \\sqrt{\\frac{\\lambda_{max}(P(j))}{\\lambda_{min}(P(k))}
    \\prod_{i=j}^{k-1} \\left(1 - \\frac{q}{\\lambda_{max}(P(i))}\\right)}

for every pair ``j <= k <= N`` (``|z(k)|^2 <= V(k) / lambda_min(P(k))``, ``V(j) <= lambda_max(P(j)) |z(j)|^2``:
the discrete-time Lyapunov criterion for uniform exponential stability, Rugh, *Linear System Theory*,
2nd ed. 1996, the chapter on discrete-time Lyapunov stability criteria, with the decrease taken step by
step rather than at its worst). Bounding every factor by ``1 - q/c2`` gives the single-rate bound
``sqrt(c2/c1) (1 - q/c2)^((k-j)/2)`` (``uniform_constant``, ``uniform_rate``), which is true but needs
about ``c2 ln(c2/c1)`` steps to fall below 1: a stretch where ``P`` is large (a transient that grows
the state before it contracts) sets the rate of the whole run. The per-step bound keeps each step's
own factor; for n = 1 it is exact (``1 - q/P(k) = a(k)^2 P(k+1)/P(k)``: the product telescopes to
``prod |a(i)|``).

The certificate reads ``B`` over windows, as :mod:`toolkit.truth.transition` reads ``|Phi|``: with
``theta = max_j B(j, j+L) < 1`` for a window length L (the shortest of 1, 2, 4, ... up to ``max_window``)
and ``rate = theta^(1/L)``,

.. math::

    |\\Phi(k, j)| \\le B(j, k) \\le c \\, r^{k-j}, \\qquad r = \\theta^{1/L}, \\quad
    c = \\max_{j \\le k} B(j, k) \\, r^{-(k-j)} \\le M / \\theta

(``B(j, k) <= B(j, m) B(m, k)``, since ``lambda_max(P(m)) >= lambda_min(P(m))``, so a long window is
full windows, each at most theta, times a shorter one, at most M). ``log B(j, k) = a(j) - d(k) + S(k)
- S(j)`` with prefix sums S, so theta costs O(N) per window length and c is one running maximum, O(N).

``P(k) = sum_i Phi(i, k)' Q Phi(i, k)`` is the least solution of the per-step LMIs
``A(k)' P(k+1) A(k) - P(k) <= -Q`` with ``P(N) >= P_N``, so ``c2`` here is the smallest a Lyapunov
certificate of this form can have (the tests check it against cvxpy).

The terminal ``P_N`` is the frozen Lyapunov solution of the last closed loop when it is Schur stable
(the run continued with its last gain held), else ``Q``; the bound holds for any ``P_N >= q I``. Every
figure is of the finite run; ``certified`` asks that every window of some length up to ``max_window``
contract by the bound, so the run holds at least two such windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..jit import JIT
from ..validation import check_nonnegative_int, check_positive
from .products import product_into
from .transition import check_schedule, default_window, sym_eig_extremes

__all__ = ["LyapunovCertificate", "lyapunov_certificate", "lyapunov_sequence", "terminal_weight", "step_bounds"]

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
        product_into(P, A[k], T)  # T = P(k+1) A(k)
        product_into(A[k].T, T, nxt)  # P(k) = A(k)' T + q I, symmetrised
        for i in range(n):
            for j in range(i + 1, n):
                nxt[i, j] = nxt[j, i] = 0.5 * (nxt[i, j] + nxt[j, i])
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
    """The per-step Lyapunov bound ``B(j, k) >= |Phi(k, j)|`` read over windows (module docstring).

    ``window``: the shortest window length L = 1, 2, 4, ... (at most ``max_window``) whose every window's
    bound is below 1, else the longest tried; ``contraction``: ``theta = max_j B(j, j+L)`` and
    ``worst_start`` its j; ``constant``, ``rate``: the stated bound ``|Phi(k, j)| <= constant rate^(k-j)``
    for every pair of the run, ``constant = max_{j<=k} B(j, k) rate^-(k-j)`` exactly, with the rate of
    the windows' ``theta_L^(1/L)`` (L = 1, 2, 4, ... up to ``max_window``; ``theta^(1/L)`` gives a
    constant at most ``M / theta``, M the largest bound of a window shorter than L) and the single-rate
    ``uniform_rate`` whose bound falls below 1 soonest;
    ``certified``: ``theta < 1`` (then the rate is below 1). ``c1``, ``c2``: ``c1 I <= P(k) <= c2 I``
    over the run, ``worst_step`` the k of c2; ``uniform_constant``, ``uniform_rate``: the single-rate
    bound ``sqrt(c2/c1) (1 - q/c2)^((k-j)/2)`` they give, looser, and true as well;
    ``overflow_step``: where the recursion passed ``OVERFLOW`` (then nothing is bounded: the constant
    and rate are inf), else None.
    """

    c1: float
    c2: float
    q: float
    worst_step: int
    overflow_step: int | None
    max_window: int
    window: int
    contraction: float
    worst_start: int
    constant: float
    rate: float

    @property
    def certified(self) -> bool:
        return bool(self.overflow_step is None and self.contraction < 1.0)

    @property
    def uniform_constant(self) -> float:
        return float(np.sqrt(self.c2 / self.c1))

    @property
    def uniform_rate(self) -> float:
        return float(np.sqrt(1.0 - self.q / self.c2))

    @property
    def decay_steps(self) -> float:
        """The fewest steps T after which the stated bound ``constant rate^T`` is below 1 (inf when the
        rate is not below 1)."""
        if not (np.isfinite(self.constant) and self.rate < 1.0):
            return float("inf")
        return float(np.floor(np.log(self.constant) / -np.log(self.rate)) + 1) if self.rate > 0 else 1.0

    def bound(self, steps) -> np.ndarray:
        """The certified bound on ``|Phi(j + steps, j)|``."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self.constant * self.rate ** np.asarray(steps, dtype=float)


LOG_DECREMENT_FLOOR = -300.0
"""The per-step log decrement ``(1/2) log(1 - q/lambda_max(P(k)))`` is taken at least this: it is
``-inf`` only when ``P(k) = q I`` (``A(k) = 0``), and a larger figure keeps the bound an upper bound."""


def step_bounds(lam_min: np.ndarray, lam_max: np.ndarray, q: float):
    """The terms of ``log B(j, k) = a(j) - d(k) + S(k) - S(j)``: ``a = (1/2) log lambda_max(P)``,
    ``d = (1/2) log lambda_min(P)`` (at least ``(1/2) log q``: ``P(k) >= q I``) and the prefix sums
    ``S(k) = sum_{i<k} (1/2) log(1 - q / lambda_max(P(i)))`` (N + 1 each)."""
    hi = np.maximum(lam_max, q)
    ell = np.maximum(0.5 * np.log1p(-q / hi[:-1]), LOG_DECREMENT_FLOOR)
    S = np.concatenate([[0.0], np.cumsum(ell)])
    return 0.5 * np.log(hi), 0.5 * np.log(np.maximum(lam_min, q)), S


def _windows(a, d, S, W: int) -> list:
    """``(L, max_j log B(j, j+L), its j)`` for every L = 1, 2, 4, ..., W."""
    N = S.shape[0] - 1
    out, L = [], 1
    while L <= W:
        j = np.arange(N - L + 1)
        b = a[j] - d[j + L] + S[j + L] - S[j]
        worst = int(np.argmax(b))
        out.append((L, float(b[worst]), worst))
        L *= 2
    return out


def _log_constant(a, d, S, log_rate: float) -> float:
    """``max_{j<=k} log B(j, k) - (k - j) log_rate`` in O(N): ``[a(j) - S(j) + j log_rate]`` (its running
    max over j <= k) minus ``[d(k) - S(k) + k log_rate]``."""
    k = np.arange(S.shape[0], dtype=float)
    u = a - S + k * log_rate
    v = d - S + k * log_rate
    return float(np.max(np.maximum.accumulate(u) - v))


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
        inf = float("inf")
        return LyapunovCertificate(c1=max(float(np.min(lam_min[over:])), q), c2=inf, q=q, worst_step=over,
                                   overflow_step=over, max_window=W, window=W, contraction=inf, worst_start=over,
                                   constant=inf, rate=inf)
    worst = int(np.argmax(lam_max))
    a, d, S = step_bounds(lam_min, lam_max, q)
    levels = _windows(a, d, S, W)
    # the verdict: the shortest window whose every bound contracts (else the longest)
    L, log_theta, start = next((lv for lv in levels if lv[1] < 0.0), levels[-1])
    # the stated rate: any r gives a true bound with its own exact constant c(r); of the windows' rates
    # theta_L^(1/L) and the single-rate bound's sqrt(1 - q/c2) (at which c(r) <= sqrt(c2/c1)), the one
    # whose bound falls below 1 soonest (log c / -log r steps), the smaller rate on a tie
    log_rates = [lt / Lv for Lv, lt, _ in levels] + [max(0.5 * np.log1p(-q / lam_max[worst]), LOG_DECREMENT_FLOOR)]
    best = None
    for lr in log_rates:
        lc = _log_constant(a, d, S, lr)
        key = (lc / -lr if lr < 0.0 else np.inf, lr)
        if best is None or key < best[0]:
            best = (key, lc, lr)
    _, log_c, log_rate = best
    with np.errstate(over="ignore"):
        constant, theta, rate = (float(np.exp(v)) for v in (log_c, log_theta, log_rate))
    return LyapunovCertificate(c1=max(float(np.min(lam_min)), q), c2=float(lam_max[worst]), q=q, worst_step=worst,
                               overflow_step=None, max_window=W, window=L, contraction=theta, worst_start=start,
                               constant=constant, rate=rate)
