"""Lockstep over the HIL port is the in-process run, tick for tick (shm and UDP; firmware and RTL)."""
from __future__ import annotations

import numpy as np
import pytest

from .conftest import PARAMS, controller, run_hil, shm_url, udp_url

CASES = [("smoke.toml", "pid_runup_low_speed.toml", 12_000), ("hold_15k.toml", "pid_runup_high_speed.toml", 8_000)]


@pytest.mark.parametrize("transport", ["shm", "udp"])
@pytest.mark.parametrize("scenario,params,ticks", CASES)
def test_lockstep_duty_and_counters_identical_to_twin_run(reference_runs, transport, scenario, params, ticks):
    ref_duty, ref_counters, ref = reference_runs(scenario, ticks)
    url = shm_url() if transport == "shm" else udp_url()
    with controller(url, PARAMS / params) as proc:
        duty, res = run_hil(scenario, url, ticks)
    assert res.exit_code == 0, res.message
    assert duty.shape == ref_duty.shape == (ticks, 4)
    bad = np.argwhere(duty != ref_duty)
    assert bad.size == 0, f"first difference at tick {bad[0][0]}"
    assert res.run.summary["fixed_point_counters"] == ref_counters
    assert res.run.summary["max_abs_deflection_m"] == ref.summary["max_abs_deflection_m"]
    h = res.hil
    assert h["on_time"] == h["ticks"] == ticks and h["missing"] == h["late"] == 0
    assert h["loop_delay_ticks"]["applied_in_own_tick"] == ticks
    assert h["regs_mismatch"] == 0
    # the controller's own totals (its goodbye) are the counters the twin accumulated from the answers
    assert h["controller_goodbye"]["counters"] == list(ref_counters.values())
    assert "the twin stopped the run" in proc.report


def test_rtl_over_the_port_matches_the_cosimulation():
    """The Verilated RTL as the controller behind the port gives the duty codes of ``twin firmware cosim``."""
    import dataclasses

    from firmware_model import regmap as rm
    from firmware_model.rtl import RTL_DATAPATH_VERSION
    if RTL_DATAPATH_VERSION != rm.DATAPATH_VERSION:
        pytest.skip("the RTL implements another datapath version than the firmware model")
    from firmware_model.rtl.cosim import _run
    from firmware_model.rtl.sim import build

    from .conftest import load
    build()
    scn, rig = load("smoke.toml")
    from twin.sim import model as mdl
    m = mdl.compile_model(rig, dataclasses.replace(scn))
    ticks = 4_000
    _, cosim_duty, _, _ = _run(scn, rig, m, ticks * m.dt_s, True, False)
    url = shm_url()
    with controller(url, PARAMS / "pid_runup_low_speed.toml", rtl=True):
        duty, res = run_hil("smoke.toml", url, ticks)
    assert res.exit_code == 0
    np.testing.assert_array_equal(duty, cosim_duty[:ticks])
