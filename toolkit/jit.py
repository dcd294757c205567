"""The compile flags of every Numba kernel of the package, in one place.

``JIT``: cached to disk (next to the sources), NumPy's error model (a division by zero gives ``inf``/``nan``
as in NumPy and skips Python's per-division zero check). ``INLINE``: the same, inlined at the Numba IR
level where a driver calls it in its inner loop (the array arguments of a call cost reference counting;
inlined, Numba drops it). ``PARALLEL``: a driver whose ``prange`` loop Numba splits across its threads.

Base layer: the ground truth's kernels (``truth/``) and the engine's both read these. The cache stamp shared
by the engine's and the critics' kernels lives with them (:mod:`toolkit.engine.config`).
"""

JIT = dict(cache=True, error_model="numpy")
INLINE = dict(error_model="numpy", inline="always")
PARALLEL = dict(cache=True, error_model="numpy", parallel=True)

__all__ = ["JIT", "INLINE", "PARALLEL"]
