"""``twin calibrate``: fit a rig and its run-up controller pair to declared targets (:mod:`twin.calibrate`)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub) -> None:
    """Add ``twin calibrate`` to the ``twin`` subcommands."""
    p = sub.add_parser(
        "calibrate", help="least-squares calibration of a rig (and its run-up PID) to declared targets",
        description="Fit the tunables of a calibration file (modal damping, air gaps, unbalance phases, "
                    "PID gains) so that the linear closed loop meets its targets; print the table "
                    "target / paper / before / after / residual.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("rig", type=Path, help="rig file (scenarios/rigs/*.toml)")
    p.add_argument("targets", type=Path, help="calibration file (scenarios/calibration/*.toml)")
    p.add_argument("--out", type=Path, help="write the calibrated rig here (may be RIG itself)")
    p.add_argument("--params-out", type=Path, metavar="DIR",
                   help="write the calibrated controller sets into DIR (same file names)")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write DIR/<name>.calibration.json and .md (default: beside --out)")
    p.add_argument("--evaluate", action="store_true", help="only evaluate the targets, fit nothing")
    p.add_argument("--runup", type=Path, metavar="SCENARIO",
                   help="afterwards simulate this run-up on the calibrated rig and compare its 1x peaks "
                        "with the linear prediction (JSON + PNG beside the report)")
    p.add_argument("--max-evals", type=int, default=400, help="limit of model evaluations")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    from firmware_model.params import load_params
    from twin.calibrate import report
    from twin.calibrate.evaluate import Evaluator
    from twin.calibrate.fit import calibrate
    from twin.calibrate.model import Setup
    from twin.calibrate.targets import load_calibration
    from twin.errors import InputError
    from twin.rig import load_rig

    rig = load_rig(args.rig)
    if not rig.is_full:
        raise InputError(str(args.rig), "amb", "calibration needs a full rig (AMBs, sensors, amplifier)")
    cal = load_calibration(args.targets, max_rpm=rig.max_speed_rad_s * 30 / 3.141592653589793)
    if args.max_evals < 1:
        raise InputError("command line", "--max-evals", f"{args.max_evals}: allowed >= 1")
    for path in (args.out, args.params_out, args.report):
        if path is not None and args.evaluate:
            raise InputError("command line", "--evaluate", "fits nothing, so it writes no files; drop --out etc.")
    if args.params_out is not None and not args.params_out.is_dir():
        raise InputError("command line", "--params-out", f"{args.params_out} is not a directory")
    low, high = load_params(cal.controller_low), load_params(cal.controller_high)
    setup = Setup(rig, low, high, cal.switch_rpm)
    names = [u.name for u in cal.tunables]
    ev = Evaluator(cal.targets, names)

    if args.evaluate:
        before, _ = ev.metrics(setup)
        print(report.text_table(report.rows(cal, before, None)))
        return 0

    print(f"calibrating {len(names)} tunables against {len(cal.targets)} targets ({cal.source})")
    fit = calibrate(setup, cal, max_evals=args.max_evals, evaluator=ev)
    finish(cal, fit, ev, out=args.out, params_out=args.params_out, report_dir=args.report, runup=args.runup)
    return 0


def finish(cal, fit, ev, *, out=None, params_out=None, report_dir=None, runup=None) -> list[str]:
    """Write the calibrated files and reports of a fit, print the table; returns the unmet targets."""
    from firmware_model.params import load_params
    from twin.calibrate import report
    from twin.calibrate.model import Setup
    from twin.calibrate.write import params_text, rig_text, rounded, tied_kd_text, write_all
    from twin.rig import load_rig

    names = [u.name for u in cal.tunables]
    low, high = fit.before.low, fit.before.high
    changes = {n: rounded(n, v) for n, v, v0 in zip(names, fit.values_after, fit.values_before)
               if rounded(n, v) != rounded(n, v0)}
    files = {}
    if out is not None:
        rig_changes = {n: v for n, v in changes.items() if not n.startswith(("low.", "high."))}
        files[out] = (rig_text(fit.before.rig.text, rig_changes, fit.serves), "rig")
    if params_out is not None:
        for which, ps in (("low", low), ("high", high)):
            text = params_text(Path(ps.source).read_text(), changes, fit.serves, which)
            if which == "high" and cal.kd_high_over_low is not None:
                text = tied_kd_text(text, {sd: cal.kd_high_over_low * rounded(
                    "kd", getattr(fit.after.low, f"pos_{sd}").kd_a_s_per_m) for sd in ("upper", "lower")},
                    cal.kd_high_over_low)
            files[params_out / Path(ps.source).name] = (text, "params")
    write_all(files)

    # "after" as the files read back (values rounded as written)
    after_setup = fit.after
    if out is not None:
        after_setup = Setup(load_rig(out), after_setup.low, after_setup.high, cal.switch_rpm)
    if params_out is not None:
        after_setup = Setup(after_setup.rig, load_params(params_out / Path(low.source).name),
                            load_params(params_out / Path(high.source).name), cal.switch_rpm)
    after, r_after = ev.metrics(after_setup)
    t_rows = report.rows(cal, fit.metrics_before, after)
    u_rows = report.tunable_rows(cal, fit.values_before, fit.values_after, fit.serves)
    print(report.text_table(t_rows, u_rows))
    summary = f"cost {fit.cost_before:.4g} -> {fit.cost_after:.4g} in {fit.nfev} evaluations ({fit.message})"
    print(summary)
    unmet = [r["target"] for r in t_rows if not r["met_after"]]
    notes = ["closed-loop pole maxima before / after (1/s): " + ", ".join(
        f"{k} {fit.poles_before[k]:.3g} / {v:.3g}" for k, v in r_after.max_real_pole.items()), summary]
    if unmet:
        notes.append("not met: " + ", ".join(unmet))
        print("not met: " + ", ".join(unmet))
    rep_dir = report_dir or (Path(out).parent if out is not None else None)
    if runup is not None:
        notes += _runup(runup, cal, after_setup, params_out, rep_dir)
    if rep_dir is not None:
        extra = {"max_real_pole_before": fit.poles_before, "max_real_pole_after": r_after.max_real_pole,
                 "cost_before": fit.cost_before, "cost_after": fit.cost_after, "evaluations": fit.nfev,
                 "written": [str(p) for p in files]}
        for p in report.write_reports(Path(rep_dir), cal, t_rows, u_rows, extra, notes):
            print(f"wrote {p}")
    for p in files:
        print(f"wrote {p}")
    return unmet


def _runup(scenario, cal, setup, params_out, rep_dir) -> list[str]:
    """Simulate the run-up on the calibrated rig; print and return its 1x peaks against the linear ones."""
    import json

    from twin.calibrate import runup

    swap = {}
    if params_out is not None:
        swap = {Path(ps.source).name: Path(ps.source) for ps in (setup.low, setup.high)}
    print(f"simulating {scenario} on the calibrated rig ...")
    cmp = runup.compare(scenario, rig=setup.rig, controllers=swap)
    lines = ["run-up 1x peaks, simulated vs linear steady state (rpm, um):"]
    for p in cmp["peaks"]:
        lines.append(f"  {p['location']:13s} {p['band_rpm'][0]:6.0f}-{p['band_rpm'][1]:6.0f} rpm: "
                     f"run-up {p['simulated_rpm']:7.0f} rpm {p['simulated_um']:7.2f} um | "
                     f"linear {p['linear_rpm']:7.0f} rpm {p['linear_um']:7.2f} um")
    lines.append(f"  run summary critical speeds (rpm): {cmp['summary']['critical_speeds_rpm']}")
    print("\n".join(lines))
    if rep_dir is not None:
        Path(rep_dir).mkdir(parents=True, exist_ok=True)
        js = Path(rep_dir) / f"{cal.name}.runup_1x.json"
        js.write_text(json.dumps({k: v for k, v in cmp.items() if k != "summary"}
                                 | {"critical_speeds_rpm": cmp["summary"]["critical_speeds_rpm"]}, indent=1))
        png = js.with_suffix(".png")
        runup.plot(cmp, png, title=f"{Path(scenario).name}: run-up 1x vs linear prediction")
        print(f"wrote {js}\nwrote {png}")
    return lines
