"""Ground truth with a known model (Section III-A): Riccati recursions (7)-(9), Q-matrix (13)-(15), gain (16), relation (18).

Sign convention: the paper writes ``u = L xi`` with ``L = -Huu^{-1} Hu_xi`` (16); the toolkit stores
``K = -L = Huu^{-1} Hu_xi``, so that ``f = -K eta`` as in (50). Every function here is batched over
leading axes: ``A`` of shape (..., l, l), ``B`` (..., l, m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import InputError
from ..jit import JIT
from ..model.augmented import AugmentedProblem
from .doubling import doubling

__all__ = [
    "cost_to_go",
    "q_value",
    "RiccatiSolution",
    "DareSolution",
    "q_matrix",
    "gain_from_q",
    "value_from_q",
    "backward_riccati",
    "forward_riccati",
    "frozen_dare",
    "frozen_dare_control",
]


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def _T(M: np.ndarray) -> np.ndarray:
    return np.swapaxes(M, -1, -2)


@dataclass(frozen=True)
class RiccatiSolution:
    """The solution of a Riccati recursion over N steps: values, Q-matrices and gains.

    ``K[k] = Huu(k)^{-1} Hu_eta(k)`` is the gain applied at step k (``f = -K eta``), and
    ``P[k] = [I; -K]' H [I; -K]`` (18).

    Attributes
    ----------
    P : (N+1, l, l) ndarray
        The value matrices ``P(0..N)``.
    H : (N, l+m, l+m) ndarray
        The Q-function matrices (14)-(15) of steps 0..N-1.
    K : (N, m, l) ndarray
        The gains (16), ``K = -L``.

    References
    ----------
    The value from the Q-matrix (18) of the paper (Section III-A).

    Examples
    --------
    >>> from toolkit import backward_riccati, build_scenario
    >>> solution = backward_riccati(build_scenario("paper", steps=50).problem)
    >>> solution.P.shape, solution.H.shape, solution.K.shape
    ((51, 2, 2), (50, 3, 3), (50, 1, 2))
    """

    P: np.ndarray
    H: np.ndarray
    K: np.ndarray


@dataclass(frozen=True)
class DareSolution:
    """Stabilising solutions of the frozen-time DARE and their gains.

    Attributes
    ----------
    P : (..., l, l) ndarray
        The stabilising solutions (NaN where none exists and the solver was not strict).
    K : (..., m, l) ndarray
        Their gains ``K = (R + B'PB)^{-1} B'PA``.

    Examples
    --------
    >>> from toolkit import frozen_dare
    >>> solution = frozen_dare([[1.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> round(float(solution.P[0, 0]), 6), round(float(solution.K[0, 0]), 6)
    (1.618034, 0.618034)
    """

    P: np.ndarray
    K: np.ndarray


def q_matrix(A: np.ndarray, B: np.ndarray, S: np.ndarray, R: np.ndarray, P_next: np.ndarray) -> np.ndarray:
    r"""The Q-function matrix (14)-(15) for the value ``P_next`` of the next step.

    .. math::
        H = \begin{bmatrix} A^T P A + S & A^T P B \\ B^T P A & B^T P B + R \end{bmatrix}

    Batched over the leading axes (one step per entry).

    Parameters
    ----------
    A : (..., l, l) array_like
        The state matrices.
    B : (..., l, m) array_like
        The input matrices.
    S : (l, l) array_like
        The state weight.
    R : (m, m) array_like
        The input weight.
    P_next : (..., l, l) array_like
        The value matrix ``P(k+1)`` of the next step.

    Returns
    -------
    (..., l+m, l+m) ndarray
        The symmetric Q-matrix ``H(k)``.

    References
    ----------
    The Q-function (13) and its matrix (14)-(15) of the paper (Section III-A).

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import q_matrix
    >>> q_matrix(np.eye(1), np.eye(1), np.eye(1), np.eye(1), 2 * np.eye(1))
    array([[3., 2.],
           [2., 3.]])
    """
    PA = P_next @ A
    PB = P_next @ B
    Hxx = _T(A) @ PA + S  # (15)
    Hxu = _T(A) @ PB  # (15)
    Huu = _T(B) @ PB + R  # (15)
    top = np.concatenate([Hxx, Hxu], axis=-1)
    bottom = np.concatenate([_T(Hxu), Huu], axis=-1)
    return _sym(np.concatenate([top, bottom], axis=-2))


def gain_from_q(H: np.ndarray, l: int) -> np.ndarray:
    """The gain (16) ``K = Huu^{-1} Hu_eta`` from a Q-matrix whose first ``l`` rows belong to the state.

    Parameters
    ----------
    H : (..., l+m, l+m) array_like
        Q-matrices (14)-(15), ``Huu`` positive definite.
    l : int
        The dimension of the state.

    Returns
    -------
    (..., m, l) ndarray
        The gains ``K = -L``: the policy ``u = -K xi`` minimises the Q-function (19).

    References
    ----------
    The optimal policy (16) of the paper (Section III-A); the critic's impedance law (52) is the same
    map applied to the estimate of H.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import gain_from_q
    >>> gain_from_q(np.array([[3.0, 2.0], [2.0, 4.0]]), l=1)
    array([[0.5]])
    """
    return np.linalg.solve(H[..., l:, l:], H[..., l:, :l])


def cost_to_go(P: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """(12) the optimal cost-to-go ``V*(xi) = xi' P xi`` for states ``xi`` (..., l)."""
    return np.einsum("...i,...ij,...j->...", xi, P, xi)  # (12)


def q_value(H: np.ndarray, xi: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(19) the Q-function ``Q(xi, u) = [xi; u]' H [xi; u]``; at ``u = L xi`` it is ``V*(xi)`` (17)."""
    z = np.concatenate([xi, u], axis=-1)
    return np.einsum("...i,...ij,...j->...", z, H, z)  # (19)


def value_from_q(H: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(18), from (17): ``P = [I  L'] H [I  L']'`` with ``L = -K``."""
    l = K.shape[-1]
    M = np.concatenate([np.broadcast_to(np.eye(l), K.shape[:-2] + (l, l)), -K], axis=-2)
    return _sym(_T(M) @ H @ M)


def _c(a: np.ndarray) -> np.ndarray:
    return np.require(a, dtype=float, requirements=("C",))


@njit(**JIT)
def _sweep(A, B, S, R, P, backward):
    """The Riccati recursion over the N steps of ``A`` (N, l, l), ``B`` (N, l, m), in place on ``P`` (N+1, l, l):
    backward (9) from ``P[N]`` (``P(k)`` from ``P(k+1)``), or forward (7) from ``P[0]`` (``P(k+1)`` from
    ``P(k)``), each step in the symmetric form ``S + K'RK + (A-BK)' P (A-BK)`` with the minimiser
    ``K = (R + B'PB)^-1 B'PA`` (16)/(8) and symmetrised. One compiled loop: a step is a few 3 x 3 products,
    which NumPy called from Python spent most of its time dispatching."""
    N = A.shape[0]
    for i in range(N):
        k = N - 1 - i if backward else i
        Pn = P[k + 1] if backward else P[k]  # the value the step reads
        Ak, Bk = A[k], B[k]
        PA = Pn @ Ak
        PB = Pn @ Bk
        Bt = np.ascontiguousarray(Bk.T)
        Kk = np.linalg.solve(Bt @ PB + R, Bt @ PA)  # (16) with (15), K = -L; (8) forward
        Acl = Ak - Bk @ Kk
        Pk = S + np.ascontiguousarray(Kk.T) @ R @ Kk + np.ascontiguousarray(Acl.T) @ Pn @ Acl  # (9) / (7)
        P[k if backward else k + 1] = 0.5 * (Pk + Pk.T)


def backward_riccati(problem: AugmentedProblem, P_terminal: np.ndarray | None = None) -> RiccatiSolution:
    """The backward recursion (9) over the problem's N steps: the time-varying optimum.

    .. math::
        P(k) = A^T P(k+1) A + S - A^T P(k+1) B [R + B^T P(k+1) B]^{-1} B^T P(k+1) A

    The update is evaluated in the equivalent symmetric form ``S + K'RK + (A-BK)' P (A-BK)``.

    Parameters
    ----------
    problem : AugmentedProblem
        The problem (48)-(49).
    P_terminal : (l, l) array_like, optional
        The terminal value ``P(N)``. Default: the stabilising DARE solution of the frozen system of
        step N-1 (the ``P(infinity)`` of Remark 2 for an environment frozen after the horizon).

    Returns
    -------
    RiccatiSolution
        ``P(0..N)``, the Q-matrices (14)-(15) and the optimal gains (16).

    Raises
    ------
    InputError
        If ``P_terminal`` is not (l, l), or (by default) the last frozen system has no stabilising
        DARE solution.

    References
    ----------
    The backward Riccati recursion (9), with (14)-(16), of the paper (Section III-A).

    Examples
    --------
    A frozen environment: the recursion stays at the DARE solution it starts from.

    >>> import numpy as np
    >>> from toolkit import backward_riccati, constant_environment, augment, Reference, Weights, frozen_dare
    >>> problem = augment(constant_environment(0.9, -0.1, steps=20), Reference(0.99, 1.0, 0.4), Weights(1.0, 0.2))
    >>> solution = backward_riccati(problem)
    >>> dare = frozen_dare(problem.A[0], problem.B[0], problem.S, problem.R)
    >>> bool(np.allclose(solution.P[0], dare.P)), bool(np.allclose(solution.K, dare.K))
    (True, True)
    """
    A, B, S, R = problem.A, problem.B, problem.S, problem.R
    N, l = problem.steps, problem.l
    if P_terminal is None:
        P_terminal = frozen_dare(A[-1], B[-1], S, R).P
    P_terminal = np.asarray(P_terminal, dtype=float)
    if P_terminal.shape != (l, l):
        raise InputError(f"P_terminal: expected shape ({l}, {l}), got {P_terminal.shape}")
    P = np.empty((N + 1, l, l))
    P[N] = P_terminal
    _sweep(_c(A), _c(B), _c(S), _c(R), P, True)  # (9), from P(N) down to P(0)
    H = q_matrix(A, B, S, R, P[1:])  # (14)-(15), all steps at once
    K = gain_from_q(H, l)  # (16)
    return RiccatiSolution(P=P, H=H, K=K)


def forward_riccati(problem: AugmentedProblem) -> RiccatiSolution:
    """The forward recursion (7) from ``P(0) = 0`` with the gain (8) (heuristic dynamic programming).

    .. math::
        P(k+1) = A^T(k) P(k) A(k) + S - A^T(k) P(k) B(k) [R + B^T(k) P(k) B(k)]^{-1} B^T(k) P(k) A(k)

    and ``K(k) = [R + B'(k) P(k+1) B(k)]^{-1} B'(k) P(k+1) A(k)`` (8, with K = -L). For a time-invariant
    system this is value iteration and converges to the DARE solution (Remark 2); for a
    time-varying one it lags behind the backward recursion (9), which is the optimum.

    Parameters
    ----------
    problem : AugmentedProblem
        The problem (48)-(49).

    Returns
    -------
    RiccatiSolution
        ``P(0..N)`` and the gains (8) from ``P(k+1)``.

    References
    ----------
    The forward recursion (7) and its gain (8) of the paper (Section III-A), Remark 2.

    Examples
    --------
    Value iteration on a frozen system converges to the DARE solution:

    >>> import numpy as np
    >>> from toolkit import forward_riccati, constant_environment, augment, Reference, Weights, frozen_dare
    >>> problem = augment(constant_environment(0.9, -0.1, steps=3000), Reference(0.99, 1.0, 0.4), Weights(1.0, 0.2))
    >>> P = forward_riccati(problem).P
    >>> bool(np.allclose(P[-1], frozen_dare(problem.A[0], problem.B[0], problem.S, problem.R).P))
    True
    """
    A, B, S, R = problem.A, problem.B, problem.S, problem.R
    N, l = problem.steps, problem.l
    P = np.empty((N + 1, l, l))
    P[0] = 0.0  # (7)
    _sweep(_c(A), _c(B), _c(S), _c(R), P, False)  # (7), from P(0) up to P(N)
    H = q_matrix(A, B, S, R, P[1:])  # (8) uses P(k+1), all steps at once
    K = gain_from_q(H, l)
    return RiccatiSolution(P=P, H=H, K=K)


def frozen_dare(A: np.ndarray, B: np.ndarray, S: np.ndarray, R: np.ndarray,
                tol: float = 1e-13, max_iter: int = 100, strict: bool = True) -> DareSolution:
    """Stabilising solution of the DARE of each frozen system, by the structure-preserving doubling algorithm.

    .. math::
        P = A^T P A - A^T P B (R + B^T P B)^{-1} B^T P A + S

    Batched over the leading axes of ``A`` and ``B``: one DARE per step, each doubled in a compiled loop
    until it converges (about 8 µs a step, where python-control's ``dare`` costs about 0.4 ms a call; the
    tests check the two agree).

    Parameters
    ----------
    A : (..., l, l) array_like
        The frozen state matrices.
    B : (..., l, m) array_like
        The frozen input matrices.
    S : (l, l) array_like
        The state weight, symmetric positive semi-definite.
    R : (m, m) array_like
        The input weight, symmetric positive definite.
    tol : float, optional
        Relative change of ``P`` between doublings at which an entry has converged (1e-13).
    max_iter : int, optional
        The most doublings (100; each squares the contraction).
    strict : bool, optional
        Raise where a system has no stabilising solution (True), or return NaN there (False).

    Returns
    -------
    DareSolution
        ``P`` (..., l, l) and the gains ``K = (R + B'PB)^{-1} B'PA`` (..., m, l).

    Raises
    ------
    InputError
        If ``strict`` and a frozen system has no stabilising solution (not stabilisable or not
        detectable). With ``strict=False`` those entries of ``P`` and ``K`` are NaN instead.

    Notes
    -----
    Doubling (Chu, Fan, Lin 2005)::

        A' = A (I + G H)^{-1} A,  G' = G + A (I + G H)^{-1} G A^T,  H' = H + A^T H (I + G H)^{-1} A

    from ``G = B R^{-1} B^T``, ``H = S``; ``H`` converges quadratically to ``P``.

    References
    ----------
    The frozen-time limit ``P(infinity)`` of (7) and (9), Remark 2 of the paper.

    Examples
    --------
    The scalar DARE ``p = p - p^2 / (1 + p) + 1`` has the closed form ``p = (1 + sqrt(5)) / 2``; the
    residual of the equation vanishes for every step of a batch:

    >>> import numpy as np
    >>> from toolkit import frozen_dare, build_scenario
    >>> p = float(frozen_dare([[1.0]], [[1.0]], [[1.0]], [[1.0]]).P[0, 0])
    >>> bool(abs(p - (1 + np.sqrt(5)) / 2) < 1e-12)
    True
    >>> problem = build_scenario("paper", steps=50).problem
    >>> A, B, S, R = problem.A, problem.B, problem.S, problem.R
    >>> P = frozen_dare(A, B, S, R).P
    >>> At, Bt = A.transpose(0, 2, 1), B.transpose(0, 2, 1)
    >>> residual = At @ P @ A - At @ P @ B @ np.linalg.solve(R + Bt @ P @ B, Bt @ P @ A) + S - P
    >>> bool(np.max(np.abs(residual)) < 1e-10)
    True
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    l = A.shape[-1]
    lead = A.shape[:-2]
    G = _sym(B @ np.linalg.solve(R, _T(B)))
    Af = _c(A.reshape((-1, l, l)))
    Gf = _c(np.broadcast_to(G, A.shape).reshape((-1, l, l)))
    Hk = np.empty_like(Af)
    done = np.zeros(Af.shape[0], dtype=np.bool_)
    doubling(Af, Gf, _c(np.asarray(S, dtype=float)), float(tol), int(max_iter), Hk, done)
    Hk, done = Hk.reshape(A.shape), done.reshape(lead)
    if not np.all(done):
        if strict:
            bad = np.argwhere(~done)
            where = f" (first at index {tuple(int(i) for i in bad[0])})" if bad.size and A.ndim > 2 else ""
            raise InputError(f"(A, B, S): the frozen-time DARE has no stabilising solution{where}: "
                             "expected a stabilisable (A, B) and a detectable (A, S)")
        Hk = np.where(done[..., None, None], Hk, np.nan)
    P = Hk
    with np.errstate(all="ignore"):
        K = np.linalg.solve(R + _T(B) @ P @ B, _T(B) @ P @ A)
    return DareSolution(P=P, K=K)


def frozen_dare_control(A: np.ndarray, B: np.ndarray, S: np.ndarray, R: np.ndarray) -> DareSolution:
    """The same as :func:`frozen_dare` through python-control's ``dare``, one call per step (slow; for checks)."""
    import control  # 1.4 s to import: only where it is needed

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    lead = A.shape[:-2]
    Af = A.reshape((-1,) + A.shape[-2:])
    Bf = B.reshape((-1,) + B.shape[-2:])
    P = np.empty_like(Af)
    K = np.empty((Af.shape[0], Bf.shape[-1], Af.shape[-1]))
    for i in range(Af.shape[0]):
        X, _, G = control.dare(Af[i], Bf[i], S, R)
        P[i], K[i] = X, G
    return DareSolution(P=P.reshape(lead + P.shape[1:]), K=K.reshape(lead + K.shape[1:]))
