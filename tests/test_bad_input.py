"""Bad input and misuse, one representative case per class (issue 12), for every command.

Each case builds its inputs in ``tmp_path``, runs ``twin.cli.main`` and
asserts the exit status, that stderr names the file / key / option and the
allowed range, that there is no traceback, and what ``tmp_path`` holds
before and after (a refused command leaves it exactly as it was).
"""
from __future__ import annotations

import shutil
import re
from pathlib import Path

import numpy as np
import pytest

from twin import checks
from twin.cli import main
from twin.runlog.reader import MCAP_MAGIC

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "scenarios" / "rigs" / "reference.toml"
PLAIN = ROOT / "scenarios" / "rigs" / "examples" / "plain_rotor.toml"
LOW = ROOT / "firmware_model" / "params" / "pid_runup_low_speed.toml"
HIGH = ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml"
SMOKE = ROOT / "scenarios" / "smoke.toml"

SCENARIO = """
[scenario]
name = "short"
rig = "{rig}"
controller = "{ctl}"
[[speed]]
kind = "ramp"
to_rpm = {to_rpm}
duration_s = {dur}
[simulation]
log = "{log}"
speed_cell_rpm = 1000.0
"""


def scenario(tmp, *, rig=REF, ctl=LOW, to_rpm=1000.0, dur=0.01, log="full", extra="", name="bad.toml"):
    p = tmp / name
    p.write_text(SCENARIO.format(rig=rig, ctl=ctl, to_rpm=to_rpm, dur=dur, log=log) + extra)
    return p


def tree(root: Path) -> list[str]:
    """Every path under ``root`` with its size (files), sorted."""
    return sorted(f"{p.relative_to(root)}:{p.stat().st_size if p.is_file() else 'dir'}" for p in root.rglob("*"))


def mcap_log(tmp) -> Path:
    """A small complete run log (synthetic signals)."""
    from twin.runlog import RunLogWriter, standard_channels, standard_limits
    from twin.runlog.synthetic import runup_block
    p = tmp / "run.mcap"
    with RunLogWriter(p, channels=standard_channels(), limits=standard_limits(), metadata={"scenario": "t"}) as w:
        w.append(0, runup_block(0, 400, duration_s=0.01, top_rpm=100.0))
    p.with_suffix(".rbl").unlink()
    return p


# --- each case: (setup(tmp) -> argv, expected substrings of stderr); exit status 2, nothing written -------

def _binary_scenario(t):
    (t / "s.toml").write_bytes(b"[scenario]\x00\x01\x02")
    return ["run", str(t / "s.toml"), "--out", str(t / "out")], [str(t / "s.toml"), "binary data", "TOML"]


def _non_utf8_rig(t):
    (t / "rig.toml").write_bytes(PLAIN.read_bytes().replace(b"# A plain", b"# \xe9 plain"))
    return ["campbell", str(t / "rig.toml")], [str(t / "rig.toml"), "not UTF-8", "offset"]


def _params_is_a_folder(t):
    (t / "p.toml").mkdir()
    return ["sensitivity", str(REF), str(t / "p.toml")], [str(t / "p.toml"), "is a folder; expected a file"]


def _empty_params(t):
    (t / "p.toml").write_text("")
    return ["firmware", "registers", str(t / "p.toml")], [str(t / "p.toml"), "file is empty"]


def _vectors_header_not_json(t):
    (t / "vec").mkdir()
    (t / "vec" / "header.json").write_text("{not json")
    (t / "vec" / "vectors.csv").write_text("tick\n0\n")
    return ["firmware", "check", str(t / "vec")], [str(t / "vec" / "header.json"), "not valid JSON"]


def _vectors_source_not_utf8(t):
    (t / "src.toml").write_bytes(b"name = \"\xff\"\n")
    return (["firmware", "vectors", str(t / "src.toml"), "--out", str(t / "v")],
            [str(t / "src.toml"), "SOURCE", "not UTF-8"])


def _magic_only_mcap(t):
    (t / "m.mcap").write_bytes(MCAP_MAGIC)
    return ["view", str(t / "m.mcap")], [str(t / "m.mcap"), "LOG", "8 bytes", "twin.run"]


def _truncated_mcap(t):
    log = mcap_log(t)
    cut = t / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:60])
    log.unlink()
    return ["replay", str(cut)], [str(cut), "LOG", "truncated"]


def _empty_mcap(t):
    (t / "e.mcap").write_bytes(b"")
    return ["replay", str(t / "e.mcap")], [str(t / "e.mcap"), "file is empty"]


def _bench_scenario_folder(t):
    (t / "s.toml").mkdir()
    return ["bench", str(t / "s.toml"), "--seconds", "0.01"], [str(t / "s.toml"), "is a folder"]


def _plain_rotor_run(t):
    p = scenario(t, rig=PLAIN)
    return ["run", str(p), "--out", str(t / "out")], [str(PLAIN), "[amb], [sensors], [amplifier], [stator]",
                                                      "missing", "a scenario run"]


def _plain_rotor_sensitivity(t):
    return ["sensitivity", str(PLAIN), str(LOW)], [str(PLAIN), "[amb]", "twin sensitivity"]


def _out_is_a_file(t):
    (t / "out").write_text("notes")
    return ["run", str(scenario(t)), "--out", str(t / "out")], [str(t / "out"), "--out", "is a file"]


def _out_empty(t):
    return ["run", str(scenario(t)), "--out", ""], ["--out", "empty; expected a folder"]


def _out_unwritable_log_off(t):
    if not Path("/sys").is_dir():
        pytest.skip("no /sys")
    return (["run", str(scenario(t, log="off")), "--out", "/sys/twin-out"],
            ["/sys/twin-out", "--out", "cannot be created"])


def _json_into_missing_folder(t):
    return (["campbell", str(PLAIN), "--speeds-rpm", "0", "--json", str(t / "nope" / "c.json")],
            [str(t / "nope" / "c.json"), "--json", "does not exist"])


def _disk_space(t):
    need = 6.0e6 * 300000.0   # twin.sim.cli.LOG_BYTES_PER_S["full"] x the run
    if shutil.disk_usage(t).free > need:
        pytest.skip("more than 1.8 TB free")
    p = scenario(t, to_rpm=0.0, dur=300000.0)
    # an implausible run length is named as the likely cause: the scenario's step, not only --out
    return ["run", str(p), "--out", str(t / "out")], [str(p), "speed[0].duration_s", "1.8 TB", str(t / "out"),
                                                      "milliseconds written as seconds"]


def _disk_mass_overflows(t):
    rig = t / "heavy.toml"
    text = REF.read_text()
    i = text.index("mass_kg = 1.3")  # the first disk of the reference rig
    rig.write_text(text[:i] + "mass_kg = 1e308" + text[i + len("mass_kg = 1.3"):])
    out = t / "c.json"
    return ["campbell", str(rig), "--json", str(out)], [str(rig), "rotor.disks[0].mass_kg", "10000"]


def _mcap_cut_inside_its_first_block(t):
    log = mcap_log(t)
    cut = t / "half.mcap"
    cut.write_bytes(log.read_bytes()[:log.stat().st_size // 2])
    log.unlink()
    return ["replay", str(cut), "--rrd", str(t / "half.rrd")], [str(cut), "LOG", "truncated", "nothing to show"]


def _mcap_cut_measure_campbell(t):
    argv, _ = _mcap_cut_inside_its_first_block(t)
    cut = argv[1]
    return (["measure", "campbell", cut, "--png", str(t / "c.png"), "--model-speeds", "0"],
            [cut, "LOG", "truncated", "nothing to measure"])


def _name_escapes_out(t):
    p = scenario(t)
    p.write_text(p.read_text().replace('name = "short"', 'name = "../../evil"'))
    return ["run", str(p), "--out", str(t / "out" / "sub")], [str(p), "scenario.name", "'../../evil'", "'/'"]


def _existing_blueprint(t):
    (t / "out").mkdir()
    (t / "out" / "short.rbl").write_text("hand-edited")
    return ["run", str(scenario(t)), "--out", str(t / "out")], [str(t / "out" / "short.rbl"), "--overwrite"]


def _cannot_levitate(t):
    # the run-up PID with a tenth of its proportional gain: k_i Kp no longer beats the negative stiffness
    weak = t / "weak.toml"
    weak.write_text(re.sub(r"kp_a_per_m = ([0-9.e+]+)", lambda m: f"kp_a_per_m = {float(m.group(1)) / 10:g}",
                           Path(LOW).read_text()))
    p = scenario(t, ctl=weak, to_rpm=30000.0, dur=1.0)
    return ["run", str(p), "--out", str(t / "out")], [str(weak), "cannot levitate", "unstable at 0 rpm",
                                                      "from 0 to 30000 rpm", "--force"]


def _switch_never_fires(t):
    p = scenario(t, extra=f'[[switch]]\nat_speed_rpm = 6000.0\ncontroller = "{HIGH}"\n')
    return ["run", str(p), "--out", str(t / "out")], [str(p), "switch[0].at_speed_rpm", "6000 rpm is never reached",
                                                      "[0, 1000] rpm"]


def _fault_after_end(t):
    p = scenario(t, extra='[[fault]]\nkind = "controller_off"\nat_time_s = 0.01\n')
    return ["run", str(p), "--out", str(t / "out")], [str(p), "fault[0].at_time_s", "never fires", "[0, 0.01)"]


def _duration_exact(t):
    p = scenario(t, to_rpm=0.0, dur=300000.0, extra='[[speed]]\nkind = "hold"\nduration_s = 0.1\n')
    return ["run", str(p), "--out", str(t / "out")], [str(p), "total duration 300000.1 s exceeds 300000 s"]


def _speeds_zero_count(t):
    return ["campbell", str(PLAIN), "--speeds-rpm", "0:40000:0"], ["--speeds-rpm", "count 0", "count >= 1"]


def _negative_fmax(t):
    return ["campbell", str(PLAIN), "--fmax-hz", "-5"], ["--fmax-hz", "expected a number > 0"]


def _zero_seconds(t):
    return ["bench", str(SMOKE), "--seconds", "0"], ["--seconds", "expected a number > 0"]


def _negative_ticks(t):
    return (["firmware", "vectors", str(LOW), "--out", str(t / "v"), "--ticks", "-5"],
            ["--ticks", "expected an integer >= 1"])


def _negative_window(t):
    return ["replay", str(t / "x.mcap"), "--from", "-1"], ["--from", "expected a number >= 0"]


REFUSED = {
    "file: binary scenario (run)": _binary_scenario,
    "file: rig not UTF-8 (campbell)": _non_utf8_rig,
    "file: params is a folder (sensitivity)": _params_is_a_folder,
    "file: empty params (firmware registers)": _empty_params,
    "file: header.json not JSON (firmware check)": _vectors_header_not_json,
    "file: vectors source not UTF-8 (firmware vectors)": _vectors_source_not_utf8,
    "file: MCAP of only the magic (view)": _magic_only_mcap,
    "file: truncated MCAP (replay)": _truncated_mcap,
    "file: empty MCAP (replay)": _empty_mcap,
    "file: scenario is a folder (bench)": _bench_scenario_folder,
    "rig: plain rotor (run)": _plain_rotor_run,
    "rig: plain rotor (sensitivity)": _plain_rotor_sensitivity,
    "output: --out is a file": _out_is_a_file,
    "output: --out empty": _out_empty,
    "output: --out not writable, --log off": _out_unwritable_log_off,
    "output: --json into a missing folder": _json_into_missing_folder,
    "output: disk space for the log": _disk_space,
    "rig: disk mass 1e308 overflows the matrices (campbell)": _disk_mass_overflows,
    "file: MCAP cut at half of its first block (replay)": _mcap_cut_inside_its_first_block,
    "file: MCAP cut at half of its first block (measure campbell)": _mcap_cut_measure_campbell,
    "name: scenario name with ../": _name_escapes_out,
    "name: existing .rbl is not overwritten": _existing_blueprint,
    "nonsense: controller cannot levitate": _cannot_levitate,
    "nonsense: switch speed never reached": _switch_never_fires,
    "nonsense: fault at the end": _fault_after_end,
    "nonsense: exact numbers in messages": _duration_exact,
    "option: --speeds-rpm 0:40000:0": _speeds_zero_count,
    "option: negative --fmax-hz": _negative_fmax,
    "option: --seconds 0": _zero_seconds,
    "option: negative --ticks": _negative_ticks,
    "option: negative --from": _negative_window,
}


@pytest.mark.parametrize("case", list(REFUSED), ids=list(REFUSED))
def test_bad_input_is_refused_in_one_line_and_leaves_nothing(case, tmp_path, capsys):
    work = tmp_path / "work"
    work.mkdir()
    argv, expected = REFUSED[case](work)
    before = tree(tmp_path)
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for text in expected:
        assert text in err, (text, err)
    # one line of error (argparse adds its usage lines before it)
    assert len([line for line in err.splitlines() if "error:" in line]) == 1
    assert tree(tmp_path) == before


def test_implausible_rig_values_are_warned_with_the_plausible_range(tmp_path, capsys):
    """Density in g/cm3 as kg/m3, a disk mass in g as kg, a diameter in cm as m: warned, then computed."""
    text = (PLAIN.read_text().replace("density_kg_m3 = 7810.0", "density_kg_m3 = 7.81")
            .replace("mass_kg = 1.62", "mass_kg = 1620.0").replace("outer_diameter_m = 0.04", "outer_diameter_m = 4.0"))
    rig = tmp_path / "rig.toml"
    rig.write_text(text)
    out = tmp_path / "c.json"
    assert main(["campbell", str(rig), "--speeds-rpm", "0", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    for key, rng in (("rotor.elements[0].density_kg_m3", "plausible [1000, 22000]"),
                     ("rotor.disks[0].mass_kg", "plausible [0, 100]"),
                     ("rotor.elements[0].outer_diameter_m", "plausible [0.001, 0.5]")):
        line = next(line for line in err.splitlines() if key in line)
        assert line.startswith(f"warning: {rig}: {key}:") and rng in line
    assert out.exists()


def test_force_runs_a_controller_set_that_fails_the_levitation_check(tmp_path, capsys):
    p = scenario(tmp_path, to_rpm=30000.0, dur=0.005, log="off")
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--quiet", "--force"]) == 0
    assert sorted(f.name for f in out.iterdir()) == ["short.envelope.png", "short.summary.json"]


def test_shipped_plain_rotor_is_plausible(capsys):
    from twin.inputs.rig import load_rig
    load_rig(PLAIN)
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("value, text", [(300000.1, "300000.1"), (300000.0, "300000"), (1e-5, "1e-05"),
                                         (2.11e11, "2.11e+11"), (0.1 + 0.2, "0.30000000000000004")])
def test_numbers_in_messages_read_back_exactly(value, text):
    assert checks.num(value) == text and float(checks.num(value)) == value


def test_speed_type_accepts_ranges_and_lists():
    assert np.array_equal(checks.speeds_rpm("0:100:3"), [0.0, 50.0, 100.0])
    assert np.array_equal(checks.speeds_rpm("300,100"), [100.0, 300.0])


def test_console_script_prints_one_line_without_traceback(tmp_path):
    """The same path through a real process: ``python -m twin.cli`` exits 2 with one line on stderr."""
    import subprocess
    import sys
    p = tmp_path / "s.toml"
    p.write_bytes(b"\xe9t\xe9 = 1\n")  # Latin-1, not UTF-8
    r = subprocess.run([sys.executable, "-m", "twin.cli", "campbell", str(p)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [f"error: {p}: (file): not UTF-8 text (byte 0xe9 at offset 0); "
                                             "expected a TOML file"]
