"""The generalized notch filter's stability over speed (twin.comp.stability) against python-control."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import control
import numpy as np
import pytest

from firmware_model.params import Compensation, NotchBearing, load_params
from twin.analysis.closedloop import closed_loop, frequency_response
from twin.comp.stability import _FrequencyModel, notch_stability, require_notch_stability
from twin.errors import InputError
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
HI = ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml"


@pytest.fixture(scope="module")
def rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")


@pytest.fixture(scope="module")
def model(rig):
    return _FrequencyModel(rig, load_params(HI))


def _cl_io(cl, out_name):
    n_in = [cl.input_labels.index(f"n[{i}]") for i in range(4)]
    out = [cl.output_labels.index(f"{out_name}[{i}]") for i in range(4)]
    return n_in, out


@pytest.mark.parametrize("rpm", [9000.0, 22000.0])
def test_sensitivity_and_poles_equal_python_control(rig, model, rpm):
    ps = load_params(HI)
    w = rpm * math.pi / 30
    cl = closed_loop(rig, ps, speed_rad_s=w)
    n_in, y_out = _cl_io(cl, "y_meas")
    S_pc = frequency_response(cl, [rpm / 60], y_out, n_in)[:, :, 0]
    assert np.abs(model.sensitivity(w) - S_pc).max() < 1e-9 * np.abs(S_pc).max()
    for mode, out_name in (("force_free", "y_meas"), ("runout", "y_sen")):
        n_in, out = _cl_io(cl, out_name)
        G = control.ss(cl.A, cl.B[:, n_in], cl.C[out], cl.D[np.ix_(out, n_in)])
        k, xi = [300.0, 300.0, 150.0, 150.0], [0.3, 0.3, -0.8, -0.8]
        N = control.append(*[control.ss(control.tf([k[c] * math.cos(xi[c]), -k[c] * w * math.sin(xi[c])],
                                                   [1.0, 0.0, w * w])) for c in range(4)])
        ref = np.linalg.eigvals(control.feedback(G, N, sign=-1).A)   # y_hat = N e subtracted: n = -y_hat
        got = model.closed_loop_poles(w, mode, k, xi)
        assert got.real.max() == pytest.approx(ref.real.max(), abs=1e-6 * w)
        near = lambda p: np.sort_complex(p[np.abs(np.abs(p.imag) - w) < 600])  # noqa: E731
        assert np.allclose(near(got), near(ref), atol=1e-6 * w)


def test_first_order_criterion_matches_exact_poles_away_from_a_mode(rig, model):
    # at 28,000 rpm no closed-loop mode is near 1x: the notch poles sit at j Omega - (k/2) eig(K E S)
    ps = dataclasses.replace(load_params(HI), compensation=Compensation(
        True, "force_free", NotchBearing(40.0, 20.0), NotchBearing(40.0, 20.0)))
    w = 28000 * math.pi / 30
    lam = notch_stability(rig, ps, [28000.0]).eig[0] * 40.0
    pred = np.sort_complex(1j * w - 0.5 * lam)
    p = model.closed_loop_poles(w, "force_free", [40.0] * 4, [math.radians(20.0)] * 4)
    got = np.sort_complex(p[np.abs(p.imag - w) < 30])
    assert got.shape == (4,) and np.abs(got - pred).max() < 0.5   # 1/s, against rates of ~20 1/s


def test_shipped_compensated_sets_are_stable_where_used(rig):
    for name in ("hold_22k_comp_ff", "hold_22k_comp_runout", "runup_comp_ff"):
        require_notch_stability(rig, load_scenario(ROOT / "scenarios" / f"{name}.toml"))


def test_a_set_unstable_in_its_speed_range_is_refused(rig, tmp_path):
    # the runout set with phase 0 is stable only near 22,000 rpm: switched on at 13,000 rpm it is refused
    text = (ROOT / "scenarios" / "runup_comp_ff.toml").read_text()
    text = text.replace("pid_runup_high_speed_comp_ff.toml", "pid_runup_high_speed_comp_runout.toml")
    text = text.replace('rig = "rigs/reference.toml"', f'rig = "{ROOT / "scenarios" / "rigs" / "reference.toml"}"')
    text = text.replace('"../firmware_model/', f'"{ROOT / "firmware_model"}/')
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        require_notch_stability(rig, load_scenario(p))
    msg = str(e.value)
    assert "pid_runup_high_speed_comp_runout.toml" in msg and "notch makes the loop unstable at" in msg, msg
    assert "rpm" in msg and "phase_deg" in msg
