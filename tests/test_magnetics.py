"""Tests of twin.magnetics against closed forms (docs/physics.md 1, paper Eqs. 2-6)."""
import math

import numpy as np
import pytest

from twin.errors import InputError
from twin.magnetics.coil import coil_back_emf_constant_v_s_per_m, coil_inductance_h
from twin.magnetics.linearise import amb_force_constant_n_m2_per_a2, amb_ideal_current_gain_n_per_a, amb_ideal_stiffness_n_per_m, amb_linearisation, amb_max_force_n, amb_max_force_saturated_n, amb_max_force_unsaturated_n, amb_network_stiffness_n_per_m
from twin.magnetics.network import amb_flux_linkage, amb_force, amb_force_converged, amb_force_pair, amb_pole_flux_density
from twin.magnetics.spec import AMB_NPARAM, MU0, AmbSpec, compile_amb
from twin.magnetics.pmsm import PmsmSpec, pmsm_airgap_flux_density_t, pmsm_negative_stiffness_n_per_m
from twin.tomlread import Table

G0 = 0.4e-3
A = 6e-4
N = 90.0
ALPHA = math.pi / 8


def ideal() -> AmbSpec:
    """No iron, no saturation, no derating."""
    return AmbSpec(air_gap_m=G0, pole_area_m2=A, turns_per_horseshoe=N, pole_half_angle_rad=ALPHA,
                   iron_path_length_m=0.0, iron_relative_permeability=1.0,
                   saturation_flux_density_t=math.inf, force_derating=1.0,
                   control_coil_resistance_ohm=0.4)


K = MU0 * N ** 2 * A * math.cos(ALPHA) / 4.0


def test_force_constant_matches_physics_table():
    assert amb_force_constant_n_m2_per_a2(ideal()) == pytest.approx(1.41e-6, rel=2e-3)
    assert compile_amb(ideal()).shape == (AMB_NPARAM,)


@pytest.mark.parametrize("ic", [-4.0, -1.3, 0.0, 0.7, 2.5, 4.0])
def test_ideal_force_at_centre_is_two_horseshoe_closed_form(ic):
    p = compile_amb(ideal())
    ib = 4.0
    fx, fy, bmax = amb_force(p, 0.0, 0.0, ic, 0.0, ib)
    expected = K * ((ib + ic) ** 2 - (ib - ic) ** 2) / G0 ** 2
    assert fx == pytest.approx(expected, rel=1e-12, abs=1e-9)
    assert abs(fy) < 1e-9
    assert bmax == pytest.approx(MU0 * N * (ib + abs(ic)) / (2 * G0), rel=1e-12)


@pytest.mark.parametrize("ib", [1.0, 2.4, 4.3, 8.0])
def test_ideal_linearisation_closed_forms(ib):
    s = ideal()
    k_i, k_x = amb_linearisation(s, ib)
    assert k_i == pytest.approx(4 * K * ib / G0 ** 2, rel=1e-4)
    assert k_i == pytest.approx(amb_ideal_current_gain_n_per_a(s, ib), rel=1e-4)
    # 8-pole network: -mu0 N^2 A I_B^2 / g0^3 = textbook / cos(alpha)
    assert k_x == pytest.approx(-MU0 * N ** 2 * A * ib ** 2 / G0 ** 3, rel=1e-4)
    assert k_x == pytest.approx(amb_network_stiffness_n_per_m(s, ib), rel=1e-4)
    assert k_x == pytest.approx(amb_ideal_stiffness_n_per_m(s, ib) / math.cos(ALPHA), rel=1e-4)
    assert amb_ideal_stiffness_n_per_m(s, ib) == pytest.approx(-4 * K * ib ** 2 / G0 ** 3, rel=1e-12)
    # textbook ratio -I_B/g0, network ratio -I_B/(g0 cos alpha)
    assert amb_ideal_stiffness_n_per_m(s, ib) / amb_ideal_current_gain_n_per_a(s, ib) == \
        pytest.approx(-ib / G0, rel=1e-12)
    assert k_x / k_i == pytest.approx(-ib / (G0 * math.cos(ALPHA)), rel=1e-4)


def test_ideal_stiffness_is_isotropic():
    p = compile_amb(ideal())
    h = 1e-8
    kyy = (amb_force(p, 0, h, 0, 0, 3.0)[1] - amb_force(p, 0, -h, 0, 0, 3.0)[1]) / (2 * h)
    kxy = (amb_force(p, 0, h, 0, 0, 3.0)[0] - amb_force(p, 0, -h, 0, 0, 3.0)[0]) / (2 * h)
    assert -kyy == pytest.approx(amb_network_stiffness_n_per_m(ideal(), 3.0), rel=1e-4)
    assert abs(kxy) < 1e-6 * abs(kyy)


def test_gains_scale_with_bias_unsaturated():
    s = AmbSpec.reference()
    s = AmbSpec(**{**s.__dict__, "saturation_flux_density_t": math.inf})
    ib = np.linspace(1.0, 8.0, 8)
    ks = np.array([amb_linearisation(s, i) for i in ib])
    np.testing.assert_allclose(ks[:, 0] / ib, ks[0, 0], rtol=1e-6)
    np.testing.assert_allclose(ks[:, 1] / ib ** 2, ks[0, 1], rtol=1e-6)
    # iron adds l_fe/(2 mu_r) to the gap, derating scales the force
    g = G0 + 0.15 / 6000.0
    assert ks[0, 0] == pytest.approx(0.9 * 4 * K / g ** 2, rel=1e-4)


@pytest.mark.parametrize("spec", [ideal(), AmbSpec.reference()], ids=["ideal", "reference"])
def test_force_odd_symmetry(spec):
    p = compile_amb(spec)
    for dx, ic in [(3e-5, 0.0), (0.0, 1.5), (-7e-5, 2.0), (1e-4, -3.0)]:
        f1 = amb_force(p, dx, 0.0, ic, 0.0, 4.3)
        f2 = amb_force(p, -dx, 0.0, -ic, 0.0, 4.3)
        assert f1[0] == pytest.approx(-f2[0], rel=1e-12, abs=1e-9)
        assert abs(f1[1]) < 1e-9 and abs(f2[1]) < 1e-9
        # the same on the y axis
        g = amb_force(p, 0.0, dx, 0.0, ic, 4.3)
        assert g[1] == pytest.approx(f1[0], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("spec", [ideal(), AmbSpec.reference()], ids=["ideal", "reference"])
def test_force_pair_is_two_forces_to_the_bit(spec):
    """amb_force_pair (the kernel's call) gives the bits of amb_force of each bearing, also saturated
    and off centre, where the Newton iteration of the two bearings takes different numbers of passes."""
    p = compile_amb(spec)
    rng = np.random.default_rng(7)
    for _ in range(300):
        dx0, dy0, dx1, dy1 = rng.uniform(-3.5e-4, 3.5e-4, 4) * rng.choice([0.01, 0.3, 1.0])
        icx0, icy0, icx1, icy1 = rng.uniform(-12.0, 12.0, 4) * rng.choice([0.02, 0.3, 1.0])
        ib0, ib1 = rng.choice([0.0, 2.4, 4.3, 7.6, 10.0], 2)
        pair = amb_force_pair(p, dx0, dy0, icx0, icy0, ib0, dx1, dy1, icx1, icy1, ib1)
        assert pair[:3] == amb_force(p, dx0, dy0, icx0, icy0, ib0)
        assert pair[3:] == amb_force(p, dx1, dy1, icx1, icy1, ib1)


def test_saturation_bounds_force_and_is_subquadratic():
    s = AmbSpec.reference()
    p = compile_amb(s)
    f_sat = amb_max_force_saturated_n(s)
    assert f_sat == pytest.approx(0.9 * 1.5 ** 2 * A * math.cos(ALPHA) / MU0, rel=1e-12)
    ib = np.linspace(0.5, 40.0, 80)
    f = np.array([amb_force(p, 0.0, 0.0, i, 0.0, i)[0] for i in ib])
    assert np.all(f < f_sat)
    assert f[-1] > 0.9 * f_sat
    # F/I^2 falls (sub-quadratic) and bmax stays below B_sat
    assert np.all(np.diff(f / ib ** 2) < 0)
    assert amb_force(p, 0.0, 0.0, 40.0, 0.0, 40.0)[2] < 1.5
    # far below saturation it is the unsaturated limit
    assert f[0] == pytest.approx(amb_max_force_unsaturated_n(s, 0.5), rel=1e-3)


def test_control_beyond_bias_reverses_far_side_flux_and_force_peaks():
    ib = 4.3
    bp = np.zeros(8)
    # ideal: far horseshoe (poles 4, 5) flux crosses zero at I_c = I_B
    p = compile_amb(ideal())
    amb_pole_flux_density(p, 0, 0, 0.5 * ib, 0, ib, bp)
    far_before = bp[4]
    amb_pole_flux_density(p, 0, 0, 1.5 * ib, 0, ib, bp)
    assert far_before * bp[4] < 0
    amb_pole_flux_density(p, 0, 0, ib, 0, ib, bp)
    assert abs(bp[4]) < 1e-12
    # with saturation the force is no longer monotone in I_c
    p = compile_amb(AmbSpec.reference())
    ic = np.linspace(0, 8 * ib, 400)
    f = np.array([amb_force(p, 0, 0, c, 0, ib)[0] for c in ic])
    k = int(np.argmax(f))
    assert ic[k] > ib and k < len(ic) - 1
    assert f[-1] < 0.9 * f[k]


def test_flux_conservation_holds_over_wide_range():
    p = compile_amb(AmbSpec.reference())
    rng = np.random.default_rng(1)
    bp = np.zeros(8)
    for _ in range(300):
        dx, dy = rng.uniform(-2e-4, 2e-4, 2)
        icx, icy = rng.uniform(-12, 12, 2)
        ib = rng.uniform(0, 10)
        res = amb_pole_flux_density(p, dx, dy, icx, icy, ib, bp)
        assert abs(res) <= 1e-9 * max(np.abs(bp).max(), 1e-3)
        assert np.abs(bp).max() < 1.5


def _network_force_by_root_finding(spec: AmbSpec, dx, dy, icx, icy, ib):
    """The 8-pole network of the module docstring, written out again and solved with brentq."""
    from scipy.optimize import brentq
    theta = np.deg2rad(-22.5 + 45.0 * np.arange(8))
    sign = np.array([1, -1, -1, 1, 1, -1, -1, 1])
    wx = np.array([1, 1, 0, 0, -1, -1, 0, 0])
    wy = np.array([0, 0, 1, 1, 0, 0, -1, -1])
    g0 = spec.air_gap_m
    gap = np.maximum(g0 - dx * np.cos(theta) - dy * np.sin(theta), 0.05 * g0)
    gap = gap + spec.iron_path_length_m / (2 * spec.iron_relative_permeability)
    mmf = sign * spec.turns_per_horseshoe / 2 * (ib + wx * icx + wy * icy)

    def b_of(v):
        b_lin = MU0 * (mmf - v) / gap
        return b_lin / (1 + (b_lin / spec.saturation_flux_density_t) ** 4) ** 0.25

    v = brentq(lambda v: b_of(v).sum(), mmf.min(), mmf.max(), xtol=1e-14, rtol=1e-15)
    b = b_of(v)
    c = spec.force_derating * spec.pole_area_m2 / (2 * MU0)
    return c * np.sum(b ** 2 * np.cos(theta)), c * np.sum(b ** 2 * np.sin(theta)), c * np.sum(b ** 2)


def test_kernel_force_matches_root_found_network():
    """amb_force (one pass + first-order last step) and the converged solver vs brentq, saturation included."""
    spec = AmbSpec.reference()
    p = compile_amb(spec)
    rng = np.random.default_rng(7)
    worst = {"wide": 0.0, "normal": 0.0, "converged": 0.0}
    for k in range(800):
        if k % 2:  # anywhere: up to 10 A bias (saturated), |I_c| <= I_B, 0.25 mm off centre
            ib = rng.uniform(1.0, 10.0)
            dx, dy = rng.uniform(-2.5e-4, 2.5e-4, 2)
            icx, icy = rng.uniform(-ib, ib, 2)
        else:  # normal operation of the run-up: 4.3 A, |I_c| < 1 A, 50 um
            ib = 4.3
            dx, dy = rng.uniform(-5e-5, 5e-5, 2)
            icx, icy = rng.uniform(-1.0, 1.0, 2)
        fx, fy, scale = _network_force_by_root_finding(spec, dx, dy, icx, icy, ib)
        kx, ky, _ = amb_force(p, dx, dy, icx, icy, ib)
        cx, cy, _ = amb_force_converged(p, dx, dy, icx, icy, ib)
        case = "wide" if k % 2 else "normal"
        worst[case] = max(worst[case], math.hypot(kx - fx, ky - fy) / scale)
        worst["converged"] = max(worst["converged"], math.hypot(cx - fx, cy - fy) / scale)
    # relative to the sum of all pole forces (the force itself may be near zero); the
    # extrapolated last step errs by ~26 (dV/spread)^2 with dV/spread <= 1e-4 (measured 2.6e-7, 5.3e-9)
    assert worst["wide"] < 1e-6
    assert worst["normal"] < 2e-8
    assert worst["converged"] < 1e-11  # brentq's own resolution


def test_ideal_coil_inductance_and_back_emf():
    s = ideal()
    for ib in (2.4, 4.3):
        # series channel of two horseshoe coils: 2 L0, L0 = mu0 N^2 A / (2 g0)
        assert coil_inductance_h(s, ib) == pytest.approx(MU0 * N ** 2 * A / G0, rel=1e-6)
        k_i, _ = amb_linearisation(s, ib)
        assert coil_back_emf_constant_v_s_per_m(s, ib) == pytest.approx(k_i, rel=1e-6)
    p = compile_amb(s)
    # the bias alone links no flux with the control channels at the centre
    assert max(abs(v) for v in amb_flux_linkage(p, 0, 0, 0, 0, 4.3)) < 1e-15


def test_reference_coil_electrics():
    s = AmbSpec.reference()
    L = coil_inductance_h(s, 4.3)
    # per horseshoe coil L/2 in the 5-10 mH range of docs/physics.md 1.6
    assert 5e-3 < L / 2 < 10e-3
    # saturation lowers L
    assert coil_inductance_h(s, 7.6) < coil_inductance_h(s, 2.4)
    k_i, _ = amb_linearisation(s, 2.4)
    assert coil_back_emf_constant_v_s_per_m(s, 2.4) == pytest.approx(k_i, rel=2e-2)


def test_pmsm_by_hand():
    s = PmsmSpec.reference()
    b = 1.2 / (1 + 2.5 * 1.05 / 6)
    assert b == pytest.approx(0.8348, abs=1e-4)
    assert pmsm_airgap_flux_density_t(s) == pytest.approx(b, rel=1e-12)
    k = -math.pi * 0.04 * 0.08 * b ** 2 / (2 * 4e-7 * math.pi * 2.5e-3)
    assert pmsm_negative_stiffness_n_per_m(s) == pytest.approx(k, rel=1e-12)
    assert k == pytest.approx(-1.115e6, rel=1e-3)


def _amb_table(**over):
    r = AmbSpec.reference()
    d = {"air_gap_m": r.air_gap_m, "pole_area_m2": r.pole_area_m2,
         "turns_per_horseshoe": r.turns_per_horseshoe,
         "pole_half_angle_deg": math.degrees(r.pole_half_angle_rad),
         "iron_path_length_m": r.iron_path_length_m,
         "iron_relative_permeability": r.iron_relative_permeability,
         "saturation_flux_density_t": r.saturation_flux_density_t, "force_derating": r.force_derating,
         "control_coil_resistance_ohm": r.control_coil_resistance_ohm,
         "leakage_inductance_h": r.leakage_inductance_h}
    d.update(over)
    return Table(d, "rig.toml", "amb")


def _pmsm_table(**over):
    r = PmsmSpec.reference()
    d = {k: getattr(r, k) for k in ("airgap_radius_m", "active_length_m", "magnetic_gap_m",
                                    "magnet_thickness_m", "remanence_t", "magnet_relative_permeability")}
    d.update(over)
    return Table(d, "rig.toml", "pmsm")


def test_from_table_units():
    s = AmbSpec.from_table(_amb_table())
    assert s.air_gap_m == AmbSpec.reference().air_gap_m
    assert s.pole_half_angle_rad == pytest.approx(math.pi / 8, rel=1e-12)
    p = PmsmSpec.from_table(_pmsm_table(remanence_t=1.1))
    assert p.remanence_t == 1.1


def test_missing_amb_key_is_named():
    t = _amb_table()
    del t.data["force_derating"]
    with pytest.raises(InputError, match="amb.force_derating: missing"):
        AmbSpec.from_table(t)


@pytest.mark.parametrize("key,value", [
    ("air_gap_m", 0.0), ("air_gap_m", -1e-4), ("force_derating", 1.2), ("force_derating", 0.0),
    ("pole_half_angle_deg", 60.0), ("iron_relative_permeability", 0.5),
    ("saturation_flux_density_t", 0.0), ("air_gap_mm", 0.4), ("turns_per_horseshoe", "90")])
def test_bad_amb_table_names_key(key, value):
    with pytest.raises(InputError) as exc:
        AmbSpec.from_table(_amb_table(**{key: value}))
    assert f"amb.{key}" in str(exc.value) and "rig.toml" in str(exc.value)


@pytest.mark.parametrize("key,value", [("magnetic_gap_m", 0.0), ("magnet_relative_permeability", 0.9),
                                       ("remanence_tesla", 1.2)])
def test_bad_pmsm_table_names_key(key, value):
    with pytest.raises(InputError) as exc:
        PmsmSpec.from_table(_pmsm_table(**{key: value}))
    assert f"pmsm.{key}" in str(exc.value)


def test_reference_max_forces_order():
    s = AmbSpec.reference()
    # at 7.6 A the DWS limit is saturation-limited (docs/physics.md 1.6: ~800 N)
    assert amb_max_force_n(s, 7.6) < amb_max_force_unsaturated_n(s, 7.6)
    assert amb_max_force_n(s, 7.6) < amb_max_force_saturated_n(s)
    assert amb_max_force_n(s, 2.4) == pytest.approx(amb_max_force_unsaturated_n(s, 2.4), rel=2e-2)


def test_four_lane_square_roots_and_divisions_give_the_scalar_bits():
    """twin.magnetics.simd and the network's four-pole saturation: IEEE rounds each lane as the scalar
    operation does, so the vector form is the scalar one to the bit (zeros, tiny, saturated, no B_sat)."""
    from numba import njit
    from twin.magnetics import network as nw
    from twin.magnetics.simd import div4, sqrt4

    @njit
    def lanes(x, y):
        out = np.empty((x.shape[0], 4))
        for i in range(0, x.shape[0] - 3, 4):
            s = sqrt4(x[i], x[i + 1], x[i + 2], x[i + 3])
            q = div4(y[i], y[i + 1], y[i + 2], y[i + 3], x[i], x[i + 1], x[i + 2], x[i + 3])
            for k in range(4):
                out[i + k, 0] = s[k]
                out[i + k, 1] = q[k]
                out[i + k, 2] = math.sqrt(x[i + k])
                out[i + k, 3] = y[i + k] / x[i + k]
        return out

    rng = np.random.default_rng(5)
    x = np.abs(rng.standard_normal(4000)) * 10.0 ** rng.integers(-300, 300, 4000)
    y = rng.standard_normal(4000) * 10.0 ** rng.integers(-30, 30, 4000)
    x[:4] = (0.5, 1e-310, 2.0, 3.0)
    out = lanes(x, y)
    np.testing.assert_array_equal(out[:, 0], out[:, 2])
    np.testing.assert_array_equal(out[:, 1], out[:, 3])
    for inv in (0.0, 1.0 / 1.2, 1.0 / 0.3):
        b = rng.standard_normal(400) * 2.0
        b[:4] = (0.0, -0.0, 1e-300, 40.0)
        for i in range(0, b.size, 4):
            got_b, got_d = nw._sat4(b[i], b[i + 1], b[i + 2], b[i + 3], inv)
            for k in range(4):
                assert (got_b[k], got_d[k]) == nw._sat(b[i + k], inv)
