"""``twin measure ...``: measurements on the running twin, made as on the rig.

``twin measure sensitivity SCENARIO --out DIR``: ``S_ii`` from noise and
stepped-sine excitation through the firmware's test-signal registers
(paper Eq. 7, Fig. 6); ``twin measure campbell LOG --png OUT``: the measured
Campbell diagram of the upper sensor from a run-up log (Fig. 7B).
"""
from __future__ import annotations

import json
from pathlib import Path

from twin import checks
from twin.errors import InputError
from twin.inputs.scenario import CHANNELS


def _cmd_sensitivity(args) -> int:
    import numpy as np

    from twin.measure import sensitivity as sens
    from twin.inputs.rig import load_rig, require_controlled_rig
    from twin.inputs.scenario import load_scenario

    out = checks.check_output_dir(args.out, "--out")
    scn = load_scenario(args.scenario)
    rig = load_rig(scn.rig_path)
    require_controlled_rig(rig, "twin measure sensitivity")
    channels = [c.strip() for c in args.channel.split(",")] if args.channel else list(CHANNELS)
    for c in channels:
        if c not in CHANNELS:
            raise InputError("command line", "--channel", f"{c!r}: expected a comma list of {', '.join(CHANNELS)}")
    params = None
    if args.params:
        from firmware_model.params import load_params
        load_params(args.params)  # validated before any work
        params = Path(args.params).resolve()
    stem = checks.check_file_stem(scn.name, str(scn.source), "scenario.name")
    paths = {"json": out / f"{stem}.sensitivity.json", "png": out / f"{stem}.sensitivity.png"}
    checks.check_new_outputs(paths.values(), "--out", overwrite=args.overwrite)
    results = []
    for rpm in args.speed_rpm:
        print(f"measuring S_ii at {rpm:,.0f} rpm ({args.excitation}, {', '.join(channels)}) ...")
        m = sens.measure(rig, scn, speed_rpm=float(rpm), channels=channels, excitation=args.excitation,
                         amplitude_m=args.amplitude_um * 1e-6, seconds=args.seconds, controller=params,
                         progress=not args.quiet)
        results.append(m)
        for name, c in m.channels.items():
            good = c.coherence > sens.COHERENCE_MIN
            err = np.abs(c.measured_db - c.analytic_db)[good]
            serr = np.abs(c.sine_db - c.sine_analytic_db)
            share = c.voltage_limit_ticks / max(c.ticks, 1)
            noise = (f"noise coherence > {sens.COHERENCE_MIN:g} at {100 * good.mean():.0f} % of the points, where "
                     f"|measured - model| <= {err.max(initial=0.0):.2f} dB; " if args.excitation == "noise" else "")
            print(f"  {name}: peak {c.peak_db():5.1f} dB measured, {c.analytic_db.max():5.1f} dB linear model; "
                  f"{noise}{c.sine_db.size} sine points within {serr.max(initial=0.0):.2f} dB; "
                  f"{100 * share:.1f} % of the ticks at the voltage limit")
    out.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": str(scn.source), "rig": str(rig.source), "excitation": args.excitation,
           "note": "S_ii = (y_i + n_i)/n_i (paper Eq. 7): noise/sine through the firmware's test-signal register "
                   "of channel i, H1 estimate with coherence (scipy.signal), 1/24-octave bands; analytic_db from "
                   "the linear closed loop (twin.analysis.closedloop)",
           "measurements": [m.to_json() for m in results]}
    if len(results) == 1:
        doc.update(results[0].to_json())  # a single speed: frequency_hz and channels at the top level too
    tmp = paths["json"].with_suffix(".json.part")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(paths["json"])
    sens.plot(results, paths["png"], title=f"{scn.name}: sensitivity measured on the twin (Eq. 7) and linear model")
    print(f"wrote {paths['json']}, {paths['png']}")
    return 0


def _cmd_campbell(args) -> int:
    from twin.measure import campbell as mc
    from twin.runlog.reader import check_run_log
    png = checks.check_output_file(args.png, "--png", overwrite=args.overwrite)
    check_run_log(args.log, "LOG")
    res = mc.measured_campbell(args.log, window_s=args.window_s, fmax_hz=args.fmax, channel=args.channel)
    model = mc.model_lines(args.log, res, n_speeds=args.model_speeds, fmax_hz=args.fmax) if args.model_speeds else None
    mc.plot(res, model, png, cut_um=args.cut_um)
    print(f"{res.amplitude_m.shape[0]} windows of {args.window_s:g} s from {res.speed_rpm.min():,.0f} to "
          f"{res.speed_rpm.max():,.0f} rpm; largest amplitude {res.amplitude_m.max() * 1e6:.2f} um "
          f"(colour cut off at {args.cut_um:g} um)")
    print(f"wrote {png}")
    return 0


def register(sub) -> None:
    """Add ``twin measure sensitivity`` and ``twin measure campbell``."""
    p = sub.add_parser("measure", help="measurements on the running twin, as on the rig (sensitivity, Campbell)",
                       description=__doc__.splitlines()[0])
    msub = p.add_subparsers(dest="measure_command", metavar="MEASUREMENT", required=True)
    s = msub.add_parser("sensitivity", help="S_ii from noise / sine excitation on the nonlinear fixed-point twin",
                        description="The paper's Eq. 7 on the twin: noise (or sines) added to the measured position "
                                    "through the firmware's test-signal registers at a held speed, S_ii from "
                                    "cross spectra with coherence, stepped sines below 100 Hz where the noise "
                                    "coherence is low, against the linear closed loop. Writes "
                                    "DIR/<name>.sensitivity.json and .png (like Fig. 6).")
    s.add_argument("scenario", help="scenario file (TOML): rig, noise options, controller set per speed")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--excitation", choices=("noise", "sine"), default="noise",
                   help="noise (plus sine points below 100 Hz where its coherence is low; default) or sines only")
    s.add_argument("--channel", help=f"comma list of {', '.join(CHANNELS)} (default all)")
    s.add_argument("--speed-rpm", type=checks.speeds_rpm, default=checks.speeds_rpm("0,15000"),
                   help="held speeds, comma list or start:stop:count (default 0,15000)")
    s.add_argument("--params", help="controller parameter set to use (default: the scenario's set at each speed)")
    s.add_argument("--seconds", type=checks.positive_float, default=16.0, help="noise record per channel and speed (s, default 16)")
    s.add_argument("--amplitude-um", type=checks.positive_float, default=1.0, help="noise RMS / sine RMS at the sensor (µm, default 1)")
    s.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.set_defaults(func=_cmd_sensitivity)
    c = msub.add_parser("campbell", help="measured Campbell diagram of the upper sensor from a run-up log (Fig. 7B)",
                        description="Spectrogram of the upper sensor's signal over speed from a run log, colour "
                                    "cut off at 1 µm, with the closed-loop model's eigenfrequencies dashed on top "
                                    "(rig and controller sets from the log's attachments).")
    c.add_argument("log", help="run log (.mcap) of a run-up")
    c.add_argument("--png", required=True, help="output figure")
    c.add_argument("--channel", choices=("upper_x", "upper_y", "lower_x", "lower_y"), default="upper_x",
                   help="sensor channel (default upper_x)")
    c.add_argument("--window-s", type=checks.positive_float, default=0.2, help="spectrogram window (s, default 0.2: 5 Hz resolution)")
    c.add_argument("--fmax", type=checks.positive_float, default=1000.0, help="largest frequency shown (Hz, default 1000)")
    c.add_argument("--cut-um", type=checks.positive_float, default=1.0, help="colour scale cut-off (µm, default 1)")
    c.add_argument("--model-speeds", type=checks.nonnegative_int, default=40, help="speeds of the closed-loop model lines (0: none)")
    c.add_argument("--overwrite", action="store_true", help="replace an existing figure")
    c.set_defaults(func=_cmd_campbell)
