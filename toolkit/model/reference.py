"""The reference generator (46): ``p(k+1) = U p(k)``, ``xd(k) = G p(k)``, optionally re-triggered."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import as_matrix, as_vector, check_nonnegative_int, check_observable

__all__ = ["Reference"]


@dataclass(frozen=True)
class Reference:
    """``U`` (q x q), ``G`` (n x q), the initial state ``p0`` (q), and an optional re-trigger period.

    With ``retrigger = T`` the state is set back to ``p0`` at steps T, 2T, ...; the transitions
    into those steps are not transitions of (46) and no temporal-difference update may use them.
    Invariant: ``(U, G)`` observable, as (46) requires.
    """

    U: np.ndarray
    G: np.ndarray
    p0: np.ndarray
    retrigger: int | None = None

    def __post_init__(self):
        U = as_matrix("U", self.U)
        if U.shape[0] != U.shape[1]:
            raise InputError(f"U: expected a square matrix, got shape {U.shape}")
        G = as_matrix("G", self.G, shape=(None, U.shape[0]))
        p0 = as_vector("p0", self.p0)  # a copy: the caller's array is not kept
        if p0.shape != (U.shape[0],):
            raise InputError(f"p0: expected {U.shape[0]} entries to match U {U.shape}, got {p0.shape[0]}")
        check_observable(U, G)
        radius = float(np.max(np.abs(np.linalg.eigvals(U))))
        if not radius < 1.0:  # p is not driven by f: (48) is stabilisable only if U is Schur stable
            raise InputError(f"U: expected a reference generator whose eigenvalues lie inside the unit circle (the "
                             f"force f does not act on p, so the cost (49) of the augmented problem (47)-(48) is "
                             f"finite only when p decays; the paper takes U = 0.99), got spectral radius {radius:.6g}")
        if self.retrigger is not None:
            object.__setattr__(self, "retrigger", check_nonnegative_int("retrigger", self.retrigger, minimum=1))
        object.__setattr__(self, "U", U)
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "p0", p0)

    @property
    def q(self) -> int:
        return self.U.shape[0]

    def states(self, steps: int, start: int = 0, p_start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``p(start..start+steps)`` of shape (steps+1, q) and ``valid`` of shape (steps,).

        ``valid[i]`` is False where ``p(start+i+1)`` is a re-trigger rather than ``U p(start+i)``.
        ``p_start`` is ``p(start)`` (default: ``p0`` at ``start = 0``; a long run passes the last state).
        """
        p = np.empty((steps + 1, self.q))
        valid = np.ones(steps, dtype=bool)
        p[0] = self.p0 if p_start is None else p_start
        for i in range(steps):
            k = start + i
            if self.retrigger is not None and (k + 1) % self.retrigger == 0:
                p[i + 1] = self.p0
                valid[i] = False
            else:
                p[i + 1] = self.U @ p[i]  # (46)
        return p, valid
