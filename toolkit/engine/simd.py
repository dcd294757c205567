"""Scalar functions the loop vectoriser can vectorise, for the loops over a tile's lanes.

``np.sqrt`` of a float compiles to a call of the C library's ``sqrt`` (which may set ``errno``), and a loop
with a call in it stays scalar. :func:`sqrt` compiles to LLVM's ``llvm.sqrt`` instead: the IEEE square
root, correctly rounded like the C library's, so its numbers are bitwise those of ``np.sqrt`` (a NaN for a
negative argument, -0 for -0), and a loop of it becomes ``vsqrtpd``.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload

__all__ = ["sqrt"]


def sqrt(x):
    """The IEEE square root of the float ``x`` (``np.sqrt`` when the kernels run interpreted)."""
    return np.sqrt(x)


@intrinsic
def _llvm_sqrt(typingctx, x):
    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.sqrt", [ir.DoubleType()])
        return builder.call(fn, [args[0]])

    return types.float64(types.float64), codegen


@overload(sqrt, inline="always")
def _sqrt(x):
    if isinstance(x, types.Float):
        return lambda x: _llvm_sqrt(float(x))
    return None
