"""Closed loop and sensitivity against the block formula S = (I + P_yu C_y)^-1."""
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.analysis.closedloop import closed_loop, controller, frequency_response, iso_zone, max_real_pole
from twin.analysis.linear import plant
from twin.inputs.rig import load_rig

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def setup():
    rig = load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")
    ps = load_params(ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml")
    return rig, ps


def test_closed_loop_matches_python_control_feedback(setup):
    """The named-signal interconnection equals python-control's feedback() of the 8x8 loop P_yu C.

    Both are evaluated with the balanced frequency response: feedback()'s
    realization, evaluated directly, loses all digits at some frequencies.

    ``y = [y_sen; i_f] = P_yu u``, ``u = C [y_sen + n; i_f]``, so
    ``y_meas = [(I - P_yu C)^-1]_11 n`` = ``feedback(I, P_yu C, sign=+1)``.
    """
    import control
    rig, ps = setup
    w = 15000 * np.pi / 30
    P = plant(rig, speed_rad_s=w, bias_current_a=ps.bias_current_a)
    C = controller(ps)
    cl = closed_loop(rig, ps, speed_rad_s=w, plant_sys=P)
    assert max_real_pole(cl) < 0
    ys = [P.output_labels.index(f"y_sen[{i}]") for i in range(4)] + [P.output_labels.index(f"i_f[{i}]") for i in range(4)]
    us = [P.input_labels.index(f"u_set[{i}]") for i in range(4)]
    T = control.feedback(control.ss([], [], [], np.eye(8)), P[ys, us] * C, sign=1)
    n_in = [cl.input_labels.index(f"n[{i}]") for i in range(4)]
    y_out = [cl.output_labels.index(f"y_meas[{i}]") for i in range(4)]
    for f in (5.0, 10.0, 30.0, 100.0, 1000.0):
        np.testing.assert_allclose(frequency_response(cl, [f], y_out, n_in)[:, :, 0],
                                   frequency_response(T, [f], list(range(4)), list(range(4)))[:, :, 0], rtol=1e-6, atol=1e-9)
    # far above the loop bandwidth the loop gain vanishes: |S| -> 1
    np.testing.assert_allclose(np.abs(np.diag(frequency_response(cl, [20000.0], y_out, n_in)[:, :, 0])), 1.0,
                               atol=0.05)


def test_iso_zones():
    assert [iso_zone(x) for x in (3.0, 9.4, 9.6, 11.9, 13.0, 20.0)] == ["A", "A", "B", "B", "C", "D"]


def test_sensitivity_cli_writes_json_and_png(tmp_path):
    import json
    from twin.cli import main
    j, p = tmp_path / "s.json", tmp_path / "s.png"
    assert main(["sensitivity", str(ROOT / "scenarios" / "rigs" / "reference.toml"),
                 str(ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml"),
                 "--speeds-rpm", "0,30000", "--json", str(j), "--png", str(p)]) == 0
    data = json.loads(j.read_text())
    assert [r["speed_rpm"] for r in data["speeds"]] == [0.0, 30000.0]
    assert all(len(r["peak_db"]) == 4 and all(x > 0 for x in r["peak_db"]) for r in data["speeds"])
    assert p.read_bytes()[:4] == b"\x89PNG"
