"""The quadratic Q-function basis (35)-(38): ``Q(z) = z' H z = phi(z)' theta``.

The paper writes ``phi = z (x) z`` and ``theta = vec(H)`` (35). The Kronecker product repeats every
cross term ``z_i z_j`` twice, so its columns are exactly collinear and least squares on them is
singular; the toolkit uses the same function on its ``(l+m)(l+m+1)/2`` distinct monomials:
``phi = [z_i z_j, i <= j]`` and ``theta = [H_ii, 2 H_ij (i < j)]``, so ``phi' theta = z' H z``
exactly as in (35).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from ..engine.config import INLINE, JIT

__all__ = ["QuadraticBasis", "dimensions", "indices", "h_from_theta_into", "policy_map", "h_at"]


@dataclass(frozen=True)
class QuadraticBasis:
    """Monomials of ``z`` (dimension ``d = l + m``) and the maps between ``theta`` and ``H``."""

    l: int
    m: int

    @property
    def d(self) -> int:
        return self.l + self.m

    @property
    def size(self) -> int:
        """The parameter count ``(l+m)(l+m+1)/2``."""
        return self.d * (self.d + 1) // 2

    @cached_property
    def rows(self) -> np.ndarray:
        return np.triu_indices(self.d)[0]

    @cached_property
    def cols(self) -> np.ndarray:
        return np.triu_indices(self.d)[1]

    @cached_property
    def _flat(self) -> np.ndarray:
        return self.rows * self.d + self.cols

    @cached_property
    def _weight(self) -> np.ndarray:
        return np.where(self.rows == self.cols, 1.0, 0.5)

    def features(self, z: np.ndarray) -> np.ndarray:
        """``phi(z)`` (38) for ``z`` of shape (..., d): shape (..., size); ``phi(z)' theta`` is the
        Q-function (19) ``z' H z`` in the form (35)."""
        return z[..., self.rows] * z[..., self.cols]

    def theta_from_h(self, H: np.ndarray) -> np.ndarray:
        """``theta`` (37) of a symmetric ``H`` (..., d, d)."""
        return H[..., self.rows, self.cols] / self._weight

    def h_from_theta(self, theta: np.ndarray) -> np.ndarray:
        """The symmetric ``H`` (..., d, d) whose quadratic form is ``phi' theta``."""
        half = np.zeros(theta.shape[:-1] + (self.d * self.d,))
        half[..., self._flat] = theta * self._weight
        H = half.reshape(theta.shape[:-1] + (self.d, self.d))
        return H + np.swapaxes(np.triu(H, 1), -1, -2)


@njit(**JIT)
def dimensions(l, m):
    """The sizes of the basis of ``z = [eta; f]`` (eta of dimension l, f of m): ``d = l + m``, the
    ``p = d(d+1)/2`` monomials ``phi(z)`` of (38), and the ``r = l(l+1)/2`` monomials ``chi(eta)`` that
    the next step's features are linear in (``psi = T(K) chi``, :func:`policy_map`)."""
    d = l + m
    return d, d * (d + 1) // 2, l * (l + 1) // 2


@njit(**JIT)
def indices(d):
    """The monomials' row and column indices ``(i, j), i <= j`` in the order of ``np.triu_indices(d)``."""
    p = d * (d + 1) // 2
    rows, cols = np.empty(p, np.int64), np.empty(p, np.int64)
    a = 0
    for i in range(d):
        for j in range(i, d):
            rows[a], cols[a] = i, j
            a += 1
    return rows, cols


@njit(**INLINE)
def h_at(theta, tau, p, rows, cols, H):
    """(35)/(37): the symmetric ``H`` (d, d) of ``theta0 + tau theta1`` (``theta`` = ``[theta0; theta1]``, the
    drift critic's; ``tau = 0``: ``theta0`` alone, the first p entries), so that ``z' H z = phi(z)' theta``."""
    for i in range(p):
        v = theta[i]
        if tau != 0.0:
            v += tau * theta[p + i]  # theta(t) = theta0 + tau theta1
        r, c = rows[i], cols[i]
        if r == c:
            H[r, r] = v
        else:
            H[r, c] = 0.5 * v
            H[c, r] = 0.5 * v


@njit(**INLINE)
def h_from_theta_into(theta, b, rows, cols, H):
    """(35)/(37): the symmetric ``H`` (d, d) of run b's ``theta[b]``, so that ``z' H z = phi(z)' theta``."""
    h_at(theta[b], 0.0, rows.shape[0], rows, cols, H)


@njit(**INLINE)
def policy_map(K, b, rows, cols, M, T):
    """(23) ``T(K)`` (p, r) of run b's gain ``K[b]`` (m, l): ``phi([eta; -K eta]) = T(K) chi(eta)``, with
    ``chi`` the r = l(l+1)/2 monomials ``eta_c eta_e`` (c <= e) in the order of the basis; ``M`` (l + m, l)
    receives ``[I; -K]``, the next state-action under the policy, ``z(k+1) = M eta(k+1)``."""
    l = M.shape[1]
    m = K.shape[1]
    for i in range(l):
        for j in range(l):
            M[i, j] = 1.0 if i == j else 0.0
    for i in range(m):
        for j in range(l):
            M[l + i, j] = -K[b, i, j]  # (23) u(k+1) = -K eta(k+1)
    for i in range(rows.shape[0]):  # phi_i(M eta) = sum_(c<=e) T[i, ce] eta_c eta_e
        ri, ci = rows[i], cols[i]
        j = 0
        for c in range(l):
            T[i, j] = M[ri, c] * M[ci, c]
            j += 1
            for e in range(c + 1, l):
                T[i, j] = M[ri, c] * M[ci, e] + M[ri, e] * M[ci, c]
                j += 1
