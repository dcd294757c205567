"""The reference generator (46): ``p(k+1) = U p(k)``, ``xd(k) = G p(k)``, optionally re-triggered."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import as_matrix, as_vector, check_nonnegative_int, check_observable

__all__ = ["Reference"]


@dataclass(frozen=True)
class Reference:
    """The reference generator (46): ``p(k+1) = U p(k)``, ``xd(k) = G p(k)``, optionally re-triggered.

    With ``retrigger = T`` the state is set back to ``p0`` at steps T, 2T, ...; the transitions
    into those steps are not transitions of (46) and no temporal-difference update may use them.
    Invariant: ``(U, G)`` observable, as (46) requires, and ``U`` Schur stable (``f`` does not act on
    ``p``, so the cost (49) is finite only when ``p`` decays).

    Parameters
    ----------
    U : (q, q) array_like or float
        The generator's matrix.
    G : (n, q) array_like or float
        The output map from ``p`` to the desired position ``xd``.
    p0 : (q,) array_like or float
        The initial state ``p(0)``.
    retrigger : int or None, optional
        The re-trigger period T (None: never).

    Attributes
    ----------
    U, G, p0 : ndarray
        The validated copies (2-D, 2-D, 1-D).
    retrigger : int or None
        The period.

    Raises
    ------
    InputError
        If ``U`` is not square or not Schur stable, the shapes do not match, ``(U, G)`` is not
        observable, or ``retrigger`` is not a positive integer.

    References
    ----------
    The reference generator (46) of the paper (Section III-C).

    Examples
    --------
    >>> from toolkit import Reference
    >>> ref = Reference(U=0.99, G=1.0, p0=0.4, retrigger=3)
    >>> p, valid = ref.states(4)
    >>> p[:, 0].round(4), valid
    (array([0.4  , 0.396, 0.392, 0.4  , 0.396]), array([ True,  True, False,  True]))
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
        key = (steps, start, None if p_start is None else np.asarray(p_start, dtype=float).tobytes())
        memo = self.__dict__.setdefault("_states_memo", {})  # a pure function of the frozen fields: kept, copied out
        if key not in memo:
            if len(memo) >= 4:
                memo.pop(next(iter(memo)))
            memo[key] = self._compute_states(steps, start, p_start)
        p, valid = memo[key]
        return p.copy(), valid.copy()

    def __getstate__(self) -> dict:  # a pickled reference (a sweep's worker) leaves the memo behind
        return {k: v for k, v in self.__dict__.items() if k != "_states_memo"}

    def _compute_states(self, steps: int, start: int, p_start) -> tuple[np.ndarray, np.ndarray]:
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
