"""``twin design bench``: timings of the optimisers on fixed design problems (:mod:`twin.design.bench`)."""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from twin import checks
from twin.design import cli_options as options
from twin.errors import InputError

HELP = "timings of the optimisers on fixed design problems"
DESCRIPTION = ("Objective evaluation rate and, per optimiser and bias, gamma, evaluations and wall time of designs at "
               "the speed sets {0, 31,000} rpm (and the 4.3 A dense sets); prints a table.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", nargs="?", default=str(Path(__file__).resolve().parents[2] / "scenarios" / "rigs" /
                                                  "reference.toml"),
                   help="rig file (TOML; default scenarios/rigs/reference.toml)")
    p.add_argument("--starts", type=checks.nonnegative_int, default=4, metavar="N",
                   help="random starts besides the PID per design (default 4)")
    p.add_argument("--methods", default=",".join(options.METHODS), help="comma list of optimisers to compare")
    p.add_argument("--biases", default="4.3,3.0,2.4", help="bias currents (A) of the {0, 31,000} designs")
    p.add_argument("--no-dense", action="store_true", help="skip the 4.3 A design at the dense speed sets (G_zw at 11 speeds, W_S S at 4)")
    p.add_argument("--json", metavar="OUT", help="also write the table as JSON here")


def run(a) -> int:
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    for m in methods:
        if m not in options.METHODS:
            raise InputError("command line", "--methods", f"{m!r}: one of {', '.join(options.METHODS)}")
    biases = options.bias_range(a.biases)
    if a.json:
        checks.check_output_file(a.json, "--json", overwrite=True)
    from twin.design import bench as B
    rig = options.design_rig(a.rig)
    print(f"machine load (1/5/15 min): {' '.join(f'{v:.2f}' for v in os.getloadavg())}, {os.cpu_count()} cores",
          flush=True)
    for c, npts, dt in B.objective_rates(rig):
        print(f"objective with gradient, paper's 8 systems ({npts} frequency points), sharpness {c:.0f}/gamma: "
              f"{1 / dt:.1f} evaluations/s ({dt * 1e3:.0f} ms each)", flush=True)
    print("| I_B | speed sets G / S (rpm) | method | gamma grid | gamma exact | evaluations | wall time | CPU time "
          "| load |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |", flush=True)
    rows = []
    for r in B.run_designs(rig, B.cases(biases, not a.no_dense), methods, a.starts):
        rows.append(r)
        print(f"| {r['bias_current_a']:g} A | {r['speed_sets']} | {r['method']} | {r['gamma']:.4f} | "
              f"{r['gamma_exact']:.4f} | {r['evaluations']} | {r['wall_time_s']:.0f} s | {r['cpu_time_s']:.0f} s | "
              f"{r['load_1min']:.1f} |", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    print(B.TARGETS)
    return 0
