"""Synchronous compensation on the twin, held at 22,000 rpm (scenarios/hold_22k_comp_*.toml).

Each run starts at speed with the rotor centred; the 1x is taken over the last ten of a number of
revolutions (whole turns, demodulated with the spin angle) and compared with the run without
compensation over the same turns, so the start transient is the same in both.

* force-free: the 1x control current of both AMBs falls by at least 20 dB within 50 revolutions;
* runout: the 1x of both bearings' sensor signals falls by at least 20 dB within 200 revolutions.
  Not within 50: at 22,000 rpm the loop gain at 1x is small (eig(S - I) about 0.1) and a closed-loop
  mode at 356 Hz sits next to 1x, so the fastest stable notch found converges at 4.9 1/s
  (twin.comp.stability.notch_poles; 20 dB in about 0.47 s = 170 revolutions), and removing the
  sensor's 1x costs 1x current: 1.35 A (upper) and 2.0 A (lower) at 200 revolutions, against 0.16
  and 0.26 A without (measured with this test's runs).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.sim import kernel as kn
from twin.sim import model as mdl
from twin.sim import parts, state
from twin.sim.runner import make_block, make_data

ROOT = Path(__file__).resolve().parents[1]
RPM = 22000.0
DT = 25e-6
REV_TICKS = 60.0 / RPM / DT          # 109.09 ticks per revolution
REVS = {"off": 200, "ff": 50, "runout": 200}


@pytest.fixture(scope="module")
def runs():
    rig = load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")
    out = {}
    for v in ("off", "ff", "runout"):
        n = int(math.ceil(REVS[v] * REV_TICKS)) + 1
        scn = load_scenario(ROOT / "scenarios" / f"hold_22k_comp_{v}.toml")
        m = mdl.compile_model(rig, scn)
        d = make_data(m, scn.seed)
        blk = make_block(m, n, log_on=True, shapes_per_block=1)
        kn.run_ticks(m, d, n, True, blk)
        phi = m.seg_phi0[0] + m.seg_omega0[0] * DT * np.arange(n)   # held: phi = phi_0 + Omega t
        assert phi[-1] == pytest.approx(parts.speed_phase(m, n - 1, (n - 1) * DT)[2], rel=1e-12)
        out[v] = (blk.log_f[:n, state.LF_IC].copy(), blk.log_f[:n, state.LF_POS].copy(), phi)
    return out


def _one_x_per_bearing(sig, phi, rev0, rev1):
    """Per bearing ``sqrt(|X_x|^2 + |X_y|^2)`` of the 1x phasors over revolutions rev0..rev1."""
    k0, k1 = int(round(rev0 * REV_TICKS)), int(round(rev1 * REV_TICKS))
    rot = np.exp(-1j * phi[k0:k1])[:, None]
    X = 2 * np.mean(sig[k0:k1] * rot, axis=0)
    return np.array([math.hypot(abs(X[0]), abs(X[1])), math.hypot(abs(X[2]), abs(X[3]))])


def test_force_free_removes_the_1x_control_current_of_both_amb(runs):
    off = _one_x_per_bearing(runs["off"][0], runs["off"][2], 40, 50)
    on = _one_x_per_bearing(runs["ff"][0], runs["ff"][2], 40, 50)
    db = 20 * np.log10(off / on)
    assert off.min() > 0.05, off                   # A: the uncompensated 1x current is there
    assert db.min() >= 20.0, (off, on, db)


def test_runout_mode_removes_the_1x_of_both_sensor_signals(runs):
    off = _one_x_per_bearing(runs["off"][1], runs["off"][2], 190, 200)
    on = _one_x_per_bearing(runs["runout"][1], runs["runout"][2], 190, 200)
    db = 20 * np.log10(off / on)
    assert off.min() > 1e-6, off                   # m: the uncompensated 1x at the sensors
    assert db.min() >= 20.0, (off, on, db)
