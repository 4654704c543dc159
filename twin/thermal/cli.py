"""``twin thermal``, ``twin plan fatigue`` and ``twin calibrate-thermal``: rotor temperatures over fatigue cycles."""
from __future__ import annotations

import argparse
import json
import time

from twin import checks
from twin.errors import InputError


#: the bias currents ``--bias-a`` accepts (A): each in (0, BIAS_MAX_A]
BIAS_MAX_A = 20.0
_BIAS_RANGE = f"(0, {BIAS_MAX_A:g}] A"


def _bias_value(part: str, entry: str, which: str = "") -> float:
    try:
        v = float(part)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{entry!r} is not a bias: expected a number or upper/lower, e.g. 2.4 or 2.0/3.0 (A, each in "
            f"{_BIAS_RANGE})") from None
    if not 0 < v <= BIAS_MAX_A:
        raise argparse.ArgumentTypeError(f"{which}{part.strip()} A is not allowed; expected bias currents in "
                                         f"{_BIAS_RANGE}")
    return v


def _biases(text: str) -> list:
    """Comma-separated bias currents (A), each in (0, 20]: a number for both radial bearings or ``U/L`` for
    upper ``U`` and lower ``L`` (dissimilar bias, paper Section 5), e.g. ``2.4,2.0/3.0`` -> ``[2.4, (2.0, 3.0)]``;
    a list of bare integers ("2,4") is refused as a likely decimal comma (2,4 A for 2.4 A)."""
    checks.refuse_decimal_comma(text, "2.4", "2.0,4.0")
    out = []
    for part in text.split(","):
        if "/" not in part:
            out.append(_bias_value(part, part))
            continue
        sides = part.split("/")
        if len(sides) != 2:
            raise argparse.ArgumentTypeError(
                f"{part!r} has {len(sides)} values; a dissimilar bias is upper/lower, e.g. 2.0/3.0 (A, each in "
                f"{_BIAS_RANGE})")
        out.append((_bias_value(sides[0], part, "upper "), _bias_value(sides[1], part, "lower ")))
    return out


def _temp_c(text: str) -> float:
    return checks._bounded(text, float, "a temperature in (-50, 1000] °C", lo=-50, hi=1000, lo_open=True)


#: the upper rotor's plausible steady limit (°C): the PMSM's magnets "should remain well below 100 °C"
#: (paper Section 4, which plans at 92 °C); above it a warning, from the kelvin range up an error
ROTOR_LIMIT_PLAUSIBLE_MAX_C = 100.0
#: a rotor limit from here up is taken for kelvin typed as Celsius (0 °C = 273.15 K) and refused
ROTOR_LIMIT_KELVIN_C = 273.15


def _rotor_limit_c(text: str) -> float:
    """``--max-rotor-temp-c``: a temperature (°C) below the kelvin range; above 100 °C a warning."""
    v = _temp_c(text)
    if v >= ROTOR_LIMIT_KELVIN_C:
        raise argparse.ArgumentTypeError(
            f"{checks.num(v)} °C is not plausible for a rotor with permanent magnets (plausible: above the "
            f"ambient up to {ROTOR_LIMIT_PLAUSIBLE_MAX_C:g} °C, paper Section 4); a temperature in kelvin? "
            f"{checks.num(v)} K = {v - 273.15:.2f} °C")
    if v > ROTOR_LIMIT_PLAUSIBLE_MAX_C:
        checks.warn("command line", "--max-rotor-temp-c",
                    f"{checks.num(v)} °C is above the plausible range (ambient .. {ROTOR_LIMIT_PLAUSIBLE_MAX_C:g} °C: "
                    "the PMSM's magnets should remain well below 100 °C, paper Section 4)")
    return v


def register(sub) -> None:
    """Add ``thermal``, ``plan`` and ``calibrate-thermal`` to the ``twin`` CLI."""
    p = sub.add_parser("thermal", help="rotor temperatures over a fatigue scenario's [cycle] (Figs. 15-16)")
    p.add_argument("scenario", help="scenario file with a [cycle] table; its rig needs [losses] and [thermal]")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--until-c", type=_temp_c, default=94.0,
                   help="report the cycles until the upper rotor position reaches this (°C, default 94)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs of the same name")
    p.set_defaults(func=_thermal)

    pl = sub.add_parser("plan", help="test planning")
    psub = pl.add_subparsers(dest="plan_command", metavar="SUBCOMMAND")
    pl.set_defaults(func=lambda args: (pl.print_help(), 2)[1])
    p = psub.add_parser("fatigue", help="shortest t15k per bias below a rotor temperature, and the test days")
    p.add_argument("rig", help="rig file with [losses] and [thermal]")
    p.add_argument("--bias-a", type=_biases, required=True,
                   help="bias currents (A, each in (0, 20]), a comma list with decimal points, e.g. 2.4,2.6,3.0; "
                        "U/L for a different bias in the upper and lower radial AMB, e.g. 2.4,2.0/3.0")
    p.add_argument("--max-rotor-temp-c", type=_rotor_limit_c, required=True,
                   help="limit of the steady upper rotor (°C; plausible up to 100 °C, e.g. 92 as in the paper)")
    p.add_argument("--cycles", type=checks.positive_int, default=200000, help="cycles of the test (default 200000)")
    p.add_argument("--t30k-s", type=checks.positive_float, default=1.0, help="hold at 30,000 rpm (s, > 0; default 1)")
    p.add_argument("--sweep", help="design sweep (sweep.json of twin design sweep) or dissimilar-bias map (map.json "
                                   "of twin design map, for U/L entries): plan only its permissible biases")
    p.add_argument("--posterior", help="posterior of the thermal calibration (twin calibrate-thermal --posterior): "
                                       "adds the 5-95 %% band of every hold time, cycle time and test days")
    p.add_argument("--posterior-samples", type=checks.positive_int, default=100,
                   help="posterior samples to plan with (default 100)")
    p.add_argument("--out", required=True, help="output folder (plan.json, plan.png)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing plan.json and plan.png")
    p.set_defaults(func=_plan)

    p = sub.add_parser("calibrate-thermal", help="fit [losses]/[thermal] values to the paper's Section 4 facts")
    p.add_argument("rig", help="rig file with [losses] and [thermal]")
    p.add_argument("targets", help="thermal calibration file (scenarios/calibration/thermal_targets.toml)")
    p.add_argument("--out", help="write the calibrated rig here (only the calibrated lines change)")
    p.add_argument("--report", help="folder for <name>.calibration.json|md")
    p.add_argument("--evaluate", action="store_true", help="only evaluate the targets")
    p.add_argument("--posterior", help="write the Laplace posterior of the tunables here (JSON, for twin plan "
                                       "fatigue --posterior)")
    p.add_argument("--second-start", action="store_true",
                   help="repeat the fit from a second start (the optimum reflected in the bounds), keep the better")
    p.add_argument("--overwrite", action="store_true", help="replace existing --out and report files")
    p.set_defaults(func=_calibrate)


def _thermal(args) -> int:
    from twin.thermal.figures import thermal_figure
    from twin.thermal.run import load_case, run_case
    case = load_case(args.scenario)
    if args.until_c <= case.trig.thermal.ambient_c:
        raise InputError("command line", "--until-c", f"{args.until_c:g} °C is not above the ambient "
                                                       f"{case.trig.thermal.ambient_c:g} °C of the rig's [thermal]")
    out = checks.check_output_dir(args.out, "--out")
    paths = {k: out / f"{case.name}.thermal.{k}" for k in ("json", "png", "rrd")}
    checks.check_new_outputs(paths.values(), "--out", overwrite=args.overwrite)
    t0 = time.perf_counter()
    from twin.thermal.planner import bias_label
    print(f"{case.name}: I_B = {bias_label(case.bias_a)} A, {case.cycles} cycles of {case.cycle.cycle_s:g} s "
          f"(t30k {case.cycle.hold_high_s:g} s, t15k {case.cycle.hold_low_s:g} s) ...", flush=True)
    res = run_case(case, until_c=args.until_c)
    out.mkdir(parents=True, exist_ok=True)
    paths["json"].write_text(json.dumps(res, indent=1))
    thermal_figure([res], paths["png"], title=f"{case.name}: rotor temperature (I_B = {bias_label(case.bias_a)} A)")
    from twin.thermal.view import write_thermal_rrd
    write_thermal_rrd(res, paths["rrd"], png=paths["png"].read_bytes())
    dt = time.perf_counter() - t0
    n = res["cycles_to_limit"]
    print(f"  upper rotor reaches {args.until_c:g} °C "
          + (f"in cycle {n} ({res['cycles_to_limit_fractional']:.1f} cycles, {res['hours_to_limit']:.2f} h)"
             if n is not None else
             f"in none of the {case.cycles} cycles (it ends at {res['rotor_upper_c'][-1]:.1f} °C)"))
    print(f"  periodic steady state: upper {res['steady_rotor_upper_c']:.1f} °C, lower "
          f"{res['steady_rotor_lower_c']:.1f} °C; rotor losses {res['rotor_loss_cycle_mean_w']:.1f} W (cycle mean)")
    print(f"  {dt:.2f} s; wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _plan(args) -> int:
    from twin.thermal.figures import plan_figure
    from twin.thermal.params import load_thermal_rig
    from twin.thermal.planner import bias_label, plan, sweep_permissible
    trig = load_thermal_rig(args.rig)
    if args.max_rotor_temp_c <= trig.thermal.ambient_c:
        raise InputError("command line", "--max-rotor-temp-c",
                         f"{args.max_rotor_temp_c:g} °C is not above the ambient {trig.thermal.ambient_c:g} °C "
                         f"of the rig's [thermal]")
    excluded = []
    biases = args.bias_a
    if args.sweep:
        biases, excluded = sweep_permissible(args.sweep, biases)
        if not biases:
            raise InputError(args.sweep, "feasible", "none of " + ", ".join(bias_label(b) for b in args.bias_a)
                             + " A is permissible in the sweep (no controller with gamma <= 1)")
    out = checks.check_output_dir(args.out, "--out")
    paths = [out / "plan.json", out / "plan.png"]
    checks.check_new_outputs(paths, "--out", overwrite=args.overwrite)
    # every bias is checked (limit reachable) before anything is written
    t0 = time.perf_counter()
    post = None
    if args.posterior:
        from twin.thermal.uncertainty import load_posterior
        post = load_posterior(args.posterior, trig)
    res = plan(trig, biases, max_c=args.max_rotor_temp_c, cycles=args.cycles, t30k_s=args.t30k_s)
    if post is not None:
        from twin.thermal.uncertainty import plan_bands
        bands = plan_bands(trig, post, biases, max_c=args.max_rotor_temp_c, cycles=args.cycles,
                           t30k_s=args.t30k_s, k=args.posterior_samples)
        for r, b in zip(res["biases"], biases):
            r["band"] = bands[b]
        res["posterior"] = {"source": post["source"], "method": post["method"],
                            "samples": min(len(post["samples"]), args.posterior_samples)}
    res["excluded"] = excluded
    res["sweep"] = args.sweep
    out.mkdir(parents=True, exist_ok=True)
    paths[0].write_text(json.dumps(res, indent=1))
    plan_figure(res, paths[1])
    print(f"{'I_B (A)':>9} {'t15k (s)':>9} {'t30k (s)':>9} {'cycle (s)':>10} {'steady (°C)':>11} "
          f"{'lower (°C)':>10} {'max (°C)':>8} {'days':>7}   {'whole s: t15k':>13} {'cycle':>6} {'days':>6}")
    if any(r["lower_bias_current_a"] != r["bias_current_a"] for r in res["biases"]):
        print("  (U/L: upper/lower radial AMB; steady: the upper rotor position, lower: the lower one)")
    for r in res["biases"]:
        print(f"{_bias_cell(r):>9} {r['t15k_s']:9.1f} {r['t30k_s']:9.1f} {r['cycle_s']:10.1f} "
              f"{r['steady_rotor_upper_c']:11.2f} {r['steady_rotor_lower_c']:10.2f} {r['rotor_upper_max_c']:8.2f} "
              f"{r['test_days']:7.1f}   "
              f"{r['t15k_whole_s']:13.0f} {r['cycle_whole_s']:6.0f} {r['test_days_whole_s']:6.1f}"
              + ("" if r["limit_binding"] else "  (limit not binding: shortest hold)"))
    if post is not None:
        print(f"5-95 % bands over {res['posterior']['samples']} posterior samples ({args.posterior}):")
        print(f"{'I_B (A)':>9} {'t15k exact (s)':>16} {'t15k (s)':>12} {'cycle (s)':>14} {'days':>12} "
              f"{'whole s: t15k':>14} {'days':>12}")
        for r in res["biases"]:
            b = r["band"]
            print(f"{_bias_cell(r):>9} {b['t15k_exact_s'][0]:7.2f}-{b['t15k_exact_s'][1]:<8.2f} "
                  f"{b['t15k_s'][0]:5.1f}-{b['t15k_s'][1]:<6.1f} {b['cycle_s'][0]:6.1f}-{b['cycle_s'][1]:<7.1f} "
                  f"{b['test_days'][0]:5.1f}-{b['test_days'][1]:<6.1f} "
                  f"{b['t15k_whole_s'][0]:6.0f}-{b['t15k_whole_s'][1]:<7.0f} "
                  f"{b['test_days_whole_s'][0]:5.1f}-{b['test_days_whole_s'][1]:<6.1f}"
                  + (f"  ({b['limit_out_of_reach']} samples cannot reach the limit)" if b["limit_out_of_reach"] else ""))
    for r in excluded:
        print(f"{_bias_cell(r):>9}  excluded: {r['reason']}")
    print(f"{time.perf_counter() - t0:.2f} s; wrote {paths[0]}, {paths[1]}")
    return 0


def _bias_cell(row: dict) -> str:
    """A plan row's bias for the table: ``2.40``, or ``2.00/3.00`` (upper/lower) for a dissimilar pair."""
    u, lo = row["bias_current_a"], row.get("lower_bias_current_a", row["bias_current_a"])
    return f"{u:.2f}" if u == lo else f"{u:.2f}/{lo:.2f}"


def _calibrate(args) -> int:
    from twin.thermal.calibration import run_calibration
    from twin.thermal.uncertainty import importance_posterior
    return run_calibration(args, posterior=importance_posterior)
