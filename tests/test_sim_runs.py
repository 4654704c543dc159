"""Whole runs: determinism, chunking, scenario validation, faults, the CLI."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from twin.errors import InputError
from twin.inputs.rig import load_rig
from twin.inputs.scenario import load_scenario
from twin.sim import kernel as kn
from twin.sim import state
from twin.sim import model as mdl
from twin.sim.runner import make_block, make_data, simulate

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "scenarios" / "smoke.toml"


@pytest.fixture(scope="module")
def smoke():
    scn = load_scenario(SMOKE)
    rig = load_rig(scn.rig_path)
    return scn, rig, mdl.compile_model(rig, scn)


def _run(m, seed, sizes, log=True):
    d = make_data(m, seed)
    logs = []
    for n in sizes:
        out = make_block(m, n, log_on=log, shapes_per_block=2)
        kn.run_ticks(m, d, n, log, out)
        logs.append((out.log_adc[:n].copy(), out.log_defl[:n].copy(), out.log_f[:n].copy()))
    cat = [np.concatenate([lg[i] for lg in logs]) for i in range(3)]
    return d, cat


def test_same_seed_is_bit_identical_and_chunking_changes_nothing(smoke):
    scn, rig, m = smoke
    d1, a1 = _run(m, 11, [3000])
    d2, a2 = _run(m, 11, [3000])
    d3, a3 = _run(m, 11, [1, 999, 1234, 766])
    for x, y in ((d1, d2), (d1, d3)):
        for f in state.SimData._fields:
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f), err_msg=f)
    for p, q in zip(a1, a3):
        np.testing.assert_array_equal(p, q)
    d4, a4 = _run(m, 12, [3000])
    assert not np.array_equal(a1[0], a4[0])  # the seed matters (noise on)


def test_looked_up_pulse_exponentials_give_the_computed_run_to_the_bit(smoke):
    """The kernel looks up each duty code's two exponentials (parts.pulse_growth_table); a model whose
    table is empty (duty_max -1: every code beyond it) computes them in the tick: the same run."""
    scn, rig, m = smoke
    d1, a1 = _run(m, 11, [3000])
    d2, a2 = _run(m._replace(duty_max=-1), 11, [3000])
    assert np.abs(d1.duty).max() > 100  # the run drives the coils
    for f in ("zr", "zi", "coil_i", "cur_filt", "duty", "fw_state", "pos_next", "sen_s"):
        np.testing.assert_array_equal(getattr(d1, f), getattr(d2, f), err_msg=f)
    for p, q in zip(a1, a2):
        np.testing.assert_array_equal(p, q)


def test_the_warm_up_compiles_what_a_run_calls(smoke):
    """twin.sim.warmup compiles the tick loop's callees for the argument types run_ticks passes, and the rotor-loss
    meter's kernels for the types a run hands them (the run adds no specialisation); with the cache warm
    it starts nothing."""
    from numba import typeof
    from twin.sim import warmup
    from twin.thermal import rotorloss
    scn, rig, m = smoke
    d = make_data(m, 1)
    warmup.meter_warmup(rig.source)
    kernels = (rotorloss.rotor_loss_samples, rotorloss._windows)
    assert [len(k.signatures) for k in kernels] == [1, 1]
    simulate(scn, rig=rig, model=m, progress=False, max_ticks=400)
    assert [len(k.signatures) for k in kernels] == [1, 1]
    # the second process compiles the tick loop's callees for the types of what the loop passes them
    passed = {"_fw_step_call": (d.fw_regs, d.fw_state, d.fw_counters, d.adc, d.duty),
              "_amb_force_pair_call": (m.amb_p,) + (0.0,) * 10,
              "_contact_forces_call": (m.cell_czT_re[0], m.cell_czT_im[0], m.cell_hcon[0], d.y, d.zr, d.zi, d.u,
                                       d.con_scratch, d.race_omega, m.con_gap_m, m.con_radius_m,
                                       m.con_race_inertia, m.con_k, m.con_c, m.con_mu, 0.0, m.dt_s),
              "_float_step_call": (d.fw_fregs, d.fw_fstate, d.adc, d.duty_f)}
    assert [name for name, _ in warmup.callee_signatures()] == list(passed)
    for name, sig in warmup.callee_signatures():
        assert sig == tuple(typeof(a) for a in passed[name]), name
    warm = warmup.start(rig.source)
    started = warm.started
    warm.close()  # a process started by mistake is not left behind
    assert not started


def test_the_warm_up_finds_a_cold_cache_by_the_index_files_name(tmp_path, monkeypatch):
    """Cold means no index of the firmware step under NUMBA_CACHE_DIR (or beside the sources); a lock
    file alone is no entry."""
    from twin.sim import warmup
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    sub = tmp_path / "work_main_twin_sim"
    sub.mkdir()
    (sub / "kernel._fw_step_call-121.py311.nbi.lock").write_text("")
    assert warmup._cold()
    (sub / "kernel._fw_step_call-121.py311.nbi").write_bytes(b"")
    assert not warmup._cold()


def test_smoke_run_levitates_within_limits(smoke):
    scn, rig, m = smoke
    res = simulate(scn, rig=rig, model=m, progress=False)
    s = res.summary
    assert s["within_limits"]
    assert max(s["max_abs_deflection_m"].values()) < 50e-6
    assert all(v == 0 for v in s["touchdown_contacts"].values())
    assert max(s["max_abs_control_current_a"].values()) < 7.6
    assert s["sim_time_s"] == pytest.approx(0.3)
    # the 1x response per 50 rpm bin at every location, the first three as in RunResult
    sync = json.loads(json.dumps(s))["synchronous_response_m"]
    assert list(sync) == ["speeds_rpm", *mdl.SYNC_LOCATIONS]
    rpm = np.array(sync["speeds_rpm"])
    assert np.all(np.diff(rpm) == 50.0) and rpm[0] == 25.0 and rpm[-1] == 3025.0  # the last tick is at 3,000 rpm
    np.testing.assert_array_equal(rpm, res.sync_rpm)
    for row, loc in enumerate(("upper_sensor", "lower_sensor", "specimen")):
        np.testing.assert_array_equal(sync[loc], res.sync_amp_m[row])
    assert all(len(sync[loc]) == len(rpm) and min(sync[loc]) > 0 for loc in mdl.SYNC_LOCATIONS)
    # 0.3 s to 3,000 rpm dwells 5 ms (< 0.25 revolution) per 50 rpm bin: no 1x estimate, no critical speed
    assert s["critical_speeds_rpm"] == []


def test_controller_off_drops_rotor_on_touchdown_bearings(smoke):
    scn, rig, m = smoke
    scn2 = load_scenario(ROOT / "scenarios" / "faults" / "controller_off.toml")
    scn2 = dataclasses.replace(scn2, segments=(dataclasses.replace(scn2.segments[0], duration_s=0.4),),
                               faults=(dataclasses.replace(scn2.faults[0], at_time_s=0.05),))
    res = simulate(scn2, rig=rig, progress=False)
    s = res.summary
    assert s["touchdown_contacts"]["touchdown_upper"] > 0 and s["touchdown_contacts"]["touchdown_lower"] > 0
    kinds = {e[1] for e in res.events}
    assert {"fault", "touchdown_contact"} <= kinds
    # the touchdown bearings catch the rotor: the AMB gap (0.4 mm) is never closed, and the race
    # penetrates by what a contact force of at most 2 kN (20 x the unbalance force at 15,000 rpm)
    # compresses the contact stiffness: 2e3 / 1e8 N/m = 20 um
    pen = 2e3 / rig.contact_stiffness_n_per_m
    assert s["max_abs_deflection_m"]["node3_amb_upper"] < 0.4e-3
    for loc in ("touchdown_upper", "touchdown_lower"):
        key = f"node{2 if loc.endswith('upper') else 8}_{loc}"
        assert s["max_abs_deflection_m"][key] < rig.touchdown_gaps_m[loc] + pen, (key, s["max_abs_deflection_m"][key])


def test_sensor_lost_is_logged_and_counted(smoke):
    scn2 = load_scenario(ROOT / "scenarios" / "faults" / "sensor_lost.toml")
    scn2 = dataclasses.replace(scn2, segments=(dataclasses.replace(scn2.segments[0], duration_s=0.1),),
                               faults=(dataclasses.replace(scn2.faults[0], at_time_s=0.05),))
    rig = load_rig(scn2.rig_path)
    m = mdl.compile_model(rig, scn2)
    d = make_data(m, 1)
    out = make_block(m, 4000, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, 4000, True, out)
    lost = out.log_adc[2000:, 0]
    assert np.all(lost == 0) and np.any(out.log_adc[:2000, 0] != 0)
    assert any(out.events[i, 1] == state.E_FAULT for i in range(out.nevents[0]))


GOOD = """
[scenario]
name = "t"
rig = "{rig}"
controller = "{ctl}"
[[speed]]
kind = "ramp"
to_rpm = 1000.0
duration_s = 0.01
"""


@pytest.mark.parametrize("edit, key, allowed", [
    (lambda t: t.replace('kind = "ramp"', 'kind = "ramp"\nspeed = 3'), "speed[0].speed", "unknown key"),
    (lambda t: t.replace("to_rpm = 1000.0", "to_krpm = 1.0"), "speed[0].to_krpm", "wrong unit"),
    (lambda t: t.replace("duration_s = 0.01", "duration_s = -1.0"), "speed[0].duration_s", "(0, 300000]"),
    (lambda t: t.replace("to_rpm = 1000.0", "to_rpm = 50000.0"), "speed[0].to_rpm", "[0, 40000]"),
    (lambda t: t.replace('rig = "', 'rig = "nope/'), "scenario.rig", "not found"),
    (lambda t: t.replace('kind = "ramp"', 'kind = "sprint"'), "speed[0].kind", "ramp, hold"),
])
def test_bad_scenario_fails_before_the_run_and_leaves_nothing(tmp_path, edit, key, allowed):
    from twin.cli import main
    rig = ROOT / "scenarios" / "rigs" / "reference.toml"
    ctl = ROOT / "firmware_model" / "params" / "pid_runup_low_speed.toml"
    p = tmp_path / "bad.toml"
    p.write_text(edit(GOOD.format(rig=rig, ctl=ctl)))
    with pytest.raises(InputError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg and key in msg and allowed in msg
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()


def test_cli_run_writes_summary_png_and_log_and_refuses_overwrite(tmp_path, capsys):
    from twin.cli import main
    rig = ROOT / "scenarios" / "rigs" / "reference.toml"
    ctl = ROOT / "firmware_model" / "params" / "pid_runup_low_speed.toml"
    p = tmp_path / "short.toml"
    p.write_text(GOOD.format(rig=rig, ctl=ctl).replace('name = "t"', 'name = "short"')
                 + "[simulation]\nspeed_cell_rpm = 100.0\n")
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "short.summary.json").read_text())
    for key in ("max_abs_deflection_m", "limits_m", "max_abs_control_current_a", "bias_current_a", "voltage_use",
                "touchdown_contacts", "critical_speeds_rpm", "sim_time_s", "wall_time_s", "real_time_factor"):
        assert key in s
    assert (out / "short.envelope.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "short.mcap").stat().st_size > 0
    assert (out / "short.view.rrd").stat().st_size > 0  # the view layer, written at the end of the run
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 2  # never overwrite silently
    assert "exist" in capsys.readouterr().err


def test_vectors_recorded_from_a_scenario_are_bit_exact_in_the_oracle(tmp_path):
    """Issue 4: zero mismatches over vectors recorded from a real (closed-loop) scenario."""
    from firmware_model.kernel import fw_run, make_counters, make_state
    from firmware_model.oracle import OracleController
    from firmware_model.params import registers_from_file
    from twin.cli import main
    from twin.sim.runner import record_adc
    adc, params, meta = record_adc(SMOKE, ticks=3000)
    assert adc.shape == (3000, 8) and np.abs(adc[:, :4]).max() > 10  # real, moving signals
    regs = registers_from_file(params)
    duty = np.zeros((len(adc), 4), np.int64)
    fw_run(regs, make_state(), make_counters(), adc, duty, np.zeros((0, make_state().size), np.int64))
    od, _ = OracleController([int(r) for r in regs]).run(adc)
    assert np.array_equal(np.array(od), duty)
    out = tmp_path / "vec"
    assert main(["firmware", "vectors", str(SMOKE), "--out", str(out), "--ticks", "500"]) == 0
    assert main(["firmware", "check", str(out)]) == 0


def test_float_reference_controller_changes_little(smoke):
    """Issue 4: swapping in the float reference changes the closed loop by a small amount.

    Smoke scenario, same noise: peak deflections differ by 3e-4, peak currents by 5e-3 (measured; a peak
    current is one sample of the noise the PID amplifies, so it moves more than the deflections)."""
    scn, rig, m = smoke
    fixed = simulate(scn, rig=rig, model=m, progress=False).summary
    flt = simulate(scn, rig=rig, progress=False, float_controller=True).summary
    assert flt["controller"].startswith("float") and fixed["controller"].startswith("fixed")
    for k, v in fixed["max_abs_deflection_m"].items():
        assert flt["max_abs_deflection_m"][k] == pytest.approx(v, rel=2e-3), k
    for k, v in fixed["max_abs_control_current_a"].items():
        assert flt["max_abs_control_current_a"][k] == pytest.approx(v, rel=1e-2), k


def test_run_beyond_every_clearance_stops_with_a_clear_verdict():
    """A 4,000 g mm fragment at 15,000 rpm (10 kN) overwhelms the contact model: the run must stop, not
    produce garbage, and the summary must say so.

    (2,000 g mm did before the rig's calibration; with the calibrated modal damping the rotor rides it
    out in the touchdown bearings, 0.4 mm at most, specimen 1.9 mm, for the 1 s of this test.)"""
    scn = load_scenario(ROOT / "scenarios" / "faults" / "unbalance_jump.toml")
    scn = dataclasses.replace(scn, log="off", segments=(dataclasses.replace(scn.segments[0], duration_s=1.0),),
                              faults=(dataclasses.replace(scn.faults[0], at_time_s=0.05, unbalance_kg_m=4e-3),))
    s = simulate(scn, progress=False).summary
    assert s["aborted_at_s"] is not None and 0.05 < s["aborted_at_s"] < 1.0
    assert not s["within_limits"]
    assert s["sim_time_s"] == pytest.approx(s["aborted_at_s"] + 25e-6, abs=1e-9)


def test_the_tick_profile_finds_every_step_of_the_kernel():
    """python -m twin.sim.tickprofile instruments the kernel's own source at its step comments: each is
    there once, and the instrumented source is Python (a missing step fails with the marker's name)."""
    from twin.sim import tickprofile
    src = Path(kn.__file__).read_text()
    out = tickprofile.instrumented_source(src)
    compile(out, "<instrumented>", "exec")
    assert out.count("_cycles()") == len(tickprofile.STEPS) + 1
    with pytest.raises(RuntimeError, match="statistics on t_k"):
        tickprofile.instrumented_source(src.replace("# --- statistics on t_k", "# statistics"))
