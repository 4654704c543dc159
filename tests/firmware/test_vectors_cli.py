"""Vector files, golden vectors, and the ``twin firmware`` CLI."""
from __future__ import annotations

import json

import numpy as np

from firmware_model import regmap as rm
from firmware_model.oracle import OracleController
from firmware_model.params import registers_from_file
from firmware_model.vectors import check_vectors, read_vectors
from twin.cli import main

from .conftest import DATA_DIR, PARAMS_DIR

HI = str(PARAMS_DIR / "pid_runup_high_speed.toml")


def test_golden_vectors_match_model_and_oracle():
    gold = DATA_DIR / "golden_high_speed"
    header, table = read_vectors(gold)
    # a datapath version 2 pair: read as version 3 with the compensation off
    assert header["datapath_version"] == 2 and len(header["registers"]) == 62
    regs, state0 = rm.upgrade_v2(header["registers"], header["initial_state"])
    # registers in the golden header are still what the frozen parameter file quantises to
    assert [int(r) for r in regs] == [int(r) for r in registers_from_file(DATA_DIR / "golden_params.toml")]
    assert check_vectors(gold).ok
    # independent: the oracle reproduces the stored duties and states
    oc = OracleController(regs, state0)
    duties, states = oc.run(table[:, 1:9], trace=True)
    assert np.array_equal(np.array(duties), table[:, 9:13])
    assert np.array_equal(np.array(states)[:, :60], table[:, 13:])
    assert not np.array(states)[:, 60:].any()


def test_vectors_check_roundtrip_and_mismatch(tmp_path, capsys):
    out = tmp_path / "vec"
    assert main(["firmware", "vectors", HI, "--out", str(out), "--ticks", "300", "--seed", "3"]) == 0
    assert main(["firmware", "check", str(out)]) == 0
    # refuses to overwrite without --force
    assert main(["firmware", "vectors", HI, "--out", str(out), "--ticks", "10"]) == 2
    # corrupt one state register: check names tick and column, exits non-zero
    lines = (out / "vectors.csv").read_text().splitlines()
    header = json.loads((out / "header.json").read_text())
    col = header["columns"].index("lower_y.cur_int")
    row = lines[1 + 123].split(",")
    row[col] = str(int(row[col]) + 1)
    lines[1 + 123] = ",".join(row)
    (out / "vectors.csv").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["firmware", "check", str(out)]) == 1
    msg = capsys.readouterr().out
    assert "tick 123" in msg and "lower_y.cur_int" in msg
    assert main(["firmware", "vectors", HI, "--out", str(out), "--ticks", "10", "--force"]) == 0


def test_registers_and_verify_cli(tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["firmware", "registers", HI, "--json", str(js)]) == 0
    m = json.loads(js.read_text())
    assert m["nreg"] == 71 and sum("rel_error" in r for r in m["registers"]) == 22
    vj = tmp_path / "v.json"
    assert main(["firmware", "verify", HI, "--ticks", "1500", "--json", str(vj)]) == 0
    rep = json.loads(vj.read_text())
    assert rep["ok"] and rep["bit_exact"]["duty_mismatches"] == 0
    # closed loop on the twin: same noise, fixed vs float differ by about an ADC LSB (15 nm)
    cl = rep["closed_loop"]
    assert 0 < max(cl["max_abs_difference_m"].values()) < 200e-9
    assert max(cl["max_abs_difference_a"].values()) < 0.02
    assert "closed loop on the twin" in capsys.readouterr().out


def test_bad_params_cli_names_key(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text((PARAMS_DIR / "pid_runup_high_speed.toml").read_text().replace(
        "d_lowpass_hz = 2000.0", "d_lowpass_hz = 1.0", 1))
    assert main(["firmware", "registers", str(p)]) == 2
    assert "position.upper.d_lowpass_hz" in capsys.readouterr().err


def test_check_refuses_registers_outside_their_range(tmp_path, capsys):
    # an RTL dump whose header carries a register the datapath's width budget does not cover
    out = tmp_path / "vec"
    assert main(["firmware", "vectors", HI, "--out", str(out), "--ticks", "20"]) == 0
    header = json.loads((out / "header.json").read_text())
    for idx, value, needle in ((47, 1 << 25, "registers[47] (upper.icmd_max): 33554432 outside the allowed range "
                                              "[0, 25165823]"),
                               (0, 1, "registers[0] (version)")):
        bad = dict(header, registers=list(header["registers"]))
        bad["registers"][idx] = value
        (out / "header.json").write_text(json.dumps(bad))
        capsys.readouterr()
        assert main(["firmware", "check", str(out)]) == 2
        err = capsys.readouterr().err
        assert str(out / "header.json") in err and needle in err and "Traceback" not in err, err
    bad = dict(header, datapath_version=1)
    (out / "header.json").write_text(json.dumps(bad))
    assert main(["firmware", "check", str(out)]) == 2
    assert "datapath_version: 1: this model implements datapath version 3" in capsys.readouterr().err
