"""The kernel against the linearised plant: frequency response from voltage injection.

At fixed speed and small amplitude, a sinusoidal voltage ``U_d`` is added to
each channel's set voltage in turn (paper 3.1) while the fixed-point
controller keeps the rotor levitated. From the applied voltages ``U`` and
the responses ``Y`` (relative AMB deflections, control currents) at the
injection frequency, the plant is ``P = Y U^-1`` (four experiments make
``U`` square), independent of the controller. It must match
``twin.analysis.linear.plant`` (python-control) within 2 % in magnitude and 3 degrees
in phase from 10 Hz to 2 kHz.
"""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twin.analysis.linear import plant
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.sim import kernel as kn
from twin.sim import state
from twin.sim import model as mdl
from twin.sim.runner import make_block, make_data

ROOT = Path(__file__).resolve().parents[1]
FREQS_HZ = (10.0, 40.0, 160.0, 640.0, 2000.0)


def _identify(m, f_hz, amp_v):
    """Plant estimate (8 outputs x 4 inputs) at one frequency from four injection runs."""
    w = 2 * np.pi * f_hz
    periods = max(8, int(np.ceil(0.4 * f_hz)))
    settle = int(round((1.5 if f_hz < 50 else 0.5) / m.dt_s))  # the slowest closed-loop pole is ~1 s
    n_meas = int(round(periods / f_hz / m.dt_s))
    U = np.zeros((4, 4), complex)
    Y = np.zeros((8, 4), complex)
    for ch in range(4):
        inj = np.zeros(4)
        inj[ch] = amp_v
        mm = m._replace(inj_amp_v=inj, inj_omega_rad_s=w)
        d = make_data(mm, 0)
        out = make_block(mm, settle + n_meas, log_on=True, shapes_per_block=1)
        kn.run_ticks(mm, d, settle + n_meas, True, out)
        sl = slice(settle, settle + n_meas)
        t = np.arange(settle, settle + n_meas) * m.dt_s
        u = out.log_f[sl, state.LF_U, :]  # applied mean voltage per cycle, injection included
        y = np.hstack([out.log_defl[sl, 2:6], out.log_f[sl, state.LF_IC, :]])
        # least squares: sinusoid at w plus a quadratic for the slow closed-loop transients
        tn = (t - t[0]) / (t[-1] - t[0])
        basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), tn, tn**2])
        for sig, dst in ((u, U), (y, Y)):
            coef = np.linalg.lstsq(basis, sig, rcond=None)[0]
            dst[:, ch] = coef[0] - 1j * coef[1]   # complex amplitude of a cos(wt) + b sin(wt)
    return Y @ np.linalg.inv(U)


@pytest.mark.parametrize("speed_rpm", [0.0, 15000.0])
def test_kernel_matches_linear_plant_frequency_response(speed_rpm):
    scn = load_scenario(ROOT / "scenarios" / "faults" / "sensor_lost.toml")
    scn = dataclasses.replace(scn, faults=(), noise=False, runout=False, unbalance=False, speed_cell_rpm=100.0,
                              segments=(dataclasses.replace(scn.segments[0], omega0_rad_s=speed_rpm * np.pi / 30,
                                                            omega1_rad_s=speed_rpm * np.pi / 30),))
    rig = load_rig(scn.rig_path)
    m = mdl.compile_model(rig, scn)
    P = plant(rig, speed_rad_s=speed_rpm * np.pi / 30, bias_current_a=float(m.set_bias_a[0, 0]), residual=False)
    rows = [P.output_labels.index(f"dq[{i}]") for i in (2, 3, 4, 5)] + \
           [P.output_labels.index(f"i_c[{i}]") for i in range(4)]
    cols = [P.input_labels.index(f"u_set[{i}]") for i in range(4)]
    worst_mag, worst_ph = 0.0, 0.0
    for f in FREQS_HZ:
        # large enough above the ADC's 15 nm and the loop's quantisation activity, small enough to
        # stay linear (|I_c| << I_B): the plant's response per volt falls with frequency
        Pk = _identify(m, f, amp_v=min(0.8 * f / 10.0, 20.0))
        Pl = P(2j * np.pi * f)[np.ix_(rows, cols)]
        for r in range(8):
            big = np.abs(Pl[r]) > 0.2 * np.abs(Pl[r]).max()
            mag = np.abs(np.abs(Pk[r, big]) / np.abs(Pl[r, big]) - 1)
            ph = np.degrees(np.abs(np.angle(Pk[r, big] / Pl[r, big])))
            worst_mag, worst_ph = max(worst_mag, mag.max()), max(worst_ph, ph.max())
    print(f"{speed_rpm} rpm: worst magnitude error {100 * worst_mag:.2f} %, phase {worst_ph:.2f} deg")
    assert worst_mag < 0.02 and worst_ph < 3.0
