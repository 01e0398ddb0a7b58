"""The bits of a float64 as an int64 and back, in compiled code (an LLVM bitcast, no instruction).

For branch-free arithmetic on the representation: the exponent of
:func:`~slass_env.belief.vmath.vexp` / ``vlog``, and the ziggurat's random sign as an XOR on the
sign bit (:mod:`~slass_env.model.normals`).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def as_int(typingctx: object, x: types.Type) -> tuple:  # pragma: no cover - compiled
    """The int64 with the bits of the float64 ``x``."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def as_float(typingctx: object, x: types.Type) -> tuple:  # pragma: no cover - compiled
    """The float64 with the bits of the int64 ``x``."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


#: The sign bit of a float64, as an int64.
SIGN_BIT = -(2**63)

__all__ = ["as_int", "as_float", "SIGN_BIT"]
