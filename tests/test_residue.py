"""Residue of the command line and the docs, one test per item: each failed before its fix."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from twin.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "scenarios" / "rigs" / "reference.toml"
SMOKE = ROOT / "scenarios" / "smoke.toml"


def test_bench_default_scenario_exists():
    # the default of `twin bench` pointed at twin/scenarios/runup_0_30k.toml after the layout move
    a = build_parser().parse_args(["bench"])
    assert Path(a.scenario) == ROOT / "scenarios" / "runup_0_30k.toml" and Path(a.scenario).is_file()


# --- twin view -------------------------------------------------------------------------------------

def _log(tmp_path):
    from twin.runlog import RunLogWriter, standard_channels, standard_limits
    from twin.runlog.synthetic import runup_block
    p = tmp_path / "run.mcap"
    with RunLogWriter(p, channels=standard_channels(), limits=standard_limits(), metadata={"scenario": "t"}) as w:
        w.append(0, runup_block(0, 400, duration_s=0.01, top_rpm=100.0))
    return p


def test_view_without_a_display_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    # before: the native viewer was spawned and the command ended in a gRPC traceback after 6 s
    import sys
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    import subprocess
    log = _log(tmp_path)
    assert main(["replay", str(log), "--rrd", str(tmp_path / "run.rrd")]) == 0
    capsys.readouterr()
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("no viewer may be started"))
    for name in ("run.mcap", "run.rrd"):
        assert main(["view", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "no display" in err and "--web" in err
        assert "Traceback" not in err


def test_view_accepts_the_recording_that_replay_writes(tmp_path, capsys, monkeypatch):
    # before: `twin view RUN.rrd` was refused ("not a run log"), though `twin replay` writes it
    log = _log(tmp_path)
    rrd = tmp_path / "run.rrd"
    assert main(["replay", str(log), "--rrd", str(rrd)]) == 0 and rrd.stat().st_size > 0
    monkeypatch.setenv("DISPLAY", ":0")
    import subprocess
    calls = []

    class Proc:
        def __init__(self, cmd, *a, **k):
            calls.append(cmd)

        def wait(self):
            return 0
    monkeypatch.setattr(subprocess, "Popen", Proc)
    capsys.readouterr()
    assert main(["view", str(rrd)]) == 0
    assert calls[-1][-1] == str(rrd) and Path(calls[-1][0]).name.startswith("rerun")
    assert main(["view", str(rrd), "--web", "--no-browser", "--web-port", "9123"]) == 0
    assert "--serve-web" in calls[-1] and "9123" in calls[-1] and calls[-1][-1] == str(rrd)
    assert main(["view", str(rrd), "--from", "0.1"]) == 2
    assert "--from" in capsys.readouterr().err


# --- twin plan fatigue -----------------------------------------------------------------------------

def test_plan_refuses_a_decimal_comma(tmp_path, capsys):
    # before: "2,4" planned 2.0 A and 4.0 A without a word
    code = main(["plan", "fatigue", str(RIG), "--bias-a", "2,4", "--max-rotor-temp-c", "92", "--out",
                 str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 2 and "--bias-a" in err and "decimal comma" in err and "2.4" in err
    assert not (tmp_path / "p").exists()
    # a list written with decimal points, and a single whole number, are fine
    parser = build_parser()
    assert parser.parse_args(["plan", "fatigue", "r", "--bias-a", "2.0,4.0", "--max-rotor-temp-c", "92",
                              "--out", "o"]).bias_a == [2.0, 4.0]
    assert parser.parse_args(["plan", "fatigue", "r", "--bias-a", "3", "--max-rotor-temp-c", "92",
                              "--out", "o"]).bias_a == [3.0]


def test_design_sweep_refuses_a_decimal_comma(tmp_path, capsys):
    assert main(["design", "sweep", str(RIG), "--bias-a", "2,4", "--out", str(tmp_path / "d")]) == 2
    assert "decimal comma" in capsys.readouterr().err
    assert main(["design", "sweep", str(RIG), "--bias-a", "2.0:6.0:0.1", "--anchor-a", "4,3", "--out",
                 str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "--anchor-a" in err and "decimal comma" in err


def test_plan_refuses_a_rotor_limit_in_kelvin_and_warns_above_the_magnets(tmp_path, capsys):
    # before: 365 (kelvin typed as Celsius) planned above the magnets' limit without a word
    code = main(["plan", "fatigue", str(RIG), "--bias-a", "2.4", "--max-rotor-temp-c", "365", "--out",
                 str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 2 and "--max-rotor-temp-c" in err and "kelvin" in err and "100 °C" in err
    assert not (tmp_path / "p").exists()
    from twin.thermal.cli import _rotor_limit_c
    assert _rotor_limit_c("92") == 92.0 and "warning" not in capsys.readouterr().err
    assert _rotor_limit_c("120") == 120.0
    warn = capsys.readouterr().err
    assert "warning: command line: --max-rotor-temp-c:" in warn and "plausible range" in warn


# --- twin run --------------------------------------------------------------------------------------

def test_run_prints_its_duration_without_float_noise_and_lists_every_file(tmp_path, capsys):
    # smoke's steps 0.1 s + 0.2 s sum to 0.30000000000000004 in binary floating point
    text = SMOKE.read_text().replace('rig = "rigs/reference.toml"', f'rig = "{RIG.as_posix()}"')
    text = text.replace('controller = "../firmware_model/params/',
                        f'controller = "{(ROOT / "firmware_model" / "params").as_posix()}/')
    text = text.replace("duration_s = 0.1", "duration_s = 0.01").replace("duration_s = 0.2", "duration_s = 0.05")
    scn = tmp_path / "smoke.toml"
    scn.write_text(text)
    assert 0.01 + 0.05 != 0.06
    out = tmp_path / "out"
    assert main(["run", str(scn), "--out", str(out), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "compiling smoke (0.06 s," in cap.err and "0.060000000000000005" not in cap.err
    wrote = next(line for line in cap.out.splitlines() if line.startswith("wrote "))
    listed = {Path(p.strip()).name for p in wrote[len("wrote "):].split(",")}
    assert listed == {p.name for p in out.iterdir()}          # every file written, nothing else
    assert {".mcap", ".rbl", ".rrd", ".json", ".png"} <= {Path(n).suffix for n in listed}


def test_run_help_names_every_file_it_writes():
    from twin.sim.cli import run_outputs
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices and "run" in a.choices)
    desc = sub.choices["run"].description
    for path in run_outputs(Path("."), "NAME", "full").values():
        assert path.name.replace("NAME", "<name>") in desc, path.name


# --- twin gamma and its figure ---------------------------------------------------------------------

def _curve(Gamma_top=2.66):
    from twin.design.gamma import GammaCurve
    sp = np.linspace(0.0, 30_000.0, 31)
    G = np.full_like(sp, 0.992)
    G[20] = Gamma_top
    S4 = np.full((sp.size, 4), 0.8)
    return GammaCurve(sp, G, S4.max(axis=1), S4)


def test_gamma_figure_title_states_the_verdict(tmp_path):
    # before: titled "gamma = 0.992" on a design whose Gamma reaches 2.66 and which is not permissible
    from twin.design.report import plot_gamma
    title = plot_gamma(_curve(), tmp_path / "g.png", name="opt_ib_2p4", bias_a=2.4, gamma=0.992)
    assert "Gamma_max = 2.660 > 1" in title and "not permissible" in title and (tmp_path / "g.png").stat().st_size
    ok = plot_gamma(_curve(0.95), tmp_path / "h.png", name="opt_ib_4p3", bias_a=4.3)
    assert "Gamma_max = 0.992 <= 1, permissible" in ok


def test_design_writes_the_verdict_into_the_gamma_title(tmp_path, monkeypatch):
    from twin.design import report
    seen = {}
    monkeypatch.setattr(report, "plot_gamma", lambda c, p, **k: seen.update(k))
    monkeypatch.setattr(report, "params_toml", lambda ps, header: "")
    from types import SimpleNamespace
    r = SimpleNamespace(name="n", speeds_G_rpm=[0.0], speeds_S_rpm=[0.0], bias_current_a=2.4, gamma_exact=0.992,
                        tustin={}, curve=_curve(), feasible=False, wall_time_s=1.0, evaluations=3, stop_reason="x",
                        params=None, to_json=lambda: {})
    report.write_design(r, tmp_path, rig_source="rig")
    assert seen["name"] == "n" and seen["permissible"] is False and seen["bias_a"] == 2.4


def test_gamma_prints_the_files_it_wrote_and_a_verdict(tmp_path, capsys, monkeypatch):
    # before: `twin gamma` printed neither; the curve is a stand-in (the real one takes minutes)
    import twin.design.gamma as G
    monkeypatch.setattr(G, "gamma_curve", lambda *a, **k: _curve())
    js, png = tmp_path / "g.json", tmp_path / "g.png"
    params = ROOT / "firmware_model" / "params" / "opt_ib_2p4.toml"
    assert main(["gamma", str(RIG), str(params), "--json", str(js), "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "verdict: Gamma_max 2.66 > 1" in out and "not permissible" in out
    assert f"wrote {js}, {png}" in out and json.loads(js.read_text())["Gamma_max"] == pytest.approx(2.66)


# --- shipped documents -----------------------------------------------------------------------------

def test_params_readme_names_the_shipped_optimised_sets():
    # before: it said no optimised sets ship and named them optimised_ib_*, while opt_ib_*.toml ship
    d = ROOT / "firmware_model" / "params"
    text = (d / "README.md").read_text()
    shipped = sorted(p.name for p in d.glob("opt_ib_*.toml"))
    assert shipped and "optimised_ib_" not in text and "none\nare provided" not in text
    for name in shipped:
        row = next(line for line in text.splitlines() if f"`{name}`" in line)
        gamma = re.search(r"gamma = ([\d.]+) \(exact", (d / name).read_text()).group(1)
        assert gamma in row, (name, gamma)


def test_docs_state_the_runup_critical_speeds_of_the_shipped_summary():
    # before: the README said 1,325, 4,275 and 12,275 rpm; the shipped summary says 1,275 and 12,225 rpm
    want = json.loads((ROOT / "docs" / "runups" / "runup_0_30k.summary.json").read_text())["critical_speeds_rpm"]
    found = []
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = md.read_text()
        for m in re.finditer(r"critical speeds\s+from\s+the\s+1x\s+response\s+at\s+([\d,\s]+(?:and\s+[\d,]+)?)\s*rpm",
                             text):
            vals = [float(v.replace(",", "")) for v in re.findall(r"\d[\d,]*\d|\d", m.group(1))]
            found.append((md.name, vals))
    assert found, "no document states the run-up's critical speeds"
    for name, vals in found:
        assert vals == want, (name, vals, want)
