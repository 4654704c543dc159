"""``twin firmware rtl-replay|rtl-random|rtl-lint|synth|cosim``: the RTL's commands.

Added to the ``twin firmware`` group by :func:`firmware_model.cli.register`.
"""
from __future__ import annotations

from pathlib import Path

from twin import checks
from twin.errors import InputError


def register(sub) -> None:
    """Add the RTL subcommands to the ``twin firmware`` subparsers ``sub``."""
    p = sub.add_parser("rtl-replay", help="run a vector set on the RTL (Verilator) and dump its outputs "
                                          "in the same layout (check it with 'twin firmware check')")
    p.add_argument("dir", help="vector directory (header.json + vectors.csv)")
    p.add_argument("--out", required=True, help="output directory of the RTL dump")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.set_defaults(func=_replay)

    p = sub.add_parser("rtl-random", help="a random register set, state and stimulus on the RTL, dumped as a "
                                          "vector set")
    p.add_argument("--out", required=True, help="output directory of the RTL dump")
    p.add_argument("--ticks", type=checks.positive_int, default=4000, help="ticks (>= 1, default 4000)")
    p.add_argument("--seed", type=checks.seed, default=0,
                   help="seed of the random registers, state and stimulus (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.set_defaults(func=_random)

    p = sub.add_parser("rtl-lint", help="Verilator --lint-only -Wall on the RTL")
    p.set_defaults(func=_lint)

    p = sub.add_parser("synth", help="synthesise the RTL with Yosys (DSP48E2 target; ECP5 place and route "
                                     "with --pnr) and write the resource report")
    p.add_argument("--out", required=True, help="output directory (report.json, report.txt, logs)")
    p.add_argument("--pnr", action="store_true", help="also synthesise for ECP5 and place and route with "
                                                     "nextpnr-ecp5 for a maximum clock")
    p.add_argument("--quick", action="store_true", help="stop after DSP mapping: DSP count and latch check "
                                                       "only (about 20 s)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.set_defaults(func=_synth)

    p = sub.add_parser("cosim", help="closed loop: the twin's plant with the RTL (Verilator) as the controller")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--seconds", type=checks.positive_float, default=None,
                   help="simulated time (default: the scenario's duration)")
    p.add_argument("--compare", action="store_true",
                   help="also run the numba controller and compare every duty code")
    p.add_argument("--json", dest="json_out", help="also write the summary as JSON to this file")
    p.set_defaults(func=_cosim)


def _out_dir(args) -> Path:
    out = checks.check_output_dir(args.out, "--out")
    if out.exists() and any(out.iterdir()) and not args.force:
        raise InputError(str(out), "--out", "folder is not empty; pass --force to overwrite")
    return out


def _replay(args) -> int:
    from firmware_model.rtl import sim
    from firmware_model.rtl.bench import replay
    from firmware_model.vectors import load_checked
    checks.check_input_dir(args.dir, "DIR", files=("header.json", "vectors.csv"))
    load_checked(args.dir)                        # bad input refused before anything is built or written
    out = _out_dir(args)
    sim.build(progress=True)
    r = replay(args.dir, out)
    print(f"RTL: {r['ticks']} ticks, {r['cycles_per_tick']} clocks per tick; dump in {out} "
          f"(check it: twin firmware check {out})")
    return 0


def _random(args) -> int:
    from firmware_model.rtl import sim
    from firmware_model.rtl.bench import random_dump
    out = _out_dir(args)
    sim.build(progress=True)
    r = random_dump(out, seed=args.seed, ticks=args.ticks)
    print(f"RTL: {r['ticks']} random ticks (seed {args.seed}), {r['cycles_per_tick']} clocks per tick; "
          f"dump in {out} (check it: twin firmware check {out})")
    return 0


def _lint(args) -> int:
    from firmware_model.rtl import RTL_SOURCE
    from firmware_model.rtl.sim import lint
    clean, text = lint()
    if not clean:
        print(text)
    print(f"{RTL_SOURCE.name}: verilator --lint-only -Wall: {'clean' if clean else 'WARNINGS'}")
    return 0 if clean else 1


def _synth(args) -> int:
    from firmware_model.rtl.synth import find_tools, print_report, synthesise
    find_tools(pnr=args.pnr)
    out = _out_dir(args)
    rep = synthesise(out, pnr=args.pnr, quick=args.quick, progress=True)
    print_report(rep)
    return 0 if rep["ok"] else 1


def _cosim(args) -> int:
    from firmware_model.rtl.cosim import print_summary, run_cosim
    if args.json_out is not None:
        checks.check_output_file(args.json_out, "--json", overwrite=True)
    rep = run_cosim(args.scenario, seconds=args.seconds, compare=args.compare)
    print_summary(rep)
    if args.json_out:
        import json
        Path(args.json_out).write_text(json.dumps(rep, indent=1, default=str) + "\n")
    return 0 if rep.get("duty_identical", True) else 1
