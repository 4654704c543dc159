"""Float64 reference controller: same structure and discretisation, no quantisation.

Identical block diagram, Tustin sections, clamps and anti-windup logic as the
fixed-point kernel, in physical units (m, A, V). Used to measure the
fixed-point error and, with its impulse response, to check the
discretisation against the continuous transfer functions.

``fregs`` is a float64 ``(NREG,)`` array indexed like ``regs``: at each
coefficient's mantissa index the *unquantised* discrete coefficient in
physical units (see :func:`firmware_model.params.discrete_coefficients`),
at the limit indices the limits in A or V, at ``R_VERSION`` the volts per
duty count of the amplifier, at the test-signal indices the test signals in
ADC codes (added to the codes, not saturated); for the compensation (version 3) the
enable and mode as 0/1, each bearing's gain ``mu`` at ``QG_M`` and its phase in radians
at ``QPH``, and the encoder angle word at ``R_ANGLE`` (as the host writes it; the angle
is ``word 2 pi / 2^32``, sine and cosine exact). ``fstate`` is float64
``(NSTATE,)`` with the integer state's layout, in physical units
(positions m, currents A, voltages V, duty in counts, unrounded; the compensation's
states and estimate in m).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from firmware_model import formats as _fm
from firmware_model import regmap as _rm
from firmware_model.params import DEFAULT_AMPLIFIER, Amplifier, ParameterSet, compensation_values, discrete_coefficients

NS = _rm.NSTATE_CH
LSB_P = _fm.POSITION_LSB_M
LSB_I = _fm.CURRENT_LSB_A
ANGLE_TO_RAD = 2.0 * math.pi / 2.0 ** _fm.ANGLE_BITS


def build_float_registers(ps: ParameterSet, amp: Amplifier = DEFAULT_AMPLIFIER) -> np.ndarray:
    """float64 ``(NREG,)`` coefficient/limit array of the float reference for the amplifier ``amp``."""
    d = discrete_coefficients(ps, amp)
    f = np.zeros(_rm.NREG)
    f[_rm.R_VERSION] = amp.volt_per_count_v
    for b in range(2):
        f[_rm.pos_reg(b, _rm.PKP_M)] = d[f"pos{b}.kp"]
        f[_rm.pos_reg(b, _rm.PKI_M)] = d[f"pos{b}.ki_t2"]
        f[_rm.pos_reg(b, _rm.PKDW_M)] = d[f"pos{b}.kdw"]
        f[_rm.pos_reg(b, _rm.PAD_M)] = d[f"pos{b}.alpha_d"]
        f[_rm.pos_reg(b, _rm.PAL_M)] = d[f"pos{b}.alpha_lp"]
        f[_rm.cpl_reg(b, _rm.CKP_M)] = d[f"cpl{b}.kp"]
        f[_rm.cpl_reg(b, _rm.CKDW_M)] = d[f"cpl{b}.kdw"]
        f[_rm.cpl_reg(b, _rm.CA_M)] = d[f"cpl{b}.alpha"]
        f[_rm.cur_reg(b, _rm.IKP_M)] = d[f"cur{b}.kp"]
        f[_rm.cur_reg(b, _rm.IKI_M)] = d[f"cur{b}.ki_t2"]
        f[_rm.cur_reg(b, _rm.IA_M)] = d[f"cur{b}.alpha"]
        f[_rm.cur_reg(b, _rm.ILP_EN)] = d[f"cur{b}.lp_en"]
        f[_rm.lim_reg(b, _rm.LIM_ICMD)] = d["icmd_max_a"]
        f[_rm.lim_reg(b, _rm.LIM_PINT)] = d["icmd_max_a"]
    f[_rm.R_UMAX] = amp.voltage_max_v
    f[_rm.R_CINT] = amp.voltage_max_v
    f[_rm.R_DUTY] = float(amp.duty_max)
    q = compensation_values(ps, amp)
    f[_rm.R_COMP_EN] = q["enable"]
    f[_rm.R_COMP_MODE] = q["mode"]
    for b in range(2):
        f[_rm.comp_reg(b, _rm.QG_M)] = q[f"mu{b}"]
        f[_rm.comp_reg(b, _rm.QPH)] = q[f"phase{b}_rad"]
    return f


@njit(cache=True, inline="always")
def _notch(fregs, fstate, ch, y):
    """Float compensation of channel ``ch`` (as ``kernel._compensate``); returns ``y_c`` (m)."""
    ia = _rm.S_COMP + ch * _rm.NSTATE_COMP_CH
    if fregs[_rm.R_COMP_EN] == 0.0:
        fstate[ia + _rm.SQ_A] = 0.0
        fstate[ia + _rm.SQ_B] = 0.0
        fstate[ia + _rm.SQ_YHAT] = 0.0
        return y
    rq = _rm.R_COMP + (ch // 2) * _rm.COMP_STRIDE
    th = fregs[_rm.R_ANGLE] * ANGLE_TO_RAD
    thr = th + fregs[rq + _rm.QPH]
    a = fstate[ia + _rm.SQ_A]
    b = fstate[ia + _rm.SQ_B]
    yhat = a * math.cos(thr) + b * math.sin(thr)
    yc = y - yhat
    e = y if fregs[_rm.R_COMP_MODE] != 0.0 else yc
    mu = fregs[rq + _rm.QG_M]
    fstate[ia + _rm.SQ_A] = a + mu * e * math.cos(th)
    fstate[ia + _rm.SQ_B] = b + mu * e * math.sin(th)
    fstate[ia + _rm.SQ_YHAT] = yhat
    return yc


@njit(cache=True, inline="always")
def _clamp(v, lim):
    if v > lim:
        return lim, 1
    if v < -lim:
        return -lim, -1
    return v, 0


@njit(cache=True, inline="always")
def _lp(state, idx, u, u_prev, alpha):
    s = state[idx] + alpha * (u + u_prev - 2.0 * state[idx])
    state[idx] = s
    return s


@njit(cache=True, inline="always")
def float_step(fregs, fstate, adc_in, duty_out):
    """One tick of the float reference (same argument layout as ``fw_step``).

    Parameters
    ----------
    fregs : numpy.ndarray
        float64 ``(NREG,)`` from :func:`build_float_registers`.
    fstate : numpy.ndarray
        float64 ``(NSTATE,)`` state in physical units; updated in place.
    adc_in : numpy.ndarray
        int64 ``(8,)`` ADC codes.
    duty_out : numpy.ndarray
        float64 ``(4,)`` duty in counts (unrounded, clamped to +/-duty_max).
    """
    v_count = fregs[_rm.R_VERSION]
    # duty_out first collects each channel's position-stage sum C y (A): its own PID
    # output plus the coupling from the other bearing (no scratch arrays: no allocation)
    for ch in range(4):
        duty_out[ch] = 0.0
    for ch in range(4):
        b = ch // 2
        o = ch * NS
        y = _notch(fregs, fstate, ch, (adc_in[ch] + fregs[_rm.R_TST_POS + ch]) * LSB_P)
        yp = fstate[o + _rm.S_Y_PREV]
        rb = _rm.R_POS + b * _rm.POS_STRIDE
        p = fregs[rb + _rm.PKP_M] * y
        lpd = _lp(fstate, o + _rm.S_PDLP, y, yp, fregs[rb + _rm.PAD_M])
        d = fregs[rb + _rm.PKDW_M] * (y - lpd)
        inc = fregs[rb + _rm.PKI_M] * (y + yp)
        flag = fstate[o + _rm.S_PFLAG]
        if not ((flag > 0 and inc < 0) or (flag < 0 and inc > 0)):
            lim = fregs[_rm.R_LIM + b * _rm.LIM_STRIDE + _rm.LIM_PINT]
            fstate[o + _rm.S_PINT] = _clamp(fstate[o + _rm.S_PINT] + inc, lim)[0]
        v = p + fstate[o + _rm.S_PINT] + d
        duty_out[ch] += _lp(fstate, o + _rm.S_PLP, v, fstate[o + _rm.S_PV_PREV], fregs[rb + _rm.PAL_M])
        fstate[o + _rm.S_PV_PREV] = v
        c = 1 - b
        rc = _rm.R_CPL + c * _rm.CPL_STRIDE
        lp = _lp(fstate, o + _rm.S_CLP, y, yp, fregs[rc + _rm.CA_M])
        duty_out[ch ^ 2] += fregs[rc + _rm.CKP_M] * lp + fregs[rc + _rm.CKDW_M] * (y - lp)
    for ch in range(4):
        fstate[ch * NS + _rm.S_Y_PREV] = ((adc_in[ch] + fregs[_rm.R_TST_POS + ch]) * LSB_P
                                          - fstate[_rm.S_COMP + ch * _rm.NSTATE_COMP_CH + _rm.SQ_YHAT])
    for ch in range(4):
        b = ch // 2
        o = ch * NS
        icmd, flag = _clamp(-duty_out[ch],
                            fregs[_rm.R_LIM + b * _rm.LIM_STRIDE + _rm.LIM_ICMD])
        fstate[o + _rm.S_PFLAG] = flag
        fstate[o + _rm.S_ICMD] = icmd
        rb = _rm.R_CUR + b * _rm.CUR_STRIDE
        e = icmd - (adc_in[4 + ch] + fregs[_rm.R_TST_CUR + ch]) * LSB_I
        p = fregs[rb + _rm.IKP_M] * e
        inc = fregs[rb + _rm.IKI_M] * (e + fstate[o + _rm.S_E_PREV])
        fstate[o + _rm.S_E_PREV] = e
        uf = fstate[o + _rm.S_UFLAG]
        if not ((uf > 0 and inc > 0) or (uf < 0 and inc < 0)):
            fstate[o + _rm.S_IINT] = _clamp(fstate[o + _rm.S_IINT] + inc, fregs[_rm.R_CINT])[0]
        v = p + fstate[o + _rm.S_IINT]
        if fregs[rb + _rm.ILP_EN] != 0.0:
            u = _lp(fstate, o + _rm.S_ILP, v, fstate[o + _rm.S_IV_PREV], fregs[rb + _rm.IA_M])
        else:
            u = v
            fstate[o + _rm.S_ILP] = v
        fstate[o + _rm.S_IV_PREV] = v
        u, uf = _clamp(u, fregs[_rm.R_UMAX])
        fstate[o + _rm.S_UFLAG] = uf
        fstate[o + _rm.S_U] = u
        duty_out[ch] = u / v_count
        fstate[o + _rm.S_DUTY] = duty_out[ch]


@njit(cache=True)
def float_run(fregs, fstate, adc_block, duty_block, trace):
    """Run the float reference over ``(N, 8)`` ADC codes.

    ``duty_block`` float64 ``(N, 4)``; ``trace`` float64 ``(N, NSTATE)`` or
    ``(0, NSTATE)`` to skip.
    """
    n = adc_block.shape[0]
    record = trace.shape[0] == n
    for k in range(n):
        float_step(fregs, fstate, adc_block[k], duty_block[k])
        if record:
            trace[k, :] = fstate

