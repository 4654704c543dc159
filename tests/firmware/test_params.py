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
