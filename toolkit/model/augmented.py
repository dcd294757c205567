"""The augmented regulation problem (47)-(49): state ``eta = [x; p]``, input ``f``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import _real_array, as_matrix, check_nonnegative_int, check_symmetric_pd, check_symmetric_psd
from .environment import Environment
from .reference import Reference

__all__ = ["Weights", "AugmentedProblem", "augment", "WEIGHT_LIMIT"]

WEIGHT_LIMIT = 1e100
"""The largest weight entry accepted: ``P`` of (9) scales with the weights, and the DARE solver
(:func:`toolkit.truth.riccati.frozen_dare`) takes ``|P| > 1e150`` for a diverged iteration."""


@dataclass(frozen=True)
class Weights:
    """The weights of the cost (44): ``S1 = S1' >= 0`` on the tracking error, ``R1 = R1' > 0`` on the force.

    Parameters
    ----------
    S1 : (n, n) array_like or float
        Weight of the tracking error ``x - xd``; symmetric positive semi-definite.
    R1 : (m, m) array_like or float
        Weight of the force ``f``; symmetric positive definite.

    Attributes
    ----------
    S1, R1 : ndarray
        The validated 2-D copies.

    Raises
    ------
    InputError
        If a matrix is not symmetric, ``S1`` not positive semi-definite, ``R1`` not positive definite,
        or an entry exceeds :data:`WEIGHT_LIMIT`.

    References
    ----------
    The cost function (44) of the paper (Section III-C).

    Examples
    --------
    >>> from toolkit import Weights
    >>> w = Weights(S1=1.0, R1=0.2)
    >>> w.S1, w.R1
    (array([[1.]]), array([[0.2]]))
    """

    S1: np.ndarray
    R1: np.ndarray

    def __post_init__(self):
        S1 = check_symmetric_psd("S1", as_matrix("S1", self.S1))  # new arrays: the caller's are not kept
        R1 = check_symmetric_pd("R1", as_matrix("R1", self.R1))
        for name, M in (("S1", S1), ("R1", R1)):
            if np.max(np.abs(M)) > WEIGHT_LIMIT:
                raise InputError(f"{name}: expected entries of magnitude at most {WEIGHT_LIMIT:g} (the Riccati "
                                 f"solvers take larger values for divergence), got {np.max(np.abs(M)):g}")
        object.__setattr__(self, "S1", S1)
        object.__setattr__(self, "R1", R1)


@dataclass(frozen=True)
class AugmentedProblem:
    """The time-varying LQ problem (48)-(49) in the augmented state ``eta = [x; p]``.

    ``n`` is the dimension of x, so ``eta[:n] = x`` and ``eta[n:] = p``; ``l = n + q``.

    Parameters
    ----------
    A : (N, l, l) array_like
        The augmented state matrices of (48).
    B : (N, l, m) array_like
        The augmented input matrices of (48).
    S : (l, l) array_like
        The state weight of (49).
    R : (m, m) array_like
        The input weight of (49).
    n : int
        The dimension of x.

    Attributes
    ----------
    A, B, S, R : ndarray
        The problem's own copies.
    n : int
        The dimension of x.

    Raises
    ------
    InputError
        If the shapes do not match or ``n`` is not a positive integer.

    References
    ----------
    The augmented system (48) and its cost (49) of the paper (Section III-C).

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import AugmentedProblem
    >>> problem = AugmentedProblem(A=np.full((4, 1, 1), 0.9), B=np.ones((4, 1, 1)), S=[[1.0]], R=[[0.1]], n=1)
    >>> problem.steps, problem.l, problem.m
    (4, 1, 1)
    """

    A: np.ndarray
    B: np.ndarray
    S: np.ndarray
    R: np.ndarray
    n: int

    def __post_init__(self):
        for name in ("A", "B", "S", "R"):  # its own copies, whoever built it (writable: the kernels' types)
            object.__setattr__(self, name, _real_array(name, getattr(self, name), "a real array"))
        A, B, S, R = self.A, self.B, self.S, self.R
        if A.ndim != 3 or A.shape[1] != A.shape[2] or B.ndim != 3 or B.shape[:2] != A.shape[:2]:
            raise InputError(f"A, B: expected shapes (N, l, l) and (N, l, m), got {A.shape} and {B.shape}")
        if S.shape != A.shape[1:] or R.shape != (B.shape[2], B.shape[2]):
            raise InputError(f"S, R: expected shapes {A.shape[1:]} and {(B.shape[2], B.shape[2])}, got {S.shape} "
                             f"and {R.shape}")
        object.__setattr__(self, "n", check_nonnegative_int("n", self.n, minimum=1))

    @property
    def steps(self) -> int:
        return self.A.shape[0]

    @property
    def l(self) -> int:
        return self.A.shape[1]

    @property
    def m(self) -> int:
        return self.B.shape[2]

    def frozen(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        return self.A[k], self.B[k]


def augment(env: Environment, ref: Reference, weights: Weights) -> AugmentedProblem:
    """Build the augmented problem (47) of an environment, a reference and the weights.

    ``A = diag(Ae, U)``, ``B = [Be; 0]``, ``S = [[S1, -S1 G], [-G'S1, G'S1 G]]``, ``R = R1``: the
    tracking cost ``(x - G p)' S1 (x - G p)`` of (44) written in ``eta = [x; p]``.

    Parameters
    ----------
    env : Environment
        The environment (1), with N steps.
    ref : Reference
        The reference generator (46).
    weights : Weights
        The weights of (44).

    Returns
    -------
    AugmentedProblem
        The problem (48)-(49) over the N steps.

    Raises
    ------
    InputError
        If the shapes of ``S1``, ``R1`` or ``G`` do not match the environment's x and f.

    References
    ----------
    The augmentation (47) of the paper (Section III-C).

    Examples
    --------
    >>> from toolkit import Reference, Weights, augment, paper_profile
    >>> problem = augment(paper_profile(5), Reference(U=0.99, G=1.0, p0=0.4), Weights(S1=1.0, R1=0.2))
    >>> problem.S
    array([[ 1., -1.],
           [-1.,  1.]])
    >>> problem.A[0].round(4)
    array([[0.9636, 0.    ],
           [0.    , 0.99  ]])
    """
    n, m, q = env.n, env.m, ref.q
    if weights.S1.shape != (n, n):
        raise InputError(f"S1: expected shape ({n}, {n}) to match the environment's x, got {weights.S1.shape}")
    if weights.R1.shape != (m, m):
        raise InputError(f"R1: expected shape ({m}, {m}) to match the environment's f, got {weights.R1.shape}")
    if ref.G.shape != (n, q):
        raise InputError(f"G: expected shape ({n}, {q}) to map p to x, got {ref.G.shape}")
    N, l = env.steps, n + q
    A = np.zeros((N, l, l))
    A[:, :n, :n] = env.Ae  # (47)
    A[:, n:, n:] = ref.U
    B = np.zeros((N, l, m))
    B[:, :n, :] = env.Be  # (47)
    S1, G = weights.S1, ref.G
    S = np.block([[S1, -S1 @ G], [-G.T @ S1, G.T @ S1 @ G]])  # (47)
    return AugmentedProblem(A=A, B=B, S=0.5 * (S + S.T), R=weights.R1.copy(), n=n)
