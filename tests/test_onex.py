"""The run summary's 1x table (twin.sim.onex).

* the demodulation against closed forms: a sampled ``A cos(phi + alpha)`` with a 2x and noise on a
  speed ramp gives ``A e^{j alpha}``; a forward circular orbit of radius ``r`` gives ``r`` per bearing,
  an ellipse ``sqrt((a^2 + b^2) / 2)``; a hold split by a switch gives two rows with their sets;
* the 5 kHz sample rows against the full-rate (40 kHz) log of the same run, demodulated here;
* a short run: the force-free hold's 1x control current is lower than the uncompensated hold's in
  the same window (scenarios/hold_22k_comp_{off,ff}.toml, 0.3 s each).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_model.regmap import NREG, R_COMP_EN, R_COMP_MODE
from twin.sim import onex
from twin.sim.state import METER_COLS, METER_EVERY

ROOT = Path(__file__).resolve().parents[1]
DT = 25e-6


def _fake_model(seg_tick0, seg_omega0, seg_alpha, sw_tick=(), sw_set=(), comp=((0, 0),)):
    """The fields OneXMeter reads: a speed profile (angles integrated in closed form) and a switch schedule."""
    seg_tick0 = np.asarray(seg_tick0, np.int64)
    w0, al = np.asarray(seg_omega0, float), np.asarray(seg_alpha, float)
    phi0 = np.zeros(len(seg_tick0))
    for s in range(1, len(seg_tick0)):
        tau = (seg_tick0[s] - seg_tick0[s - 1]) * DT
        phi0[s] = phi0[s - 1] + w0[s - 1] * tau + 0.5 * al[s - 1] * tau * tau
    regs = np.zeros((len(comp), NREG), np.int64)
    for k, (en, mode) in enumerate(comp):
        regs[k, R_COMP_EN], regs[k, R_COMP_MODE] = en, mode
    big = np.iinfo(np.int64).max
    return SimpleNamespace(dt_s=DT, seg_tick0=seg_tick0, seg_omega0=w0, seg_alpha=al, seg_phi0=phi0, regs=regs,
                           sw_tick=np.array(list(sw_tick) + [big], np.int64), sw_set=np.array(list(sw_set) + [0]))


def _omega_phi(m, ticks):
    """Speed and angle at ``ticks`` written out per segment (the closed form the meter must reproduce)."""
    s = (ticks[:, None] >= m.seg_tick0[None, :]).sum(axis=1) - 1
    tau = (ticks - m.seg_tick0[s]) * DT
    return (m.seg_omega0[s] + m.seg_alpha[s] * tau,
            m.seg_phi0[s] + m.seg_omega0[s] * tau + 0.5 * m.seg_alpha[s] * tau ** 2)


def _feed(meter, m, n_ticks, signal, block=4000):
    """Sample rows as the kernel writes them (every METER_EVERY ticks of each block), from ``signal(w, phi)``
    returning the (ns, 8) currents and displacements."""
    for first in range(0, n_ticks, block):
        n = min(block, n_ticks - first)
        ticks = first + METER_EVERY * np.arange((n + METER_EVERY - 1) // METER_EVERY)
        w, phi = _omega_phi(m, ticks)
        rows = np.zeros((len(ticks), METER_COLS))
        rows[:, :8] = signal(w, phi)
        rows[:, 8] = w
        meter.samples(rows, first, n)


def test_demodulation_of_a_sampled_sinusoid_with_2x_and_noise():
    rng = np.random.default_rng(3)
    omega = 30000 * math.pi / 30                      # 500 Hz: ten samples per revolution at 5 kHz
    t = np.arange(0, 0.4, METER_EVERY * DT)
    phi = 0.3 + omega * t + 0.5 * 50.0 * t ** 2       # a slow ramp
    a, alpha = 0.137, math.radians(-47.0)
    x = a * np.cos(phi + alpha) + 0.2 * np.cos(2 * phi + 1.0) + 0.05 * rng.standard_normal(len(t))
    X = onex.demodulate(x[:, None], phi)[0]
    # noise: std of the estimate 0.05 * sqrt(2 / N) = 0.0016; the 2x leaves < 2 / N of 0.2
    assert abs(X - a * np.exp(1j * alpha)) < 0.006, (abs(X), math.degrees(np.angle(X)))


def test_per_bearing_amplitude_orbits_and_speed_bins():
    # 2,000 -> 6,000 rpm in 20 s (200 rpm/s), then 1 s held at 6,000 rpm, the compensation switched on at 20.5 s
    w0, w_end = 2000 * math.pi / 30, 6000 * math.pi / 30
    n_ramp, n_hold = int(20.0 / DT), int(1.0 / DT)
    m = _fake_model([0, n_ramp], [w0, w_end], [(w_end - w0) / 20.0, 0.0], sw_tick=[n_ramp + n_hold // 2],
                    sw_set=[1], comp=((0, 0), (1, 0)))
    meter = onex.OneXMeter(m, ["pid", "pid_comp"])
    rng = np.random.default_rng(1)
    r_up, a_lo, b_lo = 2e-3, 3e-3, 1e-3              # upper: circle (A); lower: ellipse
    d_up = 5e-6

    def signal(w, phi):
        out = np.empty((len(w), 8))
        out[:, 0], out[:, 1] = r_up * np.cos(phi + 0.4), r_up * np.sin(phi + 0.4)
        out[:, 2], out[:, 3] = a_lo * np.cos(phi - 1.0), b_lo * np.sin(phi - 1.0)
        out[:, :4] += 1e-3 * np.cos(2 * phi)[:, None] + 2e-4 * rng.standard_normal((len(w), 4))
        out[:, 4], out[:, 5] = d_up * np.cos(phi), d_up * np.sin(phi)
        out[:, 6], out[:, 7] = 0.0, 0.0
        return out

    _feed(meter, m, n_ramp + n_hold, signal)
    t = meter.summary()
    ramp = [k for k, w in enumerate(t["window"]) if w == "ramp up"]
    hold = [k for k, w in enumerate(t["window"]) if w == "hold"]
    # ramp bins centred on 2,000 (its upper half) .. 6,000 rpm (its lower half); the hold in two
    assert [t["speed_rpm"][k] for k in ramp] == [2000.0, 3000.0, 4000.0, 5000.0, 6000.0]
    assert t["speed_min_rpm"][ramp[0]] == pytest.approx(2000.0, abs=1.0)
    assert t["speed_max_rpm"][ramp[-1]] == pytest.approx(6000.0, abs=1.0)
    assert len(hold) == 2 and [t["compensation"][k] for k in hold] == ["off", "force-free"]
    assert [t["set"][k] for k in hold] == ["pid", "pid_comp"]
    assert t["speed_rpm"][hold[0]] == pytest.approx(6000.0, abs=0.1)
    assert t["t_start_s"][hold[1]] == pytest.approx(20.5, abs=1e-3)
    assert t["revolutions"][hold[0]] == pytest.approx(50.0, rel=1e-3)   # 0.5 s at 100 rev/s
    assert t["revolutions"][ramp[1]] == pytest.approx(250.0, rel=1e-3)  # 2,500 .. 3,500 rpm in 5 s
    for k in ramp + hold:
        assert t["current_a"]["upper"][k] == pytest.approx(r_up, rel=0.03), k
        assert t["current_a"]["lower"][k] == pytest.approx(math.sqrt((a_lo ** 2 + b_lo ** 2) / 2), rel=0.03), k
        assert t["displacement_m"]["upper"][k] == pytest.approx(d_up, rel=1e-3), k
        assert t["displacement_m"]["lower"][k] == pytest.approx(0.0, abs=1e-9), k
    assert onex.compensated_spans(t) == [(pytest.approx(6000.0, abs=0.1), pytest.approx(6000.0, abs=0.1),
                                          "force-free")]
    lines = onex.format_table(t)
    assert len(lines) == 2 + len(t["speed_rpm"]) and "2,000-2,500" in lines[2] and "force-free" in lines[-1]


@pytest.fixture(scope="module")
def holds():
    """hold_22k_comp_off and _ff (0.3 s at 22,000 rpm) run as twin run runs them, the first with its full-rate
    control currents kept."""
    from twin.inputs.scenario import load_scenario
    from twin.sim.runner import simulate
    from twin.sim.state import LF_IC

    out = {}
    for v in ("off", "ff"):
        scn = load_scenario(ROOT / "scenarios" / f"hold_22k_comp_{v}.toml")
        rows = []
        if v == "off":
            scn = dataclasses.replace(scn, log="full")
            res = simulate(scn, progress=False,
                           log_writer=lambda blk, first, n, m: rows.append((first, blk.log_f[:n, LF_IC].copy())))
        else:
            res = simulate(scn, progress=False)
        out[v] = (res, rows)
    return out


def test_sample_rows_agree_with_the_full_rate_log(holds):
    from twin.sim import parts
    res, rows = holds["off"]
    m = res.model
    ic = np.vstack([r for _, r in rows])
    ticks = np.arange(len(ic))
    phi = np.array([parts.speed_phase(m, int(k), k * m.dt_s)[2] for k in ticks])
    assert np.allclose(onex.spin_angle(m, ticks), phi, rtol=0, atol=1e-9)
    full = onex.bearing_amplitude(onex.demodulate(ic, phi))
    t = res.summary["synchronous_1x"]
    assert t["window"] == ["hold"] and t["compensation"] == ["off"]
    sampled = np.array([t["current_a"]["upper"][0], t["current_a"]["lower"][0]])
    assert np.allclose(sampled, full, rtol=0.01), (sampled, full)


def test_force_free_hold_shows_a_lower_1x_current_than_the_uncompensated_one(holds):
    from twin.sim.cli import format_summary
    off, ff = holds["off"][0].summary, holds["ff"][0].summary
    t_off, t_ff = off["synchronous_1x"], ff["synchronous_1x"]
    assert t_ff["compensation"] == ["force-free"] and t_off["compensation"] == ["off"]
    assert t_ff["t_start_s"] == t_off["t_start_s"] and t_ff["t_end_s"] == t_off["t_end_s"]
    for b in onex.BEARINGS:
        i_off, i_ff = t_off["current_a"][b][0], t_ff["current_a"][b][0]
        assert i_off > 0.05, (b, i_off)                     # A: the unbalance's 1x current is there
        # the whole 0.3 s (110 revolutions) including the notch's convergence: >= 12 dB lower
        assert 20 * math.log10(i_off / i_ff) >= 12.0, (b, i_off, i_ff)
    text = format_summary(ff)
    assert "1x per AMB" in text and "force-free" in text
