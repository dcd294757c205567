"""The product of two small square matrices, the one compiled loop every kernel of ``truth/`` and the
robot's lifted loop build their products with.

.. math::

    \\mathrm{out} = X Y, \\qquad \\text{returns } |X Y|_F^2 = \\sum_{i,j} (X Y)_{ij}^2

The squared Frobenius norm comes with the product at no extra pass: the scaled products of the
transition matrix (:mod:`toolkit.truth.transition`) and the stopping rule of the Stein doubling
(:mod:`toolkit.truth.slow_variation`) need it. ``X'`` is passed as ``X.T`` (a view, no copy).
"""

from __future__ import annotations

from numba import njit

from ..jit import INLINE

__all__ = ["product_into"]


@njit(**INLINE)
def product_into(X, Y, out):
    """``out = X Y`` for ``X`` (n, r), ``Y`` (r, m), ``out`` (n, m) not aliasing either; returns
    ``|X Y|_F^2``."""
    ss = 0.0
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            acc = 0.0
            for r in range(X.shape[1]):
                acc += X[i, r] * Y[r, j]
            out[i, j] = acc
            ss += acc * acc
    return ss
