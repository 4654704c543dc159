"""Calibration (twin.calibrate): target files, the fit on a problem with a known answer, the calibrated rig."""
from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.calibrate.evaluate import Evaluator
from twin.calibrate.fit import calibrate
from twin.calibrate.model import Setup, get_value, set_value
from twin.calibrate.targets import load_calibration
from twin.calibrate.write import rig_text
from twin.errors import InputError
from twin.inputs.rig import load_rig

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "scenarios" / "rigs" / "reference.toml"
TARGETS = ROOT / "scenarios" / "calibration" / "paper_pid_targets.toml"
PARAMS = ROOT / "firmware_model" / "params"

HEAD = f"""
[calibration]
name = "t"
controller_low = "{PARAMS / 'pid_runup_low_speed.toml'}"
controller_high = "{PARAMS / 'pid_runup_high_speed.toml'}"
switch_rpm = 6000.0
"""
TUNABLE = """
[[tunable]]
name = "amb.air_gap_m"
lo = 0.36e-3
hi = 0.44e-3
reason = "test"
"""
TARGET = """
[[target]]
name = "crit"
quantity = "peak_speed_rpm"
location = "specimen"
range_rpm = [500.0, 4000.0]
compare = "equal"
value = 1300.0
tolerance = 65.0
source = "paper Fig. 7A"
"""


def _write(tmp_path, text):
    p = tmp_path / "cal.toml"
    p.write_text(text)
    return p


def test_shipped_targets_file_loads():
    cal = load_calibration(TARGETS)
    assert len(cal.targets) >= 8 and len(cal.tunables) >= 10
    assert all(t.source for t in cal.targets)
    assert cal.kd_high_over_low == pytest.approx(0.64)


@pytest.mark.parametrize("edit, key, words", [
    (lambda s: s.replace('quantity = "peak_speed_rpm"', 'quantity = "peak_rpm"'), "target[0].quantity", "allowed"),
    (lambda s: s.replace("range_rpm = [500.0, 4000.0]", "range_rpm = [4000.0, 500.0]"), "target[0].range_rpm", "low < high"),
    (lambda s: s.replace("tolerance = 65.0", "tolerance = 0.0"), "target[0].tolerance", "out of range"),
    (lambda s: s.replace('source = "paper Fig. 7A"', 'source = " "'), "target[0].source", "paper"),
    (lambda s: s.replace('location = "specimen"', 'location = "node9"'), "target[0].location", "allowed"),
    (lambda s: s.replace('name = "amb.air_gap_m"', 'name = "amb.air_gap_mm"'), "tunable[0].name", "not a known tunable"),
    (lambda s: s.replace("hi = 0.44e-3", "hi = 0.3e-3"), "tunable[0].hi", "larger than lo"),
    (lambda s: s.replace("lo = 0.36e-3", "lo = -0.1e-3"), "tunable[0].lo", "positive"),
    (lambda s: s.replace("switch_rpm = 6000.0", "switch_rpm = 60000.0"), "calibration.switch_rpm", "out of range"),
    (lambda s: s.replace("tolerance = 65.0", "tolerance = 65.0\ntolerance_rpm = 3.0"), "target[0].tolerance_rpm", "unknown key"),
    (lambda s: s + TARGET, "target.name", "repeated"),
])
def test_bad_targets_file_names_file_key_and_range(tmp_path, edit, key, words):
    p = _write(tmp_path, edit(HEAD + TUNABLE + TARGET))
    with pytest.raises(InputError) as exc:
        load_calibration(p)
    msg = str(exc.value)
    assert str(p) in msg and key in msg and words in msg, msg


def test_touchdown_locations_take_the_rigs_name_or_the_run_summarys(tmp_path):
    """``touchdown_upper`` (the rig's name) and ``tdb_upper`` (the run summary's) are one location."""
    for name in ("touchdown_upper", "tdb_upper"):
        p = _write(tmp_path, HEAD + TUNABLE + TARGET.replace('location = "specimen"', f'location = "{name}"'))
        assert load_calibration(p).targets[0].location == "tdb_upper"


def test_missing_controller_file_is_named(tmp_path):
    p = _write(tmp_path, HEAD.replace("pid_runup_low_speed.toml", "nope.toml") + TUNABLE + TARGET)
    with pytest.raises(InputError, match="controller_low.*not found"):
        load_calibration(p)


@pytest.fixture(scope="module")
def reference():
    cal = load_calibration(TARGETS)
    return Setup(load_rig(RIG), load_params(cal.controller_low), load_params(cal.controller_high), cal.switch_rpm), cal


@pytest.mark.slow
def test_calibration_recovers_known_parameters(tmp_path, reference):
    """Synthetic targets from a perturbed rig: the fit from the unperturbed one finds the perturbation.

    Three tunables (AMB air gap, lower-AMB Kd below the switch, one
    unbalance phase) against five quantities of the perturbed setup, with
    tolerances far below the effect of the perturbation.
    """
    setup, _ = reference
    truth = {"amb.air_gap_m": 0.415e-3, "low.position.lower.kd_a_s_per_m": 24.0, "rotor.unbalances[3].phase_deg": 120.0}
    perturbed = setup
    for k, v in truth.items():
        perturbed = set_value(perturbed, k, v)
    targets = [
        ("sensitivity_peak_db", 'controller = "high"\nchannel = "lower"\nspeed_rpm = 0.0', 0.05),
        ("peak_speed_rpm", 'location = "specimen"\nrange_rpm = [500.0, 4000.0]', 5.0),
        ("amplitude", 'location = "specimen"\nspeed_rpm = 1200.0', 0.01),
        ("amplitude", 'location = "lower_sensor"\nspeed_rpm = 3000.0', 0.01),
        ("amplitude", 'location = "upper_sensor"\nspeed_rpm = 2000.0', 0.01),
    ]
    text = HEAD + "prior_weight = 0.0\n"
    for k, (lo, hi) in {"amb.air_gap_m": (0.38e-3, 0.43e-3), "low.position.lower.kd_a_s_per_m": (15.0, 40.0),
                        "rotor.unbalances[3].phase_deg": (60.0, 200.0)}.items():
        text += f'\n[[tunable]]\nname = "{k}"\nlo = {lo}\nhi = {hi}\nreason = "test"\n'
    body = ""
    for i, (q, keys, tol) in enumerate(targets):
        body += f'\n[[target]]\nname = "t{i}"\nquantity = "{q}"\n{keys}\ncompare = "equal"\nvalue = 0.0\n' \
                f'tolerance = {tol}\nsource = "synthetic"\n'
    cal0 = load_calibration(_write(tmp_path, text + body))
    ev = Evaluator(cal0.targets, [u.name for u in cal0.tunables], top_rpm=6000.0)
    values, _ = ev.metrics(perturbed)
    cal = dc.replace(cal0, targets=tuple(dc.replace(t, value=v) for t, v in zip(cal0.targets, values)))
    ev = Evaluator(cal.targets, [u.name for u in cal.tunables], top_rpm=6000.0)
    # 40 evaluations: 10 iterations of the fit (measured: the 8th is the first inside every tolerance below,
    # the 10th ends 2.5e-6 and 8e-6 (relative) and 3e-4 deg off; 60 evaluations ran 12, to 1e-8, 20 % more CPU)
    fit = calibrate(setup, cal, max_evals=40, progress=False, evaluator=ev)
    got = dict(zip([u.name for u in cal.tunables], fit.values_after))
    assert got["amb.air_gap_m"] == pytest.approx(truth["amb.air_gap_m"], rel=2e-3), got
    assert got["low.position.lower.kd_a_s_per_m"] == pytest.approx(24.0, rel=1e-2), got
    assert got["rotor.unbalances[3].phase_deg"] == pytest.approx(120.0, abs=1.0), got
    assert fit.cost_after < 1e-2 * fit.cost_before


def test_calibrated_reference_rig_meets_its_targets(reference):
    """The shipped rig and run-up PID meet every target of the paper's PID calibration file."""
    setup, cal = reference
    ev = Evaluator(cal.targets, [u.name for u in cal.tunables])
    metrics, resp = ev.metrics(setup)
    unmet = [(t.name, round(m, 3), t.wanted()) for t, m in zip(cal.targets, metrics) if not t.met(m)]
    assert not unmet, unmet
    assert max(resp.max_real_pole.values()) < 0


def test_rig_writer_changes_only_the_calibrated_lines(tmp_path, reference):
    setup, _ = reference
    text = RIG.read_text()
    new = rig_text(text, {"amb.air_gap_m": 0.41e-3, "rotor.unbalances[2].phase_deg": 45.0,
                          "rotor.modal_damping_ratios[1]": 0.03}, {"amb.air_gap_m": ["S_lower_peak_0rpm"]})
    p = tmp_path / "r.toml"
    p.write_text(new)
    rig = load_rig(p)
    s = dc.replace(setup, rig=rig)
    assert get_value(s, "amb.air_gap_m") == pytest.approx(0.41e-3)
    old = setup.rig.rotor
    want = [u.phase_rad for u in old.unbalances]
    want[2] = math.radians(45.0)
    np.testing.assert_allclose([u.phase_rad for u in rig.rotor.unbalances], want, atol=1e-12)
    ratios = list(old.modal_damping_ratios)
    ratios[1] = 0.03
    np.testing.assert_allclose(rig.rotor.modal_damping_ratios, ratios, atol=1e-12)
    changed = [(a, b) for a, b in zip(text.splitlines(), new.splitlines()) if a != b]
    assert len(changed) == 3 and len(text.splitlines()) == len(new.splitlines())
    old_gap = next(ln for ln in text.splitlines() if ln.startswith("air_gap_m")).split("=")[1].split("#")[0].strip()
    assert f"calibrated for S_lower_peak_0rpm (was {old_gap})" in new


def test_cli_evaluates_and_fits_a_phase_and_writes_rig_and_reports(tmp_path, capsys):
    """``twin calibrate``: --evaluate prints the table; a one-phase fit writes a loadable rig and the reports."""
    from twin.cli import main
    assert main(["calibrate", str(RIG), str(TARGETS), "--evaluate"]) == 0
    out = capsys.readouterr().out
    assert "S_lower_peak_0rpm" in out and "first_critical_rpm" in out
    assert main(["calibrate", str(RIG), str(TARGETS), "--max-evals", "0"]) == 2
    assert "--max-evals" in capsys.readouterr().err

    rig = load_rig(RIG)
    true_phase = math.degrees(rig.rotor.unbalances[3].phase_rad) + 40.0
    setup = Setup(rig, load_params(PARAMS / "pid_runup_low_speed.toml"), load_params(PARAMS / "pid_runup_high_speed.toml"),
                  6000.0)
    text = HEAD + f'\n[[tunable]]\nname = "rotor.unbalances[3].phase_deg"\nlo = -360.0\nhi = 360.0\nreason = "test"\n' \
        + '\n[[target]]\nname = "spec"\nquantity = "amplitude"\nlocation = "specimen"\nspeed_rpm = 12000.0\n' \
          'compare = "equal"\nvalue = VALUE\ntolerance = 0.01\nsource = "synthetic"\n'
    cal = load_calibration(_write(tmp_path, text.replace("VALUE", "1.0")))
    ev = Evaluator(cal.targets, [u.name for u in cal.tunables])
    value = ev.metrics(set_value(setup, "rotor.unbalances[3].phase_deg", true_phase))[0][0]
    p = _write(tmp_path, text.replace("VALUE", f"{value:.6f}"))
    out_rig = tmp_path / "rig.toml"
    assert main(["calibrate", str(RIG), str(p), "--out", str(out_rig), "--max-evals", "20"]) == 0
    got = load_rig(out_rig)
    got_value = Evaluator(cal.targets, []).metrics(dc.replace(setup, rig=got))[0][0]
    assert got_value == pytest.approx(value, abs=0.01)
    assert (tmp_path / "t.calibration.json").is_file() and (tmp_path / "t.calibration.md").is_file()
    assert "calibrated for spec" in out_rig.read_text()
    assert not list(tmp_path.glob("*.part"))
