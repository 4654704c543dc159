"""Float reference: against the continuous transfer functions, and fixed point against it."""
from __future__ import annotations

import control
import numpy as np
import pytest

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.params import CouplingPd, load_params
from firmware_model.reference_float import build_float_registers, float_run
from firmware_model.stimulus import synthetic_adc
from firmware_model.verify import compare_fixed_float

from .conftest import PARAMS_DIR

DT = fm.DT_S


def _impulse_icmd(ps, ch_in: int, ch_out: int, n: int = 1 << 15, amp: int = 64):
    """Float-reference impulse response from position code ch_in to I*(ch_out), in A/m."""
    fregs = build_float_registers(ps)
    fregs[rm.lim_reg(0, rm.LIM_ICMD)] = fregs[rm.lim_reg(1, rm.LIM_ICMD)] = 1e9
    fregs[rm.lim_reg(0, rm.LIM_PINT)] = fregs[rm.lim_reg(1, rm.LIM_PINT)] = 1e9
    adc = np.zeros((n, 8), np.int64)
    adc[0, ch_in] = amp
    tr = np.zeros((n, rm.NSTATE))
    float_run(fregs, np.zeros(rm.NSTATE), adc, np.zeros((n, 4)), tr)
    return -tr[:, ch_out * rm.NSTATE_CH + rm.S_ICMD] / (amp * fm.POSITION_LSB_M)


def _dtft(h, f_hz):
    k = np.arange(h.size)
    return np.array([np.sum(h * np.exp(-2j * np.pi * f * DT * k)) for f in f_hz])


def _ztransform(h, f_hz):
    """z-transform on the unit circle of a response that settles to a constant.

    The settled tail c contributes c / (1 - z^-1) (the integrator's step);
    the decaying rest is summed directly.
    """
    tail = h[-1]
    zinv = np.exp(-2j * np.pi * f_hz * DT)
    return _dtft(h - tail, f_hz) + tail / (1 - zinv)


def _c2d_section(num, den, f_warp_hz):
    sys = control.tf(num, den)
    if f_warp_hz is None:
        return control.sample_system(sys, DT, method="tustin")
    return control.sample_system(sys, DT, method="tustin", prewarp_frequency=2 * np.pi * f_warp_hz)


def _freq(sysd, f_hz):
    return np.array([complex(sysd(np.exp(2j * np.pi * f * DT))) for f in f_hz])


FREQS = np.array([30.0, 200.0, 1000.0, 2000.0, 5000.0])


def test_pid_matches_per_section_tustin_and_continuous():
    ps = load_params(PARAMS_DIR / "pid_runup_high_speed.toml")
    p = ps.pos_upper
    h = _impulse_icmd(ps, 0, 0)
    wd, wl = 2 * np.pi * p.d_lowpass_hz, 2 * np.pi * p.lowpass_hz
    dsec = _c2d_section([p.kd_a_s_per_m, 0.0], [1 / wd, 1], p.d_lowpass_hz)
    integ = _c2d_section([p.ki_a_per_m_s], [1, 0], None)
    lp = _c2d_section([1], [1 / wl, 1], p.lowpass_hz)
    got = _ztransform(h, FREQS)
    want = (_freq(lp, FREQS) * (p.kp_a_per_m + _freq(dsec, FREQS) + _freq(integ, FREQS)))
    assert np.allclose(got, want, rtol=1e-6), (got, want)
    # continuous C(jw): close at low frequency, and exact at the pre-warped D corner
    s = 2j * np.pi * FREQS
    cont = (p.kp_a_per_m + p.ki_a_per_m_s / s + p.kd_a_s_per_m * s / (1 + s / wd)) / (1 + s / wl)
    # Tustin's frequency warping and the sections' different pre-warp points: the figures
    # DATAPATH.md quotes (magnitude -0.16 % / -0.25 %, complex 0.46 % / 3.44 % at 200 Hz / 1 kHz,
    # the calibrated high-speed set; re-quote them there when the shipped set is re-tuned)
    assert np.allclose(got[:2], cont[:2], rtol=0.02)
    mag = np.abs(got[1:3]) / np.abs(cont[1:3]) - 1
    cplx = np.abs(got[1:3] / cont[1:3] - 1)
    assert np.allclose(100 * mag, [-0.16, -0.25], atol=0.01), mag
    assert np.allclose(100 * cplx, [0.46, 3.44], atol=0.01), cplx
    dcorner = _freq(dsec, [p.d_lowpass_hz])[0]
    sc = 2j * np.pi * p.d_lowpass_hz
    assert abs(dcorner - p.kd_a_s_per_m * sc / (1 + sc / wd)) < 1e-9 * abs(dcorner)


@pytest.mark.parametrize("kp,kd,f_lp", [(5e3, -3.0, 10.0), (-2e3, 1.5, 800.0)])
def test_coupling_matches_tustin_prewarped(kp, kd, f_lp):
    import dataclasses
    base = load_params(PARAMS_DIR / "pid_runup_high_speed.toml")
    ps = dataclasses.replace(base, cpl_upper_from_lower=CouplingPd(kp, kd, f_lp))
    h = _impulse_icmd(ps, 2, 0)           # lower_x position -> upper_x current
    h_dec = _impulse_icmd(base, 2, 0)     # decentral part only (zero: channels are separate)
    assert np.all(h_dec == 0)
    w = 2 * np.pi * f_lp
    sysd = _c2d_section([kd, kp], [1 / w, 1], f_lp)
    got = _ztransform(h, FREQS)
    assert np.allclose(got, _freq(sysd, FREQS), rtol=1e-5, atol=1e-6 * abs(kp))


def test_current_pi_matches_tustin_with_and_without_lowpass():
    import dataclasses
    from firmware_model.params import CurrentPi
    base = load_params(PARAMS_DIR / "pid_runup_high_speed.toml")
    for enabled, f_lp in ((False, 15000.0), (True, 700.0)):
        ps = dataclasses.replace(base, cur_upper=CurrentPi(95.0, 5e3, enabled, f_lp))
        fregs = build_float_registers(ps)
        fregs[rm.R_UMAX] = fregs[rm.R_CINT] = 1e12
        n, amp = 1 << 14, 1000
        adc = np.zeros((n, 8), np.int64)
        adc[0, 4] = -amp               # I_meas impulse: e = -I_meas
        tr = np.zeros((n, rm.NSTATE))
        float_run(fregs, np.zeros(rm.NSTATE), adc, np.zeros((n, 4)), tr)
        h = tr[:, rm.S_U] / (amp * fm.CURRENT_LSB_A)    # V/A
        pi = _c2d_section([95.0, 5e3], [1, 0], None)
        want = _freq(pi, FREQS)
        if enabled:
            want = want * _freq(_c2d_section([1], [1 / (2 * np.pi * f_lp), 1], f_lp), FREQS)
        assert np.allclose(_ztransform(h, FREQS), want, rtol=1e-6)


FIXED_FLOAT_DUTY_BOUND_LSB = 1.0     # 0.5 output rounding + internal quantisation
FIXED_FLOAT_ICMD_BOUND_LSB = 0.5     # in current-ADC LSB, before any clamp/saturation


def test_fixed_matches_float_within_bound_on_unsaturated_stimulus(params_path):
    ps = load_params(params_path)
    rng = np.random.default_rng(11)
    n = 8000
    t = np.arange(n) * DT
    adc = np.zeros((n, 8), np.int64)
    for j in range(4):   # sinusoids + noise, small enough to stay out of every clamp
        adc[:, j] = np.round(40 * np.sin(2 * np.pi * (40 + 90 * j) * t) + rng.normal(0, 6, n))
        adc[:, 4 + j] = np.round(30 * np.sin(2 * np.pi * 1100 * t + j) + rng.normal(0, 2, n))
    rep = compare_fixed_float(ps, adc)
    assert sum(rep["counters"].values()) == 0, rep["counters"]
    for ch in fm.CHANNEL_NAMES:
        assert rep["duty_lsb"][ch]["max"] <= FIXED_FLOAT_DUTY_BOUND_LSB, rep
        assert rep["icmd_lsb"][ch]["max"] <= FIXED_FLOAT_ICMD_BOUND_LSB, rep
        assert rep["duty_lsb"][ch]["rms"] > 0.05   # the comparison is live (rounding is visible)


def test_fixed_float_error_on_synthetic_stimulus_is_small_in_rms(params_path):
    rep = compare_fixed_float(load_params(params_path), synthetic_adc(8000, seed=2))
    for ch in fm.CHANNEL_NAMES:
        assert rep["duty_lsb"][ch]["rms"] < 0.5


def test_float_reference_adds_the_test_signals_to_the_codes(params_path):
    # DATAPATH.md step 0 in the float reference: a test signal is the same as that offset on the ADC codes
    ps = load_params(params_path)
    adc = synthetic_adc(600, seed=21) // 8
    off = np.array([25, -7, 3, 90, -11, 0, 4, 30], np.int64)
    runs = []
    for codes, test in ((adc + off, np.zeros(8)), (adc, off.astype(float))):
        fregs = build_float_registers(ps)
        fregs[rm.R_TST_POS:rm.R_TST_POS + 4] = test[:4]
        fregs[rm.R_TST_CUR:rm.R_TST_CUR + 4] = test[4:]
        duty, tr = np.zeros((600, 4)), np.zeros((600, rm.NSTATE))
        float_run(fregs, np.zeros(rm.NSTATE), codes, duty, tr)
        runs.append((duty, tr))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert np.abs(runs[0][0]).max() > 0
