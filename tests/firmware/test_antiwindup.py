"""Clamp and anti-windup behaviour on steps and ramps (fixed point and float alike)."""
from __future__ import annotations

import numpy as np

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.kernel import fw_run, make_counters, make_state
from firmware_model.params import build_registers, load_params
from firmware_model.reference_float import build_float_registers, float_run

from .conftest import PARAMS_DIR

HI = PARAMS_DIR / "pid_runup_high_speed.toml"


def _run(regs, adc):
    n = adc.shape[0]
    st, ct = make_state(), make_counters()
    d = np.zeros((n, 4), np.int64)
    tr = np.zeros((n, rm.NSTATE), np.int64)
    fw_run(regs, st, ct, adc, d, tr)
    return d, tr, ct


def test_position_step_clamps_command_and_integrator_recovers_fast():
    regs = build_registers(load_params(HI)).regs
    icmd_max = regs[rm.lim_reg(0, rm.LIM_ICMD)]
    n_hold, n_back = 10000, 400
    adc = np.zeros((n_hold + n_back, 8), np.int64)
    adc[:n_hold, 0] = 30000         # 458 um offset: Kp alone asks 7.8 A > I_B = 4.3 A
    d, tr, ct = _run(regs, adc)
    icmd = tr[:, rm.S_ICMD]
    assert icmd.min() == -icmd_max and icmd.max() <= icmd_max
    assert ct[rm.C_ICMD_CLAMP] > 0 and ct[rm.C_PAW_FREEZE] > 0
    # integrator (in I* units) never exceeds the command limit
    assert np.abs(tr[:, rm.S_PINT]).max() <= icmd_max << fm.GUARD_STATE
    # after the offset is removed the command leaves the clamp within a few ticks
    # (without anti-windup it would stay clamped while the integrator unwinds)
    after = icmd[n_hold:]
    assert np.argmax(after > -icmd_max) < 5
    assert abs(tr[n_hold - 1, rm.S_PINT]) < (icmd_max << fm.GUARD_STATE) // 10


def test_without_antiwindup_windup_would_be_large():
    # the same step on the float reference with the integrator limit removed and no freeze
    # (flag suppressed by a huge command limit) winds up far beyond the command limit
    ps = load_params(HI)
    fregs = build_float_registers(ps)
    fregs[rm.lim_reg(0, rm.LIM_ICMD)] = fregs[rm.lim_reg(0, rm.LIM_PINT)] = 1e9
    adc = np.zeros((10000, 8), np.int64)
    adc[:, 0] = 30000
    tr = np.zeros((10000, rm.NSTATE))
    float_run(fregs, np.zeros(rm.NSTATE), adc, np.zeros((10000, 4)), tr)
    assert abs(tr[-1, rm.S_PINT]) > 1.2 * ps.command_limit_a


def test_current_ramp_saturates_voltage_with_conditional_integration():
    regs = build_registers(load_params(HI)).regs
    n = 3000
    adc = np.zeros((n, 8), np.int64)
    # measured current ramps from 0 to -8 A while I* ~ 0: error ramps up, U saturates at +max
    adc[:, 4] = np.round(np.linspace(0, -8.0, n) / fm.CURRENT_LSB_A).astype(np.int64)
    adc[2000:, 4] = 0              # then the error vanishes
    d, tr, ct = _run(regs, adc)
    assert d[:, 0].max() == fm.DUTY_MAX and np.abs(d).max() <= fm.DUTY_MAX
    assert ct[rm.C_U_CLAMP] > 0 and ct[rm.C_IAW_FREEZE] > 0
    # integrator stays bounded near the clamp instead of integrating the whole ramp
    u_max = regs[rm.R_UMAX] << fm.GUARD_STATE
    assert np.abs(tr[:, rm.S_IINT]).max() <= u_max
    # once the error is gone the duty falls out of saturation quickly
    assert np.argmax(d[2000:, 0] < fm.DUTY_MAX) < 5


def test_duty_is_symmetric_and_limited_over_full_range():
    regs = build_registers(load_params(HI)).regs
    adc = np.zeros((200, 8), np.int64)
    adc[:100, 4:] = fm.ADC_MIN
    adc[100:, 4:] = fm.ADC_MAX
    d, _, _ = _run(regs, adc)
    assert (d[50:100] == fm.DUTY_MAX).all() and (d[150:] == -fm.DUTY_MAX).all()
