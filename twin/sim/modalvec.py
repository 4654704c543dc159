"""The tick's two products with the modal state, four lanes per vector instruction.

Per tick the kernel projects the complex modal state ``z = zr + j zi`` (n states) onto its
outputs, ``y_r = Re(sum_j cz[r, j] z_j) = sum_j (czT_re[j, r] zr_j - czT_im[j, r] zi_j)``, and
advances it exactly, ``z_j <- e^{lambda_j dt} z_j + sum_k bz[j, k] u_k`` (:mod:`twin.sim.model`).
Both are written here as LLVM vector code: :func:`project` keeps each block of four outputs in a
vector register over the whole sum, :func:`advance` updates four states per instruction. numba
compiles without LLVM's SLP vectorizer, and its loop vectorizer leaves the projection's sums in
memory (``y`` may alias the matrix), one store-to-load round trip per state.

Each lane does the scalar code's operations in the scalar code's order (multiplications, then the
sums left to right; no fused multiply-add, no reassociation), and IEEE 754 rounds every lane
correctly, so the results are the same bits as the plain loops (:func:`project_loop`,
:func:`advance_loop`, kept as the definition and for the tests).
"""
from __future__ import annotations

from llvmlite import ir
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

_F64 = ir.DoubleType()
_I64 = ir.IntType(64)


def _vec(n):
    return ir.VectorType(_F64, n)


def _load(builder, base, index, width):
    """``width`` doubles from ``base[index]`` on (one unaligned vector load; a scalar for width 1)."""
    p = builder.gep(base, [index])
    if width == 1:
        return builder.load(p)
    return builder.load(builder.bitcast(p, _vec(width).as_pointer()), align=8)


def _store(builder, value, base, index, width):
    p = builder.gep(base, [index])
    if width == 1:
        builder.store(value, p)
    else:
        builder.store(value, builder.bitcast(p, _vec(width).as_pointer()), align=8)


def _splat(builder, x, width):
    if width == 1:
        return x
    v = ir.Constant(_vec(width), ir.Undefined)
    for i in range(width):
        v = builder.insert_element(v, x, ir.Constant(ir.IntType(32), i))
    return v


def _blocks(n):
    """Lane widths covering ``n`` rows: fours, then a two and a one as needed (18 -> 4, 4, 4, 4, 2)."""
    widths = [4] * (n // 4)
    if n % 4 >= 2:
        widths.append(2)
    if n % 2:
        widths.append(1)
    return widths


def _contiguous(*arrays):
    """The vector loads assume C-contiguous float64 arrays (a strided view would be read wrongly)."""
    return all(isinstance(a, types.Array) and a.layout == "C" and a.dtype == types.float64 for a in arrays)


def _arrays(context, builder, sig, args):
    return [context.make_array(t)(context, builder, a) for t, a in zip(sig.args, args)]


@intrinsic(prefer_literal=True)
def project(typingctx, czT_re, czT_im, zr, zi, y, nrows):
    """``y[r] = sum_j (czT_re[j, r] zr[j] - czT_im[j, r] zi[j])`` for ``r < nrows`` (a literal int).

    ``czT_*`` (n, >= nrows), all arrays C-contiguous float64, ``zr``, ``zi`` (n,), ``y`` (>= nrows,); the rows of
    ``y`` from ``nrows`` on are left as they are. Bounds are not checked.
    """
    if not (isinstance(nrows, types.IntegerLiteral) and _contiguous(czT_re, czT_im, zr, zi, y)):
        return None
    nr = nrows.literal_value
    sig = types.void(czT_re, czT_im, zr, zi, y, nrows)

    def codegen(context, builder, signature, args):
        cre, cim, ar, ai, ay = _arrays(context, builder, signature, args[:5])
        n = builder.extract_value(cre.shape, 0)
        ncol = builder.extract_value(cre.shape, 1)
        widths = _blocks(nr)
        offsets = [sum(widths[:k]) for k in range(len(widths))]
        accs = []
        for w in widths:
            slot = cgutils.alloca_once(builder, _vec(w) if w > 1 else _F64)
            builder.store(ir.Constant(_vec(w) if w > 1 else _F64, [0.0] * w if w > 1 else 0.0), slot)
            accs.append(slot)
        with cgutils.for_range(builder, n) as loop:
            j = loop.index
            row = builder.mul(j, ncol)
            a = builder.load(builder.gep(ar.data, [j]))
            b = builder.load(builder.gep(ai.data, [j]))
            for w, off, slot in zip(widths, offsets, accs):
                at = builder.add(row, ir.Constant(_I64, off))
                term = builder.fsub(builder.fmul(_load(builder, cre.data, at, w), _splat(builder, a, w)),
                                    builder.fmul(_load(builder, cim.data, at, w), _splat(builder, b, w)))
                builder.store(builder.fadd(builder.load(slot), term), slot)
        for w, off, slot in zip(widths, offsets, accs):
            _store(builder, builder.load(slot), ay.data, ir.Constant(_I64, off), w)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def advance(typingctx, lr, li, bzr, bzi, zr, zi, rows, u):
    """``z[j] <- (lr + j li)[j] z[j] + sum_k (bzr + j bzi)[rows[k], j] u[k]`` for all states ``j``.

    All arrays C-contiguous float64. ``rows`` and ``u``: a tuple of input rows (ints) of ``bz*T`` (ninputs, n) and
    a tuple of their values (float), the same length; the sums run over ``k`` in that order.
    """
    if not (isinstance(rows, types.BaseTuple) and isinstance(u, types.BaseTuple) and len(rows) == len(u)
            and _contiguous(lr, li, bzr, bzi, zr, zi)):
        return None
    nk = len(rows)
    sig = types.void(lr, li, bzr, bzi, zr, zi, rows, u)

    def codegen(context, builder, signature, args):
        alr, ali, abr, abi, azr, azi = _arrays(context, builder, signature, args[:6])
        n = builder.extract_value(azr.shape, 0)
        ncol = builder.extract_value(abr.shape, 1)
        row_ix = [context.cast(builder, builder.extract_value(args[6], k), signature.args[6][k], types.int64)
                  for k in range(nk)]
        u_val = [context.cast(builder, builder.extract_value(args[7], k), signature.args[7][k], types.float64)
                 for k in range(nk)]
        row_base = [builder.mul(r, ncol) for r in row_ix]

        def lanes(j, w):
            ar = _load(builder, azr.data, j, w)
            ai = _load(builder, azi.data, j, w)
            cr = _load(builder, alr.data, j, w)
            ci = _load(builder, ali.data, j, w)
            new_r = builder.fsub(builder.fmul(cr, ar), builder.fmul(ci, ai))
            new_i = builder.fadd(builder.fmul(cr, ai), builder.fmul(ci, ar))
            for base, x in zip(row_base, u_val):
                at = builder.add(base, j)
                xs = _splat(builder, x, w)
                new_r = builder.fadd(new_r, builder.fmul(_load(builder, abr.data, at, w), xs))
                new_i = builder.fadd(new_i, builder.fmul(_load(builder, abi.data, at, w), xs))
            _store(builder, new_r, azr.data, j, w)
            _store(builder, new_i, azi.data, j, w)

        four = ir.Constant(_I64, 4)
        nblocks = builder.udiv(n, four)
        with cgutils.for_range(builder, nblocks) as loop:
            lanes(builder.mul(loop.index, four), 4)
        done = builder.mul(nblocks, four)
        with cgutils.for_range(builder, builder.sub(n, done)) as loop:
            lanes(builder.add(done, loop.index), 1)
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def project_loop(czT_re, czT_im, zr, zi, y, nrows):
    """:func:`project` as the plain loop: its definition, and the order of its operations."""
    for r in range(nrows):
        y[r] = 0.0
    for j in range(zr.shape[0]):
        a = zr[j]
        b = zi[j]
        for r in range(nrows):
            y[r] += czT_re[j, r] * a - czT_im[j, r] * b


@njit(cache=True)
def advance_loop(lr, li, bzr, bzi, zr, zi, rows, u):
    """:func:`advance` as the plain loop (``rows``, ``u`` as arrays here)."""
    for j in range(zr.shape[0]):
        a_r = zr[j]
        a_i = zi[j]
        nr = lr[j] * a_r - li[j] * a_i
        ni = lr[j] * a_i + li[j] * a_r
        for k in range(rows.shape[0]):
            nr += bzr[rows[k], j] * u[k]
            ni += bzi[rows[k], j] * u[k]
        zr[j] = nr
        zi[j] = ni
