"""Target runout: one geometric pattern per target, read by x and y sensors a quarter turn apart (paper 3.1)."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.analysis.closedloop import closed_loop, frequency_response
from twin.analysis.linear import position_sensor_tf
from twin.inputs.rig import load_rig
from twin.inputs.scenario import SpeedSegment, load_scenario
from twin.sim import kernel as kn
from twin.sim import state
from twin.sim import model as mdl
from twin.sim import parts
from twin.sim.runner import make_block, make_data

ROOT = Path(__file__).resolve().parents[1]
DT = 25e-6
RPM = 240.0                 # one revolution = 10,000 ticks; 2x at 8 Hz, near the 7.6 A loop's |S| peak


@pytest.fixture(scope="module")
def rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")


def test_sensors_read_one_pattern_a_quarter_turn_apart(rig):
    """``parts.runout`` equals the target's ``r(alpha - phi)`` evaluated directly from the rig's pattern."""
    ro = rig.runout
    coef = mdl._runout_coefficients(ro)
    coef_re, coef_im = np.ascontiguousarray(coef.real.T), np.ascontiguousarray(coef.imag.T)
    harm = np.zeros((2, mdl.N_HARMONICS))
    read = np.zeros(4)
    h = np.arange(1, len(ro.amplitudes_m) + 1)
    for phi in np.random.default_rng(0).uniform(0, 2 * np.pi, 20):
        parts.harmonics(math.cos(phi), math.sin(phi), harm)
        parts.runout(coef_re, coef_im, harm, read)
        for plane, beta in ((0, np.array(ro.upper_phases_rad)), (1, np.array(ro.lower_phases_rad))):
            for axis, alpha in ((0, 0.0), (1, np.pi / 2)):
                direct = np.sum(np.array(ro.amplitudes_m) * np.cos(h * (alpha - phi) + beta))
                assert read[2 * plane + axis] == pytest.approx(direct, abs=1e-15)


def _held_run(rig, *, runout: bool):
    scn = load_scenario(ROOT / "scenarios" / "smoke.toml")
    w = RPM * np.pi / 30
    scn = dataclasses.replace(scn, segments=(SpeedSegment(0.0, 1.5, w, w),), noise=False, unbalance=False,
                              runout=runout, log="off")
    m = mdl.compile_model(rig, scn)
    d = make_data(m, 0)
    n = int(round(1.5 / DT))
    out = make_block(m, n, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, n, True, out)
    return m, out.log_f[:n, state.LF_POS].copy()


def _harmonics(pos, hmax=12):
    """Phasors ``X_h`` (``x = Re(X_h e^{j h phi})``) over the last two revolutions, channels in rows."""
    rev = int(round(60.0 / RPM / DT))
    seg = pos[-2 * rev:]
    k = np.arange(len(pos) - 2 * rev, len(pos))
    phi = RPM * np.pi / 30 * k * DT
    return np.array([[2 * np.mean(seg[:, ch] * np.exp(-1j * hh * phi)) for hh in range(1, hmax + 1)]
                     for ch in range(4)])


def test_runout_at_the_upper_sensor_matches_the_closed_loop_and_stays_about_1um(rig):
    """Held 240 rpm, noise and unbalance off, runout on: the measured harmonics 1x-12x equal the linear
    loop's ``S(j h Omega) G_sensor(j h Omega) c_h`` (python-control); the higher harmonics peak at about
    1 um (paper 3.1, Fig. 7B); the y sensor reads the x sensor's pattern a quarter turn later."""
    m, pos = _held_run(rig, runout=True)
    X = _harmonics(pos)
    ps = load_params(ROOT / "firmware_model" / "params" / "pid_runup_low_speed.toml")
    w = RPM * np.pi / 30
    cl = closed_loop(rig, ps, speed_rad_s=w)
    n_in = [cl.input_labels.index(f"n[{i}]") for i in range(4)]
    y_out = [cl.output_labels.index(f"y_meas[{i}]") for i in range(4)]
    G = position_sensor_tf(rig.sensors)
    c = mdl._runout_coefficients(rig.runout)
    lsb = 15.3e-9
    for h in range(1, 13):
        f = h * RPM / 60
        S = frequency_response(cl, [f], y_out, n_in)[:, :, 0]
        expected = S @ (complex(G(2j * np.pi * f)) * c[:, h - 1])
        np.testing.assert_allclose(X[:, h - 1], expected, rtol=0.1, atol=2 * lsb)
        # the x/y relation of one pattern, seen in the measured spectrum: Y_h = X_h e^{-j h pi/2}
        for plane in (0, 1):
            xh, yh = X[2 * plane, h - 1], X[2 * plane + 1, h - 1]
            assert abs(yh - xh * np.exp(-0.5j * np.pi * h)) < 0.1 * abs(xh) + 2 * lsb, (h, plane)
    upper = np.abs(X[:2, 1:]).max()          # 2x..12x at the upper sensor
    assert 0.3e-6 < upper <= 1.0e-6, upper


def test_runout_key_switches_it_off_independently_of_the_noise(rig):
    """``noise = false`` leaves the runout on (above); ``runout = false`` removes it: no harmonic above one ADC step."""
    _, pos = _held_run(rig, runout=False)
    assert np.abs(_harmonics(pos)).max() < 15.3e-9
