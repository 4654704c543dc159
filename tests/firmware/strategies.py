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


def raw_register_sets():
    """Arbitrary register contents inside the register widths (also unstable ones)."""
    m = st.integers(-(1 << 17), (1 << 17) - 1)
    f = st.integers(0, fm.COEF_SHIFT_MAX)

    def build(ms, fs, en, icmd, seed):
        regs = np.zeros(rm.NREG, np.int64)
        regs[rm.R_VERSION] = rm.DATAPATH_VERSION
        idx_m = ([rm.pos_reg(b, o) for b in range(2) for o in range(0, 10, 2)]
                 + [rm.cpl_reg(c, o) for c in range(2) for o in range(0, 6, 2)]
                 + [rm.cur_reg(b, o) for b in range(2) for o in range(0, 6, 2)])
        for i, (mi, fi) in zip(idx_m, zip(ms, fs)):
            regs[i], regs[i + 1] = mi, fi
        for b in range(2):
            regs[rm.cur_reg(b, rm.ILP_EN)] = en[b]
            regs[rm.lim_reg(b, rm.LIM_ICMD)] = icmd[b]
            regs[rm.lim_reg(b, rm.LIM_PINT)] = icmd[b] << fm.GUARD_STATE
        regs[rm.R_UMAX] = fm.DUTY_MAX << fm.FRAC_U
        regs[rm.R_CINT] = fm.DUTY_MAX << (fm.FRAC_U + fm.GUARD_STATE)
        regs[rm.R_DUTY] = fm.DUTY_MAX
        return regs
    return st.builds(build, st.lists(m, min_size=22, max_size=22), st.lists(f, min_size=22, max_size=22),
                     st.lists(st.integers(0, 1), min_size=2, max_size=2),
                     st.lists(st.integers(1, int(9.5 / fm.CURRENT_LSB_A) << fm.FRAC_I),
                              min_size=2, max_size=2), st.just(0))


def replace(ps: ParameterSet, **kw) -> ParameterSet:
    """dataclasses.replace for the frozen parameter set."""
    return dataclasses.replace(ps, **kw)
