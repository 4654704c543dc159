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


def _interconnect(blocks, inplist, outlist, *, name=None):
    import control
    return control.interconnect(blocks, inplist=inplist, outlist=outlist, inputs=inplist, outputs=outlist, name=name)


@pytest.mark.parametrize("params", ["pid_runup_high_speed.toml", "pid_runup_low_speed.toml"])
def test_algebraic_connection_equals_python_controls_interconnect(setup, params, monkeypatch):
    """:func:`closed_loop` and :func:`controller` (algebraic connection) against python-control's ``interconnect``.

    The reference is the same block diagram connected by ``control.interconnect`` (which
    linearises the connected system numerically): the same signals and state order, the same
    matrices to round-off, the same poles and frequency responses.
    """
    import scipy.linalg as sla
    import twin.analysis.closedloop as clm
    rig, _ = setup
    ps = load_params(ROOT / "firmware_model" / "params" / params)
    w = 12000 * np.pi / 30
    P = plant(rig, speed_rad_s=w, bias_current_a=ps.bias_current_a)
    cl, c = closed_loop(rig, ps, speed_rad_s=w, plant_sys=P), controller(ps)
    with monkeypatch.context() as m:
        m.setattr(clm, "connect", _interconnect)
        m.setattr(clm, "_controller_matrices", clm._controller_matrices.__wrapped__)
        ref, c_ref = closed_loop(rig, ps, speed_rad_s=w, plant_sys=P), controller(ps)
    for new, old in ((cl, ref), (c, c_ref)):
        assert new.input_labels == old.input_labels and new.output_labels == old.output_labels
        for name in "ABCD":
            a, b = getattr(new, name), getattr(old, name)
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(b).max())
    # poles: the eigenvalues of these badly scaled loops move by ~1e-7 (relative) under round-off
    p_new, p_ref = sla.eigvals(cl.A), sla.eigvals(ref.A)
    assert len(p_new) == len(p_ref) == P.nstates + c.nstates
    for p in p_ref:
        assert np.min(np.abs(p_new - p)) <= 1e-5 * abs(p) + 1e-6
    assert max_real_pole(cl) < 0 and max_real_pole(ref) < 0
    ins = [cl.input_labels.index(n) for n in ("f_un[0]", "f_un[3]", "n[0]", "n[2]")]
    outs = [cl.output_labels.index(n) for n in ("dq[4]", "i_c[1]", "y_meas[0]", "u_set[2]")]
    f = [1.0, 37.0, 203.0, 1000.0, 5000.0]
    H_new, H_ref = frequency_response(cl, f, outs, ins), frequency_response(ref, f, outs, ins)
    np.testing.assert_allclose(H_new, H_ref, rtol=1e-6, atol=1e-9 * np.abs(H_ref).max())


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
