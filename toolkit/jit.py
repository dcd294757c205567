"""The compile flags of every Numba kernel of the package, in one place.

``JIT``: cached to disk (next to the sources), NumPy's error model (a division by zero gives ``inf``/``nan``
as in NumPy and skips Python's per-division zero check). ``INLINE``: the same, inlined at the Numba IR
level where a driver calls it in its inner loop (the array arguments of a call cost reference counting;
inlined, Numba drops it). No kernel is ``parallel=True``: the ensemble's threads are Python's
(:mod:`toolkit.engine.threads`), around kernels compiled with ``nogil=True``.
:func:`records` allocates the structured arrays the kernels keep their records in, so that the kernels also run
uncompiled (:func:`interpreted`).

Base layer: the ground truth's kernels (``truth/``) and the engine's both read these. The cache stamp shared
by the engine's and the critics' kernels lives with them (:mod:`toolkit.engine.config`).
"""

import numpy as np

JIT = dict(cache=True, error_model="numpy")
INLINE = dict(error_model="numpy", inline="always")

__all__ = ["JIT", "INLINE", "interpreted", "records"]


def interpreted() -> bool:
    """Whether the kernels run as plain Python (Numba's ``NUMBA_DISABLE_JIT=1``, read when Numba is first
    imported): the same functions, line for line, with no compile. ``occ simulate`` chooses it for a
    short run (``toolkit.cli``, ``--engine``); a notebook sets the variable before importing the toolkit."""
    from numba.core import config  # lazy: Numba's config is read once, at its import

    return bool(config.DISABLE_JIT)


def records(n: int, dtype: np.dtype) -> np.ndarray:
    """``np.zeros(n, dtype)`` for a structured ``dtype`` whose records the kernels read and write by
    attribute (``rec.field = v``): compiled, Numba gives records attributes; interpreted, the same code needs
    NumPy's record view, whose elements write through to the array."""
    out = np.zeros(n, dtype=dtype)
    return out.view(np.recarray) if interpreted() else out
