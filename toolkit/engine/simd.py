"""Scalar functions the loop vectoriser can vectorise, for the loops over a tile's lanes.

``np.sqrt`` of a float compiles to a call of the C library's ``sqrt`` (which may set ``errno``), and a loop
with a call in it stays scalar. :func:`sqrt` compiles to LLVM's ``llvm.sqrt`` instead: the IEEE square
root, correctly rounded like the C library's, so its numbers are bitwise those of ``np.sqrt`` (a NaN for a
negative argument, -0 for -0), and a loop of it becomes ``vsqrtpd``.

:func:`where` is a select: ``a if c else b`` with both values already computed, as one LLVM ``select``.
Numba turns a conditional expression into branches of its own IR, and its passes (the SSA reconstruction,
the inlining) grow faster than linearly with the branches of a function: the unrolled step of
:mod:`toolkit.critics.lstdq_lanes_l2m1`, with 370 of them, took six minutes to compile inside the lanes'
driver. As calls of :func:`where` it is one block.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload

from ..jit import interpreted

__all__ = ["sqrt", "where"]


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


def _where_python(c, a, b):
    return a if c else b


@intrinsic
def _llvm_select(typingctx, c, a, b):
    if not isinstance(c, types.Boolean):
        return None
    ty = typingctx.unify_types(types.unliteral(a), types.unliteral(b))
    if not isinstance(ty, (types.Integer, types.Float, types.Boolean)):
        return None

    def codegen(context, builder, signature, args):
        va = context.cast(builder, args[1], signature.args[1], ty)
        vb = context.cast(builder, args[2], signature.args[2], ty)
        return builder.select(args[0], va, vb)

    return ty(c, a, b), codegen


where = _where_python if interpreted() else _llvm_select
"""``where(c, a, b)``: ``a`` where the boolean ``c`` holds, else ``b`` (numbers of one kind: their common
type), both already evaluated; compiled, an LLVM ``select`` with no branch (the module's docstring);
interpreted, the conditional expression."""
