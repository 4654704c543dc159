"""What a calibration leaves behind: the calibrated files, the before/after table and reports, a run-up check."""
from __future__ import annotations

import json
from pathlib import Path

from firmware_model.params import load_params
from twin.calibrate import report
from twin.calibrate.model import Setup
from twin.calibrate.write import params_text, rig_text, rounded, tied_kd_text, write_all
from twin.inputs.rig import load_rig


def finish(cal, fit, ev, *, out=None, params_out=None, report_dir=None, runup=None) -> list[str]:
    """Write the calibrated files and reports of a fit, print the table; returns the unmet targets."""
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
        notes += check_runup(runup, cal, after_setup, params_out, rep_dir)
    if rep_dir is not None:
        extra = {"max_real_pole_before": fit.poles_before, "max_real_pole_after": r_after.max_real_pole,
                 "cost_before": fit.cost_before, "cost_after": fit.cost_after, "evaluations": fit.nfev,
                 "written": [str(p) for p in files]}
        for p in report.write_reports(Path(rep_dir), cal, t_rows, u_rows, extra, notes):
            print(f"wrote {p}")
    for p in files:
        print(f"wrote {p}")
    return unmet


def check_runup(scenario, cal, setup, params_out, rep_dir) -> list[str]:
    """Simulate the run-up on the calibrated rig; print and return its 1x peaks against the linear ones."""
    from twin.calibrate import runup  # the simulator: only when asked for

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
                                 | {"critical_speeds_rpm": cmp["summary"]["critical_speeds_rpm"]}))
        png = js.with_suffix(".png")
        runup.plot(cmp, png, title=f"{Path(scenario).name}: run-up 1x vs linear prediction")
        print(f"wrote {js}\nwrote {png}")
    return lines
