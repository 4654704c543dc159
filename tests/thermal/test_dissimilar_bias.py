"""Dissimilar bias in the upper and lower radial AMB (paper Section 5) through the loss model and the planner:
an equal pair is the single bias bit for bit; each bearing's losses depend on its own bias only (checked
against two single-bias models); ``--bias-a U/L`` parsing, its errors and a plan row with both biases."""
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from twin.cli import main
from twin.thermal import losses as L
from twin.thermal.params import load_thermal_rig
from twin.thermal.planner import plan, plan_bias, sweep_permissible

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "scenarios" / "rigs" / "reference.toml"
W = np.array([0.0, 15000 * math.pi / 30, 22000 * math.pi / 30, 30000 * math.pi / 30])
#: the components of each bearing that carry its bias (rotor, bias copper, stator iron)
UPPER = ("amb_rotor_upper", "amb_copper_upper", "amb_stator_iron_upper")
LOWER = ("amb_rotor_lower", "amb_copper_lower", "amb_stator_iron_lower")


@pytest.fixture(scope="module")
def trig():
    return load_thermal_rig(REF)


@pytest.mark.parametrize("model", ["flux_depth", "surface"])
def test_an_equal_pair_is_the_single_bias_bit_for_bit(trig, model):
    lp = trig.losses.with_value("amb_rotor_model", model)
    for b in (2.4, 3.0):
        one, pair = L.loss_model(trig, b, lp=lp), L.loss_model(trig, (b, b), lp=lp)
        assert one.i_b == pair.i_b == b
        temps = np.linspace(40.0, 90.0, len(L.COMPONENTS))
        for a, c in ((one, pair), (one.at_temperatures(temps), pair.at_temperatures(temps))):
            assert np.array_equal(a.components_w(W, 150.0), c.components_w(W, 150.0))


def test_each_bearing_at_its_own_bias(trig):
    """Upper 2.0 A, lower 3.0 A: the upper bearing's rotor, bias copper and stator iron are the 2.0 A model's,
    the lower's the 3.0 A model's; the rest does not depend on the radial bias."""
    pair, lo_m, hi_m = L.loss_model(trig, (2.0, 3.0)), L.loss_model(trig, 2.0), L.loss_model(trig, 3.0)
    assert (pair.i_b_upper, pair.i_b_lower) == (2.0, 3.0) and pair.i_b == (2.0, 3.0)
    idx = {n: k for k, n in enumerate(pair.names)}
    c, a, b = (m.components_w(W, 50.0) for m in (pair, lo_m, hi_m))
    for n in UPPER:
        assert np.array_equal(c[idx[n]], a[idx[n]]), n
    for n in LOWER:
        assert np.array_equal(c[idx[n]], b[idx[n]]), n
    rest = [k for n, k in idx.items() if n not in UPPER + LOWER]
    assert np.array_equal(c[rest], a[rest]) and np.array_equal(c[rest], b[rest])
    # and the reverse pair swaps them: 3.0 A upper, 2.0 A lower
    r = L.loss_model(trig, (3.0, 2.0)).components_w(W, 50.0)
    assert np.array_equal(r[idx["amb_rotor_upper"]], b[idx["amb_rotor_upper"]])
    assert np.array_equal(r[idx["amb_rotor_lower"]], a[idx["amb_rotor_lower"]])
    # the bias copper by hand: I_B^2 R_bias + 2 I_c,rms^2 R_c at each bearing's own bias
    R, Rc, irms = trig.rig.amb.bias_coil_resistance_ohm, trig.rig.amb.control_coil_resistance_ohm, \
        trig.losses.amb_control_current_rms_a
    for n, ib in (("amb_copper_upper", 2.0), ("amb_copper_lower", 3.0)):
        assert c[idx[n], 0] == pytest.approx(ib ** 2 * R + 2 * irms ** 2 * Rc, rel=1e-12)
    # the higher bias heats its own rotor more (B ~ I_B: between B^1.5 and B^2 at 30,000 rpm)
    ratio = c[idx["amb_rotor_lower"], -1] / c[idx["amb_rotor_upper"], -1]
    assert (1.5 ** 1.5) * 0.95 < ratio < 1.5 ** 2 * 1.05


def test_an_equal_pair_plans_the_same_row(trig):
    one = plan_bias(trig, 2.6, max_c=92.0, cycles=300, t30k_s=1.0)
    pair = plan_bias(trig, (2.6, 2.6), max_c=92.0, cycles=300, t30k_s=1.0)
    assert json.dumps(one) == json.dumps(pair)
    assert one["lower_bias_current_a"] == one["bias_current_a"] == 2.6


def test_a_lower_upper_bias_shortens_the_hold(trig):
    """The limit is on the upper rotor position: 2.0/3.0 A heats it less than 3.0/2.0 A (its own bearing
    beside it at the lower bias), and more than 2.0 A in both."""
    res = plan(trig, [2.0, (2.0, 3.0), (3.0, 2.0)], max_c=92.0, cycles=300, t30k_s=1.0, integrate=False)
    eq, lu, hu = res["biases"]
    assert (lu["bias_current_a"], lu["lower_bias_current_a"]) == (2.0, 3.0)
    assert eq["t15k_exact_s"] < lu["t15k_exact_s"] < hu["t15k_exact_s"]
    assert lu["steady_rotor_lower_c"] > eq["steady_rotor_lower_c"]
    # the lower AMB's higher bias heats its own stack most: the lower stack warms more than the upper one
    n_eq, n_lu = eq["steady_rotor_nodes_c"], lu["steady_rotor_nodes_c"]
    assert n_lu["rotor_upper"] == lu["steady_rotor_upper_c"] and n_lu["rotor_lower"] == lu["steady_rotor_lower_c"]
    assert n_lu["amb_rotor_lower"] - n_eq["amb_rotor_lower"] > n_lu["amb_rotor_upper"] - n_eq["amb_rotor_upper"]


def _bad(tmp_path, argv, capsys, pattern):
    before = sorted(tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    line = err.splitlines()[-1]
    assert re.search(pattern, line), err
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("text,pattern", [
    ("2.0/", r"--bias-a: '2\.0/' is not a bias: expected a number or upper/lower.*\(0, 20\] A"),
    ("2/3/4", r"--bias-a: '2/3/4' has 3 values; a dissimilar bias is upper/lower.*\(0, 20\] A"),
    ("2.4,2.0/25", r"--bias-a: lower 25 A is not allowed; expected bias currents in \(0, 20\] A"),
    ("0/2.0", r"--bias-a: upper 0 A is not allowed; expected bias currents in \(0, 20\] A"),
    ("/3.0", r"--bias-a: '/3\.0' is not a bias"),
    ("2.4,21", r"--bias-a: 21 A is not allowed; expected bias currents in \(0, 20\] A"),
])
def test_bad_bias_entries(tmp_path, capsys, text, pattern):
    _bad(tmp_path, ["plan", "fatigue", str(REF), "--bias-a", text, "--max-rotor-temp-c", "92",
                    "--out", str(tmp_path / "out")], capsys, pattern)


def test_a_pair_against_a_sweep_and_a_map(tmp_path, capsys):
    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"bias_current_a": [2.0, 2.4, 3.0], "feasible": [True, True, True]}))
    _bad(tmp_path, ["plan", "fatigue", str(REF), "--bias-a", "2.4,2.0/3.0", "--max-rotor-temp-c", "92",
                    "--sweep", str(sweep), "--out", str(tmp_path / "out")], capsys,
         r"--bias-a: 2\.0/3\.0 A is a dissimilar pair .* give the map.json of twin design map")
    mp = tmp_path / "map.json"
    mp.write_text(json.dumps({"upper_bias_a": [2.0, 3.0], "lower_bias_a": [2.0, 3.0],
                              "feasible": [[False, True], [False, True]], "gamma": [[1.1, 0.9], [1.2, 0.95]]}))
    kept, out = sweep_permissible(mp, [2.0, (2.0, 3.0), (3.0, 2.0), 3.0])
    assert kept == [(2.0, 3.0), 3.0]
    assert [(r["bias_current_a"], r["lower_bias_current_a"], r["gamma"]) for r in out] == [(2.0, 2.0, 1.1),
                                                                                          (3.0, 2.0, 1.2)]
    _bad(tmp_path, ["plan", "fatigue", str(REF), "--bias-a", "2.0/2.6", "--max-rotor-temp-c", "92",
                    "--sweep", str(mp), "--out", str(tmp_path / "out")], capsys,
         r"--bias-a: 2\.0/2\.6 A \(upper/lower\) is not a point of the map")


def test_plan_with_a_dissimilar_bias(tmp_path, capsys):
    out = tmp_path / "plan"
    assert main(["plan", "fatigue", str(REF), "--bias-a", "2.4,2.0/3.0", "--max-rotor-temp-c", "92",
                 "--cycles", "500", "--out", str(out)]) == 0
    d = json.loads((out / "plan.json").read_text())
    last = d["biases"][-1]
    assert (last["bias_current_a"], last["lower_bias_current_a"]) == (2.0, 3.0)
    assert last["steady_rotor_upper_c"] <= 92.0 and last["limit_binding"]
    assert d["biases"][0]["lower_bias_current_a"] == 2.4
    text = capsys.readouterr().out
    assert re.search(r"^ *2\.00/3\.00 +%.1f " % last["t15k_s"], text, re.M), text
    assert (out / "plan.png").stat().st_size > 10000


def test_posterior_bands_of_a_pair(tmp_path, capsys, trig):
    """``--posterior`` with a pair: the band is keyed by the pair, and its equal pair's band is the single bias's."""
    from twin.thermal.uncertainty import load_posterior, plan_bands
    post = load_posterior(ROOT / "scenarios" / "calibration" / "thermal_section4.posterior.json", trig)
    bands = plan_bands(trig, post, [2.4, (2.4, 2.4), (2.0, 3.0)], max_c=92.0, cycles=1000, t30k_s=1.0, k=4)
    assert bands[2.4] == bands[(2.4, 2.4)]
    assert bands[(2.0, 3.0)]["samples"] == 4 and bands[(2.0, 3.0)]["t15k_s"][0] <= bands[(2.0, 3.0)]["t15k_s"][1]
    out = tmp_path / "plan"
    assert main(["plan", "fatigue", str(REF), "--bias-a", "2.0/3.0", "--max-rotor-temp-c", "92", "--cycles", "500",
                 "--posterior", str(ROOT / "scenarios" / "calibration" / "thermal_section4.posterior.json"),
                 "--posterior-samples", "4", "--out", str(out)]) == 0
    row = json.loads((out / "plan.json").read_text())["biases"][0]
    assert row["band"]["samples"] == 4 and row["band"]["t15k_s"][0] <= row["t15k_s"] + 1.0
    assert re.search(r"^ *2\.00/3\.00 +\d", capsys.readouterr().out.split("5-95 % bands")[1], re.M)


def test_twin_thermal_takes_both_biases_from_a_dissimilar_set(tmp_path):
    """A fatigue scenario whose set gives the lower bearing its own bias (``lower_bias_current_a``): the case
    carries the pair, and its result the loss model of that pair (each bearing's copper at its own bias,
    against the single-bias models)."""
    from twin.thermal.run import load_case, loss_split
    text = (ROOT / "scenarios" / "fatigue_ib_2p4.toml").read_text()
    text = text.replace('controller = "../firmware_model/params/opt_ib_2p4.toml"',
                        f'controller = "{ROOT / "firmware_model" / "params" / "opt_ff_ib_u1p8_l2p8.toml"}"')
    text = text.replace('rig = "rigs/reference.toml"', f'rig = "{REF}"')
    (tmp_path / "f.toml").write_text(text)
    case = load_case(tmp_path / "f.toml")
    assert case.bias_a == (1.8, 2.8)
    split = loss_split(L.loss_model(case.trig, case.bias_a), case.cycle)
    for name, ib in (("amb_copper_upper", 1.8), ("amb_copper_lower", 2.8)):
        one = loss_split(L.loss_model(case.trig, ib), case.cycle)[name]["cycle_mean_w"]
        assert split[name]["cycle_mean_w"] == pytest.approx(one, rel=1e-12)
