"""``twin design single`` (and its short form ``twin design RIG ...``): one design at one bias current."""
from __future__ import annotations

import argparse

from twin import checks
from twin.design import cli_options as options
from twin.errors import InputError

HELP = "one design at one bias current: N.toml, N.design.json, N.gamma.png"
DESCRIPTION = ("Minimise Eq. 22 for one bias current from the scaled run-up PID and random starts, growing the "
               "design speed sets until Gamma(Omega) is covered; writes the parameter set N.toml, N.design.json "
               "(the result and its provenance) and N.gamma.png (Gamma over speed).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help="rig file (TOML) with [amb], sensors and amplifier, e.g. scenarios/rigs/reference.toml")
    p.add_argument("--bias-a", required=True, metavar="A", help="bias current I_B of both bearings (A, in (0, 9.5])")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder for N.toml (the parameter set), N.design.json and N.gamma.png")
    p.add_argument("--name", metavar="N", help="file stem of the outputs (default opt_ib_<bias>, e.g. opt_ib_4p3)")
    p.add_argument("--starts", type=checks.nonnegative_int, metavar="N",
                   help="random starts besides the PID (default 4; 0 with --resume)")
    p.add_argument("--seed", type=checks.seed, default=1, metavar="N", help="seed of the random starts (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs of the same name")
    p.add_argument("--start", metavar="PARAMS", help="parameter file to start from instead of the scaled run-up PID")
    p.add_argument("--single-speed-rpm", type=float, metavar="R", help="design for G_zw at this one speed only (paper Fig. 10B)")
    p.add_argument("--max-minutes", type=checks.positive_float, metavar="M", help="start no new round after this wall time")
    options.add_evaluation_budget(p)
    p.add_argument("--resume", metavar="DESIGN_JSON",
                   help="continue an earlier design (its N.design.json): its parameters and design speeds")
    p.add_argument("--g-speeds-rpm", metavar="R,R,..", help="design speeds of G_zw to begin with, as given "
                   "(default 0 and the overshoot speed 31,000)")
    p.add_argument("--s-speeds-rpm", metavar="R,R,..", help="design speeds of W_S S to begin with, as given")
    p.add_argument("--max-rounds", type=checks.positive_int, default=12, metavar="N",
                   help="rounds of the speed-set iteration (1: the given sets only; default 12)")
    p.add_argument("--method", choices=options.METHODS, default=options.DEFAULT_METHOD,
                   help=f"optimiser of Eq. 22 (default {options.DEFAULT_METHOD}; see docs/design.md)")
    p.add_argument("--warm", action="store_true",
                   help="with --start or --resume: the start is a converged design of a nearby problem; minimise "
                        "it by the trust method alone, no random starts, no repeated optimisation (as a sweep "
                        "continues its designs)")
    options.add_s_objective(p)
    options.add_levers(p)


def run(a) -> int:
    from firmware_model.params import load_params
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.design.sweep import bias_tag
    bias = options.bias(a.bias_a)
    levers = options.levers(a)
    if a.single_speed_rpm is not None and not 0 <= a.single_speed_rpm <= 40_000:
        raise InputError("command line", "--single-speed-rpm", f"{a.single_speed_rpm!r} outside 0 .. 40,000 rpm")
    rig = options.design_rig(a.rig)
    start = load_params(a.start) if a.start else None
    speeds, tustin_in_objective = None, False
    if a.resume:
        if a.start or a.single_speed_rpm is not None:
            raise InputError("command line", "--resume", "cannot be combined with --start or --single-speed-rpm")
        start, speeds, tustin_in_objective = options.resumed(a.resume, bias)
    given = options.given_speeds(a)
    if given:
        if a.resume or a.single_speed_rpm is not None:
            raise InputError("command line", "--g-speeds-rpm" if "G" in given else "--s-speeds-rpm",
                             "cannot be combined with --resume or --single-speed-rpm")
        speeds = given
    if a.warm and not (a.start or a.resume):
        raise InputError("command line", "--warm", "needs --start or --resume (the design to continue from)")
    if a.warm and a.starts:
        raise InputError("command line", "--warm", f"a warm design has no random starts (--starts {a.starts})")
    starts = a.starts if a.starts is not None else (0 if a.resume or a.warm else 4)
    name = checks.check_file_stem(a.name or bias_tag(bias), "command line", "--name")
    out = options.output_dir(a.out, tuple(f"{name}{ext}" for ext in (".toml", ".design.json", ".gamma.png")),
                             overwrite=a.overwrite)
    r = design(rig, bias, name=name, starts=starts, seed=a.seed, start_params=start,
               single_speed_rpm=a.single_speed_rpm, log=options.progress(), design_speeds=speeds,
               max_rounds=a.max_rounds, method=a.method, exact_speeds=bool(given),
               **options.s_objective(a), warm=a.warm,
               firmware_loops=bool(a.warm and tustin_in_objective),
               time_budget_s=None if a.max_minutes is None else 60 * a.max_minutes,
               max_evaluations=a.max_evaluations, **levers)
    paths = write_design(r, out, rig_source=a.rig, extra={"resumed_from": a.resume} if a.resume else None)
    lower = "" if r.lower_bias_a is None else f" (lower bearing {r.lower_bias_a:g} A)"
    print(f"{name}: I_B {bias:g} A{lower}, gamma {r.gamma:.4f} (grid) / {r.gamma_exact:.4f} (exact), Gamma "
          f"{r.curve.Gamma_min:.4f} .. {r.curve.Gamma_max:.4f}, {'feasible' if r.feasible else 'not feasible'}, "
          f"{r.evaluations} evaluations, {r.wall_time_s:.0f} s")
    print("wrote " + ", ".join(str(v) for v in paths.values()))
    return 0
