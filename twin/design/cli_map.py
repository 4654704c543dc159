"""``twin design map``: designs over upper x lower bias currents as Dask tasks (dissimilar bias; :mod:`twin.design.bias_map`)."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from twin import checks
from twin.design import cli_options as options
from twin.errors import InputError

HELP = "designs over upper x lower bias currents (dissimilar bias): map.json, map.png"
DESCRIPTION = ("One warm design per grid point of upper and lower bias currents as Dask tasks, each from the "
               "nearest equal-bias design; writes every point's design, map.json (Gamma_max, permissible points, "
               "the lowest permissible pair) and map.png (the two-dimensional Fig. 12).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help=options.RIG_HELP)
    p.add_argument("--upper-bias-a", required=True, dest="upper_bias_range", metavar="FROM:TO:STEP|A,B,..",
                   help="bias currents of the upper bearing (A, each in (0, 9.5]), e.g. 2.0:4.0:0.5")
    p.add_argument("--lower-bias-a", required=True, dest="lower_bias_range", metavar="FROM:TO:STEP|A,B,..",
                   help="bias currents of the lower bearing (A, each in (0, 9.5])")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for every point's design, map.json and "
                   "map.png (an interrupted map resumes from the designs there)")
    p.add_argument("--start-dir", metavar="DIR", help="equal-bias designs (opt_ib_*.design.json with their .toml) to start each "
                   "point from: the one nearest to the point's mean bias (default docs/design, the shipped designs)")
    options.add_cluster(p)
    p.add_argument("--max-rounds", type=checks.positive_int, default=options.SWEEP_MAX_ROUNDS, metavar="N",
                   help=f"speed-set rounds per point (default {options.SWEEP_MAX_ROUNDS})")
    p.add_argument("--trust-ftol", type=checks.positive_float, default=options.SWEEP_TRUST_FTOL,
                   help=f"the trust method's relative tolerance (default {options.SWEEP_TRUST_FTOL:g})")
    options.add_evaluation_budget(p)
    options.add_levers(p, lower_bias=False)


def run(a) -> int:
    from twin.batch import cluster
    from twin.design import bias_map as BM
    upper = options.bias_range(a.upper_bias_range, "--upper-bias-a")
    lower = options.bias_range(a.lower_bias_range, "--lower-bias-a")
    rig = options.design_rig(a.rig)
    start_dir = Path(a.start_dir) if a.start_dir else Path(__file__).resolve().parents[2] / "docs" / "design"
    starts = BM.start_designs(start_dir)
    if not starts:
        raise InputError(str(start_dir), "*.design.json", "no equal-bias designs (opt_ib_<bias>.design.json with its "
                         ".toml) to start the points from")
    opts = {"max_rounds": a.max_rounds, "trust_ftol": a.trust_ftol, **options.levers(a),
            **options.evaluation_budget(a)}
    out, rig_path, out_path = options.batch_outputs(a)
    t0 = time.perf_counter()
    done, todo = {}, []
    for u in upper:
        for v in lower:
            start = BM.nearest_start(starts, u, v)
            key = BM.point_key(rig.text, u, v, start, opts)
            c = BM.cached(out, u, v, key)
            if c:
                done[(u, v)] = c
            else:
                todo.append((BM.point_tag(u, v), BM.point_task, (rig_path, u, v, out_path, str(start), opts, key)))
    print(f"{len(upper) * len(lower)} points, {len(done)} already done, {len(todo)} to design", file=sys.stderr)

    def prog(k, n, label, r):
        print(f"[{k}/{n}] {label}: Gamma_max {r['Gamma_max']:.4f}, "
              f"{'permissible' if r['feasible'] else 'not permissible'} ({r['wall_time_s']:.0f} s)",
              file=sys.stderr, flush=True)
    with options.Workers(a) as workers:
        try:
            if todo:
                for r in cluster.run_tasks(workers.client(), todo, progress=prog):
                    done[(r["bias_current_a"], r["lower_bias_current_a"])] = r
        except Exception as e:          # a point's design failed on its worker: its error, and how to resume
            print(f"error: a design failed ({type(e).__name__}: {e}). The points finished so far are in {out} "
                  "(the same command resumes from them); no map.json written.", file=sys.stderr)
            return 1
    res = {"rig": a.rig, "compensation": opts.get("compensation"),
           "position_noise_m": opts.get("position_noise_m", 1.0e-6), "max_evaluations": a.max_evaluations,
           **BM.summary(upper, lower, done), "wall_time_s": time.perf_counter() - t0}
    (out / "map.json").write_text(json.dumps(res, indent=1))
    levers = "" if res["compensation"] is None else ", force-free notch"
    BM.plot_map(res, out / "map.png", title=f"dissimilar bias: Gamma_max over upper x lower I_B "
                f"({Path(a.rig).name}{levers})")
    p = res["lowest_permissible_sum_a"]
    print(("no permissible point" if p is None else f"lowest permissible: upper {p[0]:g} A, lower {p[1]:g} A")
          + f"; smallest Gamma_max {res['smallest_Gamma_max']['Gamma_max']:.4f} at upper "
          f"{res['smallest_Gamma_max']['upper_bias_a']:g} A, lower {res['smallest_Gamma_max']['lower_bias_a']:g} A; "
          f"wrote {out / 'map.json'}, {out / 'map.png'}")
    return 0
