"""Windage and gas conduction in a rarefied chamber, the coil nodes, temperature-dependent losses."""
import math
from dataclasses import replace

import numpy as np
import pytest

from twin.errors import InputError
from twin.thermal import cycle as C
from twin.thermal import losses as L
from twin.thermal.network import build_network
from twin.thermal.params import load_thermal_rig

RIG = "scenarios/rigs/reference.toml"


def _at(trig, p):
    return replace(trig, thermal=replace(trig.thermal, chamber_pressure_pa=p))


def test_free_molecular_limits():
    """At 1e-3 Pa (mean free path ~7 m) the shear is the free-molecular tau = a p u / sqrt(2 pi R T) and the
    gas conductance the Knudsen h = a_e (g+1)/(g-1) sqrt(R / (8 pi T)) p, about 1.2 a_e W/(m^2 K Pa) for air."""
    trig = _at(load_thermal_rig(RIG), 1e-3)
    tp = trig.thermal
    kw, kg = L.windage_coefficients(tp, tp.rotor_nodes)
    r = tp.rotor_nodes[-1]                                     # the specimen
    rs = 8.314462618 / tp.gas_molar_mass_kg_per_mol
    t = tp.ambient_c + 273.15
    a = tp.gas_accommodation
    length = r.z_to_m - r.z_from_m
    rr, rf = r.radiating_diameter_m / 2, r.face_outer_diameter_m / 2
    w = 30000 * math.pi / 30
    p_fm = a * 1e-3 / math.sqrt(2 * math.pi * rs * t) * w * w * (2 * math.pi * rr * length * rr ** 2
                                                                  + r.face_area_m2 * rf ** 2 / 2)
    assert kw[-1] * w * w == pytest.approx(p_fm, rel=5e-4)       # the Couette term in series adds 1.4e-4
    a_e = a * a / (2 * a - a * a)
    h = a_e * 1e-3 * 6.0 * math.sqrt(rs / (8 * math.pi * t))
    assert kg[-1] == pytest.approx(h * (2 * math.pi * rr * length + r.face_area_m2), rel=1e-4)
    assert 1.1 < 6.0 * math.sqrt(rs / (8 * math.pi * t)) < 1.25
    # specimen at 30,000 rpm (298 m/s): ~10 W of windage per Pa in the free-molecular regime
    assert 5.0 < kw[-1] * w * w / 1e-3 < 20.0


def test_the_continuum_limit_and_perfect_vacuum():
    trig = load_thermal_rig(RIG)
    kw0, kg0 = L.windage_coefficients(trig.thermal, trig.thermal.rotor_nodes)
    assert not kw0.any() and not kg0.any()
    # the AMB gap (0.4 mm) at 1e5 Pa (Kn = 1.7e-4; outside the rig's range, the function's limit): the
    # continuum k / g and the laminar Couette shear mu u / g
    tp = _at(trig, 1e5).thermal
    kw, kg = L.windage_coefficients(tp, tp.rotor_nodes)
    r = tp.rotor_nodes[1]
    length = r.z_to_m - r.z_from_m
    area = math.pi * r.radiating_diameter_m * length + r.face_area_m2
    assert kg[1] == pytest.approx(tp.gas_conductivity_w_per_m_k / r.radial_gap_m * area, rel=2e-3)
    rr = r.radiating_diameter_m / 2
    rf = (r.face_outer_diameter_m or r.radiating_diameter_m) / 2
    couette = tp.gas_viscosity_pa_s / r.radial_gap_m * (2 * math.pi * rr * length * rr ** 2 + r.face_area_m2 * rf ** 2 / 2)
    assert kw[1] == pytest.approx(couette, rel=2e-3)
    # at 100 Pa (Kn = 0.17 across that gap) Sherman's interpolation: between the two limits
    tp = _at(trig, 100.0).thermal
    kg100 = L.windage_coefficients(tp, tp.rotor_nodes)[1][1]
    assert 0.4 * kg[1] < kg100 < 0.8 * kg[1]


def test_the_pressure_is_validated(tmp_path):
    text = open(RIG).read().replace("chamber_pressure_pa = 0.0", "chamber_pressure_pa = 500.0")
    p = tmp_path / "rig.toml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_thermal_rig(p)
    msg = str(e.value)
    assert "thermal.chamber_pressure_pa" in msg and "100" in msg and str(p) in msg


def test_gas_cools_the_rotor_and_windage_heats_it():
    """The steady upper position falls with the pressure (gas conduction across the 0.4 mm AMB gaps
    outweighs the windage there); the windage on the rotor grows ~ p while free-molecular."""
    trig = load_thermal_rig(RIG)
    cyc = C.CycleTimes.paper(1.0, 12.0)
    temps = []
    for p in (0.0, 0.01, 1.0):
        s = _at(trig, p)
        temps.append(C.steady_upper_c(build_network(s), L.loss_model(s, 2.4), cyc))
    assert temps[0] - 0.5 < temps[1] <= temps[0] + 1e-9 and temps[2] < temps[1] - 3.0


def test_the_coils_warm_with_the_bias():
    """Paper Fig. A4: the AMB stator (coil) temperatures rise with I_B."""
    trig = load_thermal_rig(RIG)
    net = build_network(trig)
    cyc = C.CycleTimes.paper(2.0, 2.0)
    t24, _ = C.steady_with_feedback(net, L.loss_model(trig, 2.4), cyc)
    t35, _ = C.steady_with_feedback(net, L.loss_model(trig, 3.5), cyc)
    for n in ("coil_amb_upper", "coil_amb_lower"):
        k = net.index(n)
        assert t35[k] - t24[k] > 3.0
        assert t24[k] > t24[net.index("stator_" + n[5:])]


def test_temperature_dependent_losses():
    trig = load_thermal_rig(RIG)
    m = L.loss_model(trig, 2.4)
    w = 30000 * math.pi / 30
    i = L.COMPONENTS.index
    temps = np.full(len(L.COMPONENTS), 20.0)
    base = m.components_w(w, 0.0)
    temps[:] = 70.0
    hot = m.at_temperatures(temps).components_w(w, 0.0)
    lp = trig.losses
    assert hot[i("amb_copper_upper")] / base[i("amb_copper_upper")] == pytest.approx(
        1 + 50 * lp.copper_resistance_temp_coeff_per_k, rel=1e-12)
    assert hot[i("pmsm_rotor")] / base[i("pmsm_rotor")] == pytest.approx(
        (1 + 50 * lp.magnet_remanence_temp_coeff_per_k) ** 2, rel=1e-12)
    # AMB rotor: eddy ~ sigma (less the sheet skin effect), excess ~ sqrt(sigma), hysteresis held
    h0, e0, x0, _ = m.amb_rotor_parts_w(w, 0)
    h1, e1, x1, _ = m.at_temperatures(temps).amb_rotor_parts_w(w, 0)
    s = 1 / (1 + 50 * lp.lamination_resistivity_temp_coeff_per_k)
    assert h1 == pytest.approx(h0, rel=1e-12)
    assert x1 / x0 == pytest.approx(math.sqrt(s), rel=1e-12)
    assert s < e1 / e0 < 1.0
    assert 0.01 < 1 - hot[i("amb_rotor_upper")] / base[i("amb_rotor_upper")] < 0.1   # more than 1 %
