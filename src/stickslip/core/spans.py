"""Views of the kernel's arrays that cost no reference counting (numba helpers).

A numba slice ``a[i:j]`` is a new array that takes a reference on ``a``'s memory, and
releases it when it dies: two atomic operations (``lock inc``/``lock dec``) per slice; so
does every array that an inlined part binds to its parameters. The
chain's kernel took ~60 such views a step (the right-hand side's parameter and state
slices, the implicit stage's factor arrays), and on a 100-element string the reference
counting was about a third of its time (measured with ``perf``: benchmarks/bench_chain.py).
:func:`span` is the same view with no owner: ``numba.carray`` over a pointer into ``a``, as
:func:`stack_like` is over the stack. It is valid while ``a`` lives, so it is for views
made and dropped inside a call that holds ``a``, never returned out of the kernel.
"""
from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit
from numba.core import cgutils, ir_utils, types
from numba.extending import intrinsic


@intrinsic
def stack_like(typingctx, tok):
    """A pointer to len(tok) float64 on the stack frame of the function the call is compiled
    into (alloca in its entry block: the compiler can keep such a buffer in registers)."""
    count = max(len(tok), 1)

    def codegen(context, builder, sig, args):
        ptr = cgutils.alloca_once(builder, llvm_ir.ArrayType(llvm_ir.DoubleType(), count))
        return builder.bitcast(ptr, llvm_ir.DoubleType().as_pointer())
    return types.CPointer(types.float64)(tok), codegen


@intrinsic
def _address(typingctx, arr, start):
    """A pointer to ``arr[start]`` of a contiguous 1-d numeric array (no reference taken)."""
    if not (isinstance(arr, types.Array) and arr.ndim == 1 and arr.layout == "C"
            and isinstance(arr.dtype, types.Number) and isinstance(start, types.Integer)):
        return None

    def codegen(context, builder, sig, args):
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        i = context.cast(builder, args[1], sig.args[1], types.intp)
        return builder.gep(ary.data, [i])
    return types.CPointer(arr.dtype)(arr, start), codegen


@njit(cache=True)
def span(a, start, length):
    """``a[start:start + length]`` (``a`` contiguous 1-d, the span inside it) as a view that
    takes no reference on ``a``'s memory; valid while ``a`` lives."""
    return numba.carray(_address(a, start), length)


@njit(cache=True)
def tail(a, start):
    """``a[start:]`` as a :func:`span`."""
    return numba.carray(_address(a, start), a.size - start)


@njit(cache=True)
def keep(a, b):
    """Nothing: a use of ``a`` and ``b``, so that numba, which frees an array after its last
    use, keeps the memory of spans over them until this call."""
    return None


#: a double's bits: the mask that clears the sign, and inf's pattern (NaN's lie above it)
ABS_MASK = np.int64(0x7FFFFFFFFFFFFFFF)
INF_BITS = np.int64(0x7FF0000000000000)


@intrinsic
def _bits_address(typingctx, arr, start):
    """A pointer to ``arr[start]`` of a contiguous 1-d float64 array, read as int64."""
    if not (isinstance(arr, types.Array) and arr.ndim == 1 and arr.layout == "C"
            and arr.dtype == types.float64 and isinstance(start, types.Integer)):
        return None

    def codegen(context, builder, sig, args):
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        i = context.cast(builder, args[1], sig.args[1], types.intp)
        ptr = builder.gep(ary.data, [i])
        return builder.bitcast(ptr, llvm_ir.IntType(64).as_pointer())
    return types.CPointer(types.int64)(arr, start), codegen


@njit(cache=True)
def bit_span(a, start, length):
    """The float64 ``a[start:start + length]`` as int64 bit patterns, a :func:`span`. For a
    double x >= 0 (sign bit cleared), the bits' integer order is x's order, with inf above
    every finite x and NaN above inf: integer maxima of such bits vectorise, where a float
    maximum (NaN-aware) does not."""
    return numba.carray(_bits_address(a, start), length)


@intrinsic
def from_bits(typingctx, bits):
    """The float64 whose bit pattern is the int64 ``bits``."""
    if not (isinstance(bits, types.Integer) and bits.bitwidth == 64):
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], llvm_ir.DoubleType())
    return types.float64(bits), codegen


def _aliases_first(lhs, args, alias_map, arg_aliases):
    ir_utils._add_alias(lhs, args[0].name, alias_map, arg_aliases)


# numba's dead-code elimination (run after its IR inlining) drops stores into an array it
# believes fresh: a call's result is, unless the call is known to return a view of its
# argument. span, tail and bit_span are such views: say so, as numba does for numpy's view
# functions
for _f in ("span", "tail", "bit_span"):
    ir_utils.alias_func_extensions[(_f, __name__)] = _aliases_first
