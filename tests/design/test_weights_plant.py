"""The weights against the paper's formulas worked by hand; the fast plant against python-control."""
import numpy as np
import pytest

from twin.analysis.closedloop import frequency_response
from twin.design import weights as W
from twin.design.plant import PlantModel, sensitivity_plant, weighted_plant

SPEC = W.DesignSpec()
TWO_PI = 2 * np.pi


def mag(weight, f_hz):
    return abs(weight.at(np.array([1j * TWO_PI * f_hz]))[0])


def test_deflection_weight_eq12():
    # 1.25 / (0.2, 0.4, 0.4, 0.2, 2 mm), x and y
    np.testing.assert_allclose(W.w_dq(SPEC), [6250, 6250, 3125, 3125, 3125, 3125, 6250, 6250, 625, 625])


def test_current_and_voltage_weights_eq13():
    wi = W.w_current(SPEC, 4.3)
    assert mag(wi, 1e-3) == pytest.approx(1.6 / 4.3, rel=1e-6)                 # k / I_B at low frequency
    # at 500 Hz: k/I_B |(j w2 + w2) w1 / ((j w2 + w1) w2)| = k/I_B sqrt(2) 5000/sqrt(5000^2 + 500^2)
    assert mag(wi, 500.0) == pytest.approx(1.6 / 4.3 * np.sqrt(2) * 5000 / np.hypot(5000, 500), rel=1e-9)
    assert mag(wi, 1e7) == pytest.approx(1.6 / 4.3 * 10, rel=1e-3)              # x10 above 5 kHz
    wu = W.w_voltage(SPEC, 47.25)
    assert mag(wu, 5000.0) == pytest.approx(1.6 / 47.25 * np.hypot(5000, 500) / 500 * 5000 / (np.sqrt(2) * 5000),
                                            rel=1e-9)


def test_noise_weights_eq14():
    wn = W.w_noise(1e-6, SPEC)
    assert mag(wn, 1e-3) == pytest.approx(1e-6, rel=1e-6)                       # n_max at DC
    # at 500 Hz: n |3 (j w + w)| / |j w + 3 w| = n 3 sqrt(2) / sqrt(10)
    assert mag(wn, 500.0) == pytest.approx(1e-6 * 3 * np.sqrt(2) / np.sqrt(10), rel=1e-9)
    assert mag(wn, 1e8) == pytest.approx(3e-6, rel=1e-4)
    assert mag(W.w_noise(1.2e-3, SPEC), 1e-3) == pytest.approx(1.2e-3, rel=1e-6)
    assert W.w_voltage_disturbance(SPEC, 47.25).gain == pytest.approx(4.725)    # Eq. 15


def test_unbalance_weight_eq16():
    om = TWO_PI * 200.0
    s = 1j * np.array([om, 2 * om])
    bp = W.unbalance_bandpass(s, om, SPEC)
    assert abs(bp[0]) == pytest.approx(1.0, rel=1e-12)                           # unity at the spin speed
    # at 2 Omega: (0.02 * 2)^4 / |1 - 4 + 0.04 j|^4
    assert abs(bp[1]) == pytest.approx(0.04 ** 4 / abs(-3 + 0.04j) ** 4, rel=1e-9)
    g = W.unbalance_gains([3.6e-6, 2.9e-6, 18.9e-6, 16.3e-6], om)
    np.testing.assert_allclose(g[::2], np.array([3.6e-6, 2.9e-6, 18.9e-6, 16.3e-6]) * om ** 2 / np.sqrt(2))
    assert np.all(W.unbalance_bandpass(s, 0.0, SPEC) == 0)


def test_sensitivity_weight_eq21():
    ws = W.w_sensitivity(SPEC)
    assert mag(ws, 1e6) == pytest.approx(10 ** -0.6, rel=1e-6)                   # the 12 dB limit
    assert mag(ws, 0.0) == pytest.approx(10 ** -0.6 * 1.5 / 1e-3, rel=1e-9)        # 1500x below 1 mHz
    assert mag(ws, 1.5) == pytest.approx(10 ** -0.6 * abs(1.5j + 1.5) / abs(1.5j + 1e-3), rel=1e-9)


@pytest.fixture(scope="module")
def pm(reference_rig):
    return PlantModel(reference_rig, 4.3)


@pytest.mark.parametrize("rpm", [0.0, 12_000.0])
def test_fast_frequency_response_equals_state_space(pm, rpm):
    om = rpm * np.pi / 30
    f = np.array([2.0, 57.0, 283.0, rpm / 60 + 0.5, 1500.0, 9000.0])
    fb = pm.frequency_response(om, f)
    PW = weighted_plant(pm, om)
    assert PW.ninputs == 24 and PW.noutputs == 26
    assert PW.input_labels[:3] == ["w_fun[0]", "w_fun[1]", "w_fun[2]"] and PW.output_labels[-1] == "y[7]"
    H = np.moveaxis(frequency_response(PW, f, list(range(26)), list(range(24))), 2, 0)
    fast = np.block([[fb.P_zw, fb.P_zu], [fb.P_yw, fb.P_yu]])
    err = np.abs(H - fast).max(axis=(1, 2)) / np.abs(H).max(axis=(1, 2))
    assert err.max() < 1e-7
    PS = sensitivity_plant(pm, om)
    HS = np.moveaxis(frequency_response(PS, f, list(range(12)), list(range(8))), 2, 0)
    fs = pm.sensitivity_response(fb.P_yu, fb.s)
    fastS = np.block([[fs.P_zw, fs.P_zu], [fs.P_yw, fs.P_yu]])
    assert (np.abs(HS - fastS).max(axis=(1, 2)) / np.abs(HS).max(axis=(1, 2))).max() < 1e-9


@pytest.mark.parametrize("rpm", [0.0, 31_000.0])
def test_modal_expansion_equals_the_direct_solve_of_the_second_order_mechanics(pm, rpm):
    """``PlantModel.plant_blocks`` (one eigenproblem per speed) against ``Z(s) X = R`` solved per frequency,
    on a dense grid through every mode of 0.1 Hz-20 kHz: the rotor is not defective at any speed."""
    m, om = pm.mech, rpm * np.pi / 30
    s = 2j * np.pi * np.geomspace(0.1, 2e4, 800)
    Z = m.M[None] * (s * s)[:, None, None] + (m.D + om * m.G)[None] * s[:, None, None] + m.K[None]
    X = np.linalg.solve(Z, np.broadcast_to(pm.b_un, (len(s),) + pm.b_un.shape))
    b = pm.plant_blocks(om, s)
    # the unbalance-to-sensor path with the AMB coils open: dq_f and q_f minus their coil feedback term
    direct = pm.s_sen @ X
    via = b["q_f"] - pm.k_i * (pm.s_sen @ np.linalg.solve(Z, np.broadcast_to(pm.s_amb.T, (len(s), len(m.M), 4)))) @ b["i_f"]
    err = np.abs(via - direct).max(axis=(1, 2)) / np.abs(direct).max(axis=(1, 2))
    assert err.max() < 1e-9
