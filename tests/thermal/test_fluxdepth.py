"""The flux-depth AMB rotor loss model against closed forms (a single rotating harmonic in a laminated
cylinder, flux conservation in the yoke, the sheet skin factor's limits) and the paper's Section 4 level."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from twin.thermal import fluxdepth as F
from twin.thermal import losses as L
from twin.thermal.params import load_thermal_rig

RIG = "scenarios/rigs/reference.toml"


def _lp(alpha):
    return SimpleNamespace(steinmetz_kh_w_per_kg=0.02, steinmetz_alpha=alpha, eddy_kc_w_per_kg=5.3e-5,
                           excess_ke_w_per_kg=3e-4, amb_rotor_loss_factor=1.0, lamination_thickness_m=1e-6,
                           lamination_conductivity_s_per_m=2e6, shaft_conductivity_s_per_m=4e6,
                           shaft_relative_permeability=300.0)


@pytest.mark.parametrize("n,alpha", [(2, 2.0), (6, 1.8), (22, 1.6)])
def test_a_single_rotating_harmonic_in_a_laminated_cylinder(n, alpha):
    """Surface B_r = B cos(n theta) on a cylinder (no screening shaft): both components B (r/R)^(n-1) at
    n f_rot, so the depth integrals are closed forms: int rho^(a (n-1) + 1) d rho = 1 / (a (n-1) + 2)."""
    lp = _lp(alpha)
    nsamp = 2048
    amps = np.zeros(nsamp // 2 + 1, dtype=complex)
    b, R, ri, length, rho_m = 0.4, 0.05, 1e-4, 0.024, 7650.0
    amps[n] = b
    d = F.harmonics_loss(amps, lp, outer_radius_m=R, inner_radius_m=ri, length_m=length, density_kg_m3=rho_m,
                         mu_r_lam=3000.0, screened=False)
    vol = rho_m * length * 2 * math.pi * R ** 2        # kg per unit of int p rho d rho
    f = 500.0                                          # f_rot (30,000 rpm): the harmonic at n f
    ex = lambda a: (1 - (ri / R) ** (a * (n - 1) + 2)) / (a * (n - 1) + 2)   # noqa: E731
    h, e, x, s = d.parts_w(f)
    assert h == pytest.approx(lp.steinmetz_kh_w_per_kg * n * f * b ** alpha * vol * ex(alpha), rel=2e-3)
    assert x == pytest.approx(lp.excess_ke_w_per_kg * (n * f * b) ** 1.5 * vol * ex(1.5), rel=5e-3)
    assert e == pytest.approx(lp.eddy_kc_w_per_kg * (n * f * b) ** 2 * vol * ex(2.0), rel=1e-6)
    assert s == 0.0


def test_the_screened_yoke_carries_the_pole_flux_round():
    """With the shaft screening (B_r = 0 at r_i) the circumferential flux through a radial section at a zero
    of B_r is half the radial flux entering under one half-wave, R B / n, for every order: int g_t d rho = 1/n."""
    rho_i = 0.48
    for n in (2, 6, 10, 30):
        x, w = np.polynomial.legendre.leggauss(200)
        rho = 0.5 * (1 + rho_i) + 0.5 * (1 - rho_i) * x
        gr, gt = F.depth_profiles(np.array([n]), rho, rho_i, True)
        assert float(gt[:, 0] @ w) * 0.5 * (1 - rho_i) == pytest.approx(1.0 / n, rel=1e-10)
        g_end = F.depth_profiles(np.array([n]), np.array([rho_i, 1.0]), rho_i, True)
        assert g_end[0][0, 0] == pytest.approx(0.0, abs=1e-12) and g_end[0][1, 0] == pytest.approx(1.0)
        # eddy depth integral (g_r^2 + g_t^2)/2 in closed form: (1 + beta) / (2 n (1 - beta))
        beta = rho_i ** (2 * n)
        num = float(((gr[:, 0] ** 2 + gt[:, 0] ** 2) / 2 * rho) @ w) * 0.5 * (1 - rho_i)
        assert num == pytest.approx((1 + beta) / (2 * n * (1 - beta)), rel=1e-9)


def test_the_sheet_skin_factor_limits():
    assert F.lamination_skin_factor(np.array([1e-2]))[0] == pytest.approx(1.0, abs=1e-6)
    assert F.lamination_skin_factor(np.array([40.0]))[0] == pytest.approx(3 / 40.0, rel=1e-9)
    # small xi: F = 1 - xi^4 / 630 + ... (the series: (x^3/3 + x^7/2520) / (x^2 + x^6/360) x 3/x)
    assert F.lamination_skin_factor(np.array([0.3]))[0] == pytest.approx(1 - 0.3 ** 4 / 630, rel=1e-7)


def test_the_reference_rig_level_and_the_uncalibrated_steady_state():
    """The flux-depth loss at 2.4 A is some 7 x below the pole-face waveform on the whole stack, and without
    calibration (factor 1.5, the middle of docs/physics.md's 1.3-2) the steady state of the paper's Fig. 16 cycle
    (t30k 1 s, t15k 12 s) lies within 20 K of the paper's 91.5 C."""
    import json

    from twin.thermal import calibration as K
    from twin.thermal import cycle as C
    from twin.thermal.network import build_network
    trig = load_thermal_rig(RIG)
    # every calibrated value back at its value before calibration (the shipped report's "before")
    rep = json.loads(open("scenarios/calibration/thermal_section4.calibration.json").read())
    for t in rep["tunables"]:
        trig = K.set_value(trig, t["tunable"], t["before"])
    assert trig.losses.amb_rotor_loss_factor == 1.5
    m = L.loss_model(trig, 2.4)
    w30 = 30000 * math.pi / 30
    depth = sum(m.amb_rotor_parts_w(w30, 0))
    surface = L.amb_rotor_loss_w(m.amb_upper_1hz, 500.0, m.lam_mass_upper_kg, 1.5)
    assert 5.0 < surface / depth < 10.0
    assert 10.0 < depth < 30.0
    t = C.steady_upper_c(build_network(trig), m, C.CycleTimes.paper(1.0, 12.0))
    assert abs(t - 91.5) < 20.0          # measured: 82.4 C
