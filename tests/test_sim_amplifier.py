"""Amplifier trip and restart (controller_off), and the bias amplifier's slew at a controller switch."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.kernel import make_state
from twin.magnetics.coil import bias_flux_linkage_v_s
from twin.magnetics.linearise import amb_linearisation
from twin.analysis.linear import mechanics
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.sim import kernel as kn
from twin.sim import state
from twin.sim import model as mdl
from twin.sim import parts
from twin.sim.runner import make_block, make_data

ROOT = Path(__file__).resolve().parents[1]
DT = 25e-6


@pytest.fixture(scope="module")
def rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")


def _bias_closed_form(t, i0, i1, u, r, psi):
    """Voltage-limited slew of the bias winding: ``L I' = +-U - R I`` with the chord inductance, clipped at i1."""
    l_chord = (psi(i0) - psi(i1)) / (i0 - i1)
    tau = l_chord / r
    iss = math.copysign(u, i1 - i0) / r
    i = iss + (i0 - iss) * np.exp(-t / tau)
    t_end = tau * math.log((i0 - iss) / (i1 - iss))
    return np.where(t < t_end, i, i1), t_end, tau


def test_trip_coil_follows_the_freewheel_closed_form():
    """A tripped H-bridge: ``-sign(I) U`` across the coil until the current is 0, then it stays 0."""
    r, l_h, u, i0 = 0.4, 14e-3, 54.0, 3.0
    tau = l_h / r
    t0 = tau * math.log(1 + r * i0 / u)   # closed-form zero crossing, 0.76 ms
    i, y = i0, i0
    ts, cur, means = [], [], []
    charge = 0.0
    for k in range(60):
        i_new, i_mean, u_mean, y = parts.trip_coil(i, y, 0.0, u, r, l_h, DT, 1 / (2 * np.pi * 5.6e3))
        charge += i_mean * DT
        i = i_new
        ts.append((k + 1) * DT)
        cur.append(i)
        assert u_mean == pytest.approx(-u * min(DT, max(t0 - k * DT, 0.0)) / DT, abs=1e-9)
    ts, cur = np.array(ts), np.array(cur)
    exact = np.where(ts < t0, -u / r + (i0 + u / r) * np.exp(-ts / tau), 0.0)
    np.testing.assert_allclose(cur, exact, atol=1e-12)
    # charge through the coil: the integral of the closed form up to t0
    q = -u / r * t0 + (i0 + u / r) * tau * (1 - math.exp(-t0 / tau))
    assert charge == pytest.approx(q, rel=1e-9)
    assert cur[-1] == 0.0 and i == 0.0


@pytest.fixture(scope="module")
def trip_run(rig):
    """controller_off at 15,000 rpm for 0.15 s, then a restart; 0.3 s in all."""
    scn = load_scenario(ROOT / "scenarios" / "faults" / "controller_off.toml")
    scn = dataclasses.replace(scn, segments=(dataclasses.replace(scn.segments[0], duration_s=0.3),),
                              faults=(dataclasses.replace(scn.faults[0], at_time_s=0.05, duration_s=0.15),))
    m = mdl.compile_model(rig, scn)
    d = make_data(m, scn.seed)
    t0, t1 = int(m.fault_tick0[0]), int(m.fault_tick1[0])
    out = make_block(m, t1, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, t1, True, out)
    first = dict(i_b=out.log_speed[:t1, 1].copy(), ic=out.log_f[:t1, state.LF_IC].copy(),
                 defl=out.log_defl[:t1].copy(), fw_state=d.fw_state.copy(), fw_fstate=d.fw_fstate.copy(),
                 contacts=d.counts[state.K_CON_ON:state.K_CON_ON + 3].copy())
    n2 = int(round(0.3 / DT)) - t1
    out2 = make_block(m, n2, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, n2, True, out2)
    return m, t0, t1, first, out2


def test_trip_decays_bias_and_control_currents_and_drops_the_rotor(rig, trip_run):
    m, t0, t1, first, _ = trip_run
    ib0 = m.set_bias_a[0, 0]
    assert m.set_bias_a[0, 1] == ib0
    i_b = first["i_b"]
    assert np.all(i_b[:t0] == ib0)
    # the bias winding discharges into the DC link: closed form with the chord inductance psi_B(I_B)/I_B
    t = (np.arange(t0, t1) - t0) * DT
    exact, t_end, tau = _bias_closed_form(t, ib0, 0.0, m.supply_v, rig.amb.bias_coil_resistance_ohm,
                                          lambda i: bias_flux_linkage_v_s(rig.amb, i))
    np.testing.assert_allclose(i_b[t0:t1], exact, atol=1e-9)
    assert 1.5e-3 < t_end < 3e-3 and 0.02 < tau < 0.05   # 2.2 ms from 4.3 A; tau_B = 33 ms
    # control currents: 0 within t_0 = tau_c ln(1 + R |I_c| / U) (< 0.5 ms for |I_c| < 1.5 A; back-EMF aside)
    ic = first["ic"]
    assert np.abs(ic[t0]).max() > 0.05            # the loop was working against the unbalance
    assert np.all(ic[t0 + 40:t1] == 0.0)          # 1 ms after the trip
    # the rotor falls into the catchers and the touchdown bearings hold it near their clearance
    assert first["contacts"][0] > 0 and first["contacts"][1] > 0
    r_td = np.hypot(first["defl"][:, 0], first["defl"][:, 1])
    assert r_td.max() < rig.touchdown_gaps_m["touchdown_upper"] + 20e-6


def test_restart_starts_from_the_reset_state_and_ramps_the_bias_up(rig, trip_run):
    m, t0, t1, first, out2 = trip_run
    # held in reset while tripped: at the restart the state is a freshly reset controller's
    assert np.array_equal(first["fw_state"], make_state())
    assert not np.any(first["fw_fstate"])
    # the bias comes back at +U: closed form from 0 A
    n = 400
    t = np.arange(n) * DT
    exact, t_end, _ = _bias_closed_form(t, 0.0, m.set_bias_a[0, 0], m.supply_v, rig.amb.bias_coil_resistance_ohm,
                                        lambda i: bias_flux_linkage_v_s(rig.amb, i))
    np.testing.assert_allclose(out2.log_speed[:n, 1], exact, atol=1e-9)
    assert t_end < 3e-3


def test_bias_switch_slews_and_the_speed_cells_follow_the_bias(rig):
    """7.6 A -> 4.3 A at 6,000 rpm: the bias winding slews at -U (1.5 ms), and the cells in use after the
    switch carry k_ref = k_x(4.3 A): their modal update equals a fresh diagonalisation of that mechanics."""
    scn = load_scenario(ROOT / "scenarios" / "runup_0_30k.toml")
    w0, w1 = 5900 * np.pi / 30, 6100 * np.pi / 30
    seg = dataclasses.replace(scn.segments[0], duration_s=0.1, omega0_rad_s=w0, omega1_rad_s=w1)
    scn = dataclasses.replace(scn, segments=(seg,), log="off")
    m = mdl.compile_model(rig, scn)
    biases = m.set_bias_a
    assert biases.tolist() == [[7.6, 7.6], [4.3, 4.3]]
    for s, (ib, _) in enumerate(biases):
        assert m.bank_k_ref[m.set_bank[s]] == pytest.approx([amb_linearisation(rig.amb, ib)[1]] * 2, rel=1e-12)
    d = make_data(m, scn.seed)
    n = int(round(0.1 / DT))
    out = make_block(m, n, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, n, True, out)
    t_sw = int(m.sw_tick[0])
    i_b = out.log_speed[:n, 1]
    assert np.all(i_b[:t_sw] == 7.6)
    t = (np.arange(t_sw, n) - t_sw) * DT
    exact, t_end, _ = _bias_closed_form(t, 7.6, 4.3, m.supply_v, rig.amb.bias_coil_resistance_ohm,
                                        lambda i: bias_flux_linkage_v_s(rig.amb, i))
    np.testing.assert_allclose(i_b[t_sw:], exact, atol=1e-9)
    assert 1e-3 < t_end < 2.5e-3 and i_b[-1] == 4.3
    # the run ends in the 4.3 A bank
    b = m.set_bank[1]
    assert m.bank_first[b] <= d.cell[0] < m.bank_first[b] + m.bank_n[b]
    # that bank's cell at 6,100 rpm vs e^{lambda dt} of the mechanics with k_x(4.3 A), built independently
    c = int(round(w1 / m.cell_width_rad_s))
    g = m.bank_first[b] + c - m.bank_lo[b]
    mech = mechanics(rig, with_stator=True, amb_spring_n_per_m=amb_linearisation(rig.amb, 4.3)[1],
                     include_pmsm=True, reduced=True, residual=False)
    lam = np.exp(np.linalg.eigvals(mech.state_matrix(c * m.cell_width_rad_s)) * DT)  # conjugates included
    kept = m.cell_lam_re[g] + 1j * m.cell_lam_im[g]
    kept = kept[kept != 0]
    eig = np.linalg.eigvals(mech.state_matrix(c * m.cell_width_rad_s))
    assert len(kept) == np.sum(eig.imag >= 0)   # one per conjugate pair, every real one
    for z in kept:
        assert np.min(np.abs(lam - z)) < 1e-9
