"""The model-based ground truth every learned gain is judged by (computed once per environment)."""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..model.augmented import AugmentedProblem
from .riccati import DareSolution, RiccatiSolution, backward_riccati, forward_riccati, frozen_dare
from .stability import gain_cost

__all__ = ["GroundTruth", "ground_truth", "cached_ground_truth"]


@dataclass(frozen=True)
class GroundTruth:
    """The model-based ground truth of a problem: the optimum a learned gain is judged against.

    Attributes
    ----------
    backward : RiccatiSolution
        The time-varying optimum (9) over the horizon (``K_opt`` of the trace).
    frozen : DareSolution
        The frozen-time DARE at every step.
    frozen_cost : (N,) ndarray
        ``J(K_dare(k))`` on step k's frozen system, the denominator of the frozen-time suboptimality.
    forward : RiccatiSolution
        The forward recursion (7) from ``P(0) = 0``, the LQR the paper names (its gains lag the
        optimum (9) where the environment moves: the K1 error is also reported against it and
        against the frozen DARE).

    References
    ----------
    The forward recursion (7) and the backward recursion (9) of the paper (Section III-A).

    Examples
    --------
    >>> from toolkit import build_scenario, ground_truth
    >>> truth = ground_truth(build_scenario("paper", steps=50).problem)
    >>> truth.K_opt.shape, truth.frozen_cost.shape
    ((50, 1, 2), (50,))
    """

    backward: RiccatiSolution
    frozen: DareSolution
    frozen_cost: np.ndarray
    forward: RiccatiSolution

    @property
    def K_opt(self) -> np.ndarray:
        return self.backward.K


def ground_truth(problem: AugmentedProblem) -> GroundTruth:
    """The ground truth of ``problem``: the backward (9) and forward (7) recursions and the frozen DARE.

    The backward recursion ends at the frozen DARE solution of the last step (an environment frozen
    after the horizon).

    Parameters
    ----------
    problem : AugmentedProblem
        The problem (48)-(49).

    Returns
    -------
    GroundTruth
        The optimum (9), the frozen DARE and its cost at every step, the forward recursion (7).

    Raises
    ------
    InputError
        If a frozen system has no stabilising DARE solution.

    References
    ----------
    The forward recursion (7) and the backward recursion (9) of the paper (Section III-A).

    Examples
    --------
    In the middle of a long horizon the optimum (9) and the frozen DARE almost agree, since (53)
    changes slowly:

    >>> import numpy as np
    >>> from toolkit import build_scenario, ground_truth
    >>> truth = ground_truth(build_scenario("paper", steps=200).problem)
    >>> K, K_dare = truth.K_opt[100, 0, 0], truth.frozen.K[100, 0, 0]
    >>> bool(abs(K - K_dare) < 0.01 * abs(K_dare))
    True
    """
    frozen = frozen_dare(problem.A, problem.B, problem.S, problem.R)
    backward = backward_riccati(problem, P_terminal=frozen.P[-1])
    cost = gain_cost(problem.A, problem.B, problem.S, problem.R, frozen.K)
    return GroundTruth(backward=backward, frozen=frozen, frozen_cost=cost, forward=forward_riccati(problem))


_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 8


def cached_ground_truth(problem: AugmentedProblem) -> GroundTruth:
    """:func:`ground_truth`, kept for the last eight problems of the process (it depends on the problem's
    arrays, not on the seed or the method), keyed by a hash of ``A``, ``B``, ``S``, ``R``."""
    digest = hashlib.sha256()
    for a in (problem.A, problem.B, problem.S, problem.R):
        digest.update(str(a.shape).encode())
        digest.update(np.ascontiguousarray(a, dtype=float).tobytes())
    key = digest.digest()
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    truth = _CACHE[key] = ground_truth(problem)
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return truth
