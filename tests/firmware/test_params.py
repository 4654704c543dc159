"""Parameter validation: errors name the file and the parameter."""
from __future__ import annotations

import re

import pytest

from firmware_model.params import build_registers, load_params, quantise
from twin.errors import InputError

from .conftest import PARAMS_DIR

BASE = (PARAMS_DIR / "pid_runup_high_speed.toml").read_text()


def _write(tmp_path, text):
    p = tmp_path / "set.toml"
    p.write_text(text)
    return p


def _sub(pattern, repl, count=1):
    out, n = re.subn(pattern, repl, BASE, count=count)
    assert n == count
    return out


# the gain patterns match any value: the run-up gains are calibrated (twin calibrate) and change
@pytest.mark.parametrize("pattern,repl,key,words", [
    (r"d_lowpass_hz = 2000.0", "d_lowpass_hz = 5.0", "position.upper.d_lowpass_hz", "out of range"),
    (r"lowpass_hz = 15000.0", "lowpass_hz = 19000.0", "position.upper.lowpass_hz", "out of range"),
    (r"kd_a_s_per_m = [^#\n]*", "kd_a_s_per_m = -24.0 ", "position.upper.kd_a_s_per_m", "out of range"),
    (r"kp_a_per_m = [^#\n]*", "kp_a_per_m = 0.0 ", "position.upper.kp_a_per_m", "out of range"),
    (r"ki_a_per_m_s = 5.0e4", "ki_a_per_m_s = 10.0", "position.upper.ki_a_per_m_s", "out of range"),
    (r"kp_v_per_a = 95.0", "kp_v_per_a = -95.0", "current.upper.kp_v_per_a", "out of range"),
    (r"bias_current_a = 4.3", "bias_current_a = 12.0", "bias_current_a", "out of range"),
    (r"bias_current_a = 4.3", "bias_current_a = 4.3\nlower_bias_current_a = 10.0", "lower_bias_current_a",
     "out of range"),
    (r"bias_current_a = 4.3", "bias_current_a = 4.3\nlower_bias_current_a = 0.0", "lower_bias_current_a",
     "out of range"),
    (r"kp_a_per_m = [^#\n]*", "kp_a_per_m = 1.0e8 ", "position.upper.kp_a_per_m", "does not fit"),
    (r"kp_v_per_a = 95.0", "kp_v_per_a = 1.0e-9", "current.upper.kp_v_per_a", "too small"),
    (r"lowpass_enabled = false", "lowpass_enabled = true", "current.upper.lowpass_hz", "missing"),
    (r"kp_a_per_m = [^#\n]*", "kp_a_per_m = 1.7e4\nkp_a_per_mm = 3 ", "position.upper.kp_a_per_mm",
     "unknown key"),
])
def test_invalid_parameter_is_named(tmp_path, pattern, repl, key, words):
    p = _write(tmp_path, _sub(pattern, repl))
    with pytest.raises(InputError) as exc:
        load_params(p)
    assert exc.value.key == key and words in exc.value.problem
    assert str(p) in str(exc.value)


def test_coupling_accepts_negative_gains(tmp_path):
    text = BASE.replace("[coupling.upper_from_lower]    # C_q,ul: off in the decentral PID\n"
                        "kp_a_per_m = 0.0\nkd_a_s_per_m = 0.0",
                        "[coupling.upper_from_lower]\nkp_a_per_m = -5.0e3\nkd_a_s_per_m = -3.0")
    assert text != BASE
    ps = load_params(_write(tmp_path, text))
    assert ps.cpl_upper_from_lower.kd_a_s_per_m == -3.0
    rs = build_registers(ps)
    assert any(c.mantissa < 0 for c in rs.coefficients.values())


def test_shipped_sets_load_and_report_small_quantisation_error(params_path):
    rs = build_registers(load_params(params_path))
    assert len(rs.coefficients) == 22
    errs = [abs(c.rel_error) for c in rs.coefficients.values()]
    assert max(errs) < 2.0 ** -16
    for c in rs.coefficients.values():
        assert -(1 << 17) <= c.mantissa < (1 << 17) and 0 <= c.shift <= 40


def test_high_speed_is_low_speed_with_kd_minus_36_percent():
    lo = load_params(PARAMS_DIR / "pid_runup_low_speed.toml")
    hi = load_params(PARAMS_DIR / "pid_runup_high_speed.toml")
    assert (lo.bias_current_a, hi.bias_current_a) == (7.6, 4.3)
    for a, b in ((lo.pos_upper, hi.pos_upper), (lo.pos_lower, hi.pos_lower)):
        assert b.kd_a_s_per_m == pytest.approx(0.64 * a.kd_a_s_per_m)
    assert lo.cpl_upper_from_lower.kp_a_per_m == lo.cpl_upper_from_lower.kd_a_s_per_m == 0.0


@pytest.mark.parametrize("value", [1.0, -1.0, 3.3e-3, 1234.5678, 131071.0, -0.7071])
def test_quantise_uses_full_mantissa(value):
    m, f = quantise(value, key="k", source="s")
    assert abs(m) <= (1 << 17) - 1
    assert abs(m) >= (1 << 16) or f == 0
    assert abs(m / 2 ** f - value) <= 2.0 ** -(f + 1) + 1e-18


def test_quantise_rejects_too_large():
    with pytest.raises(InputError, match="does not fit"):
        quantise(131072.0, key="x.y", source="s")


def test_lower_bias_sets_the_lower_bearings_command_limit_and_its_absence_changes_nothing(tmp_path):
    """``lower_bias_current_a``: the lower bearing's I_c,max registers follow it, the upper ones and every
    other register stay; without the key (every version-2 set) the registers are those of one bias."""
    import numpy as np

    from firmware_model import formats as fm
    from firmware_model import regmap as rm
    from firmware_model.kernel import fw_run, make_counters, make_state
    one = build_registers(load_params(PARAMS_DIR / "pid_runup_high_speed.toml")).regs
    same = load_params(_write(tmp_path, _sub(r"bias_current_a = 4.3", "bias_current_a = 4.3\nlower_bias_current_a = 4.3")))
    assert not same.dissimilar and np.array_equal(build_registers(same).regs, one)
    ps = load_params(_write(tmp_path, _sub(r"bias_current_a = 4.3", "bias_current_a = 1.8\nlower_bias_current_a = 2.8")))
    assert ps.dissimilar and ps.bias_pair == (1.8, 2.8) and ps.command_limits == (1.8, 2.8)
    regs = build_registers(ps).regs
    lims = {rm.lim_reg(b, k) for b in range(2) for k in (rm.LIM_ICMD, rm.LIM_PINT)}
    for r in set(range(rm.NREG)) - lims:
        assert regs[r] == one[r], rm.register_names()[r]
    # the firmware's current command saturates at each bearing's own bias (+-1 LSB of the I-format)
    n = 200
    adc = np.zeros((n, 8), np.int64)
    adc[:, :4] = 20_000                     # far off centre on every axis: the command runs into its limit
    st, ct = make_state(), make_counters()
    fw_run(regs, st, ct, adc, np.zeros((n, 4), np.int64), np.zeros((0, rm.NSTATE), np.int64))
    icmd_a = np.array([st[ch * rm.NSTATE_CH + rm.S_ICMD] for ch in range(4)]) * fm.CURRENT_LSB_A / 2 ** fm.FRAC_I
    lsb = fm.CURRENT_LSB_A / 2 ** fm.FRAC_I
    np.testing.assert_allclose(np.abs(icmd_a), [1.8, 1.8, 2.8, 2.8], atol=lsb)
