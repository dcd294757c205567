"""Small dense linear algebra for the compiled kernels, written out into caller-owned workspaces.

At the sizes of this problem (a few to a few hundred unknowns) a LAPACK call or an allocation costs
more than the arithmetic, so the kernels solve by Gaussian elimination with partial pivoting and
test definiteness by attempting a Cholesky factorisation, into workspaces the caller allocates once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import JIT

__all__ = ["finite", "all_finite", "solve", "solve_small", "is_pd", "is_pd_shifted"]


@njit(**JIT)
def finite(a):
    """True when every entry of ``a`` is finite."""
    for v in a.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(**JIT)
def all_finite(a, b, c, d):
    """True when every entry of the four arrays is finite (the measurement check of every learning step)."""
    return finite(a) and finite(b) and finite(c) and finite(d)


@njit(**JIT)
def solve(A, Bm, X, M):
    """Solve ``A X = Bm`` (A: p x p, Bm and X: p x r) by Gaussian elimination with partial pivoting,
    in the workspace ``M`` (p, p + r); A and Bm are read before X is written, so ``X`` may be ``Bm``.

    Returns False (X undefined) when a pivot is zero or not finite.
    """
    p = A.shape[0]
    r = Bm.shape[1]
    for i in range(p):
        for j in range(p):
            M[i, j] = A[i, j]
        for j in range(r):
            M[i, p + j] = Bm[i, j]
    for c in range(p):
        piv = c
        best = abs(M[c, c])
        for i in range(c + 1, p):
            v = abs(M[i, c])
            if v > best:
                best, piv = v, i
        if not (best > 0.0) or not np.isfinite(best):
            return False
        if piv != c:
            for j in range(c, p + r):
                t = M[c, j]
                M[c, j] = M[piv, j]
                M[piv, j] = t
        inv = 1.0 / M[c, c]
        for i in range(c + 1, p):
            fct = M[i, c] * inv
            if fct != 0.0:
                for j in range(c, p + r):
                    M[i, j] -= fct * M[c, j]
    for j in range(r):
        for i in range(p - 1, -1, -1):
            s = M[i, p + j]
            for t in range(i + 1, p):
                s -= M[i, t] * X[t, j]
            X[i, j] = s / M[i, i]
    return True


@njit(**JIT)
def solve_small(A, Bm, X):
    """:func:`solve` with its own workspace (for tests and one-off calls)."""
    return solve(A, Bm, X, np.empty((A.shape[0], A.shape[0] + Bm.shape[1])))


@njit(**JIT)
def is_pd(M, shift, L):
    """Whether ``M - shift I`` (symmetric) is positive definite, by attempting a Cholesky factorisation
    into the workspace ``L`` (p, p) (only its lower triangle is written and read)."""
    p = M.shape[0]
    for j in range(p):
        s = M[j, j] - shift
        for t in range(j):
            s -= L[j, t] * L[j, t]
        if not (s > 0.0):
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, p):
            s = M[i, j]
            for t in range(j):
                s -= L[i, t] * L[j, t]
            L[i, j] = s / L[j, j]
    return True


@njit(**JIT)
def is_pd_shifted(M, shift):
    """:func:`is_pd` with its own workspace (for tests and one-off calls)."""
    return is_pd(M, shift, np.zeros(M.shape))
