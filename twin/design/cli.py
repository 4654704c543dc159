"""``twin design``, ``twin design sweep``, ``twin design bench``, ``twin gamma``: controller design (paper Section 3)."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from twin import checks
from twin.design import switches
from twin.design.sweep import DEFAULT_REDO_RULE, REDO_RULES
from twin.errors import InputError

#: the optimisers of Eq. 22 (as :data:`twin.design.optimize.METHODS`; kept here so ``twin --help`` stays light)
METHODS, DEFAULT_METHOD = ("sqp", "lse", "trust"), "trust"


def _bias(text: str, option: str = "--bias-a") -> float:
    from firmware_model.params import BIAS_MAX_A
    try:
        v = float(text)
    except ValueError:
        raise InputError("command line", option, f"{text!r} is not a number; expected a bias current in A") from None
    if not 0.0 < v <= BIAS_MAX_A:
        raise InputError("command line", option, f"{v!r} A is outside the allowed range (0, {BIAS_MAX_A:g}] A")
    return v


def bias_range(text: str, option: str = "--bias-a") -> list[float]:
    """``FROM:TO:STEP`` (A, inclusive) or a comma list ``2.4,2.6,3.0`` -> the bias currents."""
    if "," in text or ":" not in text:
        try:
            checks.refuse_decimal_comma(text, "2.4", "2.0,4.0")
        except argparse.ArgumentTypeError as exc:
            raise InputError("command line", option, str(exc)) from None
        vals = [_bias(v.strip(), option) for v in text.split(",") if v.strip()]
        if not vals:
            raise InputError("command line", option, "empty list; expected FROM:TO:STEP or A,B,...")
        return vals
    parts = text.split(":")
    if len(parts) != 3:
        raise InputError("command line", option, f"{text!r}: expected FROM:TO:STEP in A, e.g. 1.5:6.5:0.1")
    lo, hi = _bias(parts[0], option), _bias(parts[1], option)
    try:
        step = float(parts[2])
    except ValueError:
        raise InputError("command line", option, f"step {parts[2]!r} is not a number") from None
    if not step > 0:
        raise InputError("command line", option, f"step {step!r} A must be > 0")
    if hi < lo:
        raise InputError("command line", option, f"{text!r} is an inverted range (TO {hi!r} < FROM {lo!r})")
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return [round(lo + k * step, 9) for k in range(n)]


def _design_rig(path: str):
    """Load a rig and check that it can serve a design, before any output exists."""
    from twin.inputs.rig import load_rig, require_controlled_rig
    rig = load_rig(path)
    require_controlled_rig(rig, "a controller design")
    if len(rig.rotor.unbalances) != 4:
        raise InputError(path, "rotor.unbalances", f"the design's unbalance input needs the four unbalance planes "
                         f"of paper Fig. 9; the rig has {len(rig.rotor.unbalances)}")
    return rig


def _progress(prefix=""):
    def show(*msg):
        print(prefix + " ".join(str(m) for m in msg), file=sys.stderr, flush=True)
    return show


def _args_design(p: argparse.ArgumentParser) -> None:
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
    _evaluation_budget_option(p)
    p.add_argument("--resume", metavar="DESIGN_JSON",
                   help="continue an earlier design (its N.design.json): its parameters and design speeds")
    p.add_argument("--g-speeds-rpm", metavar="R,R,..", help="design speeds of G_zw to begin with, as given "
                   "(default 0 and the overshoot speed 31,000)")
    p.add_argument("--s-speeds-rpm", metavar="R,R,..", help="design speeds of W_S S to begin with, as given")
    p.add_argument("--max-rounds", type=checks.positive_int, default=12, metavar="N",
                   help="rounds of the speed-set iteration (1: the given sets only; default 12)")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help=f"optimiser of Eq. 22 (default {DEFAULT_METHOD}; see docs/design.md)")
    p.add_argument("--warm", action="store_true",
                   help="with --start or --resume: the start is a converged design of a nearby problem; minimise "
                        "it by the trust method alone, no random starts, no repeated optimisation (as a sweep "
                        "continues its designs)")
    _s_objective_options(p)
    _lever_options(p)


def _cmd_design(a) -> int:
    from firmware_model.params import load_params
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.design.sweep import bias_tag
    bias = _bias(a.bias_a)
    levers = lever_opts(a)
    if a.single_speed_rpm is not None and not 0 <= a.single_speed_rpm <= 40_000:
        raise InputError("command line", "--single-speed-rpm", f"{a.single_speed_rpm!r} outside 0 .. 40,000 rpm")
    rig = _design_rig(a.rig)
    start = load_params(a.start) if a.start else None
    speeds, tustin_in_objective = None, False
    if a.resume:
        if a.start or a.single_speed_rpm is not None:
            raise InputError("command line", "--resume", "cannot be combined with --start or --single-speed-rpm")
        start, speeds, tustin_in_objective = _resumed(a.resume, bias)
    given = {k: speed_list(v, f"--{k.lower()}-speeds-rpm") for k, v in (("G", a.g_speeds_rpm), ("S", a.s_speeds_rpm))
             if v is not None}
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
    out = checks.check_output_dir(a.out, "--out")
    checks.check_new_outputs([out / f"{name}{ext}" for ext in (".toml", ".design.json", ".gamma.png")], "--out",
                             overwrite=a.overwrite)
    out.mkdir(parents=True, exist_ok=True)
    r = design(rig, bias, name=name, starts=starts, seed=a.seed, start_params=start,
               single_speed_rpm=a.single_speed_rpm, log=_progress(), design_speeds=speeds,
               max_rounds=a.max_rounds, method=a.method, exact_speeds=bool(given),
               s_objective=a.s_objective, s_bound=a.s_full_bound, warm=a.warm,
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


def _evaluation_budget_option(p):
    p.add_argument("--max-evaluations", type=checks.positive_int, metavar="N",
                   help="per design: start no new start, round or repeated optimisation after N objective "
                   "evaluations (unlike --max-minutes, the same result on any machine and load)")


def _lever_options(p, *, lower_bias: bool = True):
    """The levers below the paper's bias (its Section 5): synchronous compensation, less position noise, and
    (``lower_bias``) a different bias in the lower bearing."""
    if lower_bias:
        p.add_argument("--lower-bias-a", metavar="A", help="bias current of the lower bearing where it differs "
                       "from --bias-a, which is then the upper one's (A, in (0, 9.5]; dissimilar bias)")
    p.add_argument("--compensation", choices=("off", "force-free"), default="off",
                   help="the firmware's synchronous notch in the design model: force-free (the 1x of the position "
                   "signals removed before the controller, at every speed from --comp-from-rpm; default off)")
    p.add_argument("--comp-gain-per-s", default="60", metavar="K[,K]",
                   help="with --compensation: notch gain k of the upper[,lower] bearing (1/s, in [0, 4000]; "
                   "default 60, the shipped force-free set's)")
    p.add_argument("--comp-phase-deg", default="-30,-60", metavar="XI[,XI]",
                   help="with --compensation: notch phase xi of the upper[,lower] bearing (deg, in [-180, 180]; "
                   "default -30,-60, the shipped force-free set's)")
    p.add_argument("--comp-from-rpm", type=float, default=13_000.0, metavar="R",
                   help="with --compensation: the notch runs from this speed up (rpm, in [0, 40,000]; default "
                   "13,000: above the rigid-body criticals, which the run-up passes with the bearings' 1x force)")
    p.add_argument("--position-noise-um", type=checks.positive_float, metavar="U",
                   help="position noise level n_q,max of Eq. 14 (µm; default the paper's 1.0, which includes the "
                   "sensor target's scratches; 0.4 is the paper's sensor noise without them)")


def _pair(text: str, option: str, lo: float, hi: float, unit: str) -> tuple[float, float]:
    """``"V"`` or ``"U,L"`` -> ``(upper, lower)`` in ``[lo, hi]``."""
    parts = [v.strip() for v in text.split(",") if v.strip()]
    if len(parts) not in (1, 2):
        raise InputError("command line", option, f"{text!r}: expected one value or upper,lower")
    vals = []
    for v in parts:
        try:
            x = float(v)
        except ValueError:
            raise InputError("command line", option, f"{v!r} is not a number ({unit})") from None
        if not lo <= x <= hi:
            raise InputError("command line", option, f"{x:g} {unit} is outside the allowed range [{lo:g}, {hi:g}]")
        vals.append(x)
    return (vals[0], vals[-1])


def lever_opts(a) -> dict:
    """The ``design()`` keywords of :func:`_lever_options` (only those given: cache keys stay as they were)."""
    opts = {}
    if getattr(a, "lower_bias_a", None) is not None:
        opts["lower_bias_a"] = _bias(a.lower_bias_a, "--lower-bias-a")
    if a.compensation != "off":
        if not 0.0 <= a.comp_from_rpm <= 40_000.0:
            raise InputError("command line", "--comp-from-rpm", f"{a.comp_from_rpm:g} rpm is outside 0 .. 40,000 rpm")
        opts["compensation"] = {"mode": "force_free",
                                "gain_per_s": list(_pair(a.comp_gain_per_s, "--comp-gain-per-s", 0.0, 4000.0, "1/s")),
                                "phase_deg": list(_pair(a.comp_phase_deg, "--comp-phase-deg", -180.0, 180.0, "deg")),
                                "from_rpm": float(a.comp_from_rpm)}
    if a.position_noise_um is not None:
        opts["position_noise_m"] = a.position_noise_um * 1e-6
    return opts


def _s_objective_options(p):
    p.add_argument("--s-objective", choices=("full", "diagonal"), default="full",
                   help="W_S S in Eq. 22: the full matrix (the paper's, default) or its diagonal W_S S_ii "
                   "with the full ||W_S S|| bounded by --s-full-bound")
    p.add_argument("--s-full-bound", type=checks.positive_float, default=1.6, metavar="B",
                   help="with --s-objective diagonal: the full ||W_S S|| weighted by 1/this in Eq. 22, so "
                   "||W_S S|| <= this whenever gamma <= 1 and about gamma x this at an optimum (default 1.6, the "
                   "largest value of the paper's designs; for a hard limit L at a gamma g give L/g)")


def speed_list(text: str, option: str) -> list[float]:
    """``"0,9700,21500,31000"`` -> speeds in rpm (each in 0 .. 40,000 rpm, at least one)."""
    vals = []
    for part in text.split(","):
        part = part.strip().replace("_", "")
        if not part:
            continue
        try:
            v = float(part)
        except ValueError:
            raise InputError("command line", option, f"{part!r} is not a number; expected speeds in rpm, "
                             "e.g. 0,9700,21500,31000") from None
        if not 0.0 <= v <= 40_000.0:
            raise InputError("command line", option, f"{v:g} rpm is outside the allowed range 0 .. 40,000 rpm")
        vals.append(v)
    if not vals:
        raise InputError("command line", option, "empty list; expected speeds in rpm, e.g. 0,31000")
    return sorted(set(vals))


def _resumed(path: str, bias: float):
    """Parameters, design speeds and whether the firmware's Tustin loops were in Eq. 22 (``tustin``
    ``in_objective``) of an earlier design's JSON, checked before anything runs."""
    from twin.design import structure as S
    d = checks.read_json(path, "--resume")
    if not isinstance(d, dict) or not isinstance(d.get("parameters"), dict):
        raise InputError(path, "parameters", "missing: not a design file written by `twin design`")
    if d.get("bias_current_a") is None or abs(float(d["bias_current_a"]) - bias) > 1e-9:
        raise InputError(path, "bias_current_a", f"{d.get('bias_current_a')!r} A, but --bias-a is {bias:g} A")
    missing = [n for n in S.NAMES if not isinstance(d["parameters"].get(n), (int, float))]
    if missing:
        raise InputError(path, "parameters", f"missing or not a number: {', '.join(missing)}")
    lp = d.get("current_lowpass_enabled", [True, True])
    speeds = {k: d.get(f"design_speeds_{k}_rpm") for k in ("G", "S")}
    for k, v in speeds.items():
        if not isinstance(v, list) or not all(isinstance(x, (int, float)) and 0 <= x <= 40_000 for x in v):
            raise InputError(path, f"design_speeds_{k}_rpm", "a list of speeds in 0 .. 40,000 rpm")
    theta = np.array([float(d["parameters"][n]) for n in S.NAMES])
    st = S.Structure(bias, (bool(lp[0]), bool(lp[1])))
    from twin.design.sweep import continuation
    return S.to_params(theta, st, name="resumed"), speeds, continuation(d)[1]


def _args_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help="rig file (TOML) with [amb], sensors and amplifier")
    p.add_argument("--bias-a", required=True, metavar="FROM:TO:STEP|A,B,..",
                   help="bias currents to design for (A): an inclusive range FROM:TO:STEP, e.g. 1.5:6.5:0.1, "
                   "or a comma list")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: one design per bias (opt_ib_*.toml, .design.json, .gamma.png), "
                   "sweep.json and sweep.png; the same command resumes from the designs already there")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--workers", type=checks.positive_int, default=2, help="local worker processes (default 2)")
    p.add_argument("--starts", type=checks.nonnegative_int, default=4, metavar="N",
                   help="random starts besides the PID of each full design (default 4)")
    p.add_argument("--seed", type=checks.seed, default=1, metavar="N", help="seed of the random starts (default 1)")
    p.add_argument("--max-minutes", type=checks.positive_float, metavar="M",
                   help="per design: start no new start, round or repeated optimisation after this wall time")
    _evaluation_budget_option(p)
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
    p.add_argument("--max-rounds", type=checks.positive_int, default=SWEEP_MAX_ROUNDS, metavar="N",
                   help=f"speed-set rounds per design (default {SWEEP_MAX_ROUNDS})")
    p.add_argument("--trust-ftol", type=checks.positive_float, default=SWEEP_TRUST_FTOL,
                   help=f"the trust method's relative tolerance in the sweep's polishes (default "
                   f"{SWEEP_TRUST_FTOL:g}; twin design uses 1e-6)")
    _s_objective_options(p)
    _lever_options(p, lower_bias=False)


def _cmd_sweep(a) -> int:
    opts = {"max_rounds": a.max_rounds, "s_objective": a.s_objective, "s_bound": a.s_full_bound,
            "trust_ftol": a.trust_ftol}
    if a.max_evaluations is not None:       # only when given: the cache keys of sweeps without it stay
        opts["max_evaluations"] = a.max_evaluations
    opts.update(lever_opts(a))
    from twin.batch import cluster
    from twin.design import sweep as SW
    from twin.design.report import plot_sweep
    biases = bias_range(a.bias_a)
    rig = _design_rig(a.rig)
    anchors, anchor_starts = _anchors(a.anchor_a, a.anchor_start, biases)
    out = checks.check_output_dir(a.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    if a.scheduler:
        cluster.check_scheduler(a.scheduler)
    t0 = time.perf_counter()
    rig_path, out_path = str(Path(a.rig).resolve()), str(out.resolve())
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
    client = local = None
    try:
        if todo:
            client, local = cluster.client_for(a.scheduler, a.workers)
            for r in cluster.run_tasks(client, todo, progress=prog):
                done[r["bias_current_a"]] = r
        if not a.collect and not a.independent:
            client, local = cluster.client_for(a.scheduler, a.workers)
            done.update(SW.run_continuation(client, rig.text, rig_path, out, biases, anchors_a=anchors,
                                            anchor_starts=anchor_starts, starts=a.starts, seed=a.seed,
                                            max_minutes=a.max_minutes, opts=opts, progress=prog,
                                            refine_passes=passes, redo_rule=a.redo_rule))
        elif passes:
            client, local = (client, local) if client else cluster.client_for(a.scheduler, a.workers)
            done.update(SW.run_redos(client, rig_path, out, biases, passes=passes, max_minutes=a.max_minutes,
                                     opts=opts, progress=prog, rule=a.redo_rule))
    except SW.TaskFailed as e:
        print(f"error: {e}. The designs finished so far are in {out} (the same command resumes from them); "
              "no sweep.json written.", file=sys.stderr)
        return 1
    finally:
        cluster.close(client, local)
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
           "best_bias_a": biases[int(np.argmin(g))], "wall_time_s": _sweep_wall_time(out, a.collect, t0),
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


def _args_map(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help="rig file (TOML) with [amb], sensors and amplifier")
    p.add_argument("--upper-bias-a", required=True, dest="upper_bias_range", metavar="FROM:TO:STEP|A,B,..",
                   help="bias currents of the upper bearing (A, each in (0, 9.5]), e.g. 2.0:4.0:0.5")
    p.add_argument("--lower-bias-a", required=True, dest="lower_bias_range", metavar="FROM:TO:STEP|A,B,..",
                   help="bias currents of the lower bearing (A, each in (0, 9.5])")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for every point's design, map.json and "
                   "map.png (an interrupted map resumes from the designs there)")
    p.add_argument("--start-dir", metavar="DIR", help="equal-bias designs (opt_ib_*.design.json with their .toml) to start each "
                   "point from: the one nearest to the point's mean bias (default docs/design, the shipped designs)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--workers", type=checks.positive_int, default=2, help="local worker processes (default 2)")
    p.add_argument("--max-rounds", type=checks.positive_int, default=SWEEP_MAX_ROUNDS, metavar="N",
                   help=f"speed-set rounds per point (default {SWEEP_MAX_ROUNDS})")
    p.add_argument("--trust-ftol", type=checks.positive_float, default=SWEEP_TRUST_FTOL,
                   help=f"the trust method's relative tolerance (default {SWEEP_TRUST_FTOL:g})")
    _evaluation_budget_option(p)
    _lever_options(p, lower_bias=False)


def _cmd_map(a) -> int:
    from twin.batch import cluster
    from twin.design import bias_map as BM
    upper = bias_range(a.upper_bias_range, "--upper-bias-a")
    lower = bias_range(a.lower_bias_range, "--lower-bias-a")
    rig = _design_rig(a.rig)
    start_dir = Path(a.start_dir) if a.start_dir else Path(__file__).resolve().parents[2] / "docs" / "design"
    starts = BM.start_designs(start_dir)
    if not starts:
        raise InputError(str(start_dir), "*.design.json", "no equal-bias designs (opt_ib_<bias>.design.json with its "
                         ".toml) to start the points from")
    opts = {"max_rounds": a.max_rounds, "trust_ftol": a.trust_ftol, **lever_opts(a)}
    if a.max_evaluations is not None:
        opts["max_evaluations"] = a.max_evaluations
    out = checks.check_output_dir(a.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    if a.scheduler:
        cluster.check_scheduler(a.scheduler)
    t0 = time.perf_counter()
    rig_path, out_path = str(Path(a.rig).resolve()), str(out.resolve())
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
    client = local = None
    try:
        if todo:
            client, local = cluster.client_for(a.scheduler, a.workers)
            for r in cluster.run_tasks(client, todo, progress=prog):
                done[(r["bias_current_a"], r["lower_bias_current_a"])] = r
    except Exception as e:          # a point's design failed on its worker: its error, and how to resume
        print(f"error: a design failed ({type(e).__name__}: {e}). The points finished so far are in {out} (the "
              "same command resumes from them); no map.json written.", file=sys.stderr)
        return 1
    finally:
        cluster.close(client, local)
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


def _anchors(anchor_text: str, start_text: str | None, biases: list[float]) -> tuple[list[float], list]:
    """``--anchor-a`` and ``--anchor-start`` checked: the anchors (A) and per anchor a design file or None."""
    from twin.design.sweep import anchor_of
    try:
        checks.refuse_decimal_comma(anchor_text, "4.3", "2.0,4.0")
    except argparse.ArgumentTypeError as exc:
        raise InputError("command line", "--anchor-a", str(exc)) from None
    anchors = [_bias(v.strip(), "--anchor-a") for v in anchor_text.split(",") if v.strip()]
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


def _sweep_wall_time(out: Path, collect: bool, t0: float) -> float | None:
    """The sweep's wall time: this run's, or with ``--collect`` the one the earlier ``sweep.json`` recorded
    (collecting takes no time to speak of; None when there is none)."""
    if not collect:
        return time.perf_counter() - t0
    try:
        return json.loads((out / "sweep.json").read_text()).get("wall_time_s")
    except (OSError, ValueError):
        return None


#: speed-set rounds per design in a sweep (a continued design starts from its neighbour's speed sets)
SWEEP_MAX_ROUNDS = 6
#: the trust method's relative tolerance in a sweep's chain and redo designs: with 1e-6 a warm polish
#: crawls (measured at 2.5 A from the shipped 2.4 A set with a 90 s budget: 1e-6 spent it in one round,
#: gamma 1.1592, Gamma up to 1.185, 109 s; 1e-5 had time for a second round: gamma 1.1584, Gamma flat, 94 s)
SWEEP_TRUST_FTOL = 1e-5


def _args_bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", nargs="?", default=str(Path(__file__).resolve().parents[2] / "scenarios" / "rigs" /
                                                  "reference.toml"),
                   help="rig file (TOML; default scenarios/rigs/reference.toml)")
    p.add_argument("--starts", type=checks.nonnegative_int, default=4, metavar="N",
                   help="random starts besides the PID per design (default 4)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma list of optimisers to compare")
    p.add_argument("--biases", default="4.3,3.0,2.4", help="bias currents (A) of the {0, 31,000} designs")
    p.add_argument("--no-dense", action="store_true", help="skip the 4.3 A design at the dense speed sets (G_zw at 11 speeds, W_S S at 4)")
    p.add_argument("--json", metavar="OUT", help="also write the table as JSON here")


def _cmd_bench(a) -> int:
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            raise InputError("command line", "--methods", f"{m!r}: one of {', '.join(METHODS)}")
    biases = bias_range(a.biases)
    if a.json:
        checks.check_output_file(a.json, "--json", overwrite=True)
    from twin.design import bench as B
    rig = _design_rig(a.rig)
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


def _args_explain(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help="rig file (TOML) with [amb], sensors and amplifier")
    p.add_argument("params", nargs="?", help="a parameter set (.toml) or a design (.design.json) to start from "
                   "(default: firmware_model/params/opt_ib_<bias>.toml)")
    p.add_argument("--bias-a", required=True, metavar="A", help="bias current I_B of the design (A, in (0, 9.5])")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for N.explain.json and N.tornado.png")
    p.add_argument("--g-speeds-rpm", help="design speeds of G_zw (default: the design's, else 0,31000)")
    p.add_argument("--s-speeds-rpm", help="design speeds of W_S S (default: the design's, else 0,31000)")
    p.add_argument("--only", help="comma list of parameter names (default: all; see twin/design/explain.py)")
    p.add_argument("--target", type=checks.positive_float, default=0.99, help="gamma to reach (default 0.99)")
    p.add_argument("--max-outer", type=checks.positive_int,
                   help="re-optimise by at most this many epigraph runs (quicker, less converged; default: the "
                   "design's full minimisation)")
    p.add_argument("--no-polish", action="store_true",
                   help="take the given set as the optimum (default: re-minimise it warm first)")
    p.add_argument("--reoptimise", action="store_true",
                   help="also re-optimise every perturbed problem warm (one design per parameter; slow)")
    _s_objective_options(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs of the same name")
    _lever_options(p)


def _cmd_explain(a) -> int:
    from firmware_model.params import PARAMS_DIR, load_params
    from twin.design import explain as E
    from twin.design import structure as S
    from twin.design.procedure import firmware_tick_s
    from twin.design.sweep import bias_tag
    bias = _bias(a.bias_a)
    rig = _design_rig(a.rig)
    known = {q.name for q in E.PERTURBATIONS}
    only = [v.strip() for v in a.only.split(",") if v.strip()] if a.only else None
    for v in only or []:
        if v not in known:
            raise InputError("command line", "--only", f"{v!r} is not a parameter; one of {', '.join(sorted(known))}")
    path = a.params or str(PARAMS_DIR / f"{bias_tag(bias)}.toml")
    sets = {"G": [0.0, 31_000.0], "S": [0.0, 31_000.0]}
    levers = lever_opts(a)
    if path.endswith(".json"):
        ps, sets, _ = _resumed(path, bias)
        d = checks.read_json(path, "PARAMS")
        for key, opt in (("lower_bias_current_a", "lower_bias_a"), ("compensation", "compensation"),
                         ("position_noise_m", "position_noise_m")):     # the design's own levers, unless given
            if d.get(key) is not None and opt not in levers:
                levers[opt] = d[key]
    else:
        if not Path(path).exists():
            raise InputError("command line", "PARAMS", f"{path}: not found (give a parameter set or a design JSON)")
        ps = load_params(path)
    for k, v in (("G", a.g_speeds_rpm), ("S", a.s_speeds_rpm)):
        if v is not None:
            sets[k] = speed_list(v, f"--{k.lower()}-speeds-rpm")
    name = bias_tag(bias)
    out = checks.check_output_dir(a.out, "--out")
    checks.check_new_outputs([out / f"{name}.explain.json", out / f"{name}.tornado.png"], "--out",
                             overwrite=a.overwrite)
    out.mkdir(parents=True, exist_ok=True)
    theta, st = S.from_params(ps)
    st = S.Structure(bias, st.current_lowpass)
    tick = firmware_tick_s(SimpleNamespace(rig=rig))
    t0 = time.perf_counter()
    res = E.explain(rig, bias, theta, st, sets, tick_s=tick, names=only, target=a.target, max_outer=a.max_outer,
                    polish=not a.no_polish, reoptimise=a.reoptimise, s_objective=a.s_objective,
                    s_bound=a.s_full_bound, log=_progress(), **levers)
    res["wall_time_s"] = time.perf_counter() - t0
    res["start"] = path
    (out / f"{name}.explain.json").write_text(json.dumps(res, indent=1, default=float))
    E.plot_tornado(res, out / f"{name}.tornado.png")
    print(f"{name}: gamma {res['gamma']:.4f} at I_B {bias:g} A (KKT residual {res['kkt_residual']:.2g}); binding:")
    for b in res["binding"][:10]:
        print(f"  {b['system']} at {b['speed_rpm']:,.0f} rpm ({b['loop']}), {b['frequency_hz']:.2f} Hz: "
              f"sigma {b['sigma']:.4f}, multiplier {b['multiplier']:.3f}; out "
              f"{', '.join(f'{n} {w:.2f}' for n, w in b['outputs'])}; in {', '.join(f'{n} {w:.2f}' for n, w in b['inputs'])}")
    reopt = a.reoptimise
    print("| parameter | plausible range | d gamma / d ln p | down / up | fixed controller |"
          + (" re-optimised |" if reopt else "") + " gamma at range ends | factor for the target | in range |")
    print("| --- " * (8 + reopt) + "|")
    for r in sorted(res["sensitivities"], key=lambda r: -abs(r["d_gamma_d_ln_p"])):
        lo, hi = r["plausible"]
        e0, e1 = r["gamma_at_plausible_ends"]
        ro = f" {r['d_gamma_d_ln_p_reoptimised']:+.4f} |" if reopt else ""
        print(f"| {r['label']} | x{lo:.3g} .. x{hi:.3g} | {r['d_gamma_d_ln_p']:+.4f} | "
              f"{r['d_gamma_d_ln_p_down']:+.4f} / {r['d_gamma_d_ln_p_up']:+.4f} | {r['d_gamma_d_ln_p_fixed']:+.4f} |{ro}"
              f" {e0:.4f} / {e1:.4f} | x{r['factor_for_target']:.3g} | {'yes' if r['target_in_plausible_range'] else 'no'} |")
    print(f"every rig parameter at its favourable end (first order): gamma {res['gamma_rig_favourable_first_order']:.4f}; "
          f"with the disturbance and noise inputs too: {res['gamma_all_favourable_first_order']:.4f} (target {a.target})")
    print(f"wrote {out / (name + '.explain.json')}, {out / (name + '.tornado.png')} ({res['wall_time_s']:.0f} s)")
    return 0


def _checked(cmd):
    """``cmd`` after checking the developer switches (a bad one stops here, before anything is written)."""
    def run(args) -> int:
        switches.active()
        return cmd(args)
    return run


def _cmd_gamma(args) -> int:
    from firmware_model.params import load_params
    from twin.design import structure as S
    from twin.design.gamma import gamma_curve
    from twin.design.plant import PlantModel
    from twin.design.report import plot_gamma
    for opt, val in (("--json", args.json), ("--png", args.png)):
        if val:
            checks.check_output_file(val, opt, overwrite=True)
    rig = _design_rig(args.rig)
    ps = load_params(args.params)
    theta, st = S.from_params(ps)
    from twin.design.compensation import DesignCompensation
    if not 0.0 <= args.comp_from_rpm <= 40_000.0:
        raise InputError("command line", "--comp-from-rpm", f"{args.comp_from_rpm:g} rpm is outside 0 .. 40,000 rpm")
    try:
        comp = DesignCompensation.of_params(ps, args.comp_from_rpm)
    except ValueError as e:
        raise InputError(args.params, "compensation.mode", str(e)) from None
    # each bearing at its own bias (a set with lower_bias_current_a)
    pm = PlantModel(rig, ps.bias_current_a, lower_bias_a=ps.bias_pair[1] if ps.dissimilar else None, compensation=comp)
    if comp is not None:
        print(f"with the set's force-free notch from {args.comp_from_rpm:,.0f} rpm", file=sys.stderr)
    t0 = time.perf_counter()

    def prog(k, n):
        if k % 30 == 0 or k == n:
            print(f"\r  Gamma: {k}/{n} speeds", end="" if k < n else "\n", file=sys.stderr, flush=True)
    c = gamma_curve(pm, theta, st, progress=prog)
    unstable = [float(v) for v, g in zip(c.speeds_rpm, c.Gamma) if not np.isfinite(g)]
    ib_text = f"{ps.bias_pair[0]:g} / {ps.bias_pair[1]:g} (upper / lower)" if ps.dissimilar else f"{ps.bias_current_a:g}"
    print(f"{ps.name} at I_B {ib_text} A: Gamma {c.Gamma_min:.4g} .. {c.Gamma_max:.4g}; "
          f"||G_zw|| up to {np.max(c.G_norm):.4g}, ||W_S S_ii|| up to {np.max(c.S_weighted):.4g}"
          + (f"; unstable at {len(unstable)} speeds from {unstable[0]:,.0f} rpm" if unstable else "")
          + f" ({time.perf_counter() - t0:.0f} s)")
    if args.json:
        def fin(a):
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]
        Path(args.json).write_text(json.dumps({
            "params": args.params, "bias_current_a": ps.bias_current_a, "speeds_rpm": fin(c.speeds_rpm),
            "Gamma": fin(c.Gamma), "G_norm": fin(c.G_norm), "S_weighted": fin(c.S_weighted),
            "Gamma_max": c.Gamma_max if np.isfinite(c.Gamma_max) else None,
            "Gamma_min": c.Gamma_min if np.isfinite(c.Gamma_min) else None, "unstable_speeds_rpm": unstable},
            indent=1))
    if args.png:
        plot_gamma(c, Path(args.png), name=ps.name, bias_a=ps.bias_current_a)
    ok = bool(np.isfinite(c.Gamma_max) and c.Gamma_max <= 1.0)
    print(f"verdict: Gamma_max {c.Gamma_max:.4g} {'<=' if ok else '>'} 1 over 0-30,000 rpm: "
          + ("permissible (Eq. 23)" if ok else "not permissible (Eq. 23)"))
    written = [v for v in (args.json, args.png) if v]
    if written:
        print("wrote " + ", ".join(written))
    return 0


#: the subcommand that ``twin design RIG ...`` stands for (see :func:`twin.cli.main`)
DEFAULT_DESIGN_SUBCOMMAND = "single"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``design`` (with ``single``, ``sweep``, ``map``, ``explain`` and ``bench``) and ``gamma``."""
    d = sub.add_parser("design", help="structured multi-speed H-infinity controller design (paper Section 3)",
                       description="Design Fig. 10A controllers by Eq. 22. `twin design RIG ...` is short for "
                       "`twin design single RIG ...`.")
    dsub = d.add_subparsers(dest="design_command", metavar="SUBCOMMAND", required=True)
    d.set_defaults(implicit_subcommand=DEFAULT_DESIGN_SUBCOMMAND)
    for name, args_of, cmd, help_, desc in (
            ("single", _args_design, _cmd_design, "one design at one bias current: N.toml, N.design.json, "
             "N.gamma.png", "Minimise Eq. 22 for one bias current from the scaled run-up PID and random "
             "starts, growing the design speed sets until Gamma(Omega) is covered; writes the parameter set "
             "N.toml, N.design.json (the result and its provenance) and N.gamma.png (Gamma over speed)."),
            ("sweep", _args_sweep, _cmd_sweep, "designs over a range of bias currents (paper Fig. 12): "
             "sweep.json, sweep.png", "One design per bias current as Dask tasks (local workers or "
             "--scheduler): a full design at the anchor, then chains continued from their neighbours and "
             "redone where the curve has a bump; writes every design, sweep.json and sweep.png "
             "(gamma and Gamma_max over I_B with the permissible range)."),
            ("map", _args_map, _cmd_map, "designs over upper x lower bias currents (dissimilar bias): map.json, "
             "map.png", "One warm design per grid point of upper and lower bias currents as Dask tasks, each "
             "from the nearest equal-bias design; writes every point's design, map.json (Gamma_max, permissible "
             "points, the lowest permissible pair) and map.png (the two-dimensional Fig. 12)."),
            ("explain", _args_explain, _cmd_explain, "which parameters bind a design: sensitivities of gamma "
             "and the binding systems", "The binding systems and frequencies of a design (Eq. 22's active "
             "constraints) and d gamma / d ln p for each rig and weight parameter over its plausible range; "
             "writes N.explain.json and N.tornado.png."),
            ("bench", _args_bench, _cmd_bench, "timings of the optimisers on fixed design problems",
             "Objective evaluation rate and, per optimiser and bias, gamma, evaluations and wall time of "
             "designs at the speed sets {0, 31,000} rpm (and the 4.3 A dense sets); prints a table.")):
        p = dsub.add_parser(name, help=help_, description=desc)
        args_of(p)
        p.set_defaults(func=_checked(cmd))
    g = sub.add_parser("gamma", help="Gamma(Omega) of Eq. 23 for a parameter set over 0-30,000 rpm, with a verdict",
                       description="Gamma(Omega) = max(||G_zw||, ||W_S S_ii|| / 10^0.6) of Eq. 23 over "
                       "0-30,000 rpm for a controller parameter set; permissible when Gamma <= 1 at every speed.")
    g.add_argument("rig", help="rig file (TOML) with [amb], sensors and amplifier")
    g.add_argument("params", help="controller parameter set (TOML, e.g. firmware_model/params/opt_ib_4p3.toml)")
    g.add_argument("--json", metavar="OUT", help="write the curve (speeds, Gamma, ||G_zw||, ||W_S S_ii||) as JSON")
    g.add_argument("--png", metavar="OUT", help="write the Gamma figure as PNG")
    g.add_argument("--comp-from-rpm", type=float, default=13_000.0, metavar="R",
                   help="for a set with its force-free compensation on: the speed from which the notch runs "
                   "(rpm, in [0, 40,000]; default 13,000, as scenarios/runup_comp_ff.toml switches it on)")
    g.set_defaults(func=_cmd_gamma)
