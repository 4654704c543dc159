"""Steady-state unbalance response of the linear closed loop (twin/analysis/unbalance_response.py)."""
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.analysis.closedloop import closed_loop, frequency_response
from twin.analysis.linear import plant
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.analysis.unbalance_response import (CURRENTS, DEFLECTIONS, LOCATION_ALIASES, LOCATIONS, loop_at_bias, peak_speed_rpm,
                                     scenario_schedule, unbalance_forces, unbalance_response)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")


def test_matches_python_control_evaluation_of_the_closed_loop_built_at_that_speed(rig):
    """The affine-in-speed, balanced evaluation equals python-control's ``C (sI - A)^-1 B`` of a loop built per speed.

    With the run-up's schedule (7.6 A set below 6,000 rpm, 4.3 A above):
    ``dq[8], dq[9]`` are the specimen's x and y, ``dq[0], dq[1]`` the upper
    touchdown bearing's, ``i_c`` the control currents; the forcing is the
    rig's unbalance as the phasors of :func:`unbalance_forces`.
    """
    sched = scenario_schedule(load_scenario(ROOT / "scenarios" / "runup_0_30k.toml"))
    speeds = np.array([1500.0, 1700.0, 12000.0])
    r = unbalance_response(rig, sched, speeds)
    outputs = {"specimen": ("dq[8]", "dq[9]"), "tdb_upper": ("dq[0]", "dq[1]"),
               "current_upper": ("i_c[0]", "i_c[1]"), "current_lower": ("i_c[2]", "i_c[3]")}
    for k, rpm in enumerate(speeds):
        w = rpm * np.pi / 30
        ps = sched(rpm)
        cl = closed_loop(rig, ps, speed_rad_s=w, plant_sys=plant(rig, speed_rad_s=w, bias_current_a=ps.bias_current_a))
        cols = [cl.input_labels.index(f"f_un[{i}]") for i in range(8)]
        for loc, (ox, oy) in outputs.items():
            rows = [cl.output_labels.index(ox), cl.output_labels.index(oy)]
            H = frequency_response(cl, [rpm / 60], rows, cols)[:, :, 0]   # balanced: cl(s) loses digits here
            x, y = H @ unbalance_forces(rig, w)
            np.testing.assert_allclose([r[loc]["x"][k], r[loc]["y"][k]], [x, y], rtol=1e-9, err_msg=loc)
            np.testing.assert_allclose(r[loc]["forward"][k], (x + 1j * y) / 2, rtol=1e-9, err_msg=loc)
    assert np.all(r["current_upper"]["amplitude_a"] > 0) and "amplitude_m" not in r["current_upper"]


def test_closed_loop_is_affine_in_speed_through_the_gyroscopic_block(rig):
    """``A0 + Omega Ag`` of :func:`loop_at_bias` is the closed loop python-control builds at ``Omega``.

    ``Ag`` is only the mechanics' ``-M^-1 G``: a speed dependence anywhere
    else in the plant or the controller would show here.
    """
    ps = load_params(ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml")
    lp = loop_at_bias(rig, ps)
    for rpm in (3000.0, 30000.0):
        w = rpm * np.pi / 30
        dA = closed_loop(rig, ps, speed_rad_s=w).A - lp.A0   # entries of A reach 3e10 1/s: compare the change
        assert np.abs(dA).max() > 100.0                     # the gyroscopic terms are there (310 1/s at 3,000 rpm)
        np.testing.assert_allclose(w * lp.Ag, dA, rtol=1e-9, atol=1e-9)


def test_location_names_are_the_run_summarys():
    """The deflections carry the run summary's names (``synchronous_response_m``); aliases map onto them."""
    from twin.sim.model import SYNC_LOCATIONS
    assert tuple(DEFLECTIONS) == SYNC_LOCATIONS
    assert set(LOCATIONS) == set(SYNC_LOCATIONS) | set(CURRENTS)
    assert all(DEFLECTIONS[name] == alias for alias, name in LOCATION_ALIASES.items())


def test_isotropic_rig_whirls_forward_only_and_the_schedule_switches_the_bias(rig):
    """An isotropic rig under unbalance whirls in a forward circle: ``Y = -j X`` (backward part 0)."""
    scn = load_scenario(ROOT / "scenarios" / "runup_0_30k.toml")
    sched = scenario_schedule(scn)
    assert sched(5999.0).bias_current_a == pytest.approx(7.6) and sched(6000.0).bias_current_a == pytest.approx(4.3)
    r = unbalance_response(rig, sched, [1000.0, 5000.0, 8000.0])
    for loc in ("upper_sensor", "lower_sensor", "specimen", "amb_upper", "amb_lower", "tdb_upper", "tdb_lower"):
        np.testing.assert_allclose(r[loc]["y"], -1j * r[loc]["x"], rtol=1e-9)
        np.testing.assert_allclose(r[loc]["amplitude_m"], np.abs(r[loc]["x"]), rtol=1e-9)


def test_response_peak_sits_where_a_closed_loop_mode_puts_it(rig):
    """The specimen's 1x peak below 5,000 rpm (about 1,700 rpm on the rig of issue 10) is a critical speed.

    A mode ``lambda = -zeta w_n + j w_n sqrt(1 - zeta^2)`` driven by a force
    ``~ Omega^2`` responds most at ``Omega = w_n / sqrt(1 - 2 zeta^2)`` (single
    mode: ``m e Omega^2 / (k - m Omega^2 + j c Omega)``); one closed-loop mode at
    that speed must put its peak within 3 % of the computed one. (On today's rig
    the mode is the first tilting mode at 25.4 Hz with zeta = 0.28: the peak lies
    13 % above its damped frequency.)
    """
    scn = load_scenario(ROOT / "scenarios" / "runup_0_30k.toml")
    sched = scenario_schedule(scn)
    r = unbalance_response(rig, sched, np.arange(500.0, 5000.0, 25.0))
    rpm = peak_speed_rpm(r, "specimen")
    w = rpm * np.pi / 30
    lam = np.linalg.eigvals(closed_loop(rig, sched(rpm), speed_rad_s=w).A)
    lam = lam[(lam.imag > 0) & (np.abs(lam) > 0.3 * w) & (np.abs(lam) < 3 * w)]
    zeta = -lam.real / np.abs(lam)
    ok = zeta < 0.6
    w_peak = np.abs(lam[ok]) / np.sqrt(1 - 2 * zeta[ok] ** 2)
    assert np.min(np.abs(w_peak / w - 1)) < 0.03, (rpm, w_peak * 30 / np.pi)
