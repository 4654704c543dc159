"""The kernel's building blocks against closed forms and independent solvers."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from twin.inputs.rig import load_rig
from twin.inputs.scenario import Fault, load_scenario
from twin.sim import kernel as kn
from twin.sim import state
from twin.sim import model as mdl
from twin.sim import parts
from twin.sim.runner import make_block, make_data

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def smoke():
    scn = load_scenario(ROOT / "scenarios" / "smoke.toml")
    rig = load_rig(scn.rig_path)
    return scn, rig, mdl.compile_model(rig, scn)


def _continuous_A(rig, scn, omega):
    """The continuous mechanics the model diagonalised, rebuilt from twin.analysis.linear."""
    from twin.magnetics.linearise import amb_linearisation
    from twin.analysis.linear import mechanics
    from firmware_model.params import load_params
    k_ref = amb_linearisation(rig.amb, load_params(scn.controller).bias_current_a)[1]
    mech = mechanics(rig, with_stator=True, amb_spring_n_per_m=k_ref, include_pmsm=True, reduced=True,
                     residual=False)
    return mech.state_matrix(omega)


def test_modal_step_is_the_exact_flow_even_for_5khz_modes(smoke):
    """Free response after 400 ticks equals expm(A t) x0 (scipy), incl. the modes up to ~5 kHz."""
    scn, rig, m = smoke
    c = 20
    omega = c * m.cell_width_rad_s
    A = _continuous_A(rig, scn, omega)
    lam = np.linalg.eigvals(A)
    f_max = np.abs(lam.imag).max() / (2 * np.pi)
    assert f_max > 4000.0  # the test covers the fast modes
    rng = np.random.default_rng(0)
    x0 = rng.standard_normal(A.shape[0]) * 1e-6
    z = m.cell_w[c] @ x0
    lam_exp = m.cell_lam_re[c] + 1j * m.cell_lam_im[c]
    for _ in range(400):
        z = lam_exp * z
    x_kernel = (m.cell_vd[c] @ z).real
    x_exact = sla.expm(A * 400 * m.dt_s) @ x0
    np.testing.assert_allclose(x_kernel, x_exact, rtol=1e-7, atol=1e-9 * np.abs(x_exact).max())
    # every mode up to 5 kHz: its per-tick multiplier is e^{lambda dt} of the continuous
    # eigenvalue, i.e. neither damped (|.|) nor detuned (angle) by the integrator
    fast = lam[(lam.imag > 0) & (lam.imag < 2 * np.pi * 5200)]
    assert fast.imag.max() > 2 * np.pi * 4000
    for lj in fast:
        err = np.min(np.abs(lam_exp - np.exp(lj * m.dt_s)))
        assert err < 1e-10


def segment_decays(t1, t_on, t2, r_ohm, l_h, tau_f):
    """The six decay factors parts.pwm_coil takes, one exponential each (any segment lengths)."""
    return (math.exp(-t1 * r_ohm / l_h), math.exp(-t_on * r_ohm / l_h), math.exp(-t2 * r_ohm / l_h),
            math.exp(-t1 / tau_f), math.exp(-t_on / tau_f), math.exp(-t2 / tau_f))


def test_pwm_coil_matches_ode_solver_and_rl_step():
    """One coil under PWM: exact segments vs solve_ivp; the envelope follows the RL step."""
    R, L, V, dt, tau_f = 0.4, 0.014, 54.0, 25e-6, 1 / (2 * math.pi * 5600)
    duty = 800  # counts of 2500
    t_on = duty / 2500 * dt
    t1 = 3e-6 + 0.5 * (22e-6 - t_on)
    t2 = dt - t1 - t_on

    def u_of(t):
        tc = t % dt
        return V if t1 <= tc < t1 + t_on else 0.0

    i, y = 0.0, 0.0
    samples = []
    ncyc = 400
    for _ in range(ncyc):
        i, i_mean, lo, hi, y = parts.pwm_coil(i, y, V, t1, t_on, t2, 0.0, R, L, tau_f,
                                           segment_decays(t1, t_on, t2, R, L, tau_f))
        samples.append((i, i_mean, hi - lo))
    # independent solution of L i' = u(t) - R i over the same cycles
    ref = solve_ivp(lambda t, x: [(u_of(t) - R * x[0]) / L], (0, ncyc * dt), [0.0],
                    t_eval=np.arange(1, ncyc + 1) * dt, max_step=0.2e-6, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose([s[0] for s in samples], ref.y[0], rtol=2e-6, atol=1e-9)
    # the cycle mean follows the RL step of the mean voltage (ripple-free averaged model)
    u_mean = V * t_on / dt
    t_mid = (np.arange(ncyc) + 0.5) * dt
    rl = u_mean / R * (1 - np.exp(-t_mid * R / L))
    np.testing.assert_allclose([s[1] for s in samples], rl, rtol=0, atol=2e-3 * u_mean / R + 5e-4)
    # ripple (pp): the rise during the pulse, (U - R i) t_on / L, since tau_L >> dt
    ripple = samples[-1][2]
    assert ripple == pytest.approx((V - R * samples[-1][1]) * t_on / L, rel=0.01)


def test_noise_generator_is_standard_normal():
    """The kernel's polar-method normals against scipy's normal distribution (KS), and independent."""
    from numba import njit
    from scipy import stats

    @njit
    def draw(rng, n):
        out = np.empty((n, 2))
        for k in range(n):
            out[k, 0], out[k, 1] = parts.gauss_pair(rng)
        return out

    x = draw(np.array([12345], np.uint64), 100_000)
    for col in (x[:, 0], x[:, 1]):
        assert stats.kstest(col, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 0.02
    assert abs(np.corrcoef(x[:-1, 0], x[1:, 0])[0, 1]) < 0.02
    assert np.std(x) == pytest.approx(1.0, abs=0.01)


def test_four_noise_pairs_are_four_polar_draws_to_the_bit():
    """parts.gauss_pairs (the kernel's draw) gives the bits of four parts.gauss_pair calls in turn."""
    from numba import njit

    @njit
    def both(n):
        rng_a = np.array([987], np.uint64)
        rng_b = np.array([987], np.uint64)
        four = np.empty(8)
        a = np.empty((n, 8))
        b = np.empty((n, 8))
        for k in range(n):
            parts.gauss_pairs(rng_a, four)
            a[k] = four
            for j in range(4):
                b[k, 2 * j], b[k, 2 * j + 1] = parts.gauss_pair(rng_b)
        return a, b, rng_a[0] == rng_b[0]

    a, b, same_state = both(20_000)
    assert np.array_equal(a, b) and same_state


def test_centred_pulse_decays_equal_the_six_exponentials(smoke):
    """The kernel's two-exponential shortcut for a pulse centred in the PWM window."""
    scn, rig, m = smoke
    dt = m.dt_s
    for s in range(m.set_coil_l_h.shape[0]):
        for bg in range(2):
            for duty in (0, 1, 700, 2187):
                t_on = duty * dt / m.duty_counts_per_cycle
                t1 = m.window_start_s + 0.5 * (m.window_s - t_on)
                t2 = dt - t1 - t_on
                ref = segment_decays(t1, t_on, t2, m.coil_r_ohm, m.set_coil_l_h[s, bg], m.aa_tau_s)
                got = parts.centred_decays(t_on, m.set_pwm_edge[s, bg], m.coil_r_ohm, m.set_coil_l_h[s, bg],
                                           m.aa_tau_s)
                np.testing.assert_allclose(got, ref, rtol=1e-14)


def test_sensor_chain_matches_lowpasses_and_fractional_delay(smoke):
    """A sinusoidal position through the exact chain: amplitude and phase of 3 LPs and 14.3 us."""
    scn, rig, m = smoke
    sen = rig.sensors
    for f in (100.0, 1000.0, 3000.0):
        w = 2 * np.pi * f
        s = np.zeros((1, 3))
        n = int(round(0.02 / m.dt_s))
        t = np.arange(n + 1) * m.dt_s
        q = np.sin(w * t)
        out = np.zeros(n)
        for k in range(n):
            out[k] = parts.sensor_step(m.sen_t, m.sen_d, s, 0, q[k], q[k + 1])  # sample taken at t[k+1]
        h = np.prod([1 / (1 + 1j * f / fc) for fc in
                     (sen.analog_lowpass_hz, sen.digital_lowpass_hz, sen.antialias_lowpass_hz)])
        h *= np.exp(-1j * w * sen.delay_s)
        tt = t[1:][n // 2:]
        expected = np.abs(h) * np.sin(w * tt + np.angle(h))
        # first-order hold of the input between ticks: error ~ (w dt)^2 / 12 of the amplitude
        tol = 1e-3 + (w * m.dt_s) ** 2 / 10
        np.testing.assert_allclose(out[n // 2:], expected, atol=tol)


def test_tripped_rotor_diverges_at_the_pmsm_only_unstable_pole(smoke):
    """Amplifiers tripped from t = 0: once the bias has decayed (3.6 ms from 7.6 A) the AMBs exert no
    force, and the rotor diverges at the unstable pole of the mechanics with the PMSM's negative stiffness."""
    from twin.analysis.linear import mechanics
    scn, rig, m = smoke
    scn0 = dataclasses.replace(scn, noise=False, runout=False, unbalance=False)
    m0 = mdl.compile_model(rig, dataclasses.replace(scn0, faults=(Fault("controller_off", 0.0, math.inf),)))
    d = make_data(m0, 0)
    x0 = np.zeros(2 * m0.n_xi)
    x0[:m0.n_xi] = np.linalg.lstsq(m0.shape_map, np.r_[np.full(m0.shape_z_m.size, 1e-12),
                                                       np.zeros(m0.shape_z_m.size)], rcond=None)[0]
    z0 = m0.cell_w[0] @ x0
    d.zr[:], d.zi[:] = z0.real, z0.imag
    state._outputs(m0.cell_czT_re[0], m0.cell_czT_im[0], d.zr, d.zi, d.y)
    n = 4000
    out = make_block(m0, n, log_on=True, shapes_per_block=1)
    kn.run_ticks(m0, d, n, True, out)
    assert out.log_speed[200, 1] == 0.0  # the bias is gone after 5 ms
    r = np.abs(out.log_defl[:, 2])  # upper AMB, x
    t = np.arange(n) * m0.dt_s
    # linear range (|dq| < 1 um), after the bias decay and the faster stable transients
    sl = np.flatnonzero((r > 1e-10) & (r < 1e-6) & (t > 0.02))
    assert len(sl) > 200
    rate = np.polyfit(t[sl], np.log(r[sl]), 1)[0]
    mech = mechanics(rig, with_stator=True, amb_spring_n_per_m=0.0, include_pmsm=True, reduced=True,
                     residual=False)
    p_max = np.linalg.eigvals(mech.state_matrix(0.0)).real.max()
    assert rate == pytest.approx(p_max, rel=0.03)
