"""The design model's levers below the paper's bias: the synchronous notch and dissimilar bias currents.

Checked against what is not the fast plant itself: python-control's interconnection of the state-space
plant with the notch blocks, the notch's closed form ``F = 1/(1 + N)``, the exact closed-loop poles of
:mod:`twin.comp.stability` (the firmware's notch on the analysis model's loop), and the AMB
linearisation of each bearing at its own bias.
"""
import numpy as np
import pytest

from firmware_model.params import PARAMS_DIR, load_params
from twin.analysis import linear
from twin.analysis.closedloop import frequency_response
from twin.comp.stability import _FrequencyModel
from twin.design import structure as S
from twin.design.compensation import DesignCompensation
from twin.design.objective import Batch, Problem, System, system_blocks
from twin.design.plant import PlantModel, sensitivity_plant, weighted_plant
from twin.magnetics.coil import coil_back_emf_constant_v_s_per_m, coil_inductance_h
from twin.magnetics.linearise import amb_linearisation

RPM = np.pi / 30
COMP = DesignCompensation((60.0, 60.0), (-30.0, -60.0), from_rpm=13_000.0)


@pytest.fixture(scope="module")
def pm_both(reference_rig):
    return PlantModel(reference_rig, 3.0, lower_bias_a=2.2, compensation=COMP)


def test_notch_response_is_the_closed_form_and_its_realisation():
    om = 22_000 * RPM
    s = 2j * np.pi * np.array([10.0, 300.0, 22_000 / 60, 400.0, 3000.0])
    F = COMP.response(om, s)
    k, xi = 60.0, np.radians([-30.0, -30.0, -60.0, -60.0])
    with np.errstate(divide="ignore", invalid="ignore"):        # N has its poles at +-j Omega (s[2])
        N = k * (s[:, None] * np.cos(xi) - om * np.sin(xi)) / (s[:, None] ** 2 + om ** 2)
    off = [0, 1, 3, 4]
    assert np.allclose(F[off], 1.0 / (1.0 + N[off]), rtol=1e-12)
    assert np.abs(F[2]).max() < 1e-12                      # no 1x reaches the controller
    A, B, C = COMP.realisation(om)
    Fr = np.array([[1.0 + (C @ np.linalg.solve(sk * np.eye(8) - A, B))[ch, ch] for ch in range(4)] for sk in s])
    assert np.allclose(Fr, F, rtol=1e-9, atol=1e-12)
    assert not COMP.active(12_000.0) and COMP.active(13_000.0) and not DesignCompensation((1, 1), (0, 0)).active(0.0)


@pytest.mark.parametrize("rpm", [12_000.0, 22_000.0])
def test_compensated_dissimilar_fast_response_equals_state_space(pm_both, rpm):
    om = rpm * RPM
    f = np.array([2.0, 57.0, 283.0, rpm / 60 + 0.5, rpm / 60, 1500.0])
    fb = system_blocks(pm_both, "G", rpm, f)
    H = np.moveaxis(frequency_response(weighted_plant(pm_both, om), f, list(range(26)), list(range(24))), 2, 0)
    fast = np.block([[fb.P_zw, fb.P_zu], [fb.P_yw, fb.P_yu]])
    scale = np.abs(H).max(axis=(1, 2))
    assert (np.abs(H - fast).max(axis=(1, 2)) / scale).max() < 1e-7
    fs = system_blocks(pm_both, "S", rpm, f)
    HS = np.moveaxis(frequency_response(sensitivity_plant(pm_both, om), f, list(range(12)), list(range(8))), 2, 0)
    fastS = np.block([[fs.P_zw, fs.P_zu], [fs.P_yw, fs.P_yu]])
    assert (np.abs(HS - fastS).max(axis=(1, 2)) / np.abs(HS).max(axis=(1, 2))).max() < 1e-8
    notch_on = rpm >= COMP.from_rpm
    assert (np.abs(fb.P_yu[4, :4]).max() < 1e-9 * np.abs(fb.P_yu[3, :4]).max()) == notch_on   # f = rpm/60 exactly


def test_dissimilar_bias_linearises_each_bearing_at_its_own_bias(reference_rig):
    amb = reference_rig.amb
    m = linear.mechanics(reference_rig, with_stator=True, bias_current_a=(3.0, 2.2), include_pmsm=True, reduced=False)
    m_u = linear.mechanics(reference_rig, with_stator=True, bias_current_a=3.0, include_pmsm=True, reduced=False)
    s_l = m.relative(reference_rig, linear.CHANNEL_LOCATION["lower"])
    dk = amb_linearisation(amb, 2.2)[1] - amb_linearisation(amb, 3.0)[1]
    assert np.allclose(m.K - m_u.K, dk * s_l.T @ s_l, rtol=1e-9, atol=1e-6 * abs(dk))
    k_i, L, k_ind = linear.channel_constants(amb, (3.0, 2.2))
    per = (3.0, 3.0, 2.2, 2.2)
    assert np.allclose(k_i, [amb_linearisation(amb, b)[0] for b in per])
    assert np.allclose(L, [coil_inductance_h(amb, b) for b in per])
    assert np.allclose(k_ind, [coil_back_emf_constant_v_s_per_m(amb, b) for b in per])


def test_design_loop_with_the_notch_has_the_poles_of_the_firmware_notch_analysis(reference_rig):
    """Problem.poles (the design's stability test with the notch's two states per channel) against
    twin.comp.stability's exact poles of the analysis model with the firmware's notch (another assembly)."""
    ps = load_params(PARAMS_DIR / "pid_runup_high_speed_comp_ff.toml")
    theta, st = S.from_params(ps)
    assert np.allclose(S.to_theta(S.to_x(theta)), theta)
    comp = DesignCompensation((ps.compensation.upper.gain_per_s, ps.compensation.lower.gain_per_s),
                              (ps.compensation.upper.phase_deg, ps.compensation.lower.phase_deg), from_rpm=13_000.0)
    pm = PlantModel(reference_rig, ps.bias_current_a, compensation=comp)
    pr = Problem(pm, [22_000.0], [22_000.0], st, theta=theta)
    lam = np.sort_complex(pr.poles(theta)[0])
    ref = np.sort_complex(_FrequencyModel(reference_rig, ps).closed_loop_poles(
        22_000 * RPM, "force_free", [60.0] * 4, np.radians([-30.0, -30.0, -60.0, -60.0])))
    a = lam[np.abs(lam) < 2 * np.pi * 5000]
    b = ref[np.abs(ref) < 2 * np.pi * 5000]
    # every pole of the analysis loop is a pole of the design loop (whose controller realisation has a few
    # more states, cancelled by zeros), the notch's pair near 1x among them
    dist = np.abs(b[:, None] - a[None, :]).min(axis=1)
    assert dist.max() < 1e-5 * np.abs(b).max()
    near = b[np.abs(np.abs(b.imag) - 22_000 * RPM) < 600]
    assert len(near) >= 8 and near.real.max() < 0


def test_force_free_notch_takes_the_unbalance_out_of_the_control_current(reference_rig):
    """At the spin frequency the compensated loop's unbalance-to-current gain falls by more than 20 dB; off it,
    it is unchanged. Not to zero: the notch is on the position channels only, and the current loop does not
    hold the coil current at zero against the back-EMF of the rotor's 1x motion (the twin's held 22,000 rpm
    run shows the same -24 to -26 dB)."""
    ps = load_params(PARAMS_DIR / "pid_runup_high_speed.toml")
    theta, st = S.from_params(ps)
    rpm = 22_000.0
    f = np.array([rpm / 60, 200.0])
    out = {}
    for c in (None, COMP):
        pm = PlantModel(reference_rig, ps.bias_current_a, compensation=c)
        _, (_, _, _, H) = Batch([System("G", rpm, f, system_blocks(pm, "G", rpm, f))]).values(theta, st)
        out[c is not None] = np.abs(H[:, 10:14, 0:8]).max(axis=(1, 2))       # z_i from w_fun
    assert out[True][0] < 0.1 * out[False][0]
    assert abs(out[True][1] / out[False][1] - 1) < 0.05


def test_a_compensated_set_is_written_with_its_compensation_table(tmp_path):
    from twin.design.report import params_toml
    ps = load_params(PARAMS_DIR / "pid_runup_high_speed_comp_ff.toml")
    (tmp_path / "c.toml").write_text(params_toml(ps, header=["test"]))
    assert load_params(tmp_path / "c.toml").compensation == ps.compensation
    assert "[compensation]" not in params_toml(load_params(PARAMS_DIR / "opt_ib_2p4.toml"), header=[])


def test_a_dissimilar_design_is_written_with_both_biases(tmp_path, monkeypatch):
    """``write_design`` of a design with ``lower_bias_a``: the set carries ``lower_bias_current_a`` (so the
    lower bearing's command limit is its own) and loads back with that pair; an equal-bias design's does not."""
    from types import SimpleNamespace

    from twin.design import report
    monkeypatch.setattr(report, "plot_gamma", lambda *a, **k: None)
    ps = load_params(PARAMS_DIR / "opt_ib_2p4.toml")
    for lower in (2.8, None):
        r = SimpleNamespace(name=f"d{lower}", speeds_G_rpm=[0.0], speeds_S_rpm=[0.0], bias_current_a=2.4,
                            lower_bias_a=lower, gamma_exact=1.0, tustin={}, curve=SimpleNamespace(
                                Gamma_min=1.0, Gamma_max=1.0), feasible=False, wall_time_s=1.0, evaluations=1,
                            stop_reason="x", params=ps, to_json=lambda: {})
        paths = report.write_design(r, tmp_path, rig_source="rig")
        back = load_params(paths["toml"])
        assert back.bias_pair == (2.4, 2.8 if lower else 2.4) and back.command_limits == back.bias_pair
        assert ("lower_bias_current_a" in paths["toml"].read_text()) == (lower is not None)
