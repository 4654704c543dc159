"""Thermal network and cycle integration against independent references."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twin.thermal import cycle as C
from twin.thermal.losses import loss_model
from twin.thermal.network import SIGMA, build_network, concentric_cylinders_k
from twin.thermal.params import load_thermal_rig

RIG = "scenarios/rigs/reference.toml"


@pytest.fixture(scope="module")
def setup():
    trig = load_thermal_rig(RIG)
    return trig, build_network(trig), loss_model(trig, 2.4)


def _radiosity_exchange(a1, a2, e1, e2, t1, t2):
    """Net exchange of a cylinder inside a cylinder by the radiosity network (view factors F11 = 0,
    F12 = 1, F21 = A1/A2, F22 = 1 - A1/A2), solved for the radiosities J1, J2."""
    eb1, eb2 = SIGMA * t1 ** 4, SIGMA * t2 ** 4
    f21 = a1 / a2
    f22 = 1 - f21
    # surface i: (Eb_i - J_i) e_i/(1 - e_i) = J_i - sum_j F_ij J_j  (net flux leaving per area)
    m = np.array([[e1 / (1 - e1) + 1.0, -1.0],
                  [-f21, e2 / (1 - e2) + 1 - f22]])
    rhs = np.array([e1 / (1 - e1) * eb1, e2 / (1 - e2) * eb2])
    j1, j2 = np.linalg.solve(m, rhs)
    return a1 * e1 / (1 - e1) * (eb1 - j1)


@pytest.mark.parametrize("d1,d2,e1,e2", [(0.1, 0.1008, 0.4, 0.7), (0.048, 0.05, 0.3, 0.9), (0.19, 0.6, 0.9, 0.8)])
def test_concentric_cylinder_radiation_against_the_radiosity_network(d1, d2, e1, e2):
    length = 0.04
    a1, a2 = math.pi * d1 * length, math.pi * d2 * length
    t1, t2 = 370.0, 300.0
    q = concentric_cylinders_k(a1, a2, e1, e2) * (t1 ** 4 - t2 ** 4)
    assert q == pytest.approx(_radiosity_exchange(a1, a2, e1, e2, t1, t2), rel=1e-12)


def test_the_network_uses_the_exchange_formula_and_the_rig_masses(setup):
    trig, net, _ = setup
    r = trig.thermal.rotor_nodes[1]          # upper AMB stack, faces the upper AMB stator
    tp = trig.thermal
    length = r.z_to_m - r.z_from_m
    a1 = math.pi * r.radiating_diameter_m * length
    a2 = math.pi * (r.radiating_diameter_m + 2 * r.radial_gap_m) * length
    eps = r.emissivity if r.emissivity is not None else tp.rotor_emissivity
    k_cyl = _radiosity_exchange(a1, a2, eps, tp.stator_emissivity, 2.0, 1.0) / 15
    k_face = _radiosity_exchange(r.face_area_m2, r.face_area_m2, eps, tp.stator_emissivity, 2.0, 1.0) / 15
    fv = tp.stator_nodes[0].coil_view_fraction
    to_stator = (net.rad_i == 1) & (net.rad_j == net.index("stator_amb_upper"))
    to_coil = (net.rad_i == 1) & (net.rad_j == net.index("coil_amb_upper"))
    assert net.rad_k[to_stator].sum() == pytest.approx((1 - fv) * k_cyl + k_face, rel=1e-12)
    assert net.rad_k[to_coil].sum() == pytest.approx(fv * k_cyl, rel=1e-12)
    assert 0 < fv < 1
    # lamination stack 100/48 mm x 40 mm SiFe on the 48 mm steel shaft
    m = (7650 * math.pi / 4 * (0.1 ** 2 - 0.048 ** 2) + 7850 * math.pi / 4 * 0.048 ** 2) * 0.04
    assert net.capacity_j_per_k[1] == pytest.approx(m * r.specific_heat_j_per_kg_k, rel=1e-9)
    # shaft conduction between the first two lump centres: 48 mm steel over 0.045 + 0.02 m
    g = 45.0 * math.pi / 4 * 0.048 ** 2 / (0.045 + 0.02)
    assert net.conductance_w_per_k[0, 1] == pytest.approx(g, rel=1e-9)


def _python_heat_out(net, t):
    """Heat leaving the network (W) at temperatures t (K), written out independently of the kernel."""
    out = float(np.sum(net.boundary_w_per_k * (t - net.boundary_k)))
    for i, j, k in zip(net.rad_i, net.rad_j, net.rad_k):
        if j < 0:
            out += k * (t[i] ** 4 - net.containment_k ** 4)
    return out


def test_energy_balance_of_a_cycle(setup):
    trig, net, model = setup
    cyc = C.CycleTimes.paper(2.0, 2.0)
    pa, pb, dt = C.resolved_steps(net, model, cyc.segments(), 0.5)
    t = np.full(net.n, 330.0)
    t[-4:] = 300.0
    temps = [t]
    for k in range(dt.size):
        t = C.integrate(net, t, (pa[k:k + 1], pb[k:k + 1], dt[k:k + 1]), 1)[0][1]
        temps.append(t)
    temps = np.array(temps)
    e_in = float(np.sum(0.5 * (pa + pb).sum(axis=1) * dt))
    q = np.array([_python_heat_out(net, x) for x in temps])
    e_out = float(np.sum(0.5 * (q[:-1] + q[1:]) * dt))
    stored = float(net.capacity_j_per_k @ (temps[-1] - temps[0]))
    assert abs(e_in - e_out - stored) / e_in < 1e-6
    # and the loss integral is the loss model's over the speed profile (midpoint rule at 0.5 s)
    exact = sum(dur * C.segment_mean_components(model, dur, a, b).sum() for dur, a, b in cyc.segments())
    assert e_in == pytest.approx(exact, rel=2e-4)


def test_the_integrator_against_scipy_radau(setup):
    trig, net, model = setup
    cyc = C.CycleTimes.paper(2.0, 2.0)
    pa, pb, dt = C.resolved_steps(net, model, cyc.segments(), 1.0)
    t0 = np.full(net.n, net.ambient_k)
    ours = C.integrate(net, t0, (pa, pb, dt), 4)[0][-1]
    g, gb, tb = net.conductance_w_per_k, net.boundary_w_per_k, net.boundary_k

    def rhs(_t, x, p):
        q = gb * (x - tb) + (np.diag(g.sum(axis=1)) - g) @ x
        for i, j, k in zip(net.rad_i, net.rad_j, net.rad_k):
            tj = net.containment_k if j < 0 else x[j]
            f = k * (x[i] ** 4 - tj ** 4)
            q[i] += f
            if j >= 0:
                q[j] -= f
        return (p - q) / net.capacity_j_per_k

    x = t0.copy()
    x0 = t0.copy()
    for _ in range(4):
        for k in range(dt.size):
            x = solve_ivp(rhs, (0, dt[k]), x, method="Radau", rtol=1e-10, atol=1e-9, args=(pa[k],)).y[:, -1]
    print(np.max(np.abs(ours - x)), ours - x0)
    assert np.max(np.abs(ours - x)) < 2e-4


def test_periodic_steady_state_newton_against_cycles_until_they_repeat(setup):
    trig, net, model = setup
    cyc = C.CycleTimes.paper(1.0, 12.0)
    steps = C.averaged_steps(net, C.cycle_mean_components(model, cyc), cyc, 4)
    t_newton, iters = C.periodic_steady_state(net, steps, np.full(net.n, net.ambient_k + 5.0))
    t_brute, n = C.integrate_until_repeat(net, steps, np.full(net.n, net.ambient_k), tol_k=1e-9)
    print(iters, n, np.max(np.abs(t_newton - t_brute)))
    assert iters <= 10 and n > 1000
    assert np.max(np.abs(t_newton - t_brute)) < 1e-5   # brute force stops at 1e-9 K per cycle


def test_cycle_averaging_against_the_time_resolved_losses(setup):
    """The cycle-mean losses change the periodic steady state by less than 0.05 K (measured: ~0.01 K)."""
    trig, net, model = setup
    for cyc in (C.CycleTimes.paper(2.0, 2.0), C.CycleTimes.paper(1.0, 12.0)):
        avg = C.periodic_steady_state(net, C.averaged_steps(net, C.cycle_mean_components(model, cyc), cyc, 4))[0]
        res = C.periodic_steady_state(net, C.resolved_steps(net, model, cyc.segments(), 0.5))[0]
        print(avg[net.upper] - res[net.upper])
        assert abs(avg[net.upper] - res[net.upper]) < 0.05
