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

__all__ = ["QuadraticBasis"]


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
        """``phi(z)`` (38) for ``z`` of shape (..., d): shape (..., size)."""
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

    def next_features_map(self, K: np.ndarray) -> np.ndarray:
        """``T(K)`` (..., size, l*l) with ``phi([eta; -K eta]) = T(K) (eta (x) eta)``.

        This is the linear map that takes the outer product of the next state to the features of
        the next state-action pair under the policy ``f = -K eta`` (the ``z(k+1)`` of (36)).
        """
        l, d = self.l, self.d
        lead = K.shape[:-2]
        M = np.concatenate([np.broadcast_to(np.eye(l), lead + (l, l)), -K], axis=-2)  # (..., d, l)
        MM = (M[..., :, None, :, None] * M[..., None, :, None, :]).reshape(lead + (d * d, l * l))
        return MM[..., self._flat, :]
