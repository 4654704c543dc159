"""Square roots and divisions of four doubles in one vector instruction, for numba-compiled code.

IEEE 754 rounds a square root and a quotient correctly, lane by lane, so ``sqrt4`` and ``div4`` give
the same bits as four scalar ``math.sqrt`` and ``/``. They exist for throughput: the reluctance
network (:mod:`twin.magnetics.network`) takes 8 divisions and 16 square roots per bearing and pass,
and these instructions are the slowest the tick loop executes; numba compiles without LLVM's SLP
vectorizer (switched off by default after miscompilations), which would otherwise pack such
independent lanes itself. Without a vector unit LLVM splits them into scalar instructions.
"""
from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

_V4 = ir.VectorType(ir.DoubleType(), 4)


def _pack(builder, values):
    v = ir.Constant(_V4, ir.Undefined)
    for i, x in enumerate(values):
        v = builder.insert_element(v, x, ir.Constant(ir.IntType(32), i))
    return v


def _unpack(context, builder, tuple_type, v):
    return context.make_tuple(builder, tuple_type,
                              [builder.extract_element(v, ir.Constant(ir.IntType(32), i)) for i in range(4)])


@intrinsic
def sqrt4(typingctx, a, b, c, d):
    """``(sqrt(a), sqrt(b), sqrt(c), sqrt(d))`` of four float64 (``llvm.sqrt.v4f64``)."""
    f = types.float64
    sig = types.UniTuple(f, 4)(f, f, f, f)

    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_V4, [_V4]), "llvm.sqrt.v4f64")
        return _unpack(context, builder, signature.return_type, builder.call(fn, [_pack(builder, args)]))

    return sig, codegen


@intrinsic
def div4(typingctx, a0, a1, a2, a3, b0, b1, b2, b3):
    """``(a0 / b0, a1 / b1, a2 / b2, a3 / b3)`` of float64 (one vector division; no zero check:
    a zero divisor gives an IEEE infinity or NaN instead of an exception)."""
    f = types.float64
    sig = types.UniTuple(f, 4)(f, f, f, f, f, f, f, f)

    def codegen(context, builder, signature, args):
        q = builder.fdiv(_pack(builder, args[:4]), _pack(builder, args[4:]))
        return _unpack(context, builder, signature.return_type, q)

    return sig, codegen
