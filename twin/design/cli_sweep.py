"""``twin design sweep``: designs over a range of bias currents as Dask tasks (paper Fig. 12; :mod:`twin.design.sweep`)."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from twin import checks
from twin.design import cli_options as options
from twin.design.sweep import DEFAULT_REDO_RULE, REDO_RULES
from twin.errors import InputError

HELP = "designs over a range of bias currents (paper Fig. 12): sweep.json, sweep.png"
DESCRIPTION = ("One design per bias current as Dask tasks (local workers or --scheduler): a full design at the "
               "anchor, then chains continued from their neighbours and redone where the curve has a bump; writes "
               "every design, sweep.json and sweep.png (gamma and Gamma_max over I_B with the permissible range).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help=options.RIG_HELP)
    p.add_argument("--bias-a", required=True, metavar="FROM:TO:STEP|A,B,..",
                   help="bias currents to design for (A): an inclusive range FROM:TO:STEP, e.g. 1.5:6.5:0.1, "
                   "or a comma list")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: one design per bias (opt_ib_*.toml, .design.json, .gamma.png), "
                   "sweep.json and sweep.png; the same command resumes from the designs already there")
    options.add_cluster(p)
    p.add_argument("--starts", type=checks.nonnegative_int, default=4, metavar="N",
                   help="random starts besides the PID of each full design (default 4)")
    p.add_argument("--seed", type=checks.seed, default=1, metavar="N", help="seed of the random starts (default 1)")
    p.add_argument("--max-minutes", type=checks.positive_float, metavar="M",
                   help="per design: start no new start, round or repeated optimisation after this wall time")
    options.add_evaluation_budget(p)
    p.add_argument("--collect", action="store_true",
                   help="design nothing new: take the designs already in DIR (whatever their inputs)")
    p.add_argument("--refine", action="store_true",
                   help="(the default) then redesign the designs --redo-rule picks, from the better neighbour's "
                   "set, pass after pass")
    p.add_argument("--no-refine", action="store_true", help="no continuation passes over the bias")
    p.add_argument("--refine-passes", type=checks.positive_int, default=3,
                   help="continuation passes at most (default 3)")
    p.add_argument("--redo-rule", choices=REDO_RULES, default=DEFAULT_REDO_RULE,
                   help="which designs a pass redoes: 'bump' (default) one whose Fig. 12 value (the larger of gamma "
                   "and Gamma_max) lies more than 1 %% above the mean of its two neighbours' (the range's ends: 2 %% "
                   "worse than their neighbour), judged and kept by that value; 'neighbour' any "
                   "design more than 2 %% worse than a neighbour, by gamma")
    p.add_argument("--independent", action="store_true",
                   help="every bias from the PID and random starts (default: one full design at the anchor, then "
                   "two chains up and down the range, each design continued from its neighbour)")
    p.add_argument("--anchor-a", default="4.3", metavar="A[,B,..]",
                   help="the chains start at the range's biases nearest to these (default 4.3 A, the paper's "
                   "design); several anchors give more, shorter chains for the workers")
    p.add_argument("--anchor-start", metavar="DESIGN_JSON[,..]",
                   help="continue the anchor designs from these designs (their sets and speed sets; one per "
                   "anchor, '-' for a full design from the PID and random starts)")
    p.add_argument("--max-rounds", type=checks.positive_int, default=options.SWEEP_MAX_ROUNDS, metavar="N",
                   help=f"speed-set rounds per design (default {options.SWEEP_MAX_ROUNDS})")
    p.add_argument("--trust-ftol", type=checks.positive_float, default=options.SWEEP_TRUST_FTOL,
                   help=f"the trust method's relative tolerance in the sweep's polishes (default "
                   f"{options.SWEEP_TRUST_FTOL:g}; twin design uses 1e-6)")
    options.add_s_objective(p)
    options.add_levers(p, lower_bias=False)


def run(a) -> int:
    opts = {"max_rounds": a.max_rounds, **options.s_objective(a), "trust_ftol": a.trust_ftol,
            **options.evaluation_budget(a), **options.levers(a)}
    from twin.batch import cluster
    from twin.design import sweep as SW
    from twin.design.report import plot_sweep
    biases = options.bias_range(a.bias_a)
    rig = options.design_rig(a.rig)
    anchors, anchor_starts = anchors_of(a.anchor_a, a.anchor_start, biases)
    out, rig_path, out_path = options.batch_outputs(a)
    t0 = time.perf_counter()
    todo, done = [], {}
    if a.collect:
        for b in biases:
            c = SW.cached(out, b, None)
            if not c:
                raise InputError(str(out), f"{SW.bias_tag(b)}.design.json", "missing or unreadable; --collect only "
                                 "summarises designs that exist")
            done[b] = c
    elif a.independent:
        for b in biases:
            c = SW.cached(out, b, SW.design_key(rig.text, b, a.starts, a.seed, a.max_minutes, opts=opts))
            if c:
                done[b] = c
            else:
                todo.append((SW.bias_tag(b), SW.design_task, (rig_path, b, out_path, a.starts, a.seed, a.max_minutes,
                                                                 opts)))
        print(f"{len(biases)} designs, {len(done)} already done, {len(todo)} to run", file=sys.stderr)

    def prog(k, n, label, r):
        print(f"[{k}/{n}]" if n is not None else f"[redo {k}]", f"{label}: gamma {SW.certified_gamma(r):.4f}, "
              f"{'feasible' if r['feasible'] else 'not feasible'} ({r.get('redo_wall_time_s', r['wall_time_s']):.0f} s)"
              + ("" if "refined" not in r else ", refined" if r["refined"] else ", kept"),
              file=sys.stderr, flush=True)

    passes = 0 if a.no_refine or a.collect else a.refine_passes
    with options.Workers(a) as workers:
        try:
            if todo:
                for r in cluster.run_tasks(workers.client(), todo, progress=prog):
                    done[r["bias_current_a"]] = r
            if not a.collect and not a.independent:
                done.update(SW.run_continuation(workers.client(), rig.text, rig_path, out, biases, anchors_a=anchors,
                                                anchor_starts=anchor_starts, starts=a.starts, seed=a.seed,
                                                max_minutes=a.max_minutes, opts=opts, progress=prog,
                                                refine_passes=passes, redo_rule=a.redo_rule))
            elif passes:
                done.update(SW.run_redos(workers.client(), rig_path, out, biases, passes=passes,
                                         max_minutes=a.max_minutes, opts=opts, progress=prog, rule=a.redo_rule))
        except SW.TaskFailed as e:
            print(f"error: {e}. The designs finished so far are in {out} (the same command resumes from them); "
                  "no sweep.json written.", file=sys.stderr)
            return 1
    rows = [done[b] for b in biases]
    g = [SW.certified_gamma(r) for r in rows]
    ok = [bool(r["feasible"]) for r in rows]
    feas = [b for b, f in zip(biases, ok) if f]
    res = {"rig": a.rig, "s_objective": a.s_objective, "compensation": opts.get("compensation"),
           "position_noise_m": opts.get("position_noise_m", 1.0e-6),
           "mode": "independent" if a.independent else "continuation",
           "trust_ftol": a.trust_ftol, "max_minutes": a.max_minutes, "max_evaluations": a.max_evaluations,
           "redo_rule": None if passes == 0 else a.redo_rule, "bias_current_a": biases, "gamma": [v if np.isfinite(v) else None for v in g],
           "feasible": ok,
           "Gamma_max": [r["Gamma_max"] for r in rows], "Gamma_min": [r["Gamma_min"] for r in rows],
           "min_feasible_bias_a": min(feas) if feas else None, "max_feasible_bias_a": max(feas) if feas else None,
           "best_bias_a": biases[int(np.argmin(g))], "wall_time_s": _wall_time(out, a.collect, t0),
           "design_wall_time_s": [r.get("wall_time_s") for r in rows],
           "refined_from": {str(b): r["refined_from"] for b, r in zip(biases, rows) if r.get("refined_from")}}
    (out / "sweep.json").write_text(json.dumps(res, indent=1))
    levers = "".join([", force-free notch" if "compensation" in opts else "",
                      f", n_q {opts['position_noise_m'] * 1e6:g} µm" if "position_noise_m" in opts else ""])
    plot_sweep(biases, g, ok, out / "sweep.png", title=f"smallest gamma over I_B ({Path(a.rig).name}, "
               f"{a.s_objective} W_S S{levers})", gamma_max=res["Gamma_max"],
               permissible="Gamma_max <= 1" if a.s_objective == "full" else
               f"Gamma_max <= 1, ||W_S S|| <= {a.s_full_bound:g} at every speed")
    print(f"permissible {res['min_feasible_bias_a']} .. {res['max_feasible_bias_a']} A, smallest gamma at "
          f"{res['best_bias_a']} A; wrote {out / 'sweep.json'}, {out / 'sweep.png'}")
    return 0


def anchors_of(anchor_text: str, start_text: str | None, biases: list[float]) -> tuple[list[float], list]:
    """``--anchor-a`` and ``--anchor-start`` checked: the anchors (A) and per anchor a design file or None."""
    from twin.design.sweep import anchor_of
    options.refuse_decimal_comma(anchor_text, "--anchor-a", "4.3")
    anchors = [options.bias(v.strip(), "--anchor-a") for v in anchor_text.split(",") if v.strip()]
    if not anchors:
        raise InputError("command line", "--anchor-a", "empty list; expected A or A,B,.. in A")
    on = [anchor_of(biases, v) for v in anchors]
    if len(set(on)) != len(on):
        raise InputError("command line", "--anchor-a", f"{anchor_text}: two anchors fall on the same bias of the "
                         f"range ({', '.join(f'{v:g}' for v in on)} A); give anchors at least one step apart")
    if start_text is None:
        return anchors, [None] * len(anchors)
    starts = [v.strip() for v in start_text.split(",")]
    if len(starts) != len(anchors):
        raise InputError("command line", "--anchor-start", f"{len(starts)} files for {len(anchors)} anchors "
                         f"({anchor_text}); give one per anchor, '-' for a full design")
    out = []
    for s in starts:
        if s == "-":
            out.append(None)
            continue
        stem = s[:-len(".design.json")] if s.endswith(".design.json") else None
        if stem is None or not Path(s).exists() or not Path(stem + ".toml").exists():
            raise InputError("command line", "--anchor-start", f"{s}: expected an existing N.design.json with its "
                             "N.toml beside it")
        out.append(s)
    return anchors, out


def _wall_time(out: Path, collect: bool, t0: float) -> float | None:
    """The sweep's wall time: this run's, or with ``--collect`` the one the earlier ``sweep.json`` recorded
    (collecting takes no time to speak of; None when there is none)."""
    if not collect:
        return time.perf_counter() - t0
    try:
        return json.loads((out / "sweep.json").read_text()).get("wall_time_s")
    except (OSError, ValueError):
        return None
