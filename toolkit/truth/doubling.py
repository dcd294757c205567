"""The structure-preserving doubling of the frozen-time DARE (Chu, Fan, Lin 2005), one compiled loop per
system: the kernel of :func:`toolkit.truth.riccati.frozen_dare`."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..jit import JIT

__all__ = ["doubling"]


@njit(**JIT)
def doubling(A, G, S, tol, max_iter, H, done):
    """The doubling iteration of :func:`toolkit.truth.riccati.frozen_dare` for each system ``i`` of ``A``
    (N, l, l), ``G`` (N, l, l) from ``H = S``, in place on ``H`` (N, l, l) and ``done`` (N,): each system
    doubles until its own ``H``
    changes by at most ``tol`` relative (``done``), or stops where ``H`` is not finite or above 1e150 (no
    stabilising solution: not ``done``). ``W = I + G H`` is factored once (Gaussian elimination with partial
    pivoting) for both ``W^-1 A`` and ``W^-1 G``; every product is a loop over the l x l entries, in scratch
    arrays allocated once (NumPy's calls cost more than the arithmetic of a 2 x 2 system).

    The engine's :func:`toolkit.engine.dare.dare_gain` (``indirect``'s DARE at every step) is the same
    iteration, kept apart on purpose: this is the ground truth the engine's is checked against (and both
    against python-control's ``dare``), and the truth's layer does not import the engine's."""
    N, l = A.shape[0], A.shape[1]
    Ak, Gk, Hk, Hn = np.empty((l, l)), np.empty((l, l)), np.empty((l, l)), np.empty((l, l))
    W, V, T = np.empty((l, l)), np.empty((l, 2 * l)), np.empty((l, l))
    for i in range(N):
        Ak[:] = A[i]
        Gk[:] = G[i]
        Hk[:] = S
        ok = False
        for _ in range(max_iter):
            for r in range(l):  # W = I + G H, V = [A | G]
                for c in range(l):
                    acc = 1.0 if r == c else 0.0
                    for t in range(l):
                        acc += Gk[r, t] * Hk[t, c]
                    W[r, c] = acc
                    V[r, c] = Ak[r, c]
                    V[r, l + c] = Gk[r, c]
            singular = False
            for c in range(l):  # V <- W^-1 V
                piv = c
                for r in range(c + 1, l):
                    if abs(W[r, c]) > abs(W[piv, c]):
                        piv = r
                if W[piv, c] == 0.0:
                    singular = True
                    break
                if piv != c:
                    for t in range(l):
                        W[c, t], W[piv, t] = W[piv, t], W[c, t]
                    for t in range(2 * l):
                        V[c, t], V[piv, t] = V[piv, t], V[c, t]
                for r in range(c + 1, l):
                    f = W[r, c] / W[c, c]
                    for t in range(c, l):
                        W[r, t] -= f * W[c, t]
                    for t in range(2 * l):
                        V[r, t] -= f * V[c, t]
            if singular:
                break
            for c in range(l - 1, -1, -1):
                for t in range(2 * l):
                    acc = V[c, t]
                    for r in range(c + 1, l):
                        acc -= W[c, r] * V[r, t]
                    V[c, t] = acc / W[c, c]
            for r in range(l):  # T = H V1
                for c in range(l):
                    acc = 0.0
                    for t in range(l):
                        acc += Hk[r, t] * V[t, c]
                    T[r, c] = acc
            for r in range(l):  # H' = H + A' H V1 (symmetrised below)
                for c in range(l):
                    acc = Hk[r, c]
                    for t in range(l):
                        acc += Ak[t, r] * T[t, c]
                    Hn[r, c] = acc
            for r in range(l):  # T = A V2; G' = G + A V2 A'
                for c in range(l):
                    acc = 0.0
                    for t in range(l):
                        acc += Ak[r, t] * V[t, l + c]
                    T[r, c] = acc
            for r in range(l):
                for c in range(l):
                    acc = Gk[r, c]
                    for t in range(l):
                        acc += T[r, t] * Ak[c, t]
                    W[r, c] = acc  # W is free: G' before its symmetrisation
            for r in range(l):
                for c in range(l):
                    Gk[r, c] = 0.5 * (W[r, c] + W[c, r])
            for r in range(l):  # A' = A V1
                for c in range(l):
                    acc = 0.0
                    for t in range(l):
                        acc += Ak[r, t] * V[t, c]
                    T[r, c] = acc
            Ak[:] = T
            change, scale = 0.0, 0.0
            for r in range(l):
                for c in range(l):
                    h = 0.5 * (Hn[r, c] + Hn[c, r])
                    change = max(change, abs(h - Hk[r, c]))
                    scale = max(scale, abs(h))
                    T[r, c] = h
            Hk[:] = T
            if not scale < 1e150:  # not finite, or diverging: no stabilising solution
                break
            if change <= tol * max(scale, 1.0):
                ok = True
                break
        H[i] = Hk
        done[i] = ok
