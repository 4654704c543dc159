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
    from twin.calibrate.outputs import finish
    from twin.calibrate.targets import load_calibration
    from twin.errors import InputError
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario

    rig = load_rig(args.rig)
    if not rig.is_full:
        raise InputError(str(args.rig), "amb", "calibration needs a full rig (AMBs, sensors, amplifier)")
    cal = load_calibration(args.targets, max_rpm=rig.max_speed_rad_s * 30 / 3.141592653589793)
    if args.max_evals < 1:
        raise InputError("command line", "--max-evals", f"{args.max_evals}: allowed >= 1")
    for path in (args.out, args.params_out, args.report):
        if path is not None and args.evaluate:
            raise InputError("command line", "--evaluate", "fits nothing, so it writes no files; drop --out etc.")
    if args.runup is not None:
        if args.evaluate:
            raise InputError("command line", "--runup", "checks a calibration; it needs the fit (drop --evaluate)")
        load_scenario(args.runup)  # a bad scenario fails before the fit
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
