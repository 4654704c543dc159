"""Hypothesis strategies: ADC blocks over the full range, valid and raw register sets."""
from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import strategies as st

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.params import (LOWPASS_MAX_HZ, LOWPASS_MIN_HZ, CurrentPi, CouplingPd,
                                   ParameterSet, PositionPid)


def adc_blocks(max_ticks: int = 60):
    """int64 (N, 8) blocks: mixes full-range codes with small, realistic ones."""
    code = st.one_of(st.integers(fm.ADC_MIN, fm.ADC_MAX), st.integers(-400, 400),
                     st.sampled_from([fm.ADC_MIN, fm.ADC_MAX, -1, 0, 1]))
    return st.lists(st.lists(code, min_size=8, max_size=8), min_size=1, max_size=max_ticks).map(
        lambda rows: np.array(rows, dtype=np.int64))


def _log(lo, hi):
    return st.floats(np.log10(lo), np.log10(hi)).map(lambda x: float(10 ** x))


def parameter_sets():
    """Random *valid* parameter sets (every value inside its documented range)."""
    lp = _log(LOWPASS_MIN_HZ, LOWPASS_MAX_HZ)
    pos = st.builds(PositionPid, kp_a_per_m=_log(1e3, 1e5), ki_a_per_m_s=_log(1e3, 1e6),
                    kd_a_s_per_m=_log(1.0, 100.0), d_lowpass_hz=lp, lowpass_hz=lp)
    signed = st.one_of(st.just(0.0), _log(1e2, 3e4), _log(1e2, 3e4).map(lambda x: -x))
    cpl = st.builds(CouplingPd, kp_a_per_m=signed, kd_a_s_per_m=signed.map(lambda x: x / 1e3),
                    lowpass_hz=lp)
    cur = st.builds(CurrentPi, kp_v_per_a=_log(5.0, 500.0), ki_v_per_a_s=_log(10.0, 1e5),
                    lowpass_enabled=st.booleans(), lowpass_hz=lp)
    return st.builds(lambda ib, frac, pu, pl, c1, c2, iu, il: ParameterSet(
        "random", "(hypothesis)", ib, ib * frac, pu, pl, c1, c2, iu, il),
        st.floats(0.5, 9.5), st.floats(0.1, 1.0), pos, pos, cpl, cpl, cur, cur)


def _in_range(lo, hi, typical=None):
    """Integers over ``[lo, hi]``, its ends, and optionally a typical sub-range."""
    opts = [st.integers(lo, hi), st.sampled_from(sorted({lo, hi, max(lo, min(hi, 0)), max(lo, min(hi, 1))}))]
    if typical is not None:
        opts.append(st.integers(*typical))
    return st.one_of(*opts)


def raw_register_sets():
    """Arbitrary register contents over the whole allowed range of every register (also unstable sets).

    Every register is drawn from ``regmap.register_ranges()`` (DATAPATH.md section 4), its ends
    included: limits up to 2^47 - 1, ``icmd_max`` up to 30 A, test signals over s16. Limits also
    come from the shipped sets' sizes so that not every example sits at a clamp.
    """
    ranges = rm.register_ranges()
    icmd_typ = (1, int(9.5 / fm.CURRENT_LSB_A) << fm.FRAC_I)
    typical = {rm.R_UMAX: (1, fm.DUTY_MAX << fm.FRAC_U), rm.R_CINT: (1, fm.DUTY_MAX << (fm.FRAC_U + fm.GUARD_STATE)),
               rm.R_DUTY: (1, fm.DUTY_MAX)}
    for b in range(2):
        typical[rm.lim_reg(b, rm.LIM_ICMD)] = icmd_typ
        typical[rm.lim_reg(b, rm.LIM_PINT)] = (1, icmd_typ[1] << fm.GUARD_STATE)
    for ch in range(4):
        typical[rm.R_TST_POS + ch] = (-400, 400)
        typical[rm.R_TST_CUR + ch] = (-400, 400)
    regs = [_in_range(lo, hi, typical.get(i)) for i, (lo, hi) in enumerate(ranges)]
    return st.tuples(*regs).map(lambda r: np.array(r, dtype=np.int64))


def excitation_blocks(n: int):
    """int64 (n, 8) test-signal blocks over s16 (mostly small excitation, some full range)."""
    code = st.one_of(st.integers(fm.ADC_MIN, fm.ADC_MAX), st.integers(-300, 300),
                     st.sampled_from([fm.ADC_MIN, fm.ADC_MAX, 0]))
    return st.lists(st.lists(code, min_size=8, max_size=8), min_size=n, max_size=n).map(
        lambda rows: np.array(rows, dtype=np.int64))


def states():
    """Arbitrary initial states over every state register's width (``regmap.state_ranges()``)."""
    return st.tuples(*[_in_range(lo, hi) for lo, hi in rm.state_ranges()]).map(
        lambda r: np.array(r, dtype=np.int64))


def replace(ps: ParameterSet, **kw) -> ParameterSet:
    """dataclasses.replace for the frozen parameter set."""
    return dataclasses.replace(ps, **kw)
