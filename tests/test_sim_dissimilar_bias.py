"""A parameter set with a different bias in each bearing (``lower_bias_current_a``): the simulator runs each
bearing at its own bias, in its force, its coils, its reference stiffness and its bias amplifier."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from twin.analysis.linear import mechanics
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.magnetics.coil import bias_flux_linkage_v_s
from twin.magnetics.linearise import amb_ideal_current_gain_n_per_a, amb_linearisation
from twin.sim import kernel as kn
from twin.sim import model as mdl
from twin.sim.runner import make_block, make_data

ROOT = Path(__file__).resolve().parents[1]
SET = ROOT / "firmware_model" / "params" / "opt_ff_ib_u1p8_l2p8_notch_off.toml"
UPPER, LOWER = 1.8, 2.8


@pytest.fixture(scope="module")
def rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")


def _scenario(faults=()):
    """The smoke scenario (levitation at standstill) with the dissimilar set, noise and unbalance off."""
    scn = load_scenario(ROOT / "scenarios" / "smoke.toml")
    return dataclasses.replace(scn, controller=SET, switches=(), noise=False, log="off", faults=tuple(faults))


def test_model_takes_each_bearings_constants_at_its_own_bias(rig):
    m = mdl.compile_model(rig, _scenario())
    assert m.set_bias_a.tolist() == [[UPPER, LOWER]]
    k_u, k_l = (amb_linearisation(rig.amb, ib)[1] for ib in (UPPER, LOWER))
    np.testing.assert_allclose(m.bank_k_ref[0], [k_u, k_l], rtol=1e-12)
    assert m.set_coil_l_h[0, 0] != m.set_coil_l_h[0, 1] and m.set_coil_kind[0, 0] != m.set_coil_kind[0, 1]
    # the speed cells carry each bearing's k_x: e^{lambda dt} of the mechanics linearised per bearing, built
    # independently (springs added on the full FE model before its reduction, twin.analysis.linear)
    mech = mechanics(rig, with_stator=True, bias_current_a=(UPPER, LOWER), include_pmsm=True, reduced=True,
                     residual=False)
    c = 40
    w = c * m.cell_width_rad_s
    eig = np.linalg.eigvals(mech.state_matrix(w))
    lam = np.exp(eig * m.dt_s)
    kept = m.cell_lam_re[c] + 1j * m.cell_lam_im[c]
    kept = kept[kept != 0]
    assert len(kept) == np.sum(eig.imag >= 0)
    for z in kept:
        assert np.min(np.abs(lam - z)) < 1e-9


def test_one_tick_force_and_coil_decay_per_bearing(rig):
    """From rest at the centre with the same control current in every coil and the controller's duty 0:
    each coil decays as ``I0 e^{-dt R / L_b}`` with its bearing's own inductance, and the force of each
    bearing is ``k_i(I_B,b)`` times its mean current: the lower bearing's is ``2.8 / 1.8`` of the upper's
    (the textbook ``k_i = 4 k I_B / g0^2``), not equal as with one bias."""
    m = mdl.compile_model(rig, _scenario())
    d = make_data(m, 1)
    i0 = 0.05
    d.coil_i[:] = i0
    out = make_block(m, 1, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, 1, True, out)
    assert np.all(out.log_duty[0] == 0)
    r = rig.amb.control_coil_resistance_ohm
    for ch in range(4):
        l_h = m.set_coil_l_h[0, ch // 2]
        assert d.coil_i[ch] == pytest.approx(i0 * math.exp(-m.dt_s * r / l_h), rel=1e-12)
    mean = d.cycle[:4]
    f = d.u[mdl.U_AMB:mdl.U_AMB + 4]          # the rotor is at the centre: the remainder is the force itself
    for ch in range(4):
        k_i = amb_linearisation(rig.amb, (UPPER, LOWER)[ch // 2])[0]
        assert f[ch] == pytest.approx(k_i * mean[ch], rel=2e-3), ch
    ratio = (f[2] / mean[2]) / (f[0] / mean[0])
    ideal = amb_ideal_current_gain_n_per_a(rig.amb, LOWER) / amb_ideal_current_gain_n_per_a(rig.amb, UPPER)
    assert ideal == pytest.approx(LOWER / UPPER)
    assert ratio == pytest.approx(ideal, rel=0.03)


def test_levitation_logs_each_bias_and_a_trip_slews_each_bearing_from_its_own(rig):
    """Levitated at standstill, then tripped (controller_off): each bias winding discharges from its own bias
    at -U (closed form with its chord inductance), and comes back to it at the restart."""
    from tests.test_sim_amplifier import _bias_closed_form
    from twin.inputs.scenario import Fault
    dt = 25e-6
    t0, dur = 0.1, 0.02
    scn = _scenario([Fault(kind="controller_off", at_time_s=t0, duration_s=dur)])
    m = mdl.compile_model(rig, scn)
    d = make_data(m, 1)
    n = int(round((t0 + dur + 0.01) / dt))
    out = make_block(m, n, log_on=True, shapes_per_block=1, meter=True)
    kn.run_ticks(m, d, n, True, out)
    k0, k1 = int(round(t0 / dt)), int(round((t0 + dur) / dt))
    ib = out.log_speed[:n, 1:3]
    assert np.all(ib[:k0] == [UPPER, LOWER])
    assert np.all(out.meter[:k0 // 8, 9:11] == [UPPER, LOWER])
    # levitated: no current beyond its own bearing's bias before the trip
    assert np.abs(out.log_f[:k0, 1, :2]).max() < UPPER and np.abs(out.log_f[:k0, 1, 2:]).max() < LOWER
    u, r = m.supply_v, rig.amb.bias_coil_resistance_ohm
    psi = lambda i: bias_flux_linkage_v_s(rig.amb, i)  # noqa: E731
    for b, i_b in enumerate((UPPER, LOWER)):
        t = (np.arange(k0, k1) - k0) * dt
        exact, _, _ = _bias_closed_form(t, i_b, 0.0, u, r, psi)
        np.testing.assert_allclose(ib[k0:k1, b], exact, atol=1e-9)
        t = (np.arange(k1, n) - k1) * dt
        exact, t_end, _ = _bias_closed_form(t, 0.0, i_b, u, r, psi)
        np.testing.assert_allclose(ib[k1:n, b], exact, atol=1e-9)
        assert ib[n - 1, b] == i_b
