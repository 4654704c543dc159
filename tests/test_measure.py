"""Measurements on the running twin (``twin measure``) against independent references.

* ``S_ii`` measured on the nonlinear fixed-point twin (noise and sines through the
  firmware's test-signal registers, scipy's spectral estimates) against the linear
  closed loop of python-control (``twin.analysis.closedloop``): within 1 dB wherever the
  coherence is above 0.9 (issue 10).
* A rig with another supply and main cycle (48 V, 50 kHz): the firmware takes both
  from the rig, so the simulation still agrees with that rig's own linear model;
  with the firmware's former constants (54 V, 40 kHz) the sine points miss by more than 1 dB.
* The measured Campbell diagram of a short run: its 1x amplitude at a held speed is
  the kernel's own synchronous demodulation of the sensor deflection.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from twin.cli import main
from twin.measure import sensitivity as sens
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
RUNUP = ROOT / "scenarios" / "runup_0_30k.toml"
HIGH = ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml"


def _check_against_model(m, name):
    c = m.channels[name]
    good = c.coherence > sens.COHERENCE_MIN
    err = np.abs(c.measured_db - c.analytic_db)
    print(f"{name} at {m.speed_rpm:g} rpm: coherence > 0.9 at {100 * good.mean():.0f} % of {good.size} points, "
          f"max |error| there {err[good].max():.2f} dB; sine points {np.round(c.sine_db - c.sine_analytic_db, 2)}")
    assert good.mean() > 0.5                       # most of the band is measured, not just a few points
    assert err[good].max() < 1.0
    assert c.sine_db.size >= 4 and np.all(c.sine_coherence > 0.99)   # the paper's "x" points below 100 Hz
    assert np.all(c.sine_frequency_hz < 100.0)
    assert np.abs(c.sine_db - c.sine_analytic_db).max() < 1.0
    assert abs(c.peak_db() - c.analytic_db.max()) < 1.0
    return c


@pytest.fixture(scope="module")
def runup():
    scn = load_scenario(RUNUP)
    return scn, load_rig(scn.rig_path)


def test_sensitivity_at_standstill_matches_linear_closed_loop(runup):
    # the paper's Fig. 6 case: 0 rpm, decentral PID, I_B = 4.3 A
    scn, rig = runup
    m = sens.measure(rig, scn, speed_rpm=0.0, channels=["lower_x"], seconds=16.0, controller=HIGH, progress=False)
    c = _check_against_model(m, "lower_x")
    # the noise coherence is low where |S_ii| is small at low frequency (current noise dominates there),
    # which is why the sine points exist
    low = m.frequency_hz < 30.0
    assert np.median(c.coherence[low]) < 0.9


def test_sensitivity_at_held_speed_matches_linear_closed_loop(runup):
    scn, rig = runup
    m = sens.measure(rig, scn, speed_rpm=15000.0, channels=["upper_y"], seconds=16.0, progress=False)
    assert Path(m.params).name == "pid_runup_high_speed.toml"   # the set the run-up has loaded at that speed
    _check_against_model(m, "upper_y")


def _rig_48v_50khz(tmp_path):
    txt = (ROOT / "scenarios" / "rigs" / "reference.toml").read_text()
    for a, b in (("supply_voltage_v = 54.0", "supply_voltage_v = 48.0"),
                 ("main_cycle_hz = 40.0e3", "main_cycle_hz = 50.0e3"),
                 ("max_mean_voltage_v = 47.25", "max_mean_voltage_v = 42.0")):
        assert a in txt
        txt = txt.replace(a, b)
    p = tmp_path / "rig_48v_50khz.toml"
    p.write_text(txt)
    return load_rig(p)


def test_rig_with_other_supply_and_cycle_agrees_with_its_linear_model(runup, tmp_path, monkeypatch):
    scn, _ = runup
    rig = _rig_48v_50khz(tmp_path)
    from firmware_model.params import Amplifier
    from twin.sim import model as mdl
    amp = Amplifier.from_rig(rig.amplifier, rig.source)
    assert (amp.counts_per_cycle, amp.duty_max) == (2000, 1750)
    m = mdl.compile_model(rig, sens.held_scenario(scn, 0.0, 0.1, HIGH))
    assert m.dt_s == 20e-6 and m.duty_max == 1750 and m.supply_v == 48.0
    meas = sens.measure(rig, scn, speed_rpm=0.0, channels=["lower_x"], seconds=16.0, controller=HIGH, progress=False)
    _check_against_model(meas, "lower_x")
    # the check can fail: the firmware compiled with its former constants (54 V, 40 kHz) on this rig
    orig = mdl.build_registers
    monkeypatch.setattr(mdl, "build_registers", lambda p, a: orig(p))
    bad = sens.measure(rig, scn, speed_rpm=0.0, channels=["lower_x"], seconds=2.0, excitation="sine",
                       controller=HIGH, progress=False).channels["lower_x"]
    assert np.abs(bad.sine_db - bad.sine_analytic_db).max() > 1.0   # measured 1.5 dB near the S_ii peak


def test_amplifier_outside_the_datapath_is_refused(tmp_path):
    from firmware_model.params import Amplifier
    from twin.errors import InputError
    with pytest.raises(InputError, match="amplifier.main_cycle_hz.*whole number"):
        Amplifier(54.0, 30_001.0, 47.0, "r.toml").check()
    with pytest.raises(InputError, match="amplifier.main_cycle_hz.*duty register allows 1..32767"):
        Amplifier(54.0, 2_000.0, 50.0, "r.toml").check()


def test_measure_sensitivity_cli(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["measure", "sensitivity", str(RUNUP), "--out", str(out), "--speed-rpm", "0", "--channel", "upper_x",
                 "--seconds", "2", "--params", str(HIGH), "--quiet"]) == 0
    doc = json.loads((out / "runup_0_30k.sensitivity.json").read_text())
    assert (out / "runup_0_30k.sensitivity.png").stat().st_size > 10_000
    ch = doc["channels"]["upper_x"]
    n = len(doc["frequency_hz"])
    assert n > 100 and len(ch["measured_db"]) == len(ch["coherence"]) == len(ch["analytic_db"]) == n
    assert isinstance(ch["peak_db"], float) and doc["measurements"][0]["speed_rpm"] == 0.0
    # no overwrite without --overwrite; bad options: one line, exit 2, nothing written
    before = sorted(p.name for p in out.iterdir())
    base = ["measure", "sensitivity", str(RUNUP), "--out", str(out), "--speed-rpm", "0", "--quiet"]
    for argv, needle in ((base + ["--channel", "upper_x"], "exist; pass --overwrite"),
                         (base + ["--channel", "upper_z", "--overwrite"], "--channel: 'upper_z'"),
                         (base + ["--seconds", "1", "--overwrite"], "--seconds: 1 s is too short")):
        capsys.readouterr()
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and "Traceback" not in err, err
        assert sorted(p.name for p in out.iterdir()) == before
    assert main(base + ["--seconds", "0", "--overwrite"]) == 2          # argparse names the option
    assert "argument --seconds: 0 is not allowed; expected a number > 0" in capsys.readouterr().err
    afile = tmp_path / "file"
    afile.write_text("x")
    assert main(["measure", "sensitivity", str(RUNUP), "--out", str(afile), "--quiet"]) == 2
    assert "is a file; expected a folder" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before


def test_measured_campbell_of_a_short_run(tmp_path, capsys):
    from twin.measure import campbell as mc
    from twin.sim.logio import BlockLogger, open_log
    from twin.sim.runner import simulate
    scn_path = tmp_path / "short_runup.toml"
    scn_path.write_text(f"""
[scenario]
name = "short_runup"
rig = "{ROOT / 'scenarios' / 'rigs' / 'reference.toml'}"
controller = "{ROOT / 'firmware_model' / 'params' / 'pid_runup_low_speed.toml'}"
seed = 3

[[speed]]
kind = "ramp"
to_rpm = 3000.0
duration_s = 1.0

[[speed]]
kind = "hold"
duration_s = 1.2

[simulation]
log = "full"
speed_cell_rpm = 50.0
""")
    scn = load_scenario(scn_path)
    rig = load_rig(scn.rig_path)
    log = tmp_path / "short_runup.mcap"
    writer = open_log(log, scn, rig, overwrite=False)
    res = simulate(scn, rig=rig, log_writer=BlockLogger(writer), progress=False)
    writer.close()
    meas = mc.measured_campbell(log, window_s=0.2, fmax_hz=500.0)
    held = meas.speed_rpm > 2999.0
    assert held.sum() >= 5
    # at the held 3000 rpm the spectrogram's 1x (50 Hz) and 2x (100 Hz, target runout) amplitudes equal a
    # least-squares fit of the logged sensor signal at the spin frequency and its double (another algorithm)
    from twin.runlog.reader import read_log
    ticks, pos = read_log(log, "sensor_position")
    t = ticks * 25e-6
    sel = t > 1.05
    for f_hz in (50.0, 100.0):
        j = int(np.argmin(np.abs(meas.frequency_hz - f_hz)))
        w = 2 * np.pi * f_hz * t[sel]
        coef = np.linalg.lstsq(np.column_stack([np.cos(w), np.sin(w), np.ones_like(w)]), pos[sel, 0], rcond=None)[0]
        fit = float(np.hypot(coef[0], coef[1]))
        spec = float(np.median(meas.amplitude_m[held, j]))
        with capsys.disabled():
            print(f"{f_hz:g} Hz at 3000 rpm: spectrogram {spec * 1e6:.3f} um, least squares {fit * 1e6:.3f} um, "
                  f"kernel 1x demodulation {res.sync_amp_m[0][np.argmin(np.abs(res.sync_rpm - 3000.0))] * 1e6:.3f} um")
        assert fit > 0.1e-6 and spec == pytest.approx(fit, rel=0.05)
    # the closed-loop model lines from the log's own attachments, and the figure from the command line
    model = mc.model_lines(log, meas, n_speeds=3, fmax_hz=500.0)
    assert model.branches_hz.shape[1] == 3 and np.isfinite(model.branches_hz).any()
    png = tmp_path / "campbell.png"
    assert main(["measure", "campbell", str(log), "--png", str(png), "--model-speeds", "3", "--fmax", "500"]) == 0
    assert png.stat().st_size > 10_000
    assert main(["measure", "campbell", str(log), "--png", str(png)]) == 2          # no overwrite
    bad = tmp_path / "empty.mcap"
    bad.write_bytes(b"")
    capsys.readouterr()
    assert main(["measure", "campbell", str(bad), "--png", str(tmp_path / "b.png")]) == 2
    assert "empty.mcap" in capsys.readouterr().err


def test_one_channel_sensitivity_figure_keeps_its_title_inside():
    """The one-panel figure of `twin measure sensitivity` used to cut a long title at both edges."""
    from twin.measure.sensitivity import ChannelResult, SensitivityMeasurement, figure

    f = np.logspace(0, 3, 50)
    ch = ChannelResult(measured_db=np.zeros(50), coherence=np.ones(50), analytic_db=np.zeros(50))
    mm = SensitivityMeasurement(0.0, "p.toml", 4.3, "noise", 1e-6, f, {"upper_x": ch})
    fig = figure([mm], title="runup_0_30k: sensitivity measured on the twin (Eq. 7) and linear model, "
                             "pid_runup_high_speed at I_B = 4.3 A")
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= fig.bbox.x1 and box.y1 <= fig.bbox.y1
