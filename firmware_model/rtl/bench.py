"""RTL test bench: replay vector sets and random stimuli on ``amb_ctrl.v`` against the model.

* :func:`replay` runs a vector directory's ADC codes on the RTL loaded with the
  header's registers and initial state (checked first, as ``twin firmware check``
  does) and writes the RTL's outputs in the same layout (DATAPATH.md section 6),
  with the registers *read back from the RTL* and the RTL's counters; ``twin
  firmware check`` then compares that dump with the model.
* :func:`random_case` draws a register set over the full allowed ranges of
  DATAPATH.md section 4 (ends included, test-signal registers at their extremes
  too), an initial state over the widths of section 5, full-range ADC codes and
  per-tick test signals; :func:`compare` runs it on the RTL and on the numba
  kernel and reports the first mismatching tick and column.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.kernel import fw_run, fw_run_excited, make_counters
from firmware_model.params import DEFAULT_AMPLIFIER
from firmware_model.rtl.sim import RtlController
from firmware_model.vectors import (ADC_COLUMNS, DUTY_COLUMNS, load_checked, make_header, write_table)


@dataclass
class Comparison:
    """RTL against the model over one run."""
    ticks: int
    cycles_per_tick: int
    mismatches: int                      # (tick, column) cells of duty and state that differ
    counter_mismatches: int
    first_tick: int | None = None
    first_column: str | None = None
    model: int | None = None
    rtl: int | None = None

    @property
    def ok(self) -> bool:
        """Every duty, state word and counter equal."""
        return self.mismatches == 0 and self.counter_mismatches == 0


def compare(regs, state0, adc, test=None) -> Comparison:
    """Run ``adc`` ``(N, 8)`` (and test signals ``(N, 8)``) on the RTL and the kernel; compare all."""
    regs = np.ascontiguousarray(regs, dtype=np.int64)
    st = np.array(state0, dtype=np.int64)
    adc = np.ascontiguousarray(adc, dtype=np.int64)
    n = adc.shape[0]
    ct = make_counters()
    duty = np.zeros((n, 4), np.int64)
    tr = np.zeros((n, rm.NSTATE), np.int64)
    if test is None:
        fw_run(regs, st, ct, adc, duty, tr)
    else:
        fw_run_excited(regs, st, ct, adc, np.ascontiguousarray(test, dtype=np.int64), duty, tr)
    with RtlController(regs, state0) as rtl:
        rduty, rtr, cyc = rtl.run(adc, test=test)
        rct = rtl.counters
    names = DUTY_COLUMNS + rm.state_names()
    model, got = np.hstack([duty, tr]), np.hstack([rduty, rtr])
    bad = model != got
    res = Comparison(n, cyc, int(bad.sum()), int((ct != rct).sum()))
    if bad.any():
        k, j = np.argwhere(bad)[0]
        res.first_tick, res.first_column, res.model, res.rtl = int(k), names[j], int(model[k, j]), int(got[k, j])
    elif res.counter_mismatches:
        j = int(np.argwhere(ct != rct)[0][0])
        res.first_column, res.model, res.rtl = "counter " + rm.COUNTER_NAMES[j], int(ct[j]), int(rct[j])
    return res


def _draw(rng: np.random.Generator, lo: int, hi: int, typical: tuple[int, int] | None) -> int:
    """One register value: an end of the range (30 %), uniform over it (35 %), or typical."""
    u = rng.random()
    if u < 0.3 or (typical is None and u >= 0.65):
        return int(rng.choice([lo, hi, max(lo, min(hi, 0))]))
    if u < 0.65 or typical is None:
        return int(rng.integers(lo, hi, endpoint=True))
    return int(rng.integers(typical[0], typical[1], endpoint=True))


def random_registers(rng: np.random.Generator) -> np.ndarray:
    """A register set over the full allowed ranges (DATAPATH.md section 4), unstable ones included.

    Coefficient shifts lean towards large values (so that products are not all huge) and limits
    towards the shipped sets' sizes, so that not every tick sits at a clamp; the ends of every
    range come up often.
    """
    ranges = rm.register_ranges()
    icmd_typ = (1, int(9.5 / fm.CURRENT_LSB_A) << fm.FRAC_I)
    typical = {rm.R_UMAX: (1, fm.DUTY_MAX << fm.FRAC_U),
               rm.R_CINT: (1, fm.DUTY_MAX << (fm.FRAC_U + fm.GUARD_STATE)), rm.R_DUTY: (1, fm.DUTY_MAX)}
    for b in range(2):
        typical[rm.lim_reg(b, rm.LIM_ICMD)] = icmd_typ
        typical[rm.lim_reg(b, rm.LIM_PINT)] = (1, icmd_typ[1] << fm.GUARD_STATE)
    for ch in range(4):
        typical[rm.R_TST_POS + ch] = (-400, 400)
        typical[rm.R_TST_CUR + ch] = (-400, 400)
    shift_regs = set()
    for base, stride, npair in ((rm.R_POS, rm.POS_STRIDE, 5), (rm.R_CPL, rm.CPL_STRIDE, 3),
                                (rm.R_CUR, rm.CUR_STRIDE, 3)):
        for blk in range(2):
            shift_regs.update(base + blk * stride + 2 * k + 1 for k in range(npair))
    shift_regs.update(rm.comp_reg(b, rm.QG_F) for b in range(2))
    for i in shift_regs:
        typical[i] = (12, fm.COEF_SHIFT_MAX)
    regs = np.array([_draw(rng, lo, hi, typical.get(i)) for i, (lo, hi) in enumerate(ranges)], np.int64)
    rm.check_registers(regs, "(random register set)")
    return regs


def random_state(rng: np.random.Generator) -> np.ndarray:
    """An initial state over every state word's width (section 5), ends included."""
    st = np.array([_draw(rng, lo, hi, None) if rng.random() < 0.5 else 0 for lo, hi in rm.state_ranges()],
                  np.int64)
    rm.check_state(st, "(random state)")
    return st


def random_stimulus(rng: np.random.Generator, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """ADC codes ``(ticks, 8)`` and host writes ``(ticks, 9)``: test signals (small, full-range and
    extreme codes mixed) and the encoder angle word (a turning 16-bit encoder at a random speed,
    or uniformly random words)."""
    def block():
        small = rng.integers(-400, 401, (ticks, 8))
        full = rng.integers(fm.ADC_MIN, fm.ADC_MAX + 1, (ticks, 8))
        ends = rng.choice(np.array([fm.ADC_MIN, fm.ADC_MAX, -1, 0, 1]), (ticks, 8))
        pick = rng.random((ticks, 8))
        # runs of held values as well (integrators and low-passes settle, clamps hold)
        hold = np.repeat(rng.integers(fm.ADC_MIN, fm.ADC_MAX + 1, (ticks // 50 + 1, 8)), 50, axis=0)[:ticks]
        return np.where(pick < 0.4, small, np.where(pick < 0.6, full, np.where(pick < 0.7, ends, hold)))
    adc = block().astype(np.int64)
    test = block().astype(np.int64)
    test[rng.random(ticks) < 0.5] = 0          # half the ticks without excitation
    turns = rng.uniform() + rng.uniform(0, 0.05) * np.arange(ticks)
    angle = (np.floor((turns % 1.0) * 65536).astype(np.int64) << 16)
    wild = rng.random(ticks) < 0.2
    angle[wild] = rng.integers(0, 1 << 32, int(wild.sum()))
    return adc, np.hstack([test, angle[:, None]])


def random_case(seed: int, ticks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(regs, state0, adc, test)`` of one seeded random case."""
    rng = np.random.default_rng(seed)
    regs = random_registers(rng)
    return regs, random_state(rng), *random_stimulus(rng, ticks)


def _dump(out: Path, header: dict, adc: np.ndarray, duty: np.ndarray, trace: np.ndarray) -> None:
    n = adc.shape[0]
    table = np.hstack([np.arange(n, dtype=np.int64)[:, None], adc, duty, trace])
    out.mkdir(parents=True, exist_ok=True)
    write_table(out, header, table)


def replay(vec_dir, out_dir) -> dict:
    """Run a vector set on the RTL and dump its outputs in the vector layout; returns a summary.

    The input is checked before anything runs or is written (another datapath version, a
    register or state word outside its range, an ADC code outside s16: ``InputError``).
    """
    header, table, regs, state, adc = load_checked(vec_dir)
    with RtlController(regs, state) as rtl:
        duty, trace, cyc = rtl.run(adc)
        back, counters = rtl.registers(), rtl.counters
    # the dump is a version-3 set (a version-2 input is read as version 3, compensation off)
    dump = make_header(back, state, counters, DEFAULT_AMPLIFIER, header.get("params_file", ""),
                       header.get("params_name", ""),
                       {"source": "RTL (amb_ctrl.v, Verilator)", "replayed": str(vec_dir),
                        "cycles_per_tick": cyc, "replayed_meta": header.get("meta")})
    if "amplifier" in header:
        dump["amplifier"] = header["amplifier"]
    _dump(Path(out_dir), dump, adc, duty, trace)
    return {"ticks": int(adc.shape[0]), "cycles_per_tick": cyc, "out": str(out_dir),
            "counters_equal": all(dump["counters_final"].get(k) == v
                                  for k, v in (header.get("counters_final") or {}).items())}


def random_dump(out_dir, *, seed: int, ticks: int) -> dict:
    """A random register set, initial state and ADC codes on the RTL, dumped in the vector layout.

    The test-signal registers are part of the register set (held over the run), so that the
    dump carries everything ``twin firmware check`` needs to re-run the model.
    """
    regs, state0, adc, _ = random_case(seed, ticks)
    with RtlController(regs, state0) as rtl:
        duty, trace, cyc = rtl.run(adc)
        back, counters = rtl.registers(), rtl.counters
    header = make_header(back, state0, counters, DEFAULT_AMPLIFIER, "(random register set)",
                         f"random seed {seed}", {"source": "RTL (amb_ctrl.v, Verilator)", "stimulus": "random",
                                                 "seed": seed, "ticks": ticks, "cycles_per_tick": cyc})
    _dump(Path(out_dir), header, adc, duty, trace)
    return {"ticks": ticks, "cycles_per_tick": cyc, "out": str(out_dir)}


__all__ = ["Comparison", "compare", "random_case", "random_registers", "random_state", "random_stimulus",
           "replay", "random_dump", "ADC_COLUMNS"]
