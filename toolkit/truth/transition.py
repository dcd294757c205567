"""The transition matrix of a time-varying closed loop ``z(k+1) = A(k) z(k)``: its growth over windows of
the run, the worst window's contraction, and the monodromy matrix of a periodic schedule.

.. math::

    \\Phi(k, j) = A(k-1) A(k-2) \\cdots A(j), \\qquad \\Phi(j, j) = I

The loop is uniformly exponentially stable (Rugh, *Linear System Theory*, 2nd ed. 1996) when
``|Phi(k, j)| <= c r^(k-j)`` with ``r < 1`` for every ``k >= j``. Here that is read off windows: if every
window of ``L`` steps contracts, ``|Phi(j+L, j)| <= theta < 1`` for all j, and ``M`` bounds every shorter
window, then by submultiplicativity ``|Phi(k, j)| <= M theta^floor((k-j)/L)``. Every norm is the
spectral norm. Products are kept as a unit-Frobenius matrix and the logarithm of its scale, so a
growing loop overflows nothing: the figures are reported as natural logarithms where they can be huge.

The window products are built by doubling, ``Phi(j+2L, j) = Phi(j+2L, j+L) Phi(j+L, j)``, so the
contraction of windows 1, 2, 4, ..., L costs ``O(N log L)`` products of ``n x n`` matrices, not the
``O(N^2)`` of all pairs; the peak over every window length up to ``peak_length`` is exact, beyond it a
bound from the binary decomposition of the length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..jit import JIT
from ..errors import InputError
from ..validation import _real_array, check_finite, check_nonnegative_int
from .products import product_into

__all__ = ["closed_loop_schedule", "check_schedule", "TransitionGrowth", "transition_growth", "Monodromy",
           "monodromy", "sym_eig_extremes", "log_norm2", "norm2_squared", "spectral_radii"]


def closed_loop_schedule(Ae, Be, K1) -> np.ndarray:
    """``A_cl(k) = Ae(k) - Be(k) K1(k)`` of the environment (1) under ``f = -K1 x - K2 p`` (50).

    Ae : (N, n, n), Be : (N, n, m), K1 : (N, m, n), finite; returns (N, n, n). The reference part of
    (50), ``-Be K2 p``, is an input of this loop, not part of it (see :mod:`toolkit.truth.certificate`).
    """
    Ae = _real_array("Ae", Ae, "an array of shape (N, n, n)")
    Be = _real_array("Be", Be, "an array of shape (N, n, m)")
    K1 = _real_array("K1", K1, "an array of shape (N, m, n)")
    if Ae.ndim != 3 or Ae.shape[1] != Ae.shape[2] or Ae.shape[0] < 1:
        raise InputError(f"Ae: expected shape (N, n, n) with N >= 1, got {Ae.shape}")
    N, n = Ae.shape[:2]
    if Be.ndim != 3 or Be.shape[:2] != (N, n):
        raise InputError(f"Be: expected shape ({N}, {n}, m) to match Ae {Ae.shape}, got {Be.shape}")
    m = Be.shape[2]
    if K1.shape != (N, m, n):
        raise InputError(f"K1: expected shape ({N}, {m}, {n}) (one m x n gain per step of the environment), "
                         f"got {K1.shape}")
    for name, v in (("Ae", Ae), ("Be", Be), ("K1", K1)):
        check_finite(name, v)
    return Ae - Be @ K1


def check_schedule(A, name: str = "A") -> np.ndarray:
    """``A`` as a finite float array of shape (N, n, n), N >= 1 (a closed-loop schedule)."""
    A = _real_array(name, A, "an array of shape (N, n, n)")
    if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] < 1 or A.shape[1] < 1:
        raise InputError(f"{name}: expected shape (N, n, n) with N, n >= 1, got {A.shape}")
    check_finite(name, A)
    return np.ascontiguousarray(A)


# ---------------------------------------------------------------------------------------------------
# compiled helpers: symmetric eigenvalues by cyclic Jacobi, spectral norms, scaled products

@njit(**JIT)
def sym_eig_extremes(S, work):
    """Smallest and largest eigenvalue of the symmetric ``S`` (n, n) by cyclic Jacobi rotations
    (``work``: an n x n workspace; S is not changed), in closed form for n <= 2."""
    n = S.shape[0]
    if n == 1:
        return S[0, 0], S[0, 0]
    if n == 2:  # mean -+ sqrt(((a - d) / 2)^2 + b^2)
        a, d, b = S[0, 0], S[1, 1], 0.5 * (S[0, 1] + S[1, 0])
        mid, half = 0.5 * (a + d), 0.5 * (a - d)
        r = np.sqrt(half * half + b * b)
        return mid - r, mid + r
    for i in range(n):
        for j in range(n):
            work[i, j] = 0.5 * (S[i, j] + S[j, i])
    for sweep in range(60):
        off = 0.0
        diag = 0.0
        for i in range(n):
            diag += work[i, i] * work[i, i]
            for j in range(i + 1, n):
                off += work[i, j] * work[i, j]
        if off <= 1e-30 * diag or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = work[p, q]
                if apq == 0.0:
                    continue
                theta = (work[q, q] - work[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for r in range(n):  # W <- W J (columns p, q)
                    wrp, wrq = work[r, p], work[r, q]
                    work[r, p] = c * wrp - s * wrq
                    work[r, q] = s * wrp + c * wrq
                for r in range(n):  # W <- J' W (rows p, q)
                    wpr, wqr = work[p, r], work[q, r]
                    work[p, r] = c * wpr - s * wqr
                    work[q, r] = s * wpr + c * wqr
    lo = work[0, 0]
    hi = work[0, 0]
    for i in range(1, n):
        lo = min(lo, work[i, i])
        hi = max(hi, work[i, i])
    return lo, hi


@njit(**JIT)
def norm2_squared(M, gram, work):
    """``|M|_2^2`` (the spectral norm squared): the largest eigenvalue of ``M'M``, 0 for M = 0. No ``exp`` or
    ``log`` on the way: those of NumPy (its SIMD loops, run when the kernels are interpreted) and of the C
    library (compiled) may differ in the last bit, and the interpreted run gives the compiled one's numbers."""
    return max(_gram_max(M, gram, work), 0.0)


@njit(**JIT)
def log_norm2(M, gram, work):
    """``log |M|_2`` (spectral norm) through the largest eigenvalue of ``M'M`` (``-inf`` for M = 0)."""
    hi = _gram_max(M, gram, work)
    if hi <= 0.0:
        return -np.inf
    return 0.5 * np.log(hi)


@njit(**JIT)
def _scaled_product(X, Y, out):
    """``out = X Y / |X Y|_F``; returns ``log |X Y|_F`` (``-inf`` and out = 0 when the product is 0)."""
    n = X.shape[0]
    ss = product_into(X, Y, out)
    if ss == 0.0:
        return -np.inf
    f = np.sqrt(ss)
    for i in range(n):
        for j in range(n):
            out[i, j] /= f
    return np.log(f)


@njit(**JIT)
def _unit_steps(A, W, logs, lognorm):
    """The one-step windows: ``W(j) = A(j) / |A(j)|_F``, ``logs(j) = log |A(j)|_F``, their log 2-norms."""
    N, n = A.shape[0], A.shape[1]
    gram = np.empty((n, n))
    work = np.empty((n, n))
    eye = np.eye(n)
    for j in range(N):
        logs[j] = _scaled_product(A[j], eye, W[j])
        lognorm[j] = logs[j] + log_norm2(W[j], gram, work) if np.isfinite(logs[j]) else -np.inf


@njit(**JIT)
def _double(W, logs, L, W2, logs2, lognorm2):
    """Windows of 2L steps from windows of L: ``Phi(j+2L, j) = Phi(j+2L, j+L) Phi(j+L, j)`` for the
    ``count = len(W) - L`` starts that fit."""
    n = W.shape[1]
    gram = np.empty((n, n))
    work = np.empty((n, n))
    for j in range(W.shape[0] - L):
        s = _scaled_product(W[j + L], W[j], W2[j])
        logs2[j] = logs[j + L] + logs[j] + s
        lognorm2[j] = logs2[j] + log_norm2(W2[j], gram, work) if np.isfinite(logs2[j]) else -np.inf


@njit(**JIT)
def _gram_max(M, gram, work):
    """``lambda_max(M'M) = |M|_2^2``."""
    product_into(M.T, M, gram)
    return sym_eig_extremes(gram, work)[1]


@njit(**JIT)
def _peak(A, length):
    """``max_{j, 1 <= i <= length} log |Phi(j+i, j)|_2`` over every window that fits (exact, O(N length)).
    Each start's product runs unscaled and is rescaled only when its norm leaves [1e-100, 1e100], so
    the logarithm is taken once per rescaling, not per product."""
    N, n = A.shape[0], A.shape[1]
    gram = np.empty((n, n))
    work = np.empty((n, n))
    cur = np.empty((n, n))
    nxt = np.empty((n, n))
    best = -np.inf
    for j in range(N):
        for a in range(n):
            for b in range(n):
                cur[a, b] = 1.0 if a == b else 0.0
        scale = 0.0  # log of the factor taken out of cur
        local = 0.0  # the largest |cur|_2^2 since the last rescaling
        for i in range(min(length, N - j)):
            product_into(A[j + i], cur, nxt)
            cur[:, :] = nxt
            g = _gram_max(cur, gram, work)
            if g > local:
                local = g
            if g > 1e200 or (0.0 < g < 1e-200):
                if local > 0.0:
                    best = max(best, scale + 0.5 * np.log(local))
                f = np.sqrt(g)
                for a in range(n):
                    for b in range(n):
                        cur[a, b] /= f
                scale += np.log(f)
                local = 1.0
            elif g == 0.0:
                break
        if local > 0.0:
            best = max(best, scale + 0.5 * np.log(local))
    return best


@njit(**JIT)
def spectral_radii(A, out):
    """The frozen spectral radius of every ``A(k)`` (N, n, n) into ``out`` (N,): the 2 x 2 eigenvalues
    ``tr/2 -+ sqrt(tr^2/4 - det)`` in closed form, larger n through LAPACK."""
    N, n = A.shape[0], A.shape[1]
    for k in range(N):
        if n == 1:
            out[k] = abs(A[k, 0, 0])
        elif n == 2:
            half = 0.5 * (A[k, 0, 0] + A[k, 1, 1])
            det = A[k, 0, 0] * A[k, 1, 1] - A[k, 0, 1] * A[k, 1, 0]
            disc = half * half - det
            if disc >= 0.0:
                r = np.sqrt(disc)
                out[k] = max(abs(half + r), abs(half - r))
            else:
                out[k] = np.sqrt(det)  # complex pair: |lambda|^2 = det
        else:
            out[k] = np.max(np.abs(np.linalg.eigvals(A[k].astype(np.complex128))))


@dataclass(frozen=True)
class TransitionGrowth:
    """The growth of ``Phi`` over the run's windows (natural logarithms of spectral norms).

    ``window``: the window L the verdict uses (the shortest power of two up to ``max_window`` whose every
    window contracts, else ``max_window``); ``contraction``: ``theta = max_j |Phi(j+L, j)|`` (the worst
    window), ``worst_start`` its j; ``peak``: ``max |Phi(j+i, j)|`` over ``1 <= i <= peak_length``, exact;
    ``peak_bound``: a bound on every window shorter than L (at least 1, the empty window); when the
    loop does not contract, ``peak_length`` is at most 8;
    ``contractions``: theta for L = 1, 2, 4, ... as computed; ``final_growth``: ``log |Phi(N, 0)|`` over
    the whole run. When the loop contracts and ``L <= peak_length``, ``peak`` is the largest
    ``|Phi(k, j)|`` over all pairs ``k > j`` of the run, exactly (a longer window is full windows, each
    at most theta, times a shorter one). When ``contracts`` (theta < 1) every pair obeys
    ``|Phi(k, j)| <= constant rate^(k-j)`` with ``rate = theta^(1/L)`` and ``constant = peak_bound / theta``.
    """

    window: int
    contraction: float
    worst_start: int
    peak: float
    peak_length: int
    peak_bound: float
    contractions: dict
    final_growth: float
    max_window: int

    @property
    def contracts(self) -> bool:
        return bool(self.contraction < 1.0)

    @property
    def rate(self) -> float:
        return float(self.contraction ** (1.0 / self.window)) if self.contracts else float("inf")

    @property
    def constant(self) -> float:
        """``M / theta`` (``M`` when theta = 0: every window of L steps maps to 0)."""
        if not self.contracts:
            return float("inf")
        return float(self.peak_bound / self.contraction) if self.contraction > 0 else float(self.peak_bound)


def default_window(steps: int) -> int:
    """The longest window a verdict may use: the largest power of two at most half the run (so the run
    holds at least two disjoint contracting windows), at least 1."""
    return 1 << max(0, int(np.floor(np.log2(max(steps // 2, 1)))))


def transition_growth(A, max_window: int | None = None, peak_length: int = 32) -> TransitionGrowth:
    """The window growth of the schedule ``A`` (N, n, n): see :class:`TransitionGrowth`.

    ``max_window`` (default ``default_window(N)``) is rounded down to a power of two; ``peak_length``
    windows are searched exhaustively for the peak (``O(N peak_length)``), longer ones bounded.
    """
    A = check_schedule(A)
    N, n = A.shape[:2]
    W_max = default_window(N) if max_window is None else check_nonnegative_int("max_window", max_window, minimum=1)
    W_max = 1 << int(np.floor(np.log2(min(W_max, N))))
    peak_length = check_nonnegative_int("peak_length", peak_length, minimum=1)
    W = np.empty((N, n, n))
    logs = np.empty(N)
    lognorm = np.empty(N)
    _unit_steps(A, W, logs, lognorm)
    L, levels, chosen = 1, {}, None
    level_max = []  # max_j log |Phi(j+2^b, j)| for b = 0, 1, ...
    while True:
        valid = lognorm[: N - L + 1]
        level_max.append(float(valid.max()))
        with np.errstate(over="ignore"):
            levels[L] = float(np.exp(valid.max()))
        if valid.max() < 0.0 or 2 * L > W_max:
            chosen = (L, levels[L], int(np.argmax(valid)))
            break
        W2, logs2, ln2 = np.empty_like(W), np.full(N, -np.inf), np.full(N, -np.inf)
        _double(W, logs, L, W2, logs2, ln2)
        W, logs, lognorm, L = W2, logs2, ln2, 2 * L
    L, theta, worst = chosen
    # every window longer than L is full windows (each <= theta < 1) times a shorter one: when the loop
    # contracts, the largest |Phi| over all pairs is over lengths 1..L, exact when L <= peak_length
    # (a loop that does not contract shows its growth in theta and final_growth: 8 lengths are searched)
    plen = min(L if theta < 1.0 else 8, peak_length, N)
    with np.errstate(over="ignore"):  # a growing loop's figures are inf, not an error
        peak = float(np.exp(_peak(A, plen)))
        # windows shorter than L: exact up to plen, beyond it the product over the binary digits of the length
        binary = float(np.exp(sum(max(0.0, v) for v in level_max[: int(np.log2(L))])))
    bound = max(1.0, peak) if L - 1 <= plen else max(1.0, peak, binary)
    return TransitionGrowth(window=L, contraction=theta, worst_start=worst, peak=peak, peak_length=plen,
                            peak_bound=bound, contractions=levels, final_growth=_final_growth(A),
                            max_window=W_max)


def _final_growth(A: np.ndarray) -> float:
    """``log |Phi(N, 0)|_2`` (the run's whole product)."""
    cur, scale = _product(A, A.shape[0])
    n = A.shape[1]
    return float(scale + log_norm2(cur, np.empty((n, n)), np.empty((n, n)))) if np.isfinite(scale) else -np.inf


@njit(**JIT)
def _product(A, T):
    """``Phi(T, 0) = e^scale cur`` with ``|cur|_F = 1``, scaled as it goes (scale ``-inf``: the product is 0)."""
    n = A.shape[1]
    cur = np.eye(n)
    nxt = np.empty((n, n))
    scale = 0.0
    for k in range(T):
        s = _scaled_product(A[k], cur, nxt)
        if not np.isfinite(s):
            return cur, -np.inf
        scale += s
        cur[:, :] = nxt
    return cur, scale


@dataclass(frozen=True)
class Monodromy:
    """The monodromy matrix ``Phi(T, 0)`` of a schedule of period T (Floquet): a T-periodic loop is
    exponentially stable iff its spectral radius is below 1, exactly; ``rate = radius^(1/T)`` per step.
    ``periodic``: whether the schedule given repeats with period T to rounding (when not, the radius
    describes the first period only)."""

    period: int
    spectral_radius: float
    rate: float
    periodic: bool

    @property
    def stable(self) -> bool:
        return bool(self.spectral_radius < 1.0)


def monodromy(A, period: int) -> Monodromy:
    """:class:`Monodromy` of the first ``period`` steps of ``A`` (N, n, n), ``1 <= period <= N``."""
    A = check_schedule(A)
    N = A.shape[0]
    T = check_nonnegative_int("period", period, minimum=1)
    if T > N:
        raise InputError(f"period: expected at most the schedule's {N} steps, got {T}")
    cur, log_scale = _product(A, T)  # Phi(T, 0) = e^log_scale cur
    if not np.isfinite(log_scale):
        return Monodromy(T, 0.0, 0.0, _is_periodic(A, T))
    log_rho = log_scale + np.log(max(np.max(np.abs(np.linalg.eigvals(cur))), np.finfo(float).tiny))
    rho = float(np.exp(log_rho))
    return Monodromy(T, rho, float(np.exp(log_rho / T)), _is_periodic(A, T))


def _is_periodic(A: np.ndarray, T: int) -> bool:
    if T == A.shape[0]:
        return True
    tol = 1e-9 * max(float(np.max(np.abs(A))), 1.0)  # a profile computed from sin/cos repeats to ~1e-13 only
    return bool(np.max(np.abs(A[T:] - A[:-T])) <= tol)
