"""The numba kernel and the pure-Python-int oracle agree bit for bit."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model import regmap as rm
from firmware_model.kernel import fw_run, fw_run_excited, fw_step, make_counters, make_state
from firmware_model.oracle import OracleController
from firmware_model.params import build_registers, registers_from_file
from firmware_model.stimulus import synthetic_adc
from firmware_model.verify import bit_exact

from twin.errors import InputError

from .strategies import adc_blocks, excitation_blocks, parameter_sets, raw_register_sets, states


def _assert_same(regs, adc, test=None, state0=None):
    r = bit_exact(regs, adc, state0, test=test)
    assert (r["duty_mismatches"], r["state_mismatches"], r["counter_mismatches"]) == (0, 0, 0), r


@given(parameter_sets(), adc_blocks())
def test_bit_exact_valid_registers(ps, adc):
    _assert_same(build_registers(ps).regs, adc)


@settings(max_examples=60)
@given(raw_register_sets(), adc_blocks())
def test_bit_exact_raw_registers_full_range(regs, adc):
    # arbitrary contents, incl. unstable filters that saturate every site
    _assert_same(regs, adc)


@settings(max_examples=60)
@given(raw_register_sets(), adc_blocks(), st.data())
def test_bit_exact_raw_registers_with_excitation(regs, adc, data):
    # the test-signal registers rewritten every tick, over their whole s16 range
    _assert_same(regs, adc, data.draw(excitation_blocks(adc.shape[0])))


@settings(max_examples=60)
@given(raw_register_sets(), states(), adc_blocks(max_ticks=20))
def test_bit_exact_from_arbitrary_initial_state(regs, state0, adc):
    # a vector header's initial_state may hold anything inside the state widths (regmap.check_state)
    rm.check_state(state0, "(hypothesis)")
    _assert_same(regs, adc, state0=state0)


def test_bit_exact_shipped_sets_with_excitation(params_path):
    # the sensitivity measurement's use: noise on the position codes, a sine on the currents
    regs = registers_from_file(params_path)
    n = 3000
    rng = np.random.default_rng(11)
    test = np.zeros((n, 8), np.int64)
    test[:, :4] = np.round(rng.normal(0.0, 60.0, (n, 4)))
    test[:, 4:] = np.round(200 * np.sin(2 * np.pi * 300.0 * 25e-6 * np.arange(n)))[:, None]
    adc = synthetic_adc(n, seed=12) // 64  # small enough that the duty does not sit at its clamp
    _assert_same(regs, adc, test)
    # and the excitation does reach the controller: the duties differ from the unexcited run
    d0, d1 = np.zeros((n, 4), np.int64), np.zeros((n, 4), np.int64)
    e = np.zeros((0, rm.NSTATE), np.int64)
    fw_run(regs, make_state(), make_counters(), adc, d0, e)
    fw_run_excited(regs, make_state(), make_counters(), adc, test, d1, e)
    assert (d0 != d1).mean() > 0.5


def test_test_signal_register_equals_shifted_adc_code(params_path):
    # step 0: a constant test signal is indistinguishable from the same offset on the ADC codes
    regs = registers_from_file(params_path)
    adc = synthetic_adc(800, seed=13) // 8
    off = np.array([37, -5, 0, 120, -9, 3, 0, 44], np.int64)
    shifted = make_state(), make_counters(), np.zeros((800, 4), np.int64)
    fw_run(regs, shifted[0], shifted[1], adc + off, shifted[2], np.zeros((0, rm.NSTATE), np.int64))
    exc = make_state(), make_counters(), np.zeros((800, 4), np.int64)
    fw_run_excited(regs, exc[0], exc[1], adc, np.tile(off, (800, 1)), exc[2], np.zeros((0, rm.NSTATE), np.int64))
    assert all(np.array_equal(a, b) for a, b in zip(shifted, exc))


@pytest.mark.parametrize("index,value,needle", [
    (rm.R_VERSION, 1, "registers[0] (version)"),
    (rm.lim_reg(0, rm.LIM_ICMD), rm.ICMD_MAX_LIMIT + 1, "registers[47] (upper.icmd_max)"),
    (rm.lim_reg(1, rm.LIM_PINT), 1 << 47, "registers[50] (lower.pos_int_max)"),
    (rm.R_DUTY, -1, "registers[53] (duty_max)"),
    (rm.pos_reg(0, rm.PKP_M), 1 << 17, "registers[1] (Cq_uu.kp_m)"),
    (rm.cur_reg(1, rm.IKI_F), 41, "registers[43] (CI_ll.ki_f)"),
    (rm.R_TST_POS + 2, -32769, "registers[56] (test_pos.lower_x)"),
])
def test_register_ranges_are_enforced(params_path, index, value, needle):
    regs = registers_from_file(params_path)
    rm.check_registers(regs, "x.json")  # a parameter file's registers are in range
    regs[index] = value
    with pytest.raises(InputError) as exc:
        rm.check_registers(regs, "x.json")
    msg = str(exc.value)
    assert msg.startswith("x.json: " + needle) and "allowed range" in msg


def test_width_budget_holds_at_the_range_ends():
    # icmd_max at its largest with full-scale opposite currents: e + e_prev still fits the
    # 27-bit pre-adder (the oracle asserts it), and one more LSB would not be accepted
    from .conftest import PARAMS_DIR
    regs = registers_from_file(PARAMS_DIR / "pid_runup_high_speed.toml")
    for b in range(2):
        regs[rm.lim_reg(b, rm.LIM_ICMD)] = rm.ICMD_MAX_LIMIT
        regs[rm.lim_reg(b, rm.LIM_PINT)] = rm.INT_MAX_LIMIT
    regs[rm.R_CINT] = rm.INT_MAX_LIMIT
    adc = np.zeros((400, 8), np.int64)
    adc[:, :4] = np.where(np.arange(400)[:, None] % 2, 32767, -32768)   # I* at +-icmd_max
    adc[:, 4:] = np.where(np.arange(400)[:, None] % 2, -32768, 32767)   # measured current opposite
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
