"""Closed loop: the twin's plant with the RTL (Verilator) as the controller, tick by tick.

The simulator's tick loop (``twin.sim.kernel.run_ticks``) calls an external
controller through ``SimData.ext_ctrl`` (``twin.sim.extctrl``) in place of
``fw_step``: here ``rtl_fw_step`` of the harness, which writes the registers
the kernel changed (register-set switches, test signals), runs one 191-clock
tick of the Verilated ``amb_ctrl`` and returns its duty codes and counters.
The call is made from the compiled kernel, so there is no Python per tick.
:func:`run_cosim` runs a scenario that way and, with ``compare``, once more
with the numba controller, and compares every duty code.
"""
from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from firmware_model.rtl.sim import RtlController, build


def _duty_collector(store: list):
    def writer(out, first, n, model):
        store.append(out.log_duty[:n].copy())
    return writer


def _run(scn, rig, m, seconds: float | None, rtl: bool, progress: bool):
    from twin.sim.runner import make_data, simulate
    d = make_data(m, scn.seed)
    ctrl = None
    if rtl:
        ctrl = RtlController(m.regs[0], d.fw_state)
        d.ext_ctrl[:2] = ctrl.controller_hook()
    duties: list = []
    max_ticks = None if seconds is None else int(round(seconds / m.dt_s))
    t0 = time.perf_counter()
    res = simulate(scn, rig=rig, model=m, data=d, log_writer=_duty_collector(duties), progress=progress,
                   max_ticks=max_ticks)
    wall = time.perf_counter() - t0
    cycles = ctrl.cycles if ctrl is not None else 0
    if ctrl is not None:
        ctrl.close()
    duty = np.concatenate(duties) if duties else np.zeros((0, 4), np.int64)
    return res.summary, duty, wall, cycles


def run_cosim(scenario_path, *, seconds: float | None = None, compare: bool = False,
              progress: bool = True) -> dict:
    """Run ``scenario_path`` with the RTL as controller; returns the summary plus speed and comparison.

    ``seconds`` caps the simulated time (the scenario's own duration by default). The
    duty codes are recorded every tick (the scenario's log level is set to full for
    that; no log file is written).
    """
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    scn = dataclasses.replace(load_scenario(scenario_path), log="full")
    from twin.sim import model as mdl
    rig = load_rig(scn.rig_path)
    build(progress=progress)
    m = mdl.compile_model(rig, scn)          # read-only during a run: one model for every run below
    # the kernel's compilation (or its load from numba's cache) outside the timed run
    _run(scn, rig, m, 10 * m.dt_s, True, False)
    summary, duty, wall, cycles = _run(scn, rig, m, seconds, True, progress)
    ticks = int(duty.shape[0])
    summary["controller"] = "RTL (firmware_model/rtl/amb_ctrl.v, Verilator, cycle-accurate)"
    rep = {"summary": summary, "ticks": ticks, "wall_s": wall, "ticks_per_s": ticks / wall if wall > 0 else 0.0,
           "rtl_clocks": cycles, "rtl_clocks_per_tick": cycles / ticks if ticks else 0.0}
    if compare:
        ref_summary, ref_duty, ref_wall, _ = _run(scn, rig, m, seconds, False, progress)
        n = min(len(ref_duty), ticks)
        bad = ref_duty[:n] != duty[:n]
        rep["numba_ticks_per_s"] = len(ref_duty) / ref_wall if ref_wall > 0 else 0.0
        rep["duty_identical"] = bool(len(ref_duty) == ticks and not bad.any())
        rep["duty_mismatches"] = int(bad.sum()) + abs(len(ref_duty) - ticks)
        if bad.any():
            k, ch = np.argwhere(bad)[0]
            rep["first_mismatch"] = {"tick": int(k), "channel": int(ch), "numba": int(ref_duty[k, ch]),
                                     "rtl": int(duty[k, ch])}
        rep["counters_identical"] = ref_summary["fixed_point_counters"] == summary["fixed_point_counters"]
        rep["duty_identical"] = rep["duty_identical"] and rep["counters_identical"]
    return rep


def print_summary(rep: dict) -> None:
    """Print the summary as ``twin run`` does, then the speed and the comparison."""
    from twin.sim.cli import format_summary
    print(format_summary(rep["summary"]))
    print(f"  controller: {rep['summary']['controller']}")
    print(f"  co-simulation: {rep['ticks']} ticks in {rep['wall_s']:.2f} s, {rep['ticks_per_s']:,.0f} ticks/s "
          f"({rep['rtl_clocks_per_tick']:.1f} RTL clocks per tick incl. register writes)")
    if "duty_identical" in rep:
        if rep["duty_identical"]:
            print(f"  duty codes and counters identical to the numba controller over {rep['ticks']} ticks "
                  f"(numba alone {rep['numba_ticks_per_s']:,.0f} ticks/s)")
        else:
            fm = rep.get("first_mismatch")
            where = (f"first at tick {fm['tick']}, channel {fm['channel']}: numba {fm['numba']}, RTL {fm['rtl']}"
                     if fm else "counters differ")
            print(f"  MISMATCH against the numba controller: {rep['duty_mismatches']} duty codes differ; {where}",
                  file=sys.stdout)
