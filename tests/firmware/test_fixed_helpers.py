"""Rounding and saturation helpers against their documented rules, edge cases included."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, strategies as st

from firmware_model.fixed import clamp_count, div_trunc, mul_shr, sat, sat_count, shr_round


@pytest.mark.parametrize("v,n,want", [
    (3, 1, 2), (-3, 1, -1), (1, 1, 1), (-1, 1, 0),      # ties go to +inf
    (5, 2, 1), (6, 2, 2), (-6, 2, -1), (-5, 2, -1), (-7, 2, -2),
    (0, 5, 0), (7, 0, 7), (-7, 0, -7),
    (-(1 << 47), 47, -1), ((1 << 47) - 1, 47, 1), (-(1 << 47), 10, -(1 << 37)),
    ((1 << 46), 47, 1), (-(1 << 46), 47, 0),             # exact tie at the largest shift
])
def test_shr_round_cases(v, n, want):
    assert shr_round(np.int64(v), n) == want


@given(st.integers(-(1 << 47), (1 << 47) - 1), st.integers(0, 47))
def test_shr_round_is_floor_of_half_up(v, n):
    from fractions import Fraction
    import math
    want = math.floor(Fraction(v, 1 << n) + Fraction(1, 2))
    assert shr_round(np.int64(v), n) == want


@pytest.mark.parametrize("v,bits,want", [
    (0, 16, 0), (32767, 16, 32767), (32768, 16, 32767), (-32768, 16, -32768), (-32769, 16, -32768),
    (1 << 62, 48, (1 << 47) - 1), (-(1 << 62), 48, -(1 << 47)), (1, 2, 1), (2, 2, 1), (-3, 2, -2),
])
def test_sat_cases(v, bits, want):
    assert sat(np.int64(v), bits) == want


def test_sat_count_counts_only_clips():
    c = np.zeros(3, np.int64)
    assert sat_count(np.int64(32767), 16, c, 1) == 32767 and c[1] == 0
    assert sat_count(np.int64(32768), 16, c, 1) == 32767 and c[1] == 1
    assert sat_count(np.int64(-32769), 16, c, 1) == -32768 and c[1] == 2
    assert clamp_count(np.int64(5), 5, c, 2) == (5, 0) and c[2] == 0
    assert clamp_count(np.int64(6), 5, c, 2) == (5, 1)
    assert clamp_count(np.int64(-6), 5, c, 2) == (-5, -1) and c[2] == 2


@pytest.mark.parametrize("a,b,want", [(-7, 2, -3), (7, 2, 3), (7, -2, -3), (-7, -2, 3),
                                      (-6, 3, -2), (0, -5, 0), (-(1 << 62), 3, -((1 << 62) // 3))])
def test_div_trunc_truncates_towards_zero(a, b, want):
    assert div_trunc(np.int64(a), np.int64(b)) == want
    assert -7 // 2 == -4  # the Python floor semantics the helper exists to avoid


@given(st.integers(-(1 << 26), (1 << 26) - 1), st.integers(-(1 << 17), (1 << 17) - 1),
       st.integers(0, 40))
def test_mul_shr_matches_exact_rounding(a, m, f):
    import math
    from fractions import Fraction
    assert mul_shr(np.int64(a), np.int64(m), f) == math.floor(Fraction(a * m, 1 << f) + Fraction(1, 2))
