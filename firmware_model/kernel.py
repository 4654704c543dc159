"""The bit-exact fixed-point controller: the per-tick function the simulator calls.

All functions are ``@njit(cache=True)`` free functions over int64 arrays.
:func:`fw_step` does not allocate or raise, so it can be called from the
simulator's own ``@njit`` kernel. The datapath is specified in
``firmware_model/DATAPATH.md``; the index constants are in
:mod:`firmware_model.regmap`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from firmware_model import formats as _fm
from firmware_model import regmap as _rm
from firmware_model.fixed import clamp_count, mul_shr, sat_count, shr_round
from firmware_model.sincos import QUARTER as _QUARTER
from firmware_model.sincos import SIN_TABLE as _SIN_TABLE
from twin.jitcache import invalidate_if_changed

# fw_step inlines the integer helpers, index constants and the sine table of these modules
_HERE = Path(__file__).resolve().parent
invalidate_if_changed(__file__, [str(_HERE / f) for f in ("fixed.py", "formats.py", "regmap.py", "sincos.py")])

# structural constants (bit widths of the design; frozen at compile time on purpose)
G = _fm.GUARD_STATE
GP = _fm.GUARD_P_MUL
FI = _fm.FRAC_I
W_DATA = _fm.W_DATA
W_SUM = _fm.W_SUM
W_ACC = _fm.W_ACC
W_ADC = _fm.ADC_BITS
NCH = _fm.NCHANNEL
NS = _rm.NSTATE_CH
SIN_TAB = _SIN_TABLE          # a global array: numba freezes it into the compiled code (the ROM)
TAB_MASK = (1 << _fm.SINCOS_BITS) - 1
ANG_TO_PH = _fm.ANGLE_BITS - _fm.PHASE_BITS          # angle word -> 16-bit phase
PH_TO_IDX = _fm.PHASE_BITS - _fm.SINCOS_BITS          # 16-bit phase -> table index
PH_MASK = (1 << _fm.PHASE_BITS) - 1
EST_TO_CODE = _fm.GUARD_COMP - _fm.COMP_EST_SHIFT + 16   # (state >> 15) * table: code * 2^-25


@njit(cache=True, inline="always")
def _compensate(regs, state, counters, ch, y):
    """Synchronous compensation of channel ``ch`` (DATAPATH.md step 0b); returns ``y_c``.

    A generalized notch filter (Herzog et al., IEEE TCST 4(5), 1996) in the rotating frame:
    ``y_hat = a cos(theta + xi) + b sin(theta + xi)``, ``y_c = y - y_hat``; the error
    ``e`` (``y_c`` force-free, ``y`` runout) is demodulated, ``a += mu e cos theta``,
    ``b += mu e sin theta``. Switched off, the states are held at 0 and ``y_c = y``.
    """
    ia = _rm.S_COMP + ch * _rm.NSTATE_COMP_CH
    if regs[_rm.R_COMP_EN] == 0:
        state[ia + _rm.SQ_A] = 0
        state[ia + _rm.SQ_B] = 0
        state[ia + _rm.SQ_YHAT] = 0
        return y
    rq = _rm.R_COMP + (ch // 2) * _rm.COMP_STRIDE
    ph = regs[_rm.R_ANGLE] >> ANG_TO_PH
    kd = ph >> PH_TO_IDX
    kr = ((ph + regs[rq + _rm.QPH]) & PH_MASK) >> PH_TO_IDX
    sd = SIN_TAB[kd]
    cd = SIN_TAB[(kd + _QUARTER) & TAB_MASK]
    sr = SIN_TAB[kr]
    cr = SIN_TAB[(kr + _QUARTER) & TAB_MASK]
    a = state[ia + _rm.SQ_A]
    b = state[ia + _rm.SQ_B]
    est = shr_round(a, _fm.COMP_EST_SHIFT) * cr + shr_round(b, _fm.COMP_EST_SHIFT) * sr
    yhat = shr_round(est, EST_TO_CODE)
    yc = sat_count(y - yhat, W_ADC, counters, _rm.C_COMP_SAT)
    e = y if regs[_rm.R_COMP_MODE] != 0 else yc
    gm = regs[rq + _rm.QG_M]
    gf = regs[rq + _rm.QG_F]
    a, _ = clamp_count(a + mul_shr(shr_round(e * cd, _fm.COMP_DEMOD_SHIFT), gm, gf), _fm.COMP_INT_MAX,
                       counters, _rm.C_COMP_INT_CLAMP)
    b, _ = clamp_count(b + mul_shr(shr_round(e * sd, _fm.COMP_DEMOD_SHIFT), gm, gf), _fm.COMP_INT_MAX,
                       counters, _rm.C_COMP_INT_CLAMP)
    state[ia + _rm.SQ_A] = a
    state[ia + _rm.SQ_B] = b
    state[ia + _rm.SQ_YHAT] = yhat
    return yc


@njit(cache=True, inline="always")
def _lp_p(state, idx, counters, u, u_prev, am, af):
    """P-domain delta-form low-pass; returns its output at GP fraction bits."""
    s = state[idx]
    yq = shr_round(s, G - GP)
    diff = sat_count(((u + u_prev) << GP) - 2 * yq, W_DATA, counters, _rm.C_PDIFF_SAT)
    s = sat_count(s + mul_shr(diff, am, af), W_ACC, counters, _rm.C_STATE_SAT)
    state[idx] = s
    return shr_round(s, G - GP)


@njit(cache=True, inline="always")
def _lp_w(state, idx, counters, v, v_prev, am, af, site):
    """I/U-domain delta-form low-pass (multiplier guard 0); returns its output."""
    s = state[idx]
    diff = sat_count(v + v_prev - 2 * shr_round(s, G), W_DATA, counters, site)
    s = sat_count(s + mul_shr(diff, am, af), W_ACC, counters, _rm.C_STATE_SAT)
    state[idx] = s
    return shr_round(s, G)


@njit(cache=True, inline="always")
def _position_pid(regs, state, counters, ch, y):
    """C_q,uu / C_q,ll of channel ``ch``: returns the low-passed PID output (I-format)."""
    b = ch // 2
    rb = _rm.R_POS + b * _rm.POS_STRIDE
    o = ch * NS
    yp = state[o + _rm.S_Y_PREV]
    # proportional
    p = mul_shr(y, regs[rb + _rm.PKP_M], regs[rb + _rm.PKP_F])
    # derivative: Kd*w_d*(y - LP_wd(y))
    lpd = _lp_p(state, o + _rm.S_PDLP, counters, y, yp, regs[rb + _rm.PAD_M], regs[rb + _rm.PAD_F])
    dop = sat_count((y << GP) - lpd, W_DATA, counters, _rm.C_DOP_SAT)
    d = mul_shr(dop, regs[rb + _rm.PKDW_M], regs[rb + _rm.PKDW_F])
    # integrator (Tustin), conditional integration on last tick's I* clamp
    inc = mul_shr(y + yp, regs[rb + _rm.PKI_M], regs[rb + _rm.PKI_F])
    flag = state[o + _rm.S_PFLAG]
    xi = state[o + _rm.S_PINT]
    if (flag > 0 and inc < 0) or (flag < 0 and inc > 0):
        counters[_rm.C_PAW_FREEZE] += 1
    else:
        lim = regs[_rm.R_LIM + b * _rm.LIM_STRIDE + _rm.LIM_PINT]
        xi, _ = clamp_count(xi + inc, lim, counters, _rm.C_PINT_CLAMP)
        state[o + _rm.S_PINT] = xi
    # sum and output low-pass
    v = sat_count(p + shr_round(xi, G) + d, W_SUM, counters, _rm.C_PSUM_SAT)
    out = _lp_w(state, o + _rm.S_PLP, counters, v, state[o + _rm.S_PV_PREV],
                regs[rb + _rm.PAL_M], regs[rb + _rm.PAL_F], _rm.C_PLP_SAT)
    state[o + _rm.S_PV_PREV] = v
    return out


@njit(cache=True, inline="always")
def _coupling(regs, state, counters, ch, y):
    """PD coupling fed by channel ``ch``'s position; returns its output (I-format).

    The output goes to the other bearing: lower channels feed C_q,ul
    (block 0), upper channels feed C_q,lu (block 1).
    """
    c = 1 - ch // 2
    rc = _rm.R_CPL + c * _rm.CPL_STRIDE
    o = ch * NS
    lp = _lp_p(state, o + _rm.S_CLP, counters, y, state[o + _rm.S_Y_PREV],
               regs[rc + _rm.CA_M], regs[rc + _rm.CA_F])
    dop = sat_count((y << GP) - lp, W_DATA, counters, _rm.C_DOP_SAT)
    lp = sat_count(lp, W_DATA, counters, _rm.C_DOP_SAT)  # only clips with unstable alpha
    return (mul_shr(lp, regs[rc + _rm.CKP_M], regs[rc + _rm.CKP_F])
            + mul_shr(dop, regs[rc + _rm.CKDW_M], regs[rc + _rm.CKDW_F]))


@njit(cache=True, inline="always")
def _current_pi(regs, state, counters, ch, icmd, i_code):
    """C_I,uu / C_I,ll of channel ``ch``: returns the duty (counts)."""
    b = ch // 2
    rb = _rm.R_CUR + b * _rm.CUR_STRIDE
    o = ch * NS
    e = sat_count(icmd - (i_code << FI), W_DATA, counters, _rm.C_ERR_SAT)
    p = mul_shr(e, regs[rb + _rm.IKP_M], regs[rb + _rm.IKP_F])
    inc = mul_shr(e + state[o + _rm.S_E_PREV], regs[rb + _rm.IKI_M], regs[rb + _rm.IKI_F])
    state[o + _rm.S_E_PREV] = e
    flag = state[o + _rm.S_UFLAG]
    xi = state[o + _rm.S_IINT]
    if (flag > 0 and inc > 0) or (flag < 0 and inc < 0):
        counters[_rm.C_IAW_FREEZE] += 1
    else:
        xi, _ = clamp_count(xi + inc, regs[_rm.R_CINT], counters, _rm.C_IINT_CLAMP)
        state[o + _rm.S_IINT] = xi
    v = sat_count(p + shr_round(xi, G), W_SUM, counters, _rm.C_ISUM_SAT)
    if regs[rb + _rm.ILP_EN] != 0:
        u = _lp_w(state, o + _rm.S_ILP, counters, v, state[o + _rm.S_IV_PREV],
                  regs[rb + _rm.IA_M], regs[rb + _rm.IA_F], _rm.C_ILP_SAT)
    else:
        # bypass; keep the state tracking so that enabling it is bumpless
        u = v
        state[o + _rm.S_ILP] = v << G
    state[o + _rm.S_IV_PREV] = v
    u, uflag = clamp_count(u, regs[_rm.R_UMAX], counters, _rm.C_U_CLAMP)
    state[o + _rm.S_UFLAG] = uflag
    state[o + _rm.S_U] = u
    duty, _ = clamp_count(shr_round(u, _fm.FRAC_U), regs[_rm.R_DUTY], counters, _rm.C_DUTY_CLAMP)
    state[o + _rm.S_DUTY] = duty
    return duty


@njit(cache=True)
def fw_step(regs, state, counters, adc_in, duty_out):
    """Advance the controller by one 40 kHz main cycle.

    Parameters
    ----------
    regs : numpy.ndarray
        int64 ``(NREG,)`` register set (see :func:`firmware_model.params.build_registers`).
    state : numpy.ndarray
        int64 ``(NSTATE,)`` internal registers; updated in place.
    counters : numpy.ndarray
        int64 ``(NCOUNTER,)`` event counters; incremented in place.
    adc_in : numpy.ndarray
        int64 ``(8,)`` ADC codes: positions ``[ux, uy, lx, ly]`` then control
        currents in the same order, each in [-32768, 32767]. The test-signal
        registers ``regs[R_TST_POS + ch]``, ``regs[R_TST_CUR + ch]`` are added
        to them (saturated to s16, DATAPATH.md step 0).
    duty_out : numpy.ndarray
        int64 ``(4,)`` output: PWM compare values (counts), ``|duty| <= duty_max``.
    """
    for a in range(2):
        cu = a
        cl = a + 2
        yu = sat_count(adc_in[cu] + regs[_rm.R_TST_POS + cu], W_ADC, counters, _rm.C_TST_SAT)
        yl = sat_count(adc_in[cl] + regs[_rm.R_TST_POS + cl], W_ADC, counters, _rm.C_TST_SAT)
        # synchronous compensation (step 0b): y_c = y - y_hat; y itself when switched off
        yu = _compensate(regs, state, counters, cu, yu)
        yl = _compensate(regs, state, counters, cl, yl)
        # position controllers and couplings (all use last tick's y_prev)
        puu = _position_pid(regs, state, counters, cu, yu)
        pll = _position_pid(regs, state, counters, cl, yl)
        clu = _coupling(regs, state, counters, cu, yu)   # C_q,lu y_u -> lower
        cul = _coupling(regs, state, counters, cl, yl)   # C_q,ul y_l -> upper
        state[cu * NS + _rm.S_Y_PREV] = yu
        state[cl * NS + _rm.S_Y_PREV] = yl
        # current commands I* = -(C y), clamped at I_c,max; flag for anti-windup
        for ch, tot in ((cu, puu + cul), (cl, pll + clu)):
            b = ch // 2
            s = sat_count(tot, W_DATA, counters, _rm.C_CMD_SUM_SAT)
            icmd, flag = clamp_count(-s, regs[_rm.R_LIM + b * _rm.LIM_STRIDE + _rm.LIM_ICMD],
                                     counters, _rm.C_ICMD_CLAMP)
            state[ch * NS + _rm.S_PFLAG] = flag
            state[ch * NS + _rm.S_ICMD] = icmd
            i_code = sat_count(adc_in[4 + ch] + regs[_rm.R_TST_CUR + ch], W_ADC, counters, _rm.C_TST_SAT)
            duty_out[ch] = _current_pi(regs, state, counters, ch, icmd, i_code)


@njit(cache=True)
def fw_run(regs, state, counters, adc_block, duty_block, trace):
    """Run ``N`` ticks; optionally record the state after every tick.

    Parameters
    ----------
    regs, state, counters : numpy.ndarray
        As for :func:`fw_step`; ``state`` and ``counters`` are updated in place.
    adc_block : numpy.ndarray
        int64 ``(N, 8)`` ADC codes per tick.
    duty_block : numpy.ndarray
        int64 ``(N, 4)`` output duties per tick.
    trace : numpy.ndarray
        int64 ``(N, NSTATE)`` state after each tick, or ``(0, NSTATE)`` to skip.
    """
    n = adc_block.shape[0]
    record = trace.shape[0] == n
    for k in range(n):
        fw_step(regs, state, counters, adc_block[k], duty_block[k])
        if record:
            for j in range(state.shape[0]):
                trace[k, j] = state[j]


@njit(cache=True)
def fw_run_excited(regs, state, counters, adc_block, test_block, duty_block, trace):
    """:func:`fw_run` with the test-signal registers written before every tick.

    ``test_block`` int64 ``(N, 8)``: per tick the position then current test
    signals (``R_TST_POS``, ``R_TST_CUR``), as a host writes them between
    main cycles; ``(N, 9)``: column 8 is the encoder angle word (``R_ANGLE``).
    ``regs`` is not modified (a copy is loaded).
    """
    r = regs.copy()
    n = adc_block.shape[0]
    record = trace.shape[0] == n
    angle = test_block.shape[1] > 8
    for k in range(n):
        for j in range(4):
            r[_rm.R_TST_POS + j] = test_block[k, j]
            r[_rm.R_TST_CUR + j] = test_block[k, 4 + j]
        if angle:
            r[_rm.R_ANGLE] = test_block[k, 8]
        fw_step(r, state, counters, adc_block[k], duty_block[k])
        if record:
            for j in range(state.shape[0]):
                trace[k, j] = state[j]


def make_state() -> np.ndarray:
    """A zeroed int64 ``(NSTATE,)`` state (controller just reset)."""
    return np.zeros(_rm.NSTATE, dtype=np.int64)


def make_counters() -> np.ndarray:
    """A zeroed int64 ``(NCOUNTER,)`` counter array."""
    return np.zeros(_rm.NCOUNTER, dtype=np.int64)
