"""``twin batch SCENARIO...``: several twin runs as Dask tasks, a table of their results."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from twin import checks
from twin.errors import InputError


def _cmd_sweep(args) -> int:
    from twin.batch import cluster, runs
    from twin.inputs.scenario import load_scenario
    out = checks.check_output_dir(args.out, "--out")
    scns = [load_scenario(p) for p in args.scenarios]      # every file valid before any run starts
    names = [s.name for s in scns]
    if len(set(names)) != len(names):
        raise InputError("command line", "SCENARIO", "two scenarios have the same name; their outputs "
                                "would collide in --out")
    if args.scheduler:
        cluster.check_scheduler(args.scheduler)
    out.mkdir(parents=True, exist_ok=True)
    todo, done = [], {}
    for path, scn in zip(args.scenarios, scns):
        sp = runs.summary_path(out, scn.name, args.seed)
        if sp.exists():
            done[scn.name] = runs.headline(sp)
        else:
            todo.append((scn.name, runs.run_task, (str(Path(path).resolve()), str(out.resolve()), args.seed,
                                                    args.log)))
    print(f"{len(scns)} runs, {len(done)} already done, {len(todo)} to run", file=sys.stderr)
    t0 = time.perf_counter()
    if todo:
        client, local = cluster.client_for(args.scheduler, args.workers)
        try:
            def prog(k, n, label, r):
                print(f"[{k}/{n}] {label} done ({r['wall_time_s']:.0f} s)", file=sys.stderr, flush=True)
            for (label, _, _), r in zip(todo, cluster.run_tasks(client, todo, progress=prog)):
                done[label] = r
        finally:
            cluster.close(client, local)
    rows = [done[n] for n in names]
    locs = list(rows[0]["max_abs_deflection_m"])
    print(f"{'scenario':28s} " + " ".join(f"{k[:14]:>14s}" for k in locs) + "   max|I_c| (A)   criticals (rpm)")
    for r in rows:
        print(f"{r['scenario']:28s} " + " ".join(f"{r['max_abs_deflection_m'][k] * 1e6:11.1f} um" for k in locs)
              + f"   {max(r['max_abs_control_current_a'].values()):8.2f}      "
              + ", ".join(f"{c:,.0f}" for c in r["critical_speeds_rpm"]))
    (out / "sweep_runs.json").write_text(json.dumps({"runs": rows, "wall_time_s": time.perf_counter() - t0},
                                                    indent=1))
    print(f"wrote {out / 'sweep_runs.json'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``batch`` (and ``sweep``, its former name, kept as an alias that ``twin --help`` does not list)."""
    for name, listed in (("batch", True), ("sweep", False)):
        kw = {"help": "several scenario runs (e.g. run-ups) as Dask tasks, a table of their results"} if listed else {}
        p = sub.add_parser(name, description="Run several scenarios as Dask tasks (local worker processes or "
                           "--scheduler), skip those whose summary exists in --out, print a table of their peak "
                           "deflections, control currents and critical speeds and write sweep_runs.json.", **kw)
        p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario files (TOML), each with its "
                       "own name (the outputs are named after it)")
        p.add_argument("--out", default="logs", help="output folder (default: logs)")
        p.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")
        p.add_argument("--workers", type=checks.positive_int, default=2, help="local worker processes (default 2)")
        p.add_argument("--seed", type=checks.seed, help="override every scenario's noise seed")
        p.add_argument("--log", choices=("off", "full"), default="off", help="log of each run (default off)")
        p.set_defaults(func=_cmd_sweep)
