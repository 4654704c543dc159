"""Steady-state unbalance response of the linear closed loop (twin/unbalance_response.py)."""
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.closedloop import closed_loop, frequency_response
from twin.linear import plant
from twin.rig import load_rig
from twin.scenario import load_scenario
from twin.unbalance_response import peak_speed_rpm, scenario_schedule, unbalance_forces, unbalance_response

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")


def test_matches_python_control_evaluation_of_the_closed_loop_built_at_that_speed(rig):
    """The affine-in-speed evaluation equals python-control's ``C (sI - A)^-1 B`` of a loop built per speed.

    ``dq[8], dq[9]`` are the specimen's x and y; the forcing is the rig's
    unbalance as the phasors of :func:`unbalance_forces`.
    """
    ps = load_params(ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml")
    speeds = np.array([1700.0, 12000.0])
    r = unbalance_response(rig, ps, speeds)
    for k, rpm in enumerate(speeds):
        w = rpm * np.pi / 30
        cl = closed_loop(rig, ps, speed_rad_s=w, plant_sys=plant(rig, speed_rad_s=w, bias_current_a=ps.bias_current_a))
        rows = [cl.output_labels.index(f"dq[{i}]") for i in (8, 9)]
        cols = [cl.input_labels.index(f"f_un[{i}]") for i in range(8)]
        H = frequency_response(cl, [rpm / 60], rows, cols)[:, :, 0]   # balanced: cl(s) loses digits here
        ref = H @ unbalance_forces(rig, w)
        np.testing.assert_allclose([r["specimen"]["x"][k], r["specimen"]["y"][k]], ref, rtol=1e-5)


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
