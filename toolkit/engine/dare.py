"""The frozen-time DARE compiled, for a method that solves one at every step (``indirect``).

The same structure-preserving doubling algorithm (Chu, Fan, Lin 2005) as the ground truth's batched
NumPy :func:`toolkit.truth.riccati.frozen_dare`, for one system, into workspaces the caller allocates
once (:func:`dare_workspace`), with :func:`toolkit.engine.linalg.solve` in place of LAPACK::

    A' = A (I + G H)^-1 A,  G' = G + A (I + G H)^-1 G A',  H' = H + A' H (I + G H)^-1 A

from ``G = B R^-1 B'``, ``H = S``; ``H`` converges quadratically to the stabilising ``P`` of
``P = A'PA - A'PB (R + B'PB)^-1 B'PA + S``, and the gain is ``K = (R + B'PB)^-1 B'PA``.
The tests check it against ``frozen_dare`` and python-control's ``dare``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .config import INLINE, JIT
from .linalg import solve

__all__ = ["DareWorkspace", "dare_workspace", "dare_gain"]


class DareWorkspace(NamedTuple):
    G: np.ndarray  # (l, l)
    H: np.ndarray  # (l, l)
    Ak: np.ndarray  # (l, l)
    W: np.ndarray  # (l, l) I + G H
    rhs: np.ndarray  # (l, 2l) [A | G]
    V: np.ndarray  # (l, 2l) W^-1 [A | G]
    Ms: np.ndarray  # (l, 3l) the solve's workspace
    T: np.ndarray  # (l, l)
    Hn: np.ndarray  # (l, l)
    Bt: np.ndarray  # (m, l) B', then B'PA
    BR: np.ndarray  # (m, l) R^-1 B'
    Rs: np.ndarray  # (m, m) R + B'PB
    PB: np.ndarray  # (l, m)
    Mm: np.ndarray  # (m, m + l)


@njit(**JIT)
def dare_workspace(l, m):
    return DareWorkspace(np.empty((l, l)), np.empty((l, l)), np.empty((l, l)), np.empty((l, l)), np.empty((l, 2 * l)),
                         np.empty((l, 2 * l)), np.empty((l, 3 * l)), np.empty((l, l)), np.empty((l, l)),
                         np.empty((m, l)), np.empty((m, l)), np.empty((m, m)), np.empty((l, m)), np.empty((m, m + l)))


@njit(**INLINE)
def dare_gain(A, B, S, R, tol, max_iter, K, ws):
    """The stabilising DARE gain of ``(A, B, S, R)`` into ``K`` (m, l); False (K undefined) when the
    doubling does not converge within ``max_iter`` steps to a finite ``P`` (no stabilising solution:
    ``(A, B)`` not stabilisable or ``(A, S)`` not detectable), as ``frozen_dare(strict=False)`` gives NaN."""
    l = A.shape[0]
    m = B.shape[1]
    G, H, Ak, W, rhs, V, Ms, T, Hn = ws.G, ws.H, ws.Ak, ws.W, ws.rhs, ws.V, ws.Ms, ws.T, ws.Hn
    Bt, BR, Rs, PB, Mm = ws.Bt, ws.BR, ws.Rs, ws.PB, ws.Mm
    for c in range(m):
        for j in range(l):
            Bt[c, j] = B[j, c]
    if not solve(R, Bt, BR, Mm):  # R^-1 B'
        return False
    for i in range(l):
        for j in range(l):
            s = 0.0
            for c in range(m):
                s += B[i, c] * BR[c, j]
            T[i, j] = s  # B R^-1 B'
    for i in range(l):
        for j in range(l):
            G[i, j] = 0.5 * (T[i, j] + T[j, i])
            H[i, j] = S[i, j]
            Ak[i, j] = A[i, j]
    done = False
    for _ in range(max_iter):
        for i in range(l):
            for j in range(l):
                s = 1.0 if i == j else 0.0
                for c in range(l):
                    s += G[i, c] * H[c, j]
                W[i, j] = s  # I + G H
                rhs[i, j] = Ak[i, j]
                rhs[i, l + j] = G[i, j]
        if not solve(W, rhs, V, Ms):  # [V1 | V2] = (I + G H)^-1 [A | G]
            return False
        for i in range(l):  # T = H V1
            for j in range(l):
                s = 0.0
                for c in range(l):
                    s += H[i, c] * V[c, j]
                T[i, j] = s
        for i in range(l):  # Hn = H + A' H V1 (symmetrised below)
            for j in range(l):
                s = 0.0
                for c in range(l):
                    s += Ak[c, i] * T[c, j]
                Hn[i, j] = H[i, j] + s
        for i in range(l):  # T = V2 A'
            for j in range(l):
                s = 0.0
                for c in range(l):
                    s += V[i, l + c] * Ak[j, c]
                T[i, j] = s
        for i in range(l):  # G = G + A V2 A' (the upper triangle, mirrored)
            for j in range(i, l):
                s = 0.0
                t = 0.0
                for c in range(l):
                    s += Ak[i, c] * T[c, j]
                    t += Ak[j, c] * T[c, i]
                G[i, j] = 0.5 * ((G[i, j] + s) + (G[j, i] + t))
                G[j, i] = G[i, j]
        for i in range(l):  # A = A V1 (T as the copy of the new A)
            for j in range(l):
                s = 0.0
                for c in range(l):
                    s += Ak[i, c] * V[c, j]
                T[i, j] = s
        change = 0.0
        scale = 0.0
        for i in range(l):
            for j in range(l):
                Ak[i, j] = T[i, j]
                h = 0.5 * (Hn[i, j] + Hn[j, i])  # the new H, symmetrised
                change = max(change, abs(h - H[i, j]))
                scale = max(scale, abs(h))
                H[i, j] = h
        if not (np.isfinite(scale) and scale < 1e150 and np.isfinite(change)):
            return False
        if change <= tol * max(scale, 1.0):
            done = True
            break
    if not done:
        return False
    for i in range(l):  # P B
        for c in range(m):
            s = 0.0
            for j in range(l):
                s += H[i, j] * B[j, c]
            PB[i, c] = s
    for a in range(m):
        for c in range(m):
            s = R[a, c]
            for j in range(l):
                s += B[j, a] * PB[j, c]
            Rs[a, c] = s  # R + B'PB
        for j in range(l):
            s = 0.0
            for i in range(l):
                s += PB[i, a] * A[i, j]
            Bt[a, j] = s  # B'PA
    return solve(Rs, Bt, K, Mm)  # (R + B'PB)^-1 B'PA
