"""Small dense linear algebra on a tile of lanes: the arrays' last axis is the lane (one run each),
``TILE`` lanes long, so every loop over lanes is a loop the compiler vectorises.

The functions do, lane by lane, the arithmetic of :func:`toolkit.engine.linalg.solve` and
:func:`toolkit.engine.linalg.is_pd` in the same order (so each lane's numbers are bitwise those of the
per-run functions); where a per-run function branches (a row swap, an early return) the lanes select.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import INLINE
from .simd import sqrt

TILE = 64
"""Lanes per tile: runs stepped together. 64, not 16: LLVM vectorises a loop over the lanes eight doubles at a
time on AVX-512 and interleaves, so a loop of 16 ran in its scalar remainder (docs/topics/ensemble-kernel.md,
its last section: the drift critic's lanes took 0.77 of the per-run time at 16, 0.29 at 64)."""


@njit(**INLINE)
def solve_lanes(M, p, r, X, ok, piv, best):
    """Solve ``A X = Bm`` in every lane by Gaussian elimination with partial pivoting, from the
    augmented ``M`` (p, p + r, TILE) = ``[A | Bm]`` (overwritten) into ``X`` (p, r, TILE); ``ok`` (TILE,)
    receives 1 where every pivot was nonzero and finite, else 0 (that lane's X undefined): lane by lane
    :func:`toolkit.engine.linalg.solve`. The row swap reads and writes each lane's pivot row (``piv``,
    ``best``: (TILE,) int64 and float workspaces); column c below the pivot holds the rows' factors."""
    T = M.shape[2]  # the lanes: a length known at run time, so the loops over lanes vectorise
    for t in range(T):
        ok[t] = 1
    for c in range(p):
        for t in range(T):
            piv[t] = c
            best[t] = abs(M[c, c, t])
        for i in range(c + 1, p):
            for t in range(T):
                v = abs(M[i, c, t])
                better = v > best[t]
                best[t] = v if better else best[t]
                piv[t] = i if better else piv[t]
        for t in range(T):
            good = (best[t] > 0.0) and np.isfinite(best[t])
            ok[t] = ok[t] if good else 0
        swaps = 0
        for t in range(T):
            swaps += 1 if piv[t] != c else 0
        if swaps > 0:  # rows c and piv exchanged in each lane (piv == c: the row onto itself)
            for j in range(c, p + r):
                for t in range(T):
                    pt = piv[t]
                    a = M[c, j, t]
                    b = M[pt, j, t]
                    M[c, j, t] = b
                    M[pt, j, t] = a
        for t in range(T):
            best[t] = 1.0 / M[c, c, t]  # the pivot's inverse
        for i in range(c + 1, p):
            for t in range(T):
                M[i, c, t] = M[i, c, t] * best[t]  # the row's factor, where column c is never read again
            for j in range(c + 1, p + r):
                for t in range(T):
                    fct = M[i, c, t]
                    v = M[i, j, t] - fct * M[c, j, t]
                    M[i, j, t] = v if fct != 0.0 else M[i, j, t]
    for j in range(r):
        for i in range(p - 1, -1, -1):
            for t in range(T):
                best[t] = M[i, p + j, t]
            for s in range(i + 1, p):
                for t in range(T):
                    best[t] -= M[i, s, t] * X[s, j, t]
            for t in range(T):
                X[i, j, t] = best[t] / M[i, i, t]


@njit(**INLINE)
def is_pd_lanes(M, p, L, ok, s):
    """Whether ``M`` (p, p, TILE) (symmetric, its lower triangle read) is positive definite in each lane,
    into ``ok`` (TILE,) (1 or 0): a Cholesky factorisation into ``L`` (p, p, TILE), lane by lane
    :func:`toolkit.engine.linalg.is_pd` with no shift. ``s`` (TILE,) is a workspace."""
    T = M.shape[2]
    for t in range(T):
        ok[t] = 1
    for j in range(p):
        for t in range(T):
            s[t] = M[j, j, t] - 0.0
        for c in range(j):
            for t in range(T):
                s[t] -= L[j, c, t] * L[j, c, t]
        for t in range(T):
            ok[t] = ok[t] if s[t] > 0.0 else 0
            L[j, j, t] = sqrt(s[t])
        for i in range(j + 1, p):
            for t in range(T):
                s[t] = M[i, j, t]
            for c in range(j):
                for t in range(T):
                    s[t] -= L[i, c, t] * L[j, c, t]
            for t in range(T):
                L[i, j, t] = s[t] / L[j, j, t]
