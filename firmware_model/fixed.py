"""Integer helpers of the fixed-point datapath (numba, int64 only).

Every helper states its rounding and overflow rule. All operate on
int64 scalars and are ``@njit(cache=True)``: compiled once each and
inlined by LLVM into the firmware step (not by numba: with ``inline="always"``
numba retyped each of their ~100 call sites, and the step's cold compile took
8.2-8.9 s of CPU instead of 2.9-3.5 s; the machine code is as fast). Python semantics to keep in mind: ``-7 // 2 == -4`` and
``-7 >> 1 == -4`` (floor); C truncates ``-7 / 2`` to ``-3`` (use
:func:`div_trunc`).
"""
from __future__ import annotations

from numba import njit


@njit(cache=True)
def sat(v, bits):
    """Saturate ``v`` to a signed ``bits``-wide word.

    Parameters
    ----------
    v : int
        Value (int64).
    bits : int
        Word length including sign, 2..63.

    Returns
    -------
    int
        ``min(max(v, -2**(bits-1)), 2**(bits-1) - 1)``.
    """
    hi = (1 << (bits - 1)) - 1
    lo = -hi - 1
    if v > hi:
        return hi
    if v < lo:
        return lo
    return v


@njit(cache=True)
def sat_count(v, bits, counters, site):
    """:func:`sat`, and add 1 to ``counters[site]`` when it clips."""
    hi = (1 << (bits - 1)) - 1
    lo = -hi - 1
    if v > hi:
        counters[site] += 1
        return hi
    if v < lo:
        counters[site] += 1
        return lo
    return v


@njit(cache=True)
def clamp_count(v, limit, counters, site):
    """Clamp ``v`` to ``[-limit, limit]`` (symmetric), counting clips.

    Returns
    -------
    tuple of int
        ``(clamped, direction)``: direction is +1 if clipped at +limit,
        -1 if clipped at -limit, else 0.
    """
    if v > limit:
        counters[site] += 1
        return limit, 1
    if v < -limit:
        counters[site] += 1
        return -limit, -1
    return v, 0


@njit(cache=True)
def shr_round(v, n):
    """Arithmetic right shift by ``n >= 0`` with round-half-up.

    ``(v + 2**(n-1)) >> n`` for ``n > 0`` (ties go towards +infinity, so
    ``shr_round(-3, 1) == -1`` and ``shr_round(3, 1) == 2``); ``v`` for
    ``n == 0``. The caller guarantees ``|v| < 2**62`` (the datapath stays
    below 2**48).
    """
    if n <= 0:
        return v
    return (v + (1 << (n - 1))) >> n


@njit(cache=True)
def mul(a, b):
    """Product of a 27-bit data word and an 18-bit coefficient.

    The caller saturates ``a`` to ``W_DATA`` bits; coefficients are
    18-bit by construction, so ``|a * b| < 2**43`` and the product fits
    the 48-bit accumulator. No rounding.
    """
    return a * b


@njit(cache=True)
def mul_shr(a, m, f):
    """``shr_round(a * m, f)``: one coefficient product site.

    ``a`` data word (<= 27 bits), ``m`` 18-bit coefficient mantissa,
    ``f`` its right shift (fraction length). Round-half-up.
    """
    return shr_round(a * m, f)


@njit(cache=True)
def div_trunc(a, b):
    """C-style integer division, truncating towards zero (``b != 0``).

    ``div_trunc(-7, 2) == -3`` whereas Python's ``-7 // 2 == -4``. The
    controller datapath has no divider; this is for host-side code that
    mirrors C firmware.
    """
    q = abs(a) // abs(b)
    if (a < 0) != (b < 0):
        return -q
    return q
