"""Loss models against closed forms (Steinmetz/Bertotti for sinusoidal flux, a trapezoid by hand)."""
import math

import numpy as np
import pytest

from twin.thermal import losses as L
from twin.thermal.params import load_thermal_rig

RIG = "scenarios/rigs/reference.toml"


class _LP:
    steinmetz_kh_w_per_kg = 0.021
    steinmetz_alpha = 1.8
    eddy_kc_w_per_kg = 5.0e-5
    excess_ke_w_per_kg = 4.0e-4


@pytest.mark.parametrize("f_hz,b_t,alpha", [(50.0, 1.5, 1.8), (400.0, 1.0, 2.0), (1000.0, 0.43, 1.6)])
def test_sinusoidal_flux_matches_the_steinmetz_closed_form(f_hz, b_t, alpha):
    lp = _LP()
    lp.steinmetz_alpha = alpha
    n = 4000
    t = np.arange(n) / (n * f_hz)
    d = L.waveform_loss_density(t, b_t * np.sin(2 * np.pi * f_hz * t), 1.0 / f_hz, lp)
    fb = f_hz * b_t
    assert d.hysteresis == pytest.approx(lp.steinmetz_kh_w_per_kg * f_hz * b_t ** alpha, rel=1e-9)
    assert d.eddy == pytest.approx(lp.eddy_kc_w_per_kg * fb ** 2, rel=1e-5)
    assert d.excess == pytest.approx(lp.excess_ke_w_per_kg * fb ** 1.5, rel=1e-4)
    assert d.total == pytest.approx(L.steinmetz_sine_w_per_kg(f_hz, b_t, lp), rel=1e-5)


def test_a_minor_loop_counts_with_its_own_amplitude():
    lp = _LP()
    lp.steinmetz_alpha = 2.0
    # one period: 0 -> 1 -> 0.4 -> 1 -> -1 -> 0: one major loop (range 2) and one minor (range 0.6)
    b = np.array([0.0, 1.0, 0.4, 1.0, -1.0])
    d = L.waveform_loss_density(np.arange(5) / 5.0, b, 1.0, lp)
    assert d.hysteresis == pytest.approx(lp.steinmetz_kh_w_per_kg * (1.0 + 0.3 ** 2), rel=1e-12)


def test_the_amb_rotor_waveform_of_n_s_s_n_poles():
    """Rotor surface waveform of the rig's AMB at the centre, checked by hand: two major loops per
    revolution (2 f_rot), four minor loops between equal poles, eddy from the slot flanks."""
    trig = load_thermal_rig(RIG)
    from twin.magnetics.spec import compile_amb
    p = compile_amb(trig.rig.amb)
    i_b = 2.4
    b_pole = L.amb_pole_flux_t(p, i_b)
    assert np.array_equal(np.sign(b_pole), [1, -1, -1, 1, 1, -1, -1, 1])
    g_eff = trig.rig.amb.air_gap_m + trig.rig.amb.iron_path_length_m / (2 * trig.rig.amb.iron_relative_permeability)
    b0 = 4e-7 * math.pi * trig.rig.amb.turns_per_horseshoe / 2 * i_b / g_eff   # linear magnetic circuit
    assert np.abs(b_pole) == pytest.approx(b0, rel=2e-3)                      # saturation < 0.2 % at 0.3 T
    lp = trig.losses
    d = L.amb_rotor_density_per_hz(p, i_b, lp)
    b = abs(b_pole[0])
    a = lp.steinmetz_alpha
    assert d.hysteresis == pytest.approx(lp.steinmetz_kh_w_per_kg * (2 * b ** a + 4 * (b / 2) ** a), rel=1e-9)
    t_half_slot = lp.amb_slot_fraction / 8 / 2          # s at 1 Hz: each flank B -> 0 or 0 -> B
    dbdt2 = 16 * b ** 2 / t_half_slot                   # 16 flanks per revolution, over 1 s
    assert d.eddy == pytest.approx(lp.eddy_kc_w_per_kg / (2 * math.pi ** 2) * dbdt2, rel=1e-9)
    e = 16 * b ** 1.5 / t_half_slot ** 0.5
    assert d.excess == pytest.approx(lp.excess_ke_w_per_kg / L.C_EXCESS * e, rel=1e-9)


def test_loss_components_scale_as_stated():
    trig = load_thermal_rig(RIG)
    m24, m35 = L.loss_model(trig, 2.4), L.loss_model(trig, 3.5)
    w15, w30 = 15000 * math.pi / 30, 30000 * math.pi / 30
    i = L.COMPONENTS.index
    c = m24.components_w(np.array([w15, w30]), 0.0)
    # AMB rotor: a f + b f^2 + c f^1.5 with all three > 0: between linear and quadratic in speed
    assert 2.0 < c[i("amb_rotor_upper"), 1] / c[i("amb_rotor_upper"), 0] < 4.0
    # bias: hysteresis and eddy ~ B^2, excess ~ B^1.5, B ~ I_B (saturation makes it a little less)
    r = m35.components_w(w30, 0.0)[i("amb_rotor_upper")] / c[i("amb_rotor_upper"), 1]
    assert (3.5 / 2.4) ** 1.5 * 0.99 < r < (3.5 / 2.4) ** 2
    # PMSM copper for the torque J_p dOmega/dt of a 10 s ramp 15k -> 30k, braking alike
    dw = (w30 - w15) / 10.0
    up, down = m24.components_w(w30, dw), m24.components_w(w30, -dw)
    torque = L.polar_inertia_kg_m2(trig.rig) * dw
    lp = trig.losses
    assert up[i("pmsm_copper")] == pytest.approx(1.5 * lp.pmsm_phase_resistance_ohm
                                                 * (torque / lp.pmsm_torque_constant_n_m_per_a) ** 2, rel=1e-12)
    assert down[i("pmsm_copper")] == up[i("pmsm_copper")]
    # bias copper: I_B^2 R of the rig's bias winding
    assert c[i("amb_copper_upper"), 0] == pytest.approx(
        2.4 ** 2 * trig.rig.amb.bias_coil_resistance_ohm + 2 * lp.amb_control_current_rms_a ** 2
        * trig.rig.amb.control_coil_resistance_ohm)


def test_polar_inertia_from_the_rig_by_hand():
    trig = load_thermal_rig(RIG)
    j = L.polar_inertia_kg_m2(trig.rig)
    # specimen FRP 190/150 x 140 mm and its steel ring 150/120: the bulk of J_p
    frp = 1600 * math.pi / 32 * (0.19 ** 4 - 0.15 ** 4) * 0.14
    ring = 7850 * math.pi / 32 * (0.15 ** 4 - 0.12 ** 4) * 0.14
    assert frp + ring < j < frp + ring + 0.025
