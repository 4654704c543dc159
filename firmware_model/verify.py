"""Verification of a parameter set: bit-exactness, fixed-vs-float error, saturation counts.

:func:`verify_params` runs the synthetic stimulus through the numba kernel,
the pure-Python-int oracle and the float64 reference. The closed-loop
comparison runs on the twin: ``twin.sim.runner.closed_loop_fixed_vs_float``
(``twin firmware verify`` calls it).
"""
from __future__ import annotations


import numpy as np

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.kernel import fw_run, fw_run_excited, make_counters, make_state
from firmware_model.oracle import OracleController
from firmware_model.params import ParameterSet, build_registers, load_params
from firmware_model.reference_float import build_float_registers, float_run
from firmware_model.stimulus import synthetic_adc


def _stats(err: np.ndarray) -> dict:
    return {"max": float(np.abs(err).max(initial=0.0)),
            "rms": float(np.sqrt(np.mean(err ** 2))) if err.size else 0.0}


def compare_fixed_float(ps: ParameterSet, adc: np.ndarray) -> dict:
    """Fixed-point vs float reference over ``adc`` ``(N, 8)``.

    Returns
    -------
    dict
        ``duty_lsb[ch]`` (error in duty counts, fixed int minus float
        unrounded) and ``icmd_lsb[ch]`` (current command error in current
        ADC LSB), each ``{"max", "rms"}``, plus ``counters``.
    """
    rs = build_registers(ps)
    n = adc.shape[0]
    st, ct = make_state(), make_counters()
    duty = np.zeros((n, 4), np.int64)
    tr = np.zeros((n, rm.NSTATE), np.int64)
    fw_run(rs.regs, st, ct, adc, duty, tr)
    fst = np.zeros(rm.NSTATE)
    fduty = np.zeros((n, 4))
    ftr = np.zeros((n, rm.NSTATE))
    float_run(build_float_registers(ps), fst, adc, fduty, ftr)
    res = {"duty_lsb": {}, "icmd_lsb": {}}
    for ch, name in enumerate(fm.CHANNEL_NAMES):
        res["duty_lsb"][name] = _stats(duty[:, ch] - fduty[:, ch])
        i_fix = tr[:, ch * rm.NSTATE_CH + rm.S_ICMD] / 2.0 ** fm.FRAC_I
        i_flt = ftr[:, ch * rm.NSTATE_CH + rm.S_ICMD] / fm.CURRENT_LSB_A
        res["icmd_lsb"][name] = _stats(i_fix - i_flt)
    res["counters"] = dict(zip(rm.COUNTER_NAMES, map(int, ct)))
    return res


def bit_exact(regs: np.ndarray, adc: np.ndarray, state0: np.ndarray | None = None,
              test: np.ndarray | None = None) -> dict:
    """Kernel vs oracle over ``adc``: mismatching duties, states and counters.

    ``test`` int64 ``(N, 8)``, optional: test signals written into the
    test-signal registers before each tick (the excitation input).
    """
    n = adc.shape[0]
    st = make_state() if state0 is None else state0.copy()
    ct = make_counters()
    duty = np.zeros((n, 4), np.int64)
    tr = np.zeros((n, rm.NSTATE), np.int64)
    oc = OracleController(regs, None if state0 is None else list(state0))
    if test is None:
        fw_run(regs, st, ct, adc, duty, tr)
    else:
        fw_run_excited(regs, st, ct, adc, np.ascontiguousarray(test, dtype=np.int64), duty, tr)
    od, os_ = oc.run(adc, trace=True, test_block=test)
    return {"ticks": n, "duty_mismatches": int((np.array(od) != duty).sum()),
            "state_mismatches": int((np.array(os_) != tr).sum()),
            "counter_mismatches": int((np.array(oc.counters) != ct).sum()),
            "samples_compared": int(duty.size + tr.size)}


def verify_params(params_path, *, ticks: int = 20000, seed: int = 1) -> dict:
    """Full verification report of one parameter file (see ``twin firmware verify``)."""
    ps = load_params(params_path)
    rs = build_registers(ps)
    adc = synthetic_adc(ticks, seed=seed)
    adc_full = synthetic_adc(max(ticks // 4, 1), seed=seed + 1, full_range=True)
    rep = {
        "params": str(params_path), "name": ps.name, "ticks": ticks, "seed": seed,
        "bit_exact": bit_exact(rs.regs, adc),
        "bit_exact_full_range": bit_exact(rs.regs, adc_full),
        "fixed_vs_float": compare_fixed_float(ps, adc),
        "quantisation": {c.key: {"real": c.real, "mantissa": c.mantissa, "shift": c.shift,
                                 "rel_error": c.rel_error}
                         for c in rs.coefficients.values()},
    }
    be = rep["bit_exact"], rep["bit_exact_full_range"]
    rep["ok"] = all(b["duty_mismatches"] == b["state_mismatches"] == b["counter_mismatches"] == 0
                    for b in be)
    return rep
