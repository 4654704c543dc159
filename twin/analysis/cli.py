"""``twin campbell`` and ``twin sensitivity``: the linear analysis of a rig, as tables, JSON and PNG."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from twin import checks


def _cmd_campbell(args) -> int:
    from twin.analysis.campbell import run_campbell
    from twin.analysis.figures import campbell_table, plot_campbell
    from twin.inputs.rig import load_rig

    rig = load_rig(args.rig)
    speeds = args.speeds_rpm
    for option, out in (("--json", args.json), ("--png", args.png)):
        if out is not None:
            checks.check_output_file(out, option, overwrite=True)
    if args.controller:
        from firmware_model.params import load_params
        from twin.analysis.closedloop import closed_loop_campbell
        from twin.inputs.rig import require_controlled_rig
        require_controlled_rig(rig, "a closed-loop Campbell diagram (--controller)")
        ps = load_params(args.controller)
        res = closed_loop_campbell(rig, lambda rpm: ps, speeds, fmax_hz=args.fmax_hz)
    else:
        res = run_campbell(rig, speeds, amb_spring_n_per_m=args.amb_as_springs, with_stator=args.with_stator,
                           include_pmsm=args.pmsm, reduced=not args.full, fmax_hz=args.fmax_hz)
    print(campbell_table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_json(), indent=1))
        print(f"wrote {args.json}")
    if args.png:
        k = args.amb_as_springs or (rig.reference_support_stiffness_n_per_m if rig.is_full else None)
        sup = f"AMBs as {k:.3g} N/m springs" if rig.is_full else "linear supports"
        if args.controller:
            sup = f"closed loop, {Path(args.controller).stem}"
        plot_campbell(res, Path(args.png), title=f"Campbell diagram: {rig.name} ({sup})")
        print(f"wrote {args.png}")
    return 0


def _cmd_sensitivity(args) -> int:
    from firmware_model.params import load_params
    from twin.analysis.closedloop import iso_zone, sensitivity_curves
    from twin.analysis.figures import plot_sensitivity
    from twin.inputs.rig import load_rig, require_controlled_rig

    rig = load_rig(args.rig)
    require_controlled_rig(rig, "twin sensitivity")
    ps = load_params(args.params)
    speeds = args.speeds_rpm
    for option, out in (("--json", args.json), ("--png", args.png)):
        if out is not None:
            checks.check_output_file(out, option, overwrite=True)
    freqs = np.logspace(0, np.log10(5000.0), 600)
    curves = sensitivity_curves(rig, ps, speeds, freqs)
    rows = []
    print(f"peak |S_ii| (dB) with {Path(args.params).name} at I_B = {ps.bias_current_a:g} A "
          "(ISO 14839-3: A < 9.5, B < 12, C < 14 dB)")
    for k, rpm in enumerate(speeds):
        peaks = curves[k].max(axis=1)
        fpk = freqs[curves[k].argmax(axis=1)]
        rows.append({"speed_rpm": float(rpm), "peak_db": [float(p) for p in peaks],
                     "peak_frequency_hz": [float(f) for f in fpk], "zone": [iso_zone(p) for p in peaks]})
        print(f"  {rpm:8.0f} rpm  " + "  ".join(f"{c} {p:5.1f} dB @ {f:6.0f} Hz ({iso_zone(p)})" for c, p, f in
                                            zip(("upper_x", "upper_y", "lower_x", "lower_y"), peaks, fpk)))
    if args.json:
        Path(args.json).write_text(json.dumps({"params": str(args.params), "bias_current_a": ps.bias_current_a,
                                               "speeds": rows}, indent=1))
        print(f"wrote {args.json}")
    if args.png:
        plot_sensitivity(freqs, curves, speeds, Path(args.png),
                         title=f"sensitivity, {Path(args.params).stem}, I_B = {ps.bias_current_a:g} A")
        print(f"wrote {args.png}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``twin campbell`` and ``twin sensitivity``."""
    p = sub.add_parser("campbell", help="Campbell diagram (table, JSON, PNG) of a rig",
                       description="Damped natural frequencies with whirl direction and damping ratio over "
                                   "spin speed, tracked branches, the 1x line and the critical speeds.")
    p.add_argument("rig", help="rig file (TOML)")
    p.add_argument("--amb-as-springs", type=checks.positive_float, metavar="N_PER_M",
                   help="replace each AMB by an isotropic spring (default: the rig's reduction "
                        "reference stiffness, 1e6 N/m for the reference rig)")
    p.add_argument("--speeds-rpm", type=checks.speeds_rpm, default="0:40000:81",
                   help="start:stop:count or a comma list (rpm)")
    p.add_argument("--with-stator", action="store_true", help="couple the stator bodies")
    p.add_argument("--pmsm", action="store_true", help="include the PMSM's negative stiffness")
    p.add_argument("--full", action="store_true", help="use the full FE model, not the reduced one")
    p.add_argument("--fmax-hz", type=checks.positive_float, default=2000.0, help="highest frequency reported (Hz, > 0)")
    p.add_argument("--controller", metavar="PARAMS",
                   help="closed-loop Campbell diagram: the rig's plant (Fig. 5, stator and PMSM included) with "
                        "this controller parameter set, rotor modes only")
    p.add_argument("--json", metavar="OUT", help="write the result as JSON")
    p.add_argument("--png", metavar="OUT", help="write the Campbell diagram as PNG")
    p.set_defaults(func=_cmd_campbell)
    p = sub.add_parser("sensitivity", help="sensitivity functions S_ii with ISO 14839-3 zones",
                       description="Diagonal sensitivity functions of the linearised closed loop (plant of the "
                                   "paper's Fig. 5 with the controller in continuous form), their peaks and "
                                   "ISO 14839-3 zones, per speed.")
    p.add_argument("rig", help="rig file (TOML)")
    p.add_argument("params", help="controller parameter set (firmware_model/params/*.toml)")
    p.add_argument("--speeds-rpm", type=checks.speeds_rpm, default="0,15000,30000",
                   help="start:stop:count or a comma list (rpm)")
    p.add_argument("--json", metavar="OUT", help="write the peaks, their frequencies and zones per speed as JSON")
    p.add_argument("--png", metavar="OUT", help="write |S_ii| over frequency with the ISO zone limits as PNG")
    p.set_defaults(func=_cmd_sensitivity)
