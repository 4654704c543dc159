"""``twin notch``: the phase-per-speed table of a compensated set (twin.comp.cli).

With the same phase xi at both AMBs, ``E G = e^{j xi} G``, so the first-order phase margin must be
``90 - max |xi + arg eig G|`` from the table's own ``arg eig G`` column (the two columns come from
different computations: the eigenvalues of ``E G`` and of ``G``); the verdict must follow the exact
poles; and at a speed where the notch's own poles are the slowest, the "near 1x" column is the largest
real part of all poles.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.params import load_params
from twin.comp.cli import format_phase_table, phase_table
from twin.inputs.rig import load_rig

ROOT = Path(__file__).resolve().parents[1]
FF = ROOT / "firmware_model" / "params" / "pid_runup_high_speed_comp_ff.toml"
RIG = ROOT / "scenarios" / "rigs" / "reference.toml"


@pytest.fixture(scope="module")
def rig():
    return load_rig(RIG)


def test_equal_phases_give_the_margin_from_arg_eig_g(rig):
    ps = load_params(FF)
    c = ps.compensation
    ps = dataclasses.replace(ps, compensation=dataclasses.replace(
        c, lower=dataclasses.replace(c.lower, phase_deg=c.upper.phase_deg)))
    t = phase_table(rig, ps, [9000.0, 22000.0, 30000.0])
    xi = c.upper.phase_deg
    for k in range(3):
        wrapped = [(xi + a + 180.0) % 360.0 - 180.0 for a in t["arg_eig_g_deg"][k]]
        assert t["phase_margin_deg"][k] == pytest.approx(90.0 - max(abs(w) for w in wrapped), abs=1e-6)


def test_shipped_force_free_set_table(rig, tmp_path):
    speeds = [2000.0, 6500.0, 7000.0, 22000.0]
    t = phase_table(rig, load_params(FF), speeds)
    assert t["mode"] == "force_free" and t["phase_deg"] == {"upper": -30.0, "lower": -60.0}
    for k in range(len(speeds)):
        stable = t["max_pole_re_per_s"][k] < 0
        assert t["verdict"][k] == ("stable" if stable else "unstable with the notch")
        assert t["max_pole_re_near_1x_per_s"][k] <= t["max_pole_re_per_s"][k] + 1e-12
    # below 6,750 rpm the notch is unstable although the first-order margin is positive (a mode next to 1x);
    # at 22,000 rpm the shipped set converges, its slowest notch pole at (k/2) Re of the first-order estimate
    assert t["verdict"][:3] == ["unstable with the notch", "unstable with the notch", "stable"]
    assert t["phase_margin_deg"][1] > 0
    assert -t["max_pole_re_near_1x_per_s"][3] == pytest.approx(t["rate_per_s"][3], rel=0.1)
    text = format_phase_table(t, name=FF.name)
    assert text.count("\n| ") == 1 + len(speeds) and "-30 / -60 deg" in text


def test_command_prints_and_writes_json(tmp_path, capsys):
    from twin.cli import main
    out = tmp_path / "t.json"
    assert main(["notch", str(RIG), str(FF), "--speeds-rpm", "22000,30000", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| 22,000 |" in text and "| 30,000 |" in text
    data = json.loads(out.read_text())
    assert data["speeds_rpm"] == [22000.0, 30000.0] and len(data["arg_eig_g_deg"][0]) == 4
    assert np.isfinite(data["max_pole_re_per_s"]).all() and math.isfinite(data["rate_per_s"][0])
