"""The numba kernel and the pure-Python-int oracle agree bit for bit."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings

from firmware_model import regmap as rm
from firmware_model.kernel import fw_run, fw_step, make_counters, make_state
from firmware_model.oracle import OracleController
from firmware_model.params import build_registers, registers_from_file
from firmware_model.stimulus import synthetic_adc
from firmware_model.verify import bit_exact

from .strategies import adc_blocks, parameter_sets, raw_register_sets


def _assert_same(regs, adc):
    r = bit_exact(regs, adc)
    assert (r["duty_mismatches"], r["state_mismatches"], r["counter_mismatches"]) == (0, 0, 0), r


@given(parameter_sets(), adc_blocks())
def test_bit_exact_valid_registers(ps, adc):
    _assert_same(build_registers(ps).regs, adc)


@settings(max_examples=60)
@given(raw_register_sets(), adc_blocks())
def test_bit_exact_raw_registers_full_range(regs, adc):
    # arbitrary contents, incl. unstable filters that saturate every site
    _assert_same(regs, adc)


def test_bit_exact_synthetic_vectors(params_path):
    regs = registers_from_file(params_path)
    _assert_same(regs, synthetic_adc(4000, seed=3))
    _assert_same(regs, synthetic_adc(1500, seed=4, full_range=True))


def test_split_run_equals_single_run(params_path):
    regs = registers_from_file(params_path)
    adc = synthetic_adc(3000, seed=5)
    s1, c1, d1 = make_state(), make_counters(), np.zeros((3000, 4), np.int64)
    fw_run(regs, s1, c1, adc, d1, np.zeros((0, rm.NSTATE), np.int64))
    s2, c2, d2 = make_state(), make_counters(), np.zeros((3000, 4), np.int64)
    empty = np.zeros((0, rm.NSTATE), np.int64)
    fw_run(regs, s2, c2, adc[:1234], d2[:1234], empty)
    fw_run(regs, s2, c2, adc[1234:], d2[1234:], empty)
    assert np.array_equal(d1, d2) and np.array_equal(s1, s2) and np.array_equal(c1, c2)
    # a repeated step from the same state gives the same result
    sa, sb = s1.copy(), s1.copy()
    da, db = np.zeros(4, np.int64), np.zeros(4, np.int64)
    fw_step(regs, sa, make_counters(), adc[7], da)
    fw_step(regs, sb, make_counters(), adc[7], db)
    assert np.array_equal(da, db) and np.array_equal(sa, sb)


def test_register_switch_mid_run_bit_exact():
    # the gain/bias schedule: swap the register array between ticks
    from .conftest import PARAMS_DIR
    lo = registers_from_file(PARAMS_DIR / "pid_runup_low_speed.toml")
    hi = registers_from_file(PARAMS_DIR / "pid_runup_high_speed.toml")
    adc = synthetic_adc(2000, seed=6)
    st_, ct = make_state(), make_counters()
    d = np.zeros((2000, 4), np.int64)
    e = np.zeros((0, rm.NSTATE), np.int64)
    fw_run(lo, st_, ct, adc[:1000], d[:1000], e)
    fw_run(hi, st_, ct, adc[1000:], d[1000:], e)
    oc = OracleController(lo)
    od = [oc.step(r) for r in adc[:1000]]
    oc.regs = [int(x) for x in hi]
    od += [oc.step(r) for r in adc[1000:]]
    assert np.array_equal(np.array(od), d)


def test_oracle_detects_a_difference():
    # the comparison can fail: a one-LSB register change is visible
    from .conftest import PARAMS_DIR
    regs = registers_from_file(PARAMS_DIR / "pid_runup_high_speed.toml")
    adc = synthetic_adc(500, seed=7) // 64  # small enough that the duty does not sit at its clamp
    other = regs.copy()
    other[rm.pos_reg(0, rm.PKP_M)] += 1
    n = adc.shape[0]
    d = np.zeros((n, 4), np.int64)
    tr = np.zeros((n, rm.NSTATE), np.int64)
    fw_run(other, make_state(), make_counters(), adc, d, tr)
    od, os_ = OracleController(regs).run(adc, trace=True)
    assert (np.array(od) != d).any() or (np.array(os_) != tr).any()


def test_callable_from_njit():
    from numba import njit

    @njit
    def sim_kernel(regs, state, counters, adc, duty, n):
        acc = 0
        for _ in range(n):
            fw_step(regs, state, counters, adc, duty)
            acc += duty[0]
        return acc

    from .conftest import PARAMS_DIR
    regs = registers_from_file(PARAMS_DIR / "pid_runup_high_speed.toml")
    adc = np.array([100, -50, 20, 0, 0, 0, 0, 0], np.int64)
    s = make_state()
    acc = sim_kernel(regs, s, make_counters(), adc, np.zeros(4, np.int64), 10)
    oc = OracleController(regs)
    assert acc == sum(oc.step(adc)[0] for _ in range(10))
