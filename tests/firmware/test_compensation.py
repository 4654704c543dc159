"""Synchronous compensation (datapath version 3, DATAPATH.md step 0b).

* switched off it is datapath version 2 bit for bit: digests taken with the version-2 model
  (every shipped parameter set, excited, also over the full ADC range) and the golden pair;
* kernel = oracle (plain ints) = an independent fixed-point library (apytypes) with it on;
* fixed point against the float reference, and both against the closed form of the notch:
  with ``xi = 0`` in mode 0 a pure 1x input decays as ``exp(-k t / 2)`` at the controller input.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.kernel import fw_run_excited, make_counters, make_state
from firmware_model.params import COMP_GAIN_SCALE, build_registers, load_params, phase_word, quantise
from firmware_model.reference_float import build_float_registers, float_run
from firmware_model.sincos import SIN_TABLE
from firmware_model.stimulus import synthetic_adc
from firmware_model.verify import bit_exact
from twin.errors import InputError

from .conftest import DATA_DIR, PARAMS_DIR
from .strategies import adc_blocks, raw_register_sets

ROOT = Path(__file__).resolve().parents[2]
DIGESTS = json.loads((DATA_DIR / "v2_digests.json").read_text())
HI = PARAMS_DIR / "pid_runup_high_speed.toml"


def _v2_digest(path: Path) -> str:
    # the procedure that wrote data/v2_digests.json with the version-2 model (compensation absent)
    regs = build_registers(load_params(path)).regs
    n = 4000
    adc = synthetic_adc(n, seed=7)
    adc[n // 2:] = synthetic_adc(n - n // 2, seed=8, full_range=True)
    rng = np.random.default_rng(5)
    test = np.zeros((n, 8), np.int64)
    test[:, :4] = np.round(rng.normal(0, 60, (n, 4)))
    test[:, 4:] = np.round(200 * np.sin(2 * np.pi * 300 * 25e-6 * np.arange(n)))[:, None]
    st_, ct = make_state(), make_counters()
    duty = np.zeros((n, 4), np.int64)
    tr = np.zeros((n, rm.NSTATE), np.int64)
    fw_run_excited(regs, st_, ct, adc, test, duty, tr)
    assert not tr[:, rm.NSTATE_V2:].any() and not ct[rm.NCOUNTER_V2:].any()
    h = hashlib.sha256()
    for a in (duty, tr[:, :rm.NSTATE_V2], ct[:rm.NCOUNTER_V2]):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_every_shipped_set_is_v2_bit_for_bit_with_compensation_off():
    # the sets shipped with datapath version 2 (data/v2_digests.json); sets added later carry their own
    # [compensation] table
    files = [ROOT / name for name in sorted(DIGESTS) if (ROOT / name).exists()]
    assert len(files) >= 15
    for f in files:
        assert load_params(f).compensation.enabled is False
        assert _v2_digest(f) == DIGESTS[str(f.relative_to(ROOT))]["sha256"], f


def _angles(n, rpm, phase0=0.0, bits=32):
    turns = phase0 + rpm / 60 * fm.DT_S * np.arange(n)
    words = np.floor((turns % 1.0) * 2 ** bits).astype(np.int64) << (32 - bits)
    return words


def _comp_regs(mode, gain_per_s=200.0, phase_deg=(0.0, 0.0), enable=1, base=HI):
    regs = build_registers(load_params(base)).regs.copy()
    regs[rm.R_COMP_EN] = enable
    regs[rm.R_COMP_MODE] = mode
    for b in range(2):
        m, f = quantise(gain_per_s * fm.DT_S * COMP_GAIN_SCALE, key="gain", source="test")
        regs[rm.comp_reg(b, rm.QG_M)], regs[rm.comp_reg(b, rm.QG_F)] = m, f
        regs[rm.comp_reg(b, rm.QPH)] = phase_word(phase_deg[b])
    rm.check_registers(regs, "test")
    return regs


@pytest.mark.parametrize("mode", [0, 1])
def test_kernel_equals_oracle_with_compensation_on(mode):
    n = 2500
    adc = synthetic_adc(n, seed=3 + mode)
    adc[:, :4] = np.clip(adc[:, :4] + np.round(900 * np.cos(2 * np.pi * 366.7 * fm.DT_S * np.arange(n)))[:, None],
                         fm.ADC_MIN, fm.ADC_MAX)
    host = np.zeros((n, 9), np.int64)
    host[:, 8] = _angles(n, 22000.0, 0.3, bits=16)
    r = bit_exact(_comp_regs(mode, 3000.0, (25.0, -140.0)), adc, test=host)
    assert (r["duty_mismatches"], r["state_mismatches"], r["counter_mismatches"]) == (0, 0, 0), r


@settings(max_examples=40)
@given(raw_register_sets(), adc_blocks(max_ticks=30), st.data())
def test_kernel_equals_oracle_random_registers_and_angles(regs, adc, data):
    # every register over its whole allowed range (gains up to 2^17 at shift 0: the clamps act)
    regs = regs.copy()
    regs[rm.R_COMP_EN] = data.draw(st.sampled_from([0, 1, 1]))
    host = np.zeros((adc.shape[0], 9), np.int64)
    host[:, 8] = data.draw(st.lists(st.integers(0, 2 ** 32 - 1), min_size=adc.shape[0], max_size=adc.shape[0]))
    r = bit_exact(regs, adc, test=host)
    assert (r["duty_mismatches"], r["state_mismatches"], r["counter_mismatches"]) == (0, 0, 0), r


def test_sine_table_against_numpy():
    k = np.arange(1024)
    ref = np.round(65536 * np.sin(2 * np.pi * k / 1024))
    assert np.array_equal(SIN_TABLE, ref.astype(np.int64))  # no ties: numpy's half-even = half away here
    assert SIN_TABLE.max() == 65536 and SIN_TABLE.min() == -65536
    # the RTL's ROM is the same table (generated into amb_ctrl.v by sincos.verilog_rom)
    from firmware_model.sincos import verilog_rom
    v = (ROOT / "firmware_model" / "rtl" / "amb_ctrl.v").read_text()
    body = v[v.index("// BEGIN SINCOS ROM\n") + len("// BEGIN SINCOS ROM\n"):v.index("    // END SINCOS ROM")]
    assert [ln.strip() for ln in body.splitlines() if ln.strip()] == \
        [ln.strip() for ln in verilog_rom().splitlines() if ln.strip()]


# --- an independent fixed-point library: apytypes ------------------------------------------------

def _apy_step(y, a, b, angle, phase, gm, gf, mode):
    """One channel's step 0b in apytypes (formats and quantisation modes written out)."""
    from apytypes import APyFixed, OverflowMode, QuantizationMode
    RND = QuantizationMode.RND          # round half towards +inf (DATAPATH shr_round)
    SAT = OverflowMode.SAT

    def fx(v, bits, frac):
        return APyFixed(int(v) % (1 << bits), bits=bits, frac_bits=frac)

    def raw(x, frac):
        # the two's-complement integer of x at ``frac`` fraction bits (exact: x has no more)
        assert x.frac_bits <= frac
        u = int(x.to_bits())
        if u >= 1 << (x.bits - 1):
            u -= 1 << x.bits
        return u << (frac - x.frac_bits)

    turn16 = angle >> 16
    kd, kr = turn16 >> 6, ((turn16 + phase) & 0xFFFF) >> 6
    tab = lambda k: fx(SIN_TABLE[k % 1024], 18, 16)  # noqa: E731
    sd, cd, sr, cr = tab(kd), tab(kd + 256), tab(kr), tab(kr + 256)
    A, B = fx(a, 42, 24), fx(b, 42, 24)
    A9 = A.cast(int_bits=18, frac_bits=9, quantization=RND)
    B9 = B.cast(int_bits=18, frac_bits=9, quantization=RND)
    est = A9 * cr + B9 * sr
    yhat = est.cast(int_bits=18, frac_bits=0, quantization=RND)
    Y = fx(y, 16, 0)
    yc = (Y - yhat).cast(int_bits=16, frac_bits=0, overflow=SAT)
    E = Y if mode else yc
    G = APyFixed(int(gm) % (1 << 18), bits=18, frac_bits=int(gf) + 14)  # mu = gain 2^-14 (DATAPATH.md)
    out = []
    for S, T in ((A, cd), (B, sd)):
        dem = (E * T).cast(int_bits=26 - 10 + 1, frac_bits=10, quantization=RND)
        inc = (dem * G).cast(int_bits=30, frac_bits=24, quantization=RND)
        v = raw(S + inc, 24)
        lim = (1 << 40) - 1
        out.append(min(max(v, -lim), lim))
    return raw(yc, 0), out[0], out[1], raw(yhat, 0)


@settings(max_examples=150)
@given(st.integers(fm.ADC_MIN, fm.ADC_MAX), st.integers(-(1 << 40) + 1, (1 << 40) - 1),
       st.integers(-(1 << 40) + 1, (1 << 40) - 1), st.integers(0, 2 ** 32 - 1), st.integers(0, 65535),
       st.integers(-(1 << 17), (1 << 17) - 1), st.integers(0, 40), st.integers(0, 1))
def test_kernel_compensation_equals_apytypes(y, a, b, angle, phase, gm, gf, mode):
    regs = np.zeros(rm.NREG, np.int64)
    regs[rm.R_VERSION] = rm.DATAPATH_VERSION
    regs[rm.R_COMP_EN], regs[rm.R_COMP_MODE], regs[rm.R_ANGLE] = 1, mode, angle
    regs[rm.comp_reg(0, rm.QG_M)], regs[rm.comp_reg(0, rm.QG_F)], regs[rm.comp_reg(0, rm.QPH)] = gm, gf, phase
    state = make_state()
    state[rm.comp_state(0, rm.SQ_A)], state[rm.comp_state(0, rm.SQ_B)] = a, b
    adc = np.zeros((1, 8), np.int64)
    adc[0, 0] = y
    tr = np.zeros((1, rm.NSTATE), np.int64)
    fw_run_excited(regs, state, make_counters(), adc, np.array([[0] * 8 + [angle]], np.int64),
                   np.zeros((1, 4), np.int64), tr)
    yc, a1, b1, yhat = _apy_step(y, a, b, angle, phase, gm, gf, mode)
    assert tr[0, rm.S_Y_PREV] == yc
    assert (tr[0, rm.comp_state(0, rm.SQ_A)], tr[0, rm.comp_state(0, rm.SQ_B)]) == (a1, b1)
    assert tr[0, rm.comp_state(0, rm.SQ_YHAT)] == yhat


# --- against the closed form and the float reference ----------------------------------------------

def _run_both(ps_regs, fregs, adc, host):
    n = adc.shape[0]
    tr = np.zeros((n, rm.NSTATE), np.int64)
    fw_run_excited(ps_regs, make_state(), make_counters(), adc, host, np.zeros((n, 4), np.int64), tr)
    ftr = np.zeros((n, rm.NSTATE))
    fst = np.zeros(rm.NSTATE)
    fr = fregs.copy()
    duty = np.zeros((1, 4))
    for k in range(n):  # the float reference reads the angle word from its registers
        fr[rm.R_ANGLE] = host[k, 8]
        float_run(fr, fst, adc[k:k + 1], duty, ftr[k:k + 1])
    return tr, ftr


def test_notch_converges_as_the_closed_form_fixed_and_float(tmp_path):
    # open loop (ADC codes given): y = A cos(theta + phi); mode 0, xi = 0: the 1x at the controller
    # input y_c decays as exp(-k t / 2) (DATAPATH.md: rate (k/2)|G|, here G = 1)
    k_gain = 400.0
    text = HI.read_text() + ("\n[compensation]\nenabled = true\nmode = \"force_free\"\n"
                             f"[compensation.upper]\ngain_per_s = {k_gain}\nphase_deg = 0.0\n"
                             f"[compensation.lower]\ngain_per_s = {k_gain}\nphase_deg = 0.0\n")
    p = tmp_path / "comp.toml"
    p.write_text(text)
    ps = load_params(p)
    regs = build_registers(ps).regs
    n, rpm = 4000, 22000.0
    theta = 2 * np.pi * (rpm / 60 * fm.DT_S * np.arange(n))
    adc = np.zeros((n, 8), np.int64)
    for ch in range(4):
        adc[:, ch] = np.round(2000 * np.cos(theta + 0.7 * ch))
    host = np.zeros((n, 9), np.int64)
    host[:, 8] = _angles(n, rpm, bits=32)
    tr, ftr = _run_both(regs, build_float_registers(ps), adc, host)
    t = np.arange(n) * fm.DT_S
    w, sig_ = 2 * np.pi * rpm / 60, k_gain / 2
    wd = math.sqrt(w * w - sig_ * sig_)
    for ch in range(4):
        # the notch is LTI, N(s) = k s / (s^2 + Omega^2): y_c(s) = y(s) / (1 + N) = A (s cos phi - Omega sin phi)
        # / (s^2 + k s + Omega^2), i.e. A e^{-kt/2} [cos phi cos wd t - (k/2 cos phi + Omega sin phi)/wd sin wd t]
        phi = 0.7 * ch
        closed = 2000 * np.exp(-sig_ * t) * (math.cos(phi) * np.cos(wd * t)
                                             - (sig_ * math.cos(phi) + w * math.sin(phi)) / wd * np.sin(wd * t))
        yc_fix = tr[:, ch * rm.NSTATE_CH + rm.S_Y_PREV].astype(float)
        yc_flt = ftr[:, ch * rm.NSTATE_CH + rm.S_Y_PREV] / fm.POSITION_LSB_M
        assert np.max(np.abs(yc_flt - closed)) < 0.006 * 2000, ch   # the one-tick LMS delay
        assert np.max(np.abs(yc_fix - closed)) < 0.008 * 2000, ch   # + table and rounding
        # converged: what is left is the table's angle step (2 pi / 1024 of the amplitude, peak)
        assert np.max(np.abs(yc_fix[-400:])) < 2000 * math.pi / 1024 + 1
        # fixed against float: the estimate agrees to a few codes throughout
        yh_fix = tr[:, rm.comp_state(ch, rm.SQ_YHAT)]
        yh_flt = ftr[:, rm.comp_state(ch, rm.SQ_YHAT)] / fm.POSITION_LSB_M
        assert np.max(np.abs(yh_fix - yh_flt)) < 0.01 * 2000 + 2


def test_compensation_table_loads_and_is_checked(tmp_path):
    base = HI.read_text()
    good = base + ("\n[compensation]\nenabled = true\nmode = \"runout\"\n"
                   "[compensation.upper]\ngain_per_s = 1500.0\nphase_deg = -90.0\n"
                   "[compensation.lower]\ngain_per_s = 10.0\nphase_deg = 45.0\n")
    p = tmp_path / "c.toml"
    p.write_text(good)
    rs = build_registers(load_params(p))
    assert rs.regs[rm.R_VERSION] == 3 and rs.regs[rm.R_COMP_EN] == 1 and rs.regs[rm.R_COMP_MODE] == 1
    assert rs.regs[rm.comp_reg(0, rm.QPH)] == 49152 and rs.regs[rm.comp_reg(1, rm.QPH)] == 8192
    c = rs.coefficients[rm.comp_reg(0, rm.QG_M)]
    assert abs(c.quantised / c.real - 1) < 2 ** -16 and abs(c.physical - 1500.0 * fm.DT_S) < 1e-15
    for old, new, key in (('mode = "runout"', 'mode = "both"', "compensation.mode"),
                          ("gain_per_s = 1500.0", "gain_per_s = 5000.0", "compensation.upper.gain_per_s"),
                          ("phase_deg = 45.0", "phase_deg = 200.0", "compensation.lower.phase_deg"),
                          ("phase_deg = 45.0", "phase_deg = 45.0\nphase = 1", "compensation.lower.phase")):
        p.write_text(good.replace(old, new))
        with pytest.raises(InputError) as e:
            load_params(p)
        assert key in str(e.value) and str(p) in str(e.value), str(e.value)


def test_v2_vector_headers_are_read_as_compensation_off():
    from firmware_model.vectors import load_checked
    header, table, regs, state, adc = load_checked(DATA_DIR / "golden_high_speed")
    assert regs.shape == (rm.NREG,) and regs[rm.R_VERSION] == 3 and not regs[rm.NREG_V2:].any()
    assert state.shape == (rm.NSTATE,) and table.shape[1] == 1 + 8 + 4 + rm.NSTATE_V2
