"""The speed-set iteration (Eq. 23): an infeasible bias keeps adding the worst speed and ships the minimax set."""
import numpy as np
import pytest

from twin.design.gamma import GammaCurve
from twin.design.procedure import infeasibility_reason, next_speed

from stand_ins import LazyFuture


def curve(G, S=None, speeds=None):
    G = np.asarray(G, float)
    speeds = np.linspace(0, 30_000, len(G)) if speeds is None else np.asarray(speeds, float)
    S = np.full(len(G), 0.5) if S is None else np.asarray(S, float)
    return GammaCurve(speeds, G, S, np.column_stack([S] * 4))


def test_an_infeasible_bias_adds_the_worst_speed_instead_of_stopping():
    c = curve([1.05, 1.2, 1.4, 1.1], speeds=[0, 10_000, 21_970.3, 30_000])
    assert c.Gamma_min > 1
    stop, kind, worst = next_speed(c, {"G": [0.0, 31_000.0], "S": [0.0, 31_000.0]})
    assert stop == "" and kind == "G" and worst == 21_970.3


def test_the_worst_speed_joins_the_set_whose_norm_is_larger_there():
    c = curve([0.9, 0.95, 0.9], S=[0.8, 1.3, 0.7])
    assert next_speed(c, {"G": [0.0], "S": [0.0]})[1:] == ("S", 15_000.0)


def test_a_flat_gamma_above_one_ships_the_minimax_set_with_the_reason():
    c = curve([1.10, 1.105, 1.102])
    stop, kind, _ = next_speed(c, {"G": [0.0, 31_000.0], "S": [0.0]})
    assert kind == "" and "flat and above 1" in stop
    why = infeasibility_reason(c, 1.105, stop)
    assert "Gamma_min 1.1000 > 1" in why and "best found over all speeds" in why
    assert infeasibility_reason(curve([0.99, 0.995]), 0.995, "x") == ""


def test_with_the_diagonal_objective_the_full_s_bound_holds_over_all_speeds_not_only_the_design_speeds():
    """Gamma (the diagonal criterion) is flat and below 1, but the full ||W_S S|| exceeds 1.6 at 15,000 rpm."""
    c = curve([0.84, 0.845, 0.842])
    c.S_full = np.array([1.5, 1.77, 1.4])
    assert next_speed(c, {"G": [0.0], "S": [0.0]})[0].startswith("Gamma_max <= 1")       # the full matrix ignored
    assert next_speed(c, {"G": [0.0], "S": [0.0]}, s_bound=1.6)[1:] == ("S", 15_000.0)
    why = infeasibility_reason(c, 0.845, "x", 1.6)
    assert "1.770 exceeds its bound 1.6 at 15,000 rpm" in why
    assert infeasibility_reason(c, 0.845, "x", 2.0) == "" and infeasibility_reason(c, 0.845, "x") == ""


def test_budget_rounds_and_repeated_speeds_stop_the_iteration():
    c = curve([1.05, 1.3, 1.1])
    assert "budget of 60 s used" in next_speed(c, {"G": [0.0], "S": []}, over_budget=True, budget="60 s")[0]
    assert "already a design speed" in next_speed(c, {"G": [15_000.0], "S": []})[0]
    assert "--max-rounds" in next_speed(c, {"G": [0.0], "S": []}, last_round=True)[0]


def test_the_sweep_redoes_designs_more_than_two_percent_worse_than_a_neighbour():
    from twin.design.sweep import refine_plan
    rec = {b: {"gamma": g, "gamma_exact": g} for b, g in ((2.0, 1.10), (2.1, 1.05), (2.2, 1.06), (2.3, 1.00))}
    # 2.0 -> from 2.1 (4.5 % better); 2.1 is within 2 % of 2.2 (and 2.0 is worse); 2.2 -> from 2.3 (5.7 %)
    assert refine_plan(list(rec), rec, rule="neighbour") == [(2.0, 2.1), (2.2, 2.3)]
    # a design continued from the better neighbour is not redone from it again (the same computation) ...
    rec[2.0]["continued_from"] = "opt_ib_2p1"
    assert refine_plan(list(rec), rec, rule="neighbour") == [(2.2, 2.3)]
    # ... unless one of the two has been redone since
    rec[2.1]["refined_from"] = "opt_ib_2p2"
    assert refine_plan(list(rec), rec, rule="neighbour") == [(2.0, 2.1), (2.2, 2.3)]
    rec[2.1]["refined_from"] = None
    rec[2.0]["refined_from"] = "opt_ib_1p9"
    assert refine_plan(list(rec), rec, rule="neighbour") == [(2.0, 2.1), (2.2, 2.3)]


def test_a_continuation_sweep_chains_each_design_from_its_neighbour_and_resumes(tmp_path, monkeypatch):
    """chain_task: every design starts from the previous bias's set and speed sets, in chain order; a rerun
    with the same inputs designs nothing (the files are the cache). The designs themselves are stand-ins."""
    import json
    from pathlib import Path

    import firmware_model.params as fparams
    import twin.design.procedure as proc
    import twin.design.report as report
    from twin.design import sweep as SW

    calls = []

    def fake_design(rig, bias, *, name, starts, seed, start_params, design_speeds, time_budget_s, log, **opts):
        calls.append((bias, start_params, design_speeds, starts, opts))
        return {"bias": bias, "G": sorted(design_speeds["G"] + [1000.0 * bias])}

    def fake_write(r, out, *, rig_source, extra):
        d = {"bias_current_a": r["bias"], "gamma": 1.0, "gamma_exact": 1.0, "feasible": False, "Gamma_max": 1.0,
             "Gamma_min": 1.0, "wall_time_s": 0.0, "design_speeds_G_rpm": r["G"], "design_speeds_S_rpm": [0.0],
             "tustin": {"in_objective": r["bias"] != 4.2}, **extra}
        (out / f"{SW.bias_tag(r['bias'])}.design.json").write_text(json.dumps(d))
        (out / f"{SW.bias_tag(r['bias'])}.toml").write_text(f"set {r['bias']}")

    monkeypatch.setattr(proc, "design", fake_design)
    monkeypatch.setattr(report, "write_design", fake_write)
    monkeypatch.setattr(fparams, "load_params", lambda p: p.read_text())
    rig = Path(__file__).resolve().parents[2] / "scenarios" / "rigs" / "reference.toml"
    fake_write({"bias": 4.3, "G": [0.0, 31000.0]}, tmp_path, rig_source=str(rig), extra={})
    biases = [round(1.5 + 0.1 * k, 1) for k in range(51)]
    assert SW.anchor_of(biases) == 4.3 and SW.anchor_of([2.0, 2.5, 3.0]) == 3.0
    (a1, down), (a2, up) = SW.chains(biases, [4.3])                      # longest first
    assert a1 == a2 == 4.3 and len(down) == 28 and len(up) == 22
    assert up[0] == 4.4 and up[-1] == 6.5 and down[0] == 4.2 and down[-1] == 1.5
    recs = SW.chain_task(str(rig), [4.2, 4.1, 4.0], str(tmp_path), 4.3, 1)
    assert [c[0] for c in calls] == [4.2, 4.1, 4.0]
    assert [c[1] for c in calls] == ["set 4.3", "set 4.2", "set 4.1"]          # from the neighbour's set
    assert calls[2][2]["G"] == [0.0, 4100.0, 4200.0, 31000.0]                  # and its speed sets
    assert all(c[4]["warm"] for c in calls)                                    # minimised warm, the Tustin
    assert [c[4]["firmware_loops"] for c in calls] == [True, False, True]     # loops as the neighbour had them
    assert all(c[3] == 0 for c in calls) and [r["continued_from"] for r in recs] == ["opt_ib_4p3", "opt_ib_4p2",
                                                                                       "opt_ib_4p1"]
    SW.chain_task(str(rig), [4.2, 4.1, 4.0], str(tmp_path), 4.3, 1)
    assert len(calls) == 3                                                      # resumed: nothing designed again


def test_the_fig12_figure_takes_gamma_max_beside_gamma_with_unstable_and_missing_values(tmp_path):
    from twin.design.report import plot_sweep
    path = tmp_path / "sweep.png"
    plot_sweep([1.5, 2.4, 3.0, 4.3], [float("inf"), 1.05, 0.98, 1.08], [False, False, True, False], path,
               gamma_max=[None, 1.9, 0.99, 1.12], permissible="Gamma_max <= 1, ||W_S S|| <= 1.6 at every speed")
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b"\x89PNG"


def test_a_redo_design_continues_from_the_neighbours_set_and_speed_sets(tmp_path, monkeypatch):
    """refine_task: warm from the neighbour's set *and* its speed sets and Tustin choice as read when planned
    (a redo on {0, 31,000} alone looked better by Eq. 22 without being a better controller); stand-in designs."""
    import json
    from pathlib import Path
    from types import SimpleNamespace

    import firmware_model.params as fparams
    import twin.design.procedure as proc
    import twin.design.report as report
    from twin.design import sweep as SW

    calls, redo_gamma_max = [], [1.0]

    def fake_design(rig, bias, *, name, starts, start_params, time_budget_s, log, **opts):
        calls.append((bias, start_params, opts))
        return SimpleNamespace(gamma=0.9, gamma_exact=0.9, bias=bias, wall_time_s=42.0,
                               curve=SimpleNamespace(Gamma_max=redo_gamma_max[0]))

    def fake_write(r, out, *, rig_source, extra):
        (out / f"{SW.bias_tag(r.bias)}.design.json").write_text(json.dumps(
            {"bias_current_a": r.bias, "gamma": r.gamma, "gamma_exact": r.gamma_exact, "feasible": False,
             "Gamma_max": 1.0, "Gamma_min": 1.0, "wall_time_s": 0.0, **extra}))

    monkeypatch.setattr(proc, "design", fake_design)
    monkeypatch.setattr(report, "write_design", fake_write)
    monkeypatch.setattr(fparams, "load_params", lambda p: Path(p).read_text())
    rig = Path(__file__).resolve().parents[2] / "scenarios" / "rigs" / "reference.toml"
    own = {"bias_current_a": 2.0, "gamma": 1.2, "gamma_exact": 1.2, "feasible": False, "Gamma_max": 1.3,
           "Gamma_min": 1.2, "wall_time_s": 0.0}
    (tmp_path / "opt_ib_2p0.design.json").write_text(json.dumps(own))
    planned = json.dumps({"design_speeds_G_rpm": [0.0, 9700.0, 31000.0], "design_speeds_S_rpm": [0.0, 31000.0],
                          "tustin": {"in_objective": True}})
    (tmp_path / "opt_ib_2p1.design.json").write_text(json.dumps({"design_speeds_G_rpm": [0.0]}))  # changed since
    rec = SW.refine_task(str(rig), 2.0, str(tmp_path), 2.1, None, "opt_ib_2p1.toml", "set 2.1", None, planned)
    bias, start, opts = calls[0]
    assert bias == 2.0 and start == "set 2.1" and opts["warm"] and opts["firmware_loops"]
    assert opts["design_speeds"] == {"G": [0.0, 9700.0, 31000.0], "S": [0.0, 31000.0]}
    assert rec["refined"] and rec["refined_from"] == "opt_ib_2p1"
    assert rec["redo_wall_time_s"] == 42.0                  # the redo's own time, whichever design was kept
    # by the bump rule a redo is judged by the Fig. 12 value: gamma 0.9 but Gamma up to 1.5 is worse than 1.3
    (tmp_path / "opt_ib_2p0.design.json").write_text(json.dumps(own))
    redo_gamma_max[0] = 1.5
    for rule, kept in (("neighbour", True), ("bump", False)):
        rec = SW.refine_task(str(rig), 2.0, str(tmp_path), 2.1, None, "opt_ib_2p1.toml", "set 2.1", None, planned,
                             rule)
        assert rec["refined"] is kept
        (tmp_path / "opt_ib_2p0.design.json").write_text(json.dumps(own))


def test_the_sweep_cli_submits_the_anchor_before_both_chains_and_reports_every_design(tmp_path, monkeypatch, capsys):
    """``twin design sweep``'s continuation step (``sweep.run_continuation``) with a stand-in Dask client whose tasks
    run when first polled: the anchor continued from ``--anchor-start``, then (submitted once the anchor has
    finished) a chain down and a chain up from it, and one progress line per design file as it appears."""
    import json

    from twin.design import sweep as SW

    submitted = []

    class Client:
        def nthreads(self):
            return {"w0": 1, "w1": 1}

        def submit(self, fn, *args, key, pure, retries):
            submitted.append((fn.__name__, args, len(ran)))
            return LazyFuture(fn, args)

    ran = []

    def fake_chain(rig_path, biases, out_dir, anchor_a, seed, max_minutes, opts, start=None):
        ran.append(list(biases))
        for b in biases:
            (tmp_path / f"{SW.bias_tag(b)}.design.json").write_text(json.dumps(
                {"bias_current_a": b, "gamma": 1.0 + abs(b - anchor_a), "feasible": False, "wall_time_s": 1.0}))
        return biases

    monkeypatch.setattr(SW, "chain_task", fake_chain)
    monkeypatch.setattr(SW, "design_task", lambda *a: pytest.fail("the anchor has a start: no full design"))
    monkeypatch.setattr(SW.time, "sleep", lambda s: None)
    start = tmp_path / "given.design.json"
    start.write_text("{}")
    biases = [4.1, 4.2, 4.3, 4.4]
    seen = []
    recs = SW.run_continuation(Client(), "rig", "rig.toml", tmp_path, biases, anchors_a=[4.3],
                               anchor_starts=[str(start)], starts=4, seed=1, max_minutes=1.5, opts={},
                               progress=lambda k, n, label, r: seen.append((k, n, label)))
    assert [s[0] for s in submitted] == ["fake_chain"] * 3
    anchor_args, down_args, up_args = (s[1] for s in submitted)               # the longer chain first
    assert anchor_args[1] == [4.3] and anchor_args[7] == str(start.resolve())
    assert up_args[1] == [4.4] and down_args[1] == [4.2, 4.1]
    assert [s[2] for s in submitted] == [0, 1, 1] and ran[0] == [4.3]          # the chains after the anchor ran
    assert sorted(label for _, _, label in seen) == sorted(SW.bias_tag(b) for b in biases)
    assert [k for k, _, _ in seen] == [1, 2, 3, 4] and all(n == 4 for _, n, _ in seen)
    assert recs[4.1]["gamma"] == pytest.approx(1.2)


def test_several_anchors_share_the_range_at_their_midpoints_and_each_chain_waits_for_its_own_anchor(
        tmp_path, monkeypatch):
    """``--anchor-a 2.4,4.3,5.5``: every other bias in exactly one chain, the chains between two anchors meet at
    the midpoint, the longest chain is submitted first, an anchor with a start file continues from it and
    one without gets a full design; a chain is submitted after its own anchor has run, and never more tasks
    than worker threads at a time."""
    import json

    from twin.design import sweep as SW

    biases = [round(1.5 + 0.1 * k, 1) for k in range(51)]
    plan = SW.chains(biases, [4.3, 2.4, 5.5])
    got = sorted(b for _, ch in plan for b in ch)
    assert got == sorted(set(biases) - {2.4, 4.3, 5.5})                     # each once, anchors excluded
    by = {(a, ch[0] > a): ch for a, ch in plan}
    assert by[(2.4, False)][0] == 2.3 and by[(2.4, False)][-1] == 1.5 and len(by[(2.4, False)]) == 9
    assert by[(2.4, True)][-1] == 3.3 and by[(4.3, False)][-1] == 3.4         # midpoint 3.35
    assert by[(4.3, True)][-1] == 4.9 and by[(5.5, False)][-1] == 5.0         # midpoint 4.9 goes to 4.3
    assert by[(5.5, True)][-1] == 6.5
    assert [len(ch) for _, ch in plan] == sorted((len(ch) for _, ch in plan), reverse=True)

    submitted = []

    class Client:
        def nthreads(self):
            return {"w0": 1, "w1": 1}

        def submit(self, fn, *args, key, pure, retries):
            f = LazyFuture(fn, args)
            done = {s[1][1][0] if s[0] == "fake_chain" else s[1][1] for s in submitted if s[2].ran}
            submitted.append((fn.__name__, args, f, sum(not s[2].ran for s in submitted), done))
            return f

    def write(b):
        (tmp_path / f"{SW.bias_tag(b)}.design.json").write_text(json.dumps(
            {"bias_current_a": b, "gamma": 1.0, "feasible": False, "wall_time_s": 1.0}))

    def fake_chain(rig_path, chain, out_dir, anchor_a, seed, max_minutes, opts, start=None):
        for b in chain:
            write(b)
        return chain

    def fake_design(rig_path, bias, out_dir, starts, seed, max_minutes, opts):
        write(bias)
        return bias

    monkeypatch.setattr(SW, "chain_task", fake_chain)
    monkeypatch.setattr(SW, "design_task", fake_design)
    monkeypatch.setattr(SW.time, "sleep", lambda s: None)
    start = tmp_path / "given.design.json"
    start.write_text("{}")
    biases = [2.0, 2.1, 2.2, 2.3, 2.4, 2.5, 2.6, 2.7]
    recs = SW.run_continuation(Client(), "rig", "rig.toml", tmp_path, biases, anchors_a=[2.1, 2.62],
                               anchor_starts=[str(start), None], starts=4, seed=1, max_minutes=None, opts={},
                               progress=lambda *a: None)
    anchors = {s[1][1][0] if s[0] == "fake_chain" else s[1][1]: s for s in submitted[:2]}
    assert anchors[2.1][0] == "fake_chain" and anchors[2.1][1][7] == str(start.resolve())
    assert anchors[2.6][0] == "fake_design"                                   # no start: a full design
    chains = [(s[1][1], s[1][3], s[4]) for s in submitted[2:]]
    assert [c for c, _, _ in chains] == [[2.2, 2.3], [2.5, 2.4], [2.0], [2.7]]  # longest first, ties in bias order
    assert all(a in done for _, a, done in chains)                             # each after its own anchor ran
    assert max(s[3] for s in submitted) <= 1         # never more tasks out than the two worker threads
    assert sorted(recs) == biases
    with pytest.raises(ValueError, match="both fall on 2.1"):
        SW.run_continuation(Client(), "rig", "rig.toml", tmp_path, biases, anchors_a=[2.1, 2.12],
                            anchor_starts=[None, None], starts=4, seed=1, max_minutes=None, opts={},
                            progress=lambda *a: None)


def test_the_sweep_anchor_options_are_checked_before_anything_runs(tmp_path):
    """``--anchor-a`` / ``--anchor-start``: one start per anchor ('-' for a full design), existing files, anchors
    on distinct biases of the range; errors name the option."""
    from twin.design.cli_sweep import anchors_of
    from twin.errors import InputError

    biases = [round(1.5 + 0.1 * k, 1) for k in range(51)]
    (tmp_path / "a.design.json").write_text("{}")
    (tmp_path / "a.toml").write_text("")
    good = str(tmp_path / "a.design.json")
    assert anchors_of("2.4,4.3", f"{good},-", biases) == ([2.4, 4.3], [good, None])
    assert anchors_of("4.3", None, biases) == ([4.3], [None])
    for anchors, starts, option, text in [("2.4,4.3", good, "--anchor-start", "1 files for 2 anchors"),
                                          ("2.4", str(tmp_path / "b.design.json"), "--anchor-start", "b.design.json"),
                                          ("2.4,2.41", None, "--anchor-a", "same bias"),
                                          ("2.4,x", None, "--anchor-a", "not a number")]:
        with pytest.raises(InputError) as e:
            anchors_of(anchors, starts, biases)
        assert option in str(e.value) and text in str(e.value)


def _write_design(out, b, gamma, **extra):
    import json

    from twin.design.sweep import bias_tag
    (out / f"{bias_tag(b)}.design.json").write_text(json.dumps(
        {"bias_current_a": b, "gamma": gamma, "gamma_exact": gamma, "Gamma_max": gamma, "feasible": False,
         "wall_time_s": 1.0, **extra}))
    (out / f"{bias_tag(b)}.toml").write_text(f"set {b} {gamma}")


def _stand_in_redo(out, b, nb_design_text):
    """A redo's outcome from the neighbour's design as planned: 0.5 % above the neighbour's gamma, kept if better."""
    import json

    from twin.design.sweep import bias_tag, certified_gamma
    nb = json.loads(nb_design_text)
    own = json.loads((out / f"{bias_tag(b)}.design.json").read_text())
    new = 1.005 * certified_gamma(nb)
    if new < certified_gamma(own):
        _write_design(out, b, new, refined_from=bias_tag(nb["bias_current_a"]))


def _stand_in_continuation(out, monkeypatch, gam):
    """Stand-in chain and redo tasks for ``run_continuation`` on the designs ``gam`` (bias -> gamma), each chain
    design continued from the one before it; returns an anchor start file."""
    from twin.design import sweep as SW

    def fake_chain(rig_path, chain, out_dir, anchor_a, seed, max_minutes, opts, start=None):
        prev = anchor_a
        for b in chain:
            _write_design(out, b, gam[b], continued_from=SW.bias_tag(prev))
            prev = b
        return chain

    def fake_redo(rig_path, b, out_dir, nb, max_minutes, start_name, start_text, opts, start_design, rule):
        _stand_in_redo(out, b, start_design)
        return {**SW.cached(out, b, None), "refined": True}

    monkeypatch.setattr(SW, "chain_task", fake_chain)
    monkeypatch.setattr(SW, "refine_task", fake_redo)
    monkeypatch.setattr(SW.time, "sleep", lambda s: None)
    start = out / "given.design.json"
    start.write_text("{}")
    (out / "given.toml").write_text("")
    return start


def test_the_redo_dataflow_takes_the_decisions_of_whole_passes_in_any_finishing_order(tmp_path):
    """``sweep.Redo``: pass p of a bias starts once it and its neighbours have finished pass p-1; whatever order
    the redos finish in, the redos run and the designs kept are those of the passes run one after another
    (:func:`refine_plan` on every record after the pass before, a pair tried once)."""
    import json
    import random

    from twin.design import sweep as SW

    gammas = [1.30, 1.20, 1.25, 1.10, 1.12, 1.02, 1.08, 1.07, 1.15]
    biases = [round(2.0 + 0.1 * k, 1) for k in range(len(gammas))]

    def passes_one_after_another(out):
        for b, g in zip(biases, gammas):
            _write_design(out, b, g)
        ran, tried = [], set()
        for npass in range(1, 4):
            recs = {b: SW.cached(out, b, None) for b in biases}
            texts = {b: (out / f"{SW.bias_tag(b)}.design.json").read_text() for b in biases}
            plan = [(b, nb) for b, nb in SW.refine_plan(biases, recs, rule="neighbour")
                    if (b, nb, SW.certified_gamma(recs[nb])) not in tried]
            tried |= {(b, nb, SW.certified_gamma(recs[nb])) for b, nb in plan}
            for b, nb in plan:
                _stand_in_redo(out, b, texts[nb])
                ran.append((b, nb, npass))
        return sorted(ran), {b: SW.cached(out, b, None) for b in biases}

    def dataflow(out, seed):
        for b, g in zip(biases, gammas):
            _write_design(out, b, g)
        redo, rng, ran = SW.Redo(biases, 3, rule="neighbour"), random.Random(seed), []
        order = list(biases)
        rng.shuffle(order)
        out_now = []
        for b in order:                                   # the chains finish in some order
            redo.settle(b, 0, out)
            out_now += redo.next_redos()
        while out_now:
            item = out_now.pop(rng.randrange(len(out_now)))   # the redos finish in any order
            b, nb, npass, _, design_text = item
            assert json.loads(design_text)["bias_current_a"] == nb
            _stand_in_redo(out, b, design_text)
            ran.append((b, nb, npass))
            redo.settle(b, npass, out)
            out_now += redo.next_redos()
        assert redo.done()
        return sorted(ran), {b: SW.cached(out, b, None) for b in biases}

    (tmp_path / "passes").mkdir()
    want_ran, want = passes_one_after_another(tmp_path / "passes")
    assert {p for _, _, p in want_ran} == {1, 2, 3} and len(want_ran) >= 5          # improvements travel
    for seed in range(6):
        (tmp_path / f"flow{seed}").mkdir()
        got_ran, got = dataflow(tmp_path / f"flow{seed}", seed)
        assert got_ran == want_ran and got == want


def test_redos_start_while_chains_elsewhere_in_the_range_still_run(tmp_path, monkeypatch):
    """``run_continuation(refine_passes=...)``: a bias's first redo goes out once its own chain and its neighbours'
    designs are done, beside a longer chain still running; never more tasks out than worker threads."""
    from twin.design import sweep as SW

    out_now, log = [], []

    class SlowFuture(LazyFuture):
        """Runs when first polled, reports done after ``polls`` polls (a task of that length)."""

        def __init__(self, fn, args, polls):
            super().__init__(fn, args)
            self.polls = polls

        def done(self):
            self.polls -= 1
            if self.polls > 0:
                return False
            return super().done()

    class Client:
        def nthreads(self):
            return {"w0": 1, "w1": 1}

        def submit(self, fn, *args, key, pure, retries):
            kind = "redo" if fn.__name__ == "fake_redo" else "chain"
            f = SlowFuture(fn, args, 2 * len(args[1]) if kind == "chain" else 1)
            out_now[:] = [x for x in out_now if not x.ran]
            out_now.append(f)
            log.append((kind, args[1], [x.args[1] for x in out_now[:-1]]))
            assert len(out_now) <= 2
            return f

    gam = {1.9: 1.0, 2.0: 1.1, 2.1: 1.1, 2.2: 1.1, 3.0: 1.1, 3.1: 1.1, 3.2: 1.1, 3.3: 1.1, 3.4: 1.1, 3.5: 1.1, 3.6: 1.1}

    start = _stand_in_continuation(tmp_path, monkeypatch, gam)
    biases = sorted(gam)                             # anchors 2.1 and 3.0: chains [2.0, 1.9], [2.2], [3.1 .. 3.6]
    redos = []
    recs = SW.run_continuation(Client(), "rig", "rig.toml", tmp_path, biases, anchors_a=[2.1, 3.0],
                               anchor_starts=[str(start), str(start)], starts=4, seed=1, max_minutes=None, opts={},
                               progress=lambda k, n, label, r: redos.append(label) if n is None else None,
                               refine_passes=3)
    first = next(k for k, (kind, _, _) in enumerate(log) if kind == "redo")
    assert log[first][1] == 2.0 and [3.1, 3.2, 3.3, 3.4, 3.5, 3.6] in log[first][2]  # beside the long chain
    # 2.0 from 1.9 (not from 2.1, which it was continued from), then the gain travels up, one pass each
    assert redos == ["opt_ib_2p0", "opt_ib_2p1", "opt_ib_2p2"]
    assert [recs[b]["gamma"] for b in (2.0, 2.1, 2.2)] == pytest.approx([1.005, 1.005 ** 2, 1.005 ** 3])
    assert [recs[b]["refined_from"] for b in (2.0, 2.1, 2.2)] == ["opt_ib_1p9", "opt_ib_2p0", "opt_ib_2p1"]


@pytest.mark.parametrize("rule", ["neighbour", "bump"])
def test_the_sweep_runs_its_redo_rule(tmp_path, monkeypatch, rule):
    """``run_continuation(redo_rule=...)`` on a steep convex curve (gamma 4 % to 2 % lower per 0.1 A), chains out
    from an anchor at 3.2 A: it has no bump, so the bump rule redoes nothing; the neighbour rule starts with the
    designs whose better neighbour is more than 2 % lower and not the one they came from (3.2 and 3.3 A)."""
    from twin.design import sweep as SW

    class Client:
        def nthreads(self):
            return {"w0": 1, "w1": 1}

        def submit(self, fn, *args, key, pure, retries):
            return LazyFuture(fn, args)

    gam = {3.0: 1.20, 3.1: 1.16, 3.2: 1.125, 3.3: 1.095, 3.4: 1.07, 3.5: 1.05}

    start = _stand_in_continuation(tmp_path, monkeypatch, gam)
    redos = []
    recs = SW.run_continuation(Client(), "rig", "rig.toml", tmp_path, sorted(gam), anchors_a=[3.2],
                               anchor_starts=[str(start)], starts=4, seed=1, max_minutes=None, opts={},
                               progress=lambda k, n, label, r: redos.append(label) if n is None else None,
                               refine_passes=3, redo_rule=rule)
    if rule == "bump":
        assert redos == [] and [recs[b]["gamma"] for b in sorted(gam)] == [gam[b] for b in sorted(gam)]
    else:
        assert set(redos[:2]) == {"opt_ib_3p2", "opt_ib_3p3"} and len(redos) > 2


def test_a_failed_task_stops_the_queue_lets_the_running_ones_finish_and_names_itself():
    """``run_queue``: after a task fails (SLICOT's QR step, once, killed a whole sweep with a traceback),
    nothing new goes out, the task still running finishes (its designs are the cache a rerun resumes from),
    and the error names the chain."""
    from twin.design import sweep as SW

    class Failing(LazyFuture):
        def result(self):
            raise ArithmeticError("\nThe (periodic) QR (or QZ) algorithm for computing\neigenvalues did not converge")

    class Slow(LazyFuture):
        polls = 3

        def done(self):
            self.polls -= 1
            return self.polls <= 0 and super().done()

    submitted, finished = [], []

    class Client:
        def nthreads(self):
            return {"w0": 1, "w1": 1}

        def submit(self, fn, *args, key, pure, retries):
            submitted.append(key.split("-")[0])
            return {"chain0": Failing, "chain1": Slow}.get(key.split("-")[0], LazyFuture)(fn, args)

    todo = [((f"chain{k}", "chain", (a, ch)), lambda *x: x, (a,)) for k, (a, ch) in
            enumerate([(2.4, [2.5, 3.3]), (4.3, [4.4, 4.9]), (1.9, [1.8, 1.5])])]
    with pytest.raises(SW.TaskFailed, match=r"the chain 2.4 -> 3.3 A failed: ArithmeticError: The \(periodic\) QR"):
        SW.run_queue(Client(), todo, lambda tag, r: finished.append(tag[0]), lambda: None, lambda: None,
                     interval_s=0.0)
    assert submitted == ["chain0", "chain1"] and finished == ["chain1"]     # chain2 never went out
