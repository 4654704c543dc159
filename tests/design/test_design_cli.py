"""twin design / design sweep / gamma: bad input is one clear line before any work; an infeasible bias is a result."""
import json
from pathlib import Path

import numpy as np
import pytest

from twin.cli import main
from twin.design.procedure import design
from twin.design.report import write_design

from stand_ins import LazyFuture

ROOT = Path(__file__).resolve().parents[2]
RIG = str(ROOT / "scenarios" / "rigs" / "reference.toml")
PLAIN = str(ROOT / "scenarios" / "rigs" / "examples" / "plain_rotor.toml")


@pytest.mark.parametrize("argv, key, words", [
    (["design", RIG, "--bias-a", "-1"], "--bias-a", "outside the allowed range (0, 9.5]"),
    (["design", RIG, "--bias-a", "0"], "--bias-a", "outside the allowed range"),
    (["design", RIG, "--bias-a", "abc"], "--bias-a", "not a number"),
    (["design", PLAIN, "--bias-a", "4.3"], "[amb]", "a controller design needs"),
    (["design", "sweep", RIG, "--bias-a", "3.0:2.0:0.1"], "--bias-a", "inverted range"),
    (["design", "sweep", RIG, "--bias-a", "2.0:3.0:0"], "--bias-a", "must be > 0"),
    (["design", "sweep", RIG, "--bias-a", "2.0:3.0"], "--bias-a", "expected FROM:TO:STEP"),
    (["design", "sweep", RIG, "--bias-a", "2.0:2.2:0.1", "--scheduler", "tcp://127.0.0.1:9"], "--scheduler",
     "no Dask scheduler answers"),
    (["design", "sweep", RIG, "--bias-a", "2.0:2.2:0.1", "--collect", "--refine"], "opt_ib_2p0.design.json",
     "missing or unreadable"),
    (["gamma", PLAIN, str(ROOT / "firmware_model" / "params" / "pid_runup_high_speed.toml")], "[amb]", "needs"),
    (["design", RIG, "--bias-a", "4.0", "--resume", str(ROOT / "docs" / "design" / "opt_ib_4p3.design.json")],
     "bias_current_a", "but --bias-a is 4 A"),
    (["design", RIG, "--bias-a", "4.3", "--resume", str(ROOT / "docs" / "design" / "sweep.json")],
     "parameters", "not a design file"),
    (["design", RIG, "--bias-a", "4.3", "--resume", str(ROOT / "docs" / "design" / "opt_ib_4p3.design.json"),
      "--single-speed-rpm", "22500"], "--resume", "cannot be combined"),
    (["design", RIG, "--bias-a", "4.3", "--g-speeds-rpm", "0,50000"], "--g-speeds-rpm", "outside the allowed range"),
    (["design", RIG, "--bias-a", "4.3", "--s-speeds-rpm", "0,fast"], "--s-speeds-rpm", "not a number"),
    (["design", RIG, "--bias-a", "4.3", "--warm"], "--warm", "needs --start or --resume"),
    (["design", RIG, "--bias-a", "4.3", "--warm", "--starts", "2", "--start",
      str(ROOT / "docs" / "design" / "opt_ib_4p3.toml")], "--warm", "no random starts"),
    (["design", "explain", RIG, "--bias-a", "4.3", "--only", "zeta_9"], "--only", "is not a parameter"),
    (["design", "explain", RIG, "nothere.toml", "--bias-a", "4.3"], "PARAMS", "not found"),
])
def test_bad_input_is_one_line_and_leaves_nothing(tmp_path, capsys, argv, key, words):
    out = tmp_path / "out"
    code = main(argv + ["--out", str(out)] if argv[0] == "design" else argv)
    err = capsys.readouterr().err
    assert code == 2
    assert key in err and words in err
    assert "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("argv", [["design", RIG, "--bias-a", "4.3", "--max-evaluations", "0"],
                                  ["design", "sweep", RIG, "--bias-a", "2.0:2.2:0.1", "--max-evaluations", "1.5"]])
def test_an_evaluation_budget_must_be_a_positive_integer(tmp_path, capsys, argv):
    out = tmp_path / "out"
    assert main(argv + ["--out", str(out)]) == 2        # argparse's error, as for every subcommand
    err = capsys.readouterr().err
    assert "--max-evaluations: " in err and "an integer >= 1" in err and not out.exists()


def test_an_infeasible_bias_is_a_result_not_an_error(reference_rig, tmp_path, monkeypatch):
    # 0.8 A cannot hold the rotor robustly: a quick design (no random start, few iterations, 4 speeds);
    # on the calibrated rig the scaled PID start cannot even be stabilised there (gamma inf, JSON null)
    r = design(reference_rig, 0.8, name="opt_ib_0p8", starts=0, max_iter=3, max_rounds=1, max_polish=0,
               gamma_speeds_rpm=[0.0, 10_000.0, 20_000.0, 30_000.0], log=lambda *a: None)
    assert not r.feasible
    assert r.gamma > 1 and (np.isfinite(r.gamma) or r.stop_reason == "no start could be stabilised")
    paths = write_design(r, tmp_path, rig_source=RIG)
    d = json.loads(paths["json"].read_text())
    for key in ("bias_current_a", "feasible", "gamma", "gamma_exact", "Gamma_max", "Gamma_min", "speeds_rpm",
                "Gamma", "G_norm", "S_weighted", "design_speeds_G_rpm", "design_speeds_S_rpm", "starts",
                "objective_evaluations", "wall_time_s"):
        assert key in d
    assert d["feasible"] is False and d["design_speeds_G_rpm"] == [0.0, 31000.0]
    if d["gamma"] is not None:
        assert d["gamma_exact"] >= d["gamma"] * (1 - 1e-9)         # a grid never exceeds the exact norm
    else:
        assert d["gamma_exact"] is None and d["stop_reason"] == "no start could be stabilised"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["opt_ib_0p8.design.json", "opt_ib_0p8.gamma.png",
                                                          "opt_ib_0p8.toml"]
    # a developer switch set in the environment is written down; a default design names none
    assert "switches" not in d
    monkeypatch.setenv("TWIN_TRUST_FINISH", "0")
    (tmp_path / "switched").mkdir()
    d = json.loads(write_design(r, tmp_path / "switched", rig_source=RIG)["json"].read_text())
    assert d["switches"] == {"TWIN_TRUST_FINISH": "0"}


@pytest.mark.parametrize("name, bad, says", [("TWIN_TRUST_ITER", "many", "not an integer"),
                                             ("TWIN_TRUST_ITER", "0", "outside the allowed range 1 .. 100000"),
                                             ("TWIN_SQP_WIDTH", "0.9", "outside the allowed range 0.0 .. 0.5"),
                                             ("TWIN_TRUST_FINISH", "yes", "allowed: 0 or 1")])
def test_a_bad_developer_switch_stops_the_command_before_anything_is_written(tmp_path, capsys, monkeypatch,
                                                                            name, bad, says):
    from twin.design import switches
    from twin.errors import InputError
    monkeypatch.setenv(name, bad)
    with pytest.raises(InputError, match=says):
        switches.value(name)
    out = tmp_path / "o"
    assert main(["design", "sweep", RIG, "--bias-a", "2.0:2.2:0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"environment: {name}: " in err and says in err and not out.exists()


def test_a_developer_switch_makes_another_sweep_cache_key(monkeypatch):
    from twin.design import switches
    from twin.design.sweep import design_key
    for name in switches.SWITCHES:
        monkeypatch.delenv(name, raising=False)
    base = design_key("rig", 2.0, 4, 1)
    assert switches.active() == {} and switches.value("TWIN_TRUST_FINISH") is True
    monkeypatch.setenv("TWIN_TRUST_FINISH", "0")
    assert switches.active() == {"TWIN_TRUST_FINISH": "0"} and switches.value("TWIN_TRUST_FINISH") is False
    assert design_key("rig", 2.0, 4, 1) != base


def test_resume_takes_the_earlier_designs_parameters_and_speed_sets():
    from firmware_model.params import load_params
    from twin.design import structure as S
    from twin.design.cli_options import resumed
    path = ROOT / "docs" / "design" / "opt_ib_4p3.design.json"
    d = json.loads(path.read_text())
    ps, speeds, tustin_in_objective = resumed(str(path), 4.3)
    assert speeds == {"G": d["design_speeds_G_rpm"], "S": d["design_speeds_S_rpm"]}
    shipped, _ = S.from_params(load_params(ROOT / "docs" / "design" / "opt_ib_4p3.toml"))
    theta, _ = S.from_params(ps)
    np.testing.assert_allclose(theta, shipped, rtol=1e-6)
    assert tustin_in_objective is d["tustin"]["in_objective"]


def test_refine_plan_picks_the_better_neighbour_by_at_least_one_percent():
    from twin.design.sweep import certified_gamma, refine_plan
    g = {2.9: 1.20, 3.0: 1.09, 3.1: 1.17, 3.2: 1.14, 3.3: 1.005, 3.4: 1.009}
    rec = {b: {"gamma": v, "gamma_exact": v * (1 - 1e-4)} for b, v in g.items()}
    rec[2.9]["gamma_exact"] = None                       # a design without an exact norm counts as infinite
    assert certified_gamma(rec[2.9]) == np.inf and certified_gamma(rec[3.0]) == 1.09
    assert refine_plan(sorted(g), rec, rule="neighbour") == [(2.9, 3.0), (3.1, 3.0), (3.2, 3.3)]


def test_bump_rule_redoes_a_bump_of_the_curve_not_its_steep_slope(tmp_path, capsys):
    """The chain designs of the 51-bias full-S sweep at 1.8-2.6 A (before its redos): gamma falls 3-4 % per
    0.1 A, so the neighbour rule redoes all but the last; the bump rule only 1.9 A, 1.1 % above its neighbours'
    mean (its redo gained 2.2 %, the others' 0.7 % at most), and the range's end by the 2 % rule."""
    from twin.design.sweep import Redo, figure_value, redo_neighbour, refine_plan
    g = {1.8: 1.5207, 1.9: 1.4723, 2.0: 1.3913, 2.1: 1.3257, 2.2: 1.2824, 2.3: 1.2375, 2.4: 1.1994, 2.5: 1.1578,
         2.6: 1.1300}
    rec = {b: {"gamma": v, "gamma_exact": v, "Gamma_max": v} for b, v in g.items()}
    biases = sorted(g)
    assert refine_plan(biases, rec, rule="neighbour") == [(b, round(b + 0.1, 1)) for b in biases[:-1]]
    assert refine_plan(biases, rec, rule="bump") == [(1.8, 1.9), (1.9, 2.0)]
    rec[1.8]["continued_from"] = "opt_ib_1p9"            # the chain's own step is not repeated by either rule
    assert refine_plan(biases, rec, rule="bump") == [(1.9, 2.0)]
    # the bump rule reads Fig. 12's value: a Gamma that is not flat (2.0 A of the bump-rule sweep: Gamma_max
    # 1.59 against gamma 1.39) is a bump the neighbour rule does not see; Gamma unknown (None) is infinite
    rec[2.0]["Gamma_max"] = 1.5925
    assert refine_plan(biases, rec, rule="bump") == [(2.0, 2.1)]        # and 1.9 A is no bump beside it
    assert {(1.9, 2.0), (2.0, 2.1)} <= set(refine_plan(biases, rec, rule="neighbour"))
    rec[2.0]["Gamma_max"] = None
    assert figure_value(rec[2.0]) == np.inf and figure_value({"gamma": 1.1, "gamma_exact": 1.0}) == 1.1
    for bad in (lambda: redo_neighbour(rec[2.0], {1.9: rec[1.9]}, rule="smooth"), lambda: Redo(biases, 3, rule="")):
        with pytest.raises(ValueError, match="redo rule"):
            bad()
    code = main(["design", "sweep", RIG, "--bias-a", "2.0:2.2:0.1", "--redo-rule", "smooth", "--out",
                 str(tmp_path / "o")])
    assert code == 2 and "--redo-rule" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_cli_methods_match_the_optimiser():
    from twin.design import cli_options
    from twin.design import optimize as O
    assert cli_options.METHODS == O.METHODS and cli_options.DEFAULT_METHOD == O.DEFAULT_METHOD


def test_a_design_minimises_again_after_switching_a_current_lowpass_off(reference_rig, monkeypatch):
    """One variable fewer is another problem: the shipped 2.4 A set (upper low-pass off) continued warm gets
    both low-passes back, the upper one at its bound; when the end switches it off, the trust method must run
    on the problem without it (measured: 1.1120 at the bound's KKT point, 1.1093 after). Polishes are
    recorded, not run (a stand-in that returns its start)."""
    from firmware_model.params import load_params
    from twin.design import optimize as O
    ps = load_params(ROOT / "firmware_model" / "params" / "opt_ib_2p4.toml")
    assert not ps.cur_upper.lowpass_enabled
    structures = []

    def record(problem, x, max_iter, method=None, deadline=lambda: False, ftol=None):
        structures.append(problem.st.current_lowpass)
        return x
    monkeypatch.setattr(O, "polish", record)
    r = design(reference_rig, 2.4, name="lp", starts=0, start_params=ps, warm=True, max_rounds=1, max_polish=0,
               design_speeds={"G": [0.0], "S": []}, exact_speeds=True, gamma_speeds_rpm=[0.0],
               log=lambda *a: None)
    assert structures[0] == (True, True)                       # the warm start may use both low-passes
    assert r.structure.current_lowpass == (False, True)        # the upper one, at its bound, switched off
    assert structures[-1] == (False, True)                     # and minimised again without it


def test_an_evaluation_budget_stops_the_design_at_the_same_point_on_every_run(reference_rig):
    """``--max-evaluations``: counted over every round's problem, honoured within one trust iteration and
    the end's checks, and (unlike a wall-time budget) the same design twice. Warm from the shipped 2.4 A set
    at 2.5 A, G at 0 rpm, Gamma at three speeds (not flat: the iteration wants a second round).

    How many evaluations the unbudgeted round 1 needs to converge depends on round-off (measured from this
    start: 877 to 1,353 with different BLAS kernels and plant assemblies), so no budget is asserted to let a
    round end; the budgets of 12 and 30 stop inside round 1 whatever its length. The unbudgeted design and
    its round 2 (which stabilises a speed the 0 rpm design does not) are the next test's."""
    from firmware_model.params import load_params
    ps = load_params(ROOT / "firmware_model" / "params" / "opt_ib_2p4.toml")

    def run(budget, rounds=3):
        return design(reference_rig, 2.5, name="b", starts=0, start_params=ps, warm=True, max_rounds=rounds,
                      max_polish=0, design_speeds={"G": [0.0], "S": []}, exact_speeds=True,
                      gamma_speeds_rpm=[0.0, 15_000.0, 30_000.0], max_evaluations=budget, log=lambda *a: None)
    a, b, more = run(12), run(12), run(30)
    assert 12 <= a.evaluations <= 12 + 8 and "budget of 12 evaluations used" in a.stop_reason
    assert 30 <= more.evaluations <= 30 + 8 and more.gamma < a.gamma       # measured: 0.597 against 0.702
    assert "budget of 30 evaluations used" in more.stop_reason and len(a.rounds) == len(more.rounds) == 1
    assert a.evaluations == b.evaluations and a.stop_reason == b.stop_reason
    np.testing.assert_array_equal(a.theta, b.theta)


def test_a_round_whose_new_speed_cannot_be_stabilised_ends_on_the_round_before(reference_rig, monkeypatch):
    """The speed that joins in round 2 (one the 0 rpm design does not stabilise, see above; 9,270 rpm, the
    golden-section point between the 0 and 15,000 rpm of the Gamma grid) and a stabilisation that fails: the
    design stops, drops that speed and ships the round-1 set on round 1's problem (finite gamma, the exact
    norms of that problem), with round 1's evaluations counted once. No evaluation budget: round 1 converges
    however many evaluations round-off makes it take (see above), far beyond the budgets above. The real
    stabilisation of round 2 is run too (its evaluations kept out of the count) and does stabilise that speed:
    without the refusal the design would go on with a stable round 2."""
    from firmware_model.params import load_params
    from twin.design import procedure as P
    ps = load_params(ROOT / "firmware_model" / "params" / "opt_ib_2p4.toml")
    real = P.O.stabilise
    calls, found, problems = [], [], []

    def stabilise(problem, x, **kw):
        calls.append(list(problem.speeds["G"]))
        problems.append(problem)
        if len(problem.speeds["G"]) == 1:
            return real(problem, x, **kw)
        e0 = problem.evaluations
        xs = real(problem, x, **kw)
        found.append(xs is not None and problem.stable(P.S.to_theta(xs)))
        problem.evaluations = e0
        return None
    monkeypatch.setattr(P.O, "stabilise", stabilise)
    r = design(reference_rig, 2.5, name="b", starts=0, start_params=ps, warm=True, max_rounds=3,
               max_polish=0, design_speeds={"G": [0.0], "S": []}, exact_speeds=True,
               gamma_speeds_rpm=[0.0, 15_000.0, 30_000.0], log=lambda *a: None)
    assert calls[-1] == [0.0, pytest.approx(9270.0, abs=50.0)]
    assert found == [True]                                  # round 2 could have been stabilised
    assert r.stop_reason == f"the set could not be made to stabilise {calls[-1][1]:,.0f} rpm as well"
    assert r.speeds_G_rpm == [0.0] and len(r.rounds) == 1 and not np.isfinite(r.rounds[0]["Gamma_max"])
    assert np.isfinite(r.gamma) and r.gamma == pytest.approx(r.rounds[0]["gamma"], rel=0.02)
    assert [e["speed_rpm"] for e in r.exact if e["kind"] == "G"] == [0.0]
    # round 1 converged (its warm minimisation's own count) and is counted once: the total is round 1's problem
    # (with whatever it was polished by after the refusal) plus the refused round 2's own (its stabilisation's
    # evaluations were kept out above); counting round 1 again would add round 1's count at the refusal
    n1 = r.starts[0]["evaluations"]       # converged: 833-1,353 measured, as round-off and BLAS make it take
    p1, p2 = problems[0], problems[-1]
    assert len(problems) == 2 and p1 is not p2 and r.rounds[0]["gamma"] > 0 and n1 > 500
    assert r.evaluations == p1.evaluations + p2.evaluations >= n1


def test_an_independent_sweep_redoes_from_the_better_neighbour_and_reports_each_redo(tmp_path, monkeypatch, capsys):
    """``twin design sweep --independent``: the designs, then the redo passes (``sweep.run_redos``) through the
    CLI with stand-in designs and a stand-in client: a redo per line, ``refined_from`` and Fig. 12 written."""
    from twin.batch import cluster
    from twin.design import sweep as SW

    gam = {2.0: 1.30, 2.1: 1.10, 2.2: 1.11}

    def write(b, g, **extra):
        (tmp_path / f"{SW.bias_tag(b)}.design.json").write_text(json.dumps(
            {"bias_current_a": b, "gamma": g, "gamma_exact": g, "feasible": False, "Gamma_max": g, "Gamma_min": g,
             "wall_time_s": 1.0, **extra}))
        (tmp_path / f"{SW.bias_tag(b)}.toml").write_text(f"set {b}")

    def fake_design(rig_path, b, out_dir, starts, seed, max_minutes, opts):
        write(b, gam[b])
        return SW.cached(tmp_path, b, None)

    def fake_redo(rig_path, b, out_dir, nb, max_minutes, start_name, start_text, opts, start_design, rule):
        assert start_text == f"set {nb}" and json.loads(start_design)["bias_current_a"] == nb
        write(b, 1.01 * gam[nb], refined_from=SW.bias_tag(nb))
        return {**SW.cached(tmp_path, b, None), "refined": True, "redo_wall_time_s": 7.0}

    class Client:
        def nthreads(self):
            return {"w0": 1}

        def submit(self, fn, *args, key, pure, retries):
            return LazyFuture(fn, args)

        def close(self):
            pass

    monkeypatch.setattr(cluster, "client_for", lambda scheduler, workers: (Client(), None))
    monkeypatch.setattr(cluster, "run_tasks", lambda client, tasks, progress: [fn(*a) for _, fn, a in tasks])
    monkeypatch.setattr(SW, "design_task", fake_design)
    monkeypatch.setattr(SW, "refine_task", fake_redo)
    monkeypatch.setattr(SW.time, "sleep", lambda s: None)
    assert main(["design", "sweep", RIG, "--bias-a", "2.0:2.2:0.1", "--out", str(tmp_path), "--independent"]) == 0
    err = capsys.readouterr().err
    assert "[redo 1] opt_ib_2p0: gamma 1.1110, not feasible (7 s), refined" in err and "[redo 2]" not in err
    res = json.loads((tmp_path / "sweep.json").read_text())
    assert res["gamma"] == pytest.approx([1.111, 1.10, 1.11]) and res["refined_from"] == {"2.0": "opt_ib_2p1"}
    assert res["redo_rule"] == "bump" and (tmp_path / "sweep.png").exists()     # the default


def test_a_sweep_whose_task_failed_says_which_and_writes_no_figure(tmp_path, monkeypatch, capsys):
    """A design that fails on its worker ends ``twin design sweep`` with one line naming the task and where
    the finished designs are, exit status 1, and no ``sweep.json`` / ``sweep.png``."""
    from twin.batch import cluster
    from twin.design import sweep as SW

    class Client:
        def close(self):
            pass

    def failing(*a, **k):
        raise SW.TaskFailed(("chain0", "chain", (2.4, [2.5, 3.3])), ArithmeticError("QR did not converge"))
    monkeypatch.setattr(cluster, "client_for", lambda scheduler, workers: (Client(), None))
    monkeypatch.setattr(SW, "run_continuation", failing)
    assert main(["design", "sweep", RIG, "--bias-a", "2.4:3.3:0.1", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "error: the chain 2.4 -> 3.3 A failed: ArithmeticError: QR did not converge" in err
    assert "the same command resumes" in err and "Traceback" not in err
    assert not (tmp_path / "sweep.json").exists() and not (tmp_path / "sweep.png").exists()
