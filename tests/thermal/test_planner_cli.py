"""twin thermal and twin plan fatigue: outputs, the planner's answer, bad input (one line, exit 2, nothing written)."""
import json
import re
from pathlib import Path

import pytest

from twin.cli import main
from twin.thermal import cycle as C
from twin.thermal.losses import loss_model
from twin.thermal.network import build_network
from twin.thermal.params import load_thermal_rig
from twin.thermal.planner import plan

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "scenarios" / "rigs" / "reference.toml"
FATIGUE = ROOT / "scenarios" / "fatigue_ib_3p5.toml"


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_plan_gives_the_shortest_hold_below_the_limit():
    trig = load_thermal_rig(REF)
    res = plan(trig, [2.4, 2.6], max_c=92.0, cycles=1000, t30k_s=1.0)
    net = build_network(trig)
    for row in res["biases"]:
        assert row["limit_binding"]
        m = loss_model(trig, row["bias_current_a"])
        assert row["steady_rotor_upper_c"] <= 92.0
        # 0.1 s shorter would exceed it: the shortest hold on the planner's 0.1 s grid
        assert C.steady_upper_c(net, m, C.CycleTimes.paper(1.0, row["t15k_s"] - 0.1)) > 92.0
        assert row["cycle_s"] == pytest.approx(20.0 + 1.0 + row["t15k_s"])
        assert row["test_days"] == pytest.approx(1000 * row["cycle_s"] / 86400)
        assert row["rotor_upper_max_c"] <= 92.0 + 1e-6        # from ambient the rotor approaches it from below
    a, b = res["biases"]
    assert a["t15k_s"] < b["t15k_s"]


def test_twin_thermal_writes_the_run(tmp_path, capsys):
    assert main(["thermal", str(FATIGUE), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    res = json.loads((tmp_path / "fatigue_ib_3p5.thermal.json").read_text())
    for key in ("cycles", "time_h", "rotor_upper_c", "rotor_lower_c", "cycles_to_limit", "steady_rotor_upper_c",
                "steady_rotor_lower_c", "loss_split"):
        assert key in res
    assert len(res["cycles"]) == len(res["rotor_upper_c"]) == 2001
    assert abs(res["cycles_to_limit"] - 387) <= 10                        # the calibrated rig, Fig. 15
    assert f"in cycle {res['cycles_to_limit']} (" in out
    assert res["rotor_upper_c"][-1] > res["rotor_lower_c"][-1]             # the upper position runs hotter
    e = res["energy_balance"]
    assert abs(e["in_j"] - e["out_j"] - e["stored_j"]) / e["in_j"] < 1e-6   # over the 2,000 cycles
    assert (tmp_path / "fatigue_ib_3p5.thermal.png").stat().st_size > 10000
    # the Rerun recording: every node's temperature over the cycles, the losses, the summary
    import rerun.chunk as rrc
    paths = {c.entity_path for c in rrc.RrdReader(str(tmp_path / "fatigue_ib_3p5.thermal.rrd")).stream()}
    for e in ("/plot/temperature/rotor_upper", "/plot/temperature/rotor_lower", "/plot/temperature/water",
              "/plot/loss/amb_rotor_upper", "/bars/loss_high", "/summary", "/figures/thermal"):
        assert e in paths, (e, sorted(paths))


def _bad(tmp_path, argv, capsys, pattern):
    before = tree(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    line = err.splitlines()[-1]            # argparse prints its usage above the one error line
    assert line.startswith(("error: ", "twin plan fatigue: error: ")), err
    assert re.search(pattern, line), err
    assert tree(tmp_path) == before


def _rig_without(tmp_path, table: str) -> Path:
    text = REF.read_text()
    lines, keep, skip = text.splitlines(), [], False
    for ln in lines:
        if ln.startswith("["):
            skip = ln.strip("[] ").split(".")[0] == table
        if not skip:
            keep.append(ln)
    p = tmp_path / "rigs" / f"no_{table}.toml"
    p.parent.mkdir(exist_ok=True)
    p.write_text("\n".join(keep) + "\n")
    return p


def _scenario(tmp_path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text.replace('rig = "rigs/reference.toml"', f'rig = "{REF}"')
                 .replace('"../firmware_model/', f'"{ROOT}/firmware_model/'))
    return p


@pytest.mark.parametrize("case", ["t30k_zero", "t30k_negative", "limit_below_ambient", "limit_unreachable",
                                  "no_losses", "no_thermal", "bias_outside_sweep", "none_permissible"])
def test_plan_bad_input(tmp_path, capsys, case):
    out = tmp_path / "out"
    base = ["plan", "fatigue", str(REF), "--bias-a", "2.4,2.6", "--max-rotor-temp-c", "92", "--cycles", "200",
            "--out", str(out)]
    if case == "t30k_zero":
        _bad(tmp_path, base + ["--t30k-s", "0"], capsys, r"--t30k-s.*0.*> 0")
    elif case == "t30k_negative":
        _bad(tmp_path, base + ["--t30k-s=-1"], capsys, r"--t30k-s.*> 0")
    elif case == "limit_below_ambient":
        argv = base[:]
        argv[argv.index("92")] = "15"
        _bad(tmp_path, argv, capsys, r"--max-rotor-temp-c: 15 °C is not above the ambient 20 °C")
    elif case == "limit_unreachable":
        argv = base[:]
        argv[argv.index("92")] = "45"
        _bad(tmp_path, argv, capsys, r"--max-rotor-temp-c: 45 C cannot be reached .* lowest reachable steady "
                                     r"temperature is \d+\.\d C")
    elif case in ("no_losses", "no_thermal"):
        table = case[3:]
        rig = _rig_without(tmp_path, table)
        argv = base[:]
        argv[2] = str(rig)
        _bad(tmp_path, argv, capsys, rf"no_{table}.toml: \[{table}\]: missing")
    else:
        sweep = tmp_path / "sweep.json"
        sweep.write_text(json.dumps({"bias_current_a": [2.4, 2.5, 2.6], "feasible": [False, True, False],
                                     "gamma": [1.1, 0.99, 1.05]}))
        if case == "bias_outside_sweep":
            _bad(tmp_path, base + ["--sweep", str(sweep), "--bias-a", "2.4,3.0"], capsys,
                 r"--bias-a: 3 A is outside the sweep; it designed 2.4-2.6 A")
        else:
            _bad(tmp_path, base + ["--sweep", str(sweep)], capsys, r"feasible: none of 2.4, 2.6 A is permissible")


@pytest.mark.parametrize("case", ["zero_hold", "no_cycle", "until_below_ambient"])
def test_thermal_bad_input(tmp_path, capsys, case):
    out = tmp_path / "out"
    if case == "zero_hold":
        s = _scenario(tmp_path, FATIGUE.read_text().replace("hold_low_s = 2.0", "hold_low_s = 0.0"))
        _bad(tmp_path, ["thermal", str(s), "--out", str(out)], capsys, r"cycle.hold_low_s: 0 s; a hold time must be > 0 s")
    elif case == "no_cycle":
        s = _scenario(tmp_path, (ROOT / "scenarios" / "runup_ib_2p4.toml").read_text())
        _bad(tmp_path, ["thermal", str(s), "--out", str(out)], capsys, r"\[cycle\]: missing")
    else:
        _bad(tmp_path, ["thermal", str(FATIGUE), "--out", str(out), "--until-c", "10"], capsys,
             r"--until-c: 10 °C is not above the ambient")
