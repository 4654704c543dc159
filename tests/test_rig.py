"""Rig files: validation errors, the calibrated reference rig, reduction, stator, plant."""
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from twin.errors import InputError
from twin.inputs.rig import load_rig

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "scenarios" / "rigs" / "reference.toml"
PLAIN = ROOT / "scenarios" / "rigs" / "examples" / "plain_rotor.toml"

MINIMAL = """
[[rotor.elements]]
count = 10
length_m = 0.02
outer_diameter_m = 0.04
inner_diameter_m = 0.0
youngs_modulus_pa = 2.11e11
shear_modulus_pa = 8.12e10
density_kg_m3 = 7810.0

[[rotor.disks]]
node = 7
mass_kg = 1.62
polar_inertia_kg_m2 = 0.0055
diametral_inertia_kg_m2 = 0.0028

[[supports]]
node = 4
stiffness_n_per_m = 1.0e6
damping_n_s_per_m = 500.0
"""


@pytest.fixture(scope="module")
def reference():
    return load_rig(REFERENCE)


def _write(tmp_path, text):
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


def test_minimal_form_is_accepted(tmp_path):
    rig = load_rig(_write(tmp_path, MINIMAL))
    assert rig.rotor.nnodes == 11 and not rig.is_full
    assert rig.supports[0].node == 4


@pytest.mark.parametrize("edit, key, allowed", [
    (lambda t: t.replace("length_m = 0.02", "length_m = -0.02"), "rotor.elements[0].length_m", "(0, 10]"),
    (lambda t: t.replace("length_m = 0.02", "length_mm = 20.0"), "rotor.elements[0].length_mm", "unknown key"),
    (lambda t: t.replace("density_kg_m3 = 7810.0\n", ""), "rotor.elements[0].density_kg_m3", "missing"),
    (lambda t: t.replace("mass_kg = 1.62", "mass_kg = 1.62\ncolour = 'red'"), "rotor.disks[0].colour", "unknown key"),
    (lambda t: t.replace("node = 7", "node = 17"), "rotor.disks[0].node", "[0, 10]"),
    (lambda t: t.replace("stiffness_n_per_m = 1.0e6", "stiffness_n_per_m = '1e6'"),
     "supports[0].stiffness_n_per_m", "expected a number"),
    (lambda t: t.replace("inner_diameter_m = 0.0", "inner_diameter_m = 0.05"),
     "rotor.elements[0].inner_diameter_m", "smaller than outer_diameter_m"),
])
def test_bad_rig_file_names_file_key_and_range(tmp_path, edit, key, allowed):
    p = _write(tmp_path, edit(MINIMAL))
    with pytest.raises(InputError) as exc:
        load_rig(p)
    msg = str(exc.value)
    assert str(p) in msg and key in msg and allowed in msg


def test_bad_reference_rig_key_is_named(tmp_path):
    text = REFERENCE.read_text().replace("saturation_flux_density_t = 1.5", "saturation_flux_density_t = 9.0")
    with pytest.raises(InputError, match=r"amb\.saturation_flux_density_t: 9 is out of range"):
        load_rig(_write(tmp_path, text))
    text = REFERENCE.read_text().replace("delay_s = 14.3e-6", "delay_us = 14.3")
    with pytest.raises(InputError, match=r"sensors\.delay_us: unknown key"):
        load_rig(_write(tmp_path, text))
    text = REFERENCE.read_text().replace("upper_phases_deg = [306, ", "upper_phases_deg = [")
    with pytest.raises(InputError, match=r"runout\.upper_phases_deg: 11 values; must have one per harmonic"):
        load_rig(_write(tmp_path, text))
    text = REFERENCE.read_text().replace("amplitudes_m = [0.15e-6,", "amplitudes_m = [0.15e-3,")
    with pytest.raises(InputError, match=r"runout\.amplitudes_m"):
        load_rig(_write(tmp_path, text))


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_rig(tmp_path / "nope.toml")


def test_reference_rig_locations_and_unbalance(reference):
    loc = reference.rotor.locations
    z = np.asarray(reference.rotor.node_z_m)
    order = ["sensor_upper", "touchdown_upper", "amb_upper", "pmsm_upper", "pmsm_lower", "amb_lower",
             "sensor_lower", "touchdown_lower", "specimen"]
    assert np.all(np.diff([z[loc[k]] for k in order]) > 0)  # paper Fig. 2 order along the shaft
    ub = [u.unbalance_kg_m * 1e6 for u in reference.rotor.unbalances]
    assert ub == pytest.approx([3.6, 2.9, 18.9, 16.3])
    assert reference.touchdown_gaps_m == pytest.approx({"touchdown_upper": 2e-4, "touchdown_lower": 2e-4,
                                                        "specimen": 2e-3})
    assert reference.amplifier.delay_s == pytest.approx(14e-6)  # paper 2.2: 3 us + half of 22 us


@pytest.fixture(scope="module")
def campbell_ref(reference):
    from twin.analysis.campbell import run_campbell
    return run_campbell(reference, np.linspace(0, 40000, 41), amb_spring_n_per_m=1e6)


def _pairs_at(res, k):
    return [m for m in res.modes[k]]


def test_reference_rig_meets_paper_fig3_targets(campbell_ref):
    res = campbell_ref
    f0 = np.array([m.frequency_hz for m in res.modes[0]])
    pairs0 = f0[::2]  # degenerate x/y pairs at standstill
    # first (backward) mode about 16 Hz at standstill, falling towards 0 at high speed
    assert 14.0 <= pairs0[0] <= 18.0
    first_b = [b for b, w in zip(res.branches_hz, res.branch_whirl) if w[-1] < 0][0]
    assert first_b[-1] < 0.5 * first_b[0] and np.all(np.diff(first_b) < 1e-9)
    # four elastic pairs below 500 Hz, the fourth about 400 Hz; 5th ~1 kHz, 6th ~1.7 kHz
    assert np.sum(pairs0 < 500) == 4
    assert 360 <= pairs0[3] <= 440
    assert 850 <= pairs0[4] <= 1150 and 1500 <= pairs0[5] <= 1900
    # 5th and 6th depend little on speed (< 12 % over 0-40 krpm)
    for f_ref in pairs0[4:6]:
        for b in res.branches_hz:
            if abs(b[0] - f_ref) < 1.0:
                assert np.max(np.abs(b / b[0] - 1)) < 0.12
    # critical speeds: three below 15 krpm, none in 15-30 krpm, 4th forward never meets 1x below 40 krpm
    crit = np.array(res.critical_speeds_rpm)
    assert len(crit) == 3 and np.all(crit < 15000)
    assert 600 <= crit[0] <= 1400  # paper: first critical 650-1300 rpm
    fourth_fwd = [b for b, w in zip(res.branches_hz, res.branch_whirl) if w[-1] > 0 and abs(b[0] - pairs0[3]) < 1]
    assert fourth_fwd and np.all(fourth_fwd[0] > res.speeds_rpm / 60.0)


def test_reduced_model_matches_full_model_below_2khz(reference):
    """Paper 2.1: modes above 5 kHz dropped; reduced vs full within 0.1 % below 2 kHz, 0-40 krpm."""
    from twin.analysis.campbell import damped_modes
    from twin.analysis.linear import mechanics

    worst = 0.0
    for k_amb in (1e6, 2e5, 5e6):  # the basis must stay valid when the support stiffness changes
        full = mechanics(reference, amb_spring_n_per_m=k_amb, reduced=False, include_pmsm=True)
        red = mechanics(reference, amb_spring_n_per_m=k_amb, reduced=True, include_pmsm=True)
        assert red.M.shape[0] < full.M.shape[0] / 4
        for rpm in np.linspace(0, 40000, 5):
            w = rpm * np.pi / 30
            outs = []
            for m in (full, red):
                cx, cy = m.rotor_translations()
                z = np.zeros_like(cx)
                outs.append(damped_modes(m.state_matrix(w), np.hstack([cx, z]), np.hstack([cy, z]), 2000.0)[0])
            ff, fr = outs
            assert len(fr) >= len(ff)
            worst = max(worst, float(np.max(np.abs(fr[:len(ff)] / ff - 1))))
    assert worst < 1e-3  # measured 6.1e-4 (README: 0.06 %)


def test_stator_has_mode_near_17000_rpm(reference):
    """Paper Section 4: a stator eigenfrequency is excited at 17,000 rpm (283 Hz)."""
    from twin.rotor.structure import stator_matrices
    M, K, _ = stator_matrices(reference.stator)
    f = np.sqrt(np.abs(sla.eigh(K, M, eigvals_only=True))) / (2 * np.pi)
    assert np.any(np.abs(f / (17000 / 60) - 1) < 0.03)
    assert f.min() < 10  # rigid-body modes on the soft base springs


def _unbalance_response(mech, rig, rpm, location):
    """Synchronous forward unbalance response amplitude (m) at a location (complex x + j y)."""
    w = rpm * np.pi / 30
    n = mech.M.shape[0]
    # forward excitation x = Re(F e^{jwt}), y = Im(F e^{jwt}): solve the complex system
    Z = -w**2 * mech.M + 1j * w * (mech.D + w * mech.G) + mech.K
    fx = np.zeros(n, complex)
    for u in rig.rotor.unbalances:
        sel = mech.rotor_node(u.node)
        fx += u.unbalance_kg_m * w**2 * np.exp(1j * u.phase_rad) * (sel[0] - 1j * sel[1])
    q = np.linalg.solve(Z, fx)
    s = mech.relative(rig, location)
    return abs(s[0] @ q), abs(s[1] @ q)


def test_unbalance_drives_forward_branch_at_critical_speeds(reference, campbell_ref):
    """The synchronous unbalance response peaks where forward branches cross 1x, not at backward crossings."""
    from twin.analysis.linear import mechanics
    import dataclasses as dc
    mech = mechanics(reference, amb_spring_n_per_m=1e6)
    rpm = np.linspace(300, 16000, 400)
    # each unbalance plane on its own: the rig's phases are calibrated to the paper's PID run-up
    # (twin calibrate) and leave the second mode almost unexcited at the specimen, which says
    # nothing about where the forward branches cross 1x
    peaks = []
    for u in reference.rotor.unbalances:
        one = dc.replace(reference, rotor=dc.replace(reference.rotor, unbalances=(u,)))
        amp = np.array([_unbalance_response(mech, one, r, "specimen")[0] for r in rpm])
        peaks += [rpm[i] for i in range(1, len(rpm) - 1) if amp[i] > amp[i - 1] and amp[i] > amp[i + 1]]
    crit = campbell_ref.critical_speeds_rpm
    for c in crit:
        assert min(abs(p - c) for p in peaks) < 0.04 * c, (c, peaks)
    # x and y responses equal in amplitude: circular forward orbit of an isotropic rotor
    ax, ay = _unbalance_response(mech, reference, crit[0], "specimen")
    assert ax == pytest.approx(ay, rel=1e-6)


def test_plain_rotor_campbell_uses_only_named_damping():
    from twin.analysis.campbell import run_campbell
    rig = load_rig(PLAIN)
    res = run_campbell(rig, [0.0, 10000.0])
    assert not rig.is_full
    assert all(m.damping_ratio > 0 for m in res.modes[0])  # bearing dashpots named in the file
    text = PLAIN.read_text().replace("damping_n_s_per_m = 500.0", "damping_n_s_per_m = 0.0")
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "undamped.toml"
        p.write_text(text)
        res0 = run_campbell(load_rig(p), [0.0, 10000.0])
    assert max(abs(m.damping_ratio) for ms in res0.modes for m in ms) < 1e-8


def test_campbell_cli_json_and_png(tmp_path):
    import json
    from twin.cli import main
    out_j, out_p = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["campbell", str(PLAIN), "--speeds-rpm", "0,5000,10000", "--json", str(out_j),
                 "--png", str(out_p)]) == 0
    data = json.loads(out_j.read_text())
    assert data["speeds_rpm"] == [0.0, 5000.0, 10000.0]
    for ms in data["modes"]:
        f = [m["frequency_hz"] for m in ms]
        assert f == sorted(f) and {m["whirl"] for m in ms} <= {"forward", "backward"}
    assert out_p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["campbell", str(PLAIN), "--speeds-rpm", "abc"]) == 2


def test_plant_structure_dc_gain_and_unstable_poles(reference):
    from twin.analysis.linear import plant, mechanics
    P = plant(reference, speed_rad_s=0.0, bias_current_a=4.3)
    assert P.ninputs == 12 and P.noutputs == 22
    # at DC the coil is a resistor: i_c = u_set / R (no motion-induced voltage); evaluated balanced
    # (P(0j) on this unbalanced realisation loses ~5 digits since the calibration's softer AMB)
    from twin.analysis.closedloop import frequency_response
    H0 = frequency_response(P, [0.0], list(range(10, 14)), list(range(8, 12)))[:, :, 0]
    R = reference.amb.control_coil_resistance_ohm
    np.testing.assert_allclose(H0, np.eye(4) / R, atol=1e-9)
    # open loop unstable: real pole pairs of the negative stiffness, as in the mechanics alone
    poles = P.poles()
    unstable = np.sort(poles[poles.real > 1e-3].real)
    mech = mechanics(reference, with_stator=True, bias_current_a=4.3, include_pmsm=True)
    lam = np.linalg.eigvals(mech.state_matrix(0.0))
    expected = np.sort(lam[lam.real > 1e-3].real)
    assert len(unstable) == len(expected) == 4
    # with u_set = 0 the coils are shorted through R: the back-EMF current brakes the motion
    # (damping ~ k_i k_ind / R), which slows the divergence but cannot stabilise it
    assert np.all(unstable < expected) and np.all(unstable > 0.3 * expected)
    assert np.all(np.abs(poles[poles.real > 1e-3].imag) < 1e-6)


def test_sensor_chain_phase_matches_delays_and_lowpasses(reference):
    from twin.analysis.linear import position_sensor_tf
    s = reference.sensors
    tf = position_sensor_tf(s)
    for f in (10.0, 100.0, 1000.0, 3000.0):
        h = complex(tf(2j * np.pi * f))
        phase = -2 * np.pi * f * s.delay_s - sum(np.arctan(f / fc) for fc in
                                                 (s.analog_lowpass_hz, s.digital_lowpass_hz, s.antialias_lowpass_hz))
        mag = np.prod([1 / np.hypot(1, f / fc) for fc in
                       (s.analog_lowpass_hz, s.digital_lowpass_hz, s.antialias_lowpass_hz)])
        assert np.angle(h) == pytest.approx(phase, abs=np.radians(0.05))
        assert abs(h) == pytest.approx(mag, rel=1e-6)
