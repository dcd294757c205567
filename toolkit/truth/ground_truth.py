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
    """``backward``: the time-varying optimum (9) over the horizon (``K_opt`` of the trace);
    ``frozen``: the frozen-time DARE at every step; ``frozen_cost``: ``J(K_dare(k))`` on step k's frozen
    system, the denominator of the frozen-time suboptimality; ``forward``: the forward recursion (7)
    from ``P(0) = 0``, the LQR the paper names (its gains lag the optimum (9) where the environment
    moves: the K1 error is also reported against it and against the frozen DARE)."""

    backward: RiccatiSolution
    frozen: DareSolution
    frozen_cost: np.ndarray
    forward: RiccatiSolution

    @property
    def K_opt(self) -> np.ndarray:
        return self.backward.K


def ground_truth(problem: AugmentedProblem) -> GroundTruth:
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
