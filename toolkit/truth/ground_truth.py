"""The model-based ground truth every learned gain is judged by (computed once per environment, and kept on
disk between processes: :func:`cached_ground_truth`)."""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from collections import OrderedDict
from dataclasses import dataclass, fields
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

from ..jit import interpreted
from ..model.augmented import AugmentedProblem
from .riccati import DareSolution, RiccatiSolution, backward_riccati, forward_riccati, frozen_dare
from .stability import gain_cost

__all__ = ["GroundTruth", "ground_truth", "cached_ground_truth", "TRUTH_CACHE_ENV", "truth_cache_dir"]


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

TRUTH_CACHE_ENV = "OCC_TRUTH_CACHE"
"""The variable that moves the ground truth's disk cache (a folder) or turns it off (``off``)."""

_SOURCES = ("truth/ground_truth.py", "truth/riccati.py", "truth/doubling.py", "truth/stability.py", "jit.py")
"""The code a ground truth's numbers depend on: a change to any of them is a new key."""


def truth_cache_dir() -> Path | None:
    """The folder of the ground truth's disk cache: ``$OCC_TRUTH_CACHE``, else ``occ-toolkit/truth`` in the
    user's cache folder (``$XDG_CACHE_HOME``, else ``~/.cache``); None when ``OCC_TRUTH_CACHE=off``."""
    where = os.environ.get(TRUTH_CACHE_ENV, "")
    if where.lower() == "off":
        return None
    if where:
        return Path(where)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "occ-toolkit" / "truth"


@lru_cache(maxsize=1)
def _code_stamp() -> bytes:
    """The sources of :data:`_SOURCES`, the versions of NumPy and Numba and whether the kernels run interpreted:
    the part of the key that is not the problem. The two engines give the same numbers
    (docs/topics/engines.md); the key still tells them apart, so a truth one engine computed never stands in
    for the other's."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]
    for name in _SOURCES:
        digest.update((root / name).read_bytes())
    for package in ("numpy", "numba"):
        digest.update(metadata.version(package).encode())
    digest.update(b"interpreted" if interpreted() else b"compiled")
    return digest.digest()


def _key(problem: AugmentedProblem) -> str:
    digest = hashlib.sha256(_code_stamp())
    for a in (problem.A, problem.B, problem.S, problem.R):
        digest.update(str(a.shape).encode())
        digest.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return digest.hexdigest()


_PARTS = (("backward", RiccatiSolution), ("frozen", DareSolution), ("forward", RiccatiSolution))


def _load(path: Path, key: str) -> GroundTruth | None:
    """The ground truth kept at ``path``, or None where there is none, or it is not whole or not this key's."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None
            parts = {name: cls(**{f.name: data[f"{name}.{f.name}"] for f in fields(cls)}) for name, cls in _PARTS}
            return GroundTruth(frozen_cost=data["frozen_cost"], **parts)
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def _store(path: Path, key: str, truth: GroundTruth) -> None:
    """Write ``truth`` to ``path`` whole or not at all (a temporary file renamed); a folder that cannot be
    written leaves the cache out, silently: the truth is computed again next time."""
    arrays = {f"{name}.{f.name}": getattr(getattr(truth, name), f.name) for name, cls in _PARTS for f in fields(cls)}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = tempfile.NamedTemporaryFile(dir=path.parent, prefix=".tmp-", suffix=".npz", delete=False)
    except OSError:
        return
    try:
        with handle:
            np.savez(handle, key=np.array(key), frozen_cost=truth.frozen_cost, **arrays)
        os.replace(handle.name, path)
    except OSError:
        try:
            Path(handle.name).unlink(missing_ok=True)
        except OSError:
            pass


def cached_ground_truth(problem: AugmentedProblem) -> GroundTruth:
    """:func:`ground_truth`, kept for the last eight problems of the process and on disk between processes
    (:func:`truth_cache_dir`; it depends on the problem's arrays ``A``, ``B``, ``S``, ``R``, not on the seed or
    the method). The key is a hash of those arrays and of the code that computes the truth (:data:`_SOURCES`,
    NumPy's and Numba's versions, interpreted or compiled kernels), so an edit of that code computes it
    anew; the file holds its key, and a file that is not whole is computed and written again. A process
    then skips the truth's 0.3-0.5 s (the frozen DARE and both recursions over ``paper``'s 500 steps)."""
    key = _key(problem)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    folder = truth_cache_dir()
    path = None if folder is None else folder / f"{key}.npz"
    truth = None if path is None else _load(path, key)
    if truth is None:
        truth = ground_truth(problem)
        if path is not None:
            _store(path, key, truth)
    _CACHE[key] = truth
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return truth
