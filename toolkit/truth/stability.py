"""Stability checks: frozen-time closed-loop spectral radius, Lyapunov cost of a gain, positive definiteness (Lemma 2)."""

from __future__ import annotations

import numpy as np

__all__ = [
    "closed_loop",
    "spectral_radius",
    "gain_cost",
    "gain_cost_control",
    "min_eigenvalue",
    "is_positive_definite",
]


def closed_loop(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``A - B K`` for ``f = -K eta``; batched over leading axes."""
    return A - B @ K


def spectral_radius(M: np.ndarray) -> np.ndarray:
    """Largest eigenvalue modulus of each square matrix in ``M``.

    Parameters
    ----------
    M : (..., l, l) array_like
        Square matrices.

    Returns
    -------
    (...) ndarray
        ``max |eig(M)|`` of each; a closed loop ``A - BK`` is Schur stable where it is below 1.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import spectral_radius
    >>> spectral_radius(np.array([[[0.5, 1.0], [0.0, -0.8]], [[0.0, 1.0], [-1.0, 0.0]]]))
    array([0.8, 1. ])
    """
    return np.max(np.abs(np.linalg.eigvals(M)), axis=-1)


def gain_cost(A: np.ndarray, B: np.ndarray, S: np.ndarray, R: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``J(K) = trace(P_K)`` on each frozen system, ``inf`` where ``A - BK`` is not Schur stable.

    ``P_K`` solves the Lyapunov equation ``P = S + K'RK + (A-BK)' P (A-BK)``: the cost of the gain
    from an identity initial covariance. Solved for every step at once through the Kronecker form
    ``(I - Acl' (x) Acl') vec(P) = vec(S + K'RK)``; :func:`gain_cost_control` is the python-control
    (``dlyap``) version the tests compare it with.

    Parameters
    ----------
    A : (N, l, l) array_like
        The frozen state matrices.
    B : (N, l, m) array_like
        The frozen input matrices.
    S : (l, l) array_like
        The state weight.
    R : (m, m) array_like
        The input weight.
    K : (N, m, l) array_like
        The gains, ``f = -K eta``.

    Returns
    -------
    (N,) ndarray
        ``J(K(k))`` on step k's frozen system (``inf`` where unstable).

    Examples
    --------
    The DARE gain has the least cost, the trace of the DARE solution:

    >>> import numpy as np
    >>> from toolkit import build_scenario, frozen_dare, gain_cost
    >>> p = build_scenario("paper", steps=5).problem
    >>> dare = frozen_dare(p.A, p.B, p.S, p.R)
    >>> bool(np.allclose(gain_cost(p.A, p.B, p.S, p.R, dare.K), np.trace(dare.P, axis1=1, axis2=2)))
    True
    >>> bool(np.all(gain_cost(p.A, p.B, p.S, p.R, 1.1 * dare.K) > gain_cost(p.A, p.B, p.S, p.R, dare.K)))
    True
    """
    Acl = closed_loop(A, B, K)
    lead = Acl.shape[:-2]
    l = Acl.shape[-1]
    Q = S + np.swapaxes(K, -1, -2) @ R @ K
    Q = np.broadcast_to(Q, lead + (l, l))
    At = np.swapaxes(Acl, -1, -2)
    kron = np.einsum("...ij,...kl->...ikjl", At, At).reshape(lead + (l * l, l * l))
    lhs = np.eye(l * l) - kron
    rho = spectral_radius(Acl)
    stable = rho < 1.0
    J = np.full(lead, np.inf)
    if np.any(stable):
        vecP = np.linalg.solve(lhs[stable], Q[stable].reshape(-1, l * l, 1))
        P = vecP.reshape(-1, l, l)
        J[stable] = np.trace(P, axis1=-2, axis2=-1)
    return J


def gain_cost_control(A: np.ndarray, B: np.ndarray, S: np.ndarray, R: np.ndarray, K: np.ndarray) -> float:
    """:func:`gain_cost` for one frozen system through python-control's ``dlyap``."""
    import control  # 1.4 s to import: only where it is needed

    Acl = closed_loop(A, B, K)
    if spectral_radius(Acl) >= 1.0:
        return float("inf")
    # dlyap(A, Q) solves A X A' - X + Q = 0; here A = Acl'
    Q = S + K.T @ R @ K
    P = control.dlyap(Acl.T, 0.5 * (Q + Q.T))
    return float(np.trace(P))


def min_eigenvalue(H: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of the symmetric part of each matrix in ``H``."""
    Hs = 0.5 * (H + np.swapaxes(H, -1, -2))
    return np.linalg.eigvalsh(Hs)[..., 0]


def is_positive_definite(H: np.ndarray) -> np.ndarray:
    """Lemma 2's property, with a tolerance that scales with the matrix."""
    scale = np.max(np.abs(H), axis=(-1, -2))
    return min_eigenvalue(H) > np.spacing(np.maximum(scale, 1.0)) * 100
