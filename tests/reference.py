"""Independent NumPy references the tests check the compiled kernels against (not used by the package)."""

import numpy as np


class EWRLS:
    """Batched EWRLS (39)-(42) in NumPy: ``theta`` (B, p) and ``W`` (B, p, p) for B estimators, the
    reset (42) tested on the smallest eigenvalue at every step."""

    def __init__(self, theta0, forgetting, rho0, rho1=None):
        self.forgetting, self.rho0, self.rho1 = forgetting, rho0, rho1
        self.theta = np.atleast_2d(np.asarray(theta0, dtype=float)).copy()
        B, p = self.theta.shape
        self._eye = np.eye(p)
        self.W = np.broadcast_to(rho0 * self._eye, (B, p, p)).copy()
        self.resets = np.zeros(B, dtype=np.int64)

    def update(self, phi, d):
        lam = self.forgetting
        Wphi = np.einsum("bij,bj->bi", self.W, phi)
        F = Wphi / (lam + np.einsum("bi,bi->b", phi, Wphi))[:, None]  # (41)
        self.theta += F * (d - np.einsum("bi,bi->b", phi, self.theta))[:, None]  # (40)
        W = (self.W - F[:, :, None] * Wphi[:, None, :]) / lam  # (41)
        self.W = 0.5 * (W + np.swapaxes(W, -1, -2))
        if self.rho1 is not None:
            low = np.linalg.eigvalsh(self.W)[:, 0] <= self.rho1  # (42)
            if np.any(low):
                self.W[low] = self.rho0 * self._eye
                self.resets += low


def next_features_map(basis, K):
    """``T(K)`` (..., size, l*l) with ``phi([eta; -K eta]) = T(K) (eta (x) eta)`` (the ``z(k+1)`` of (36))."""
    l, d = basis.l, basis.d
    lead = K.shape[:-2]
    M = np.concatenate([np.broadcast_to(np.eye(l), lead + (l, l)), -K], axis=-2)  # (..., d, l)
    MM = (M[..., :, None, :, None] * M[..., None, :, None, :]).reshape(lead + (d * d, l * l))
    flat = basis.rows * d + basis.cols
    return MM[..., flat, :]
