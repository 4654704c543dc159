"""``twin firmware ...``: register map, test-bench vectors, vector check, verification; the RTL's commands
(:mod:`firmware_model.rtl.cli`)."""
from __future__ import annotations

import json
from pathlib import Path

from twin import checks
from twin.errors import InputError


def register(subparsers) -> None:
    """Add the ``firmware`` subcommand group to the ``twin`` CLI."""
    fw = subparsers.add_parser("firmware", help="FPGA fixed-point controller model")
    sub = fw.add_subparsers(dest="firmware_command", metavar="SUBCOMMAND")
    fw.set_defaults(func=lambda args: (fw.print_help(), 2)[1])

    p = sub.add_parser("registers", help="register map of a parameter set")
    p.add_argument("params", help="parameter-set TOML file")
    p.add_argument("--json", dest="json_out", help="also write the map as JSON to this file")
    p.set_defaults(func=_registers)

    p = sub.add_parser("vectors", help="write HDL test-bench vectors")
    p.add_argument("source", help="scenario file (ADC codes recorded from the simulator running it) or "
                                  "parameter-set file (with --stimulus)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--stimulus", choices=("synthetic", "synthetic_full_range"), default="synthetic",
                   help="with a parameter-set SOURCE: pseudo-random ADC codes of realistic size (synthetic, "
                        "default) or over the whole ADC range (synthetic_full_range)")
    p.add_argument("--ticks", type=checks.positive_int, default=4000, help="ticks (>= 1, default 4000)")
    p.add_argument("--seed", type=checks.seed, default=0, help="seed of the synthetic stimulus (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.set_defaults(func=_vectors)

    p = sub.add_parser("check", help="re-verify a vector set (e.g. an RTL dump) against the model")
    p.add_argument("dir", help="vector directory (header.json + vectors.csv)")
    p.set_defaults(func=_check)

    p = sub.add_parser("verify", help="bit-exactness, fixed-vs-float error, saturation counts")
    p.add_argument("params", help="parameter-set TOML file")
    p.add_argument("--ticks", type=checks.positive_int, default=20000, help="ticks (>= 1, default 20000)")
    p.add_argument("--seed", type=checks.seed, default=1, help="seed of the random test input (default 1)")
    p.add_argument("--json", dest="json_out", help="also write the report as JSON to this file")
    p.add_argument("--no-closed-loop", dest="closed_loop", action="store_false",
                   help="skip the closed-loop fixed-vs-float comparison on the twin (smoke scenario)")
    p.set_defaults(func=_verify)

    from firmware_model.rtl.cli import register as register_rtl
    register_rtl(sub)


def register_map(params_path) -> dict:
    """Register map of a parameter file as a JSON-ready dict."""
    from firmware_model import regmap as rm
    from firmware_model.params import build_registers, load_params, register_names
    rs = build_registers(load_params(params_path))
    names = register_names()
    rows = []
    for i, v in enumerate(rs.regs):
        row = {"index": i, "name": names[i], "value": int(v)}
        if i in rs.coefficients:
            c = rs.coefficients[i]
            row.update(origin=c.key, physical=c.physical, unit=c.unit, real=c.real,
                       quantised=c.quantised, rel_error=c.rel_error,
                       format=f"s18 mantissa, value = m * 2^-{c.shift} (shift in register {i + 1})")
        elif i in rs.limits:
            o, val, unit = rs.limits[i]
            row.update(origin=o, physical=val, unit=unit)
        elif i == rm.R_VERSION:
            row.update(origin="datapath version")
        elif rm.R_TST_POS <= i < rm.R_TST_CUR + 4:
            row.update(origin="test signal (excitation), written per tick by the host", format="s16 code")
        else:
            row.update(origin="shift of register %d" % (i - 1), format="u6 right shift")
        rows.append(row)
    return {"params": str(params_path), "name": rs.params.name, "nreg": len(rows), "registers": rows}


def _check_json_out(args) -> None:
    if args.json_out is not None:
        checks.check_output_file(args.json_out, "--json", overwrite=True)


def _registers(args) -> int:
    _check_json_out(args)
    m = register_map(args.params)
    print(f"# register map of {m['name']} ({args.params}), {m['nreg']} int64 registers")
    print(f"{'idx':>3} {'name':<20} {'value':>16}  {'origin':<40} {'real':>14} {'rel err':>10}")
    for r in m["registers"]:
        real = f"{r['real']:.6g}" if "real" in r else ""
        err = f"{r['rel_error']:.2e}" if "rel_error" in r else ""
        print(f"{r['index']:>3} {r['name']:<20} {r['value']:>16}  {r.get('origin', ''):<40} {real:>14} {err:>10}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(m, indent=1) + "\n")
    return 0


def _vectors(args) -> int:
    from firmware_model.stimulus import synthetic_adc
    from firmware_model.vectors import write_vectors
    import tomllib
    out_dir = checks.check_output_dir(args.out, "--out")
    if out_dir.exists() and any(out_dir.iterdir()) and not args.force:
        raise InputError(str(out_dir), "--out", "folder is not empty; pass --force to overwrite its vector files")
    try:
        is_scenario = "scenario" in tomllib.loads(checks.read_text(args.source, "SOURCE", kind="TOML"))
    except tomllib.TOMLDecodeError:
        is_scenario = False  # load_params names the TOML error
    from firmware_model.params import DEFAULT_AMPLIFIER, Amplifier
    amp = DEFAULT_AMPLIFIER
    if is_scenario:
        # closed-loop stimulus: the ADC codes the simulator produced while running the scenario,
        # and the registers compiled for that scenario's rig's amplifier (as the simulator did)
        from twin.inputs.rig import load_rig
        from twin.inputs.scenario import load_scenario
        from twin.sim.runner import record_adc
        rig = load_rig(load_scenario(args.source).rig_path)
        amp = Amplifier.from_rig(rig.amplifier, rig.source)
        adc, params, meta = record_adc(args.source, ticks=args.ticks)
    else:
        params = args.source
        adc = synthetic_adc(args.ticks, seed=args.seed, full_range=args.stimulus.endswith("full_range"))
        meta = {"stimulus": args.stimulus, "seed": args.seed, "ticks": args.ticks}
    out = write_vectors(out_dir, params, adc, meta, force=args.force, amp=amp)
    print(f"wrote {len(adc)} ticks to {out}/header.json, {out}/vectors.csv")
    return 0


def _check(args) -> int:
    from firmware_model.vectors import check_vectors
    checks.check_input_dir(args.dir, "DIR", files=("header.json", "vectors.csv"))
    r = check_vectors(args.dir)
    if r.ok:
        print(f"OK: {r.ticks} ticks, every column matches the model")
        return 0
    print(f"MISMATCH: {r.mismatches} cells differ; first at tick {r.first_tick}, "
          f"column {r.first_column}: model {r.expected}, file {r.found}")
    return 1


def _verify(args) -> int:
    from firmware_model.verify import verify_params
    _check_json_out(args)
    rep = verify_params(args.params, ticks=args.ticks, seed=args.seed)
    print(f"# verify {rep['name']} ({rep['params']}), {rep['ticks']} ticks synthetic, seed {rep['seed']}")
    for key in ("bit_exact", "bit_exact_full_range"):
        b = rep[key]
        print(f"{key:<22} ticks {b['ticks']:>6}  samples {b['samples_compared']:>8}  "
              f"duty mism {b['duty_mismatches']}  state mism {b['state_mismatches']}  "
              f"counter mism {b['counter_mismatches']}")
    ff = rep["fixed_vs_float"]
    print(f"{'fixed - float':<14} {'duty max':>9} {'duty rms':>9} {'I* max':>9} {'I* rms':>9}  (LSB)")
    for ch in ff["duty_lsb"]:
        d, i = ff["duty_lsb"][ch], ff["icmd_lsb"][ch]
        print(f"{ch:<14} {d['max']:>9.3f} {d['rms']:>9.3f} {i['max']:>9.3f} {i['rms']:>9.3f}")
    print("counters: " + ", ".join(f"{k}={v}" for k, v in ff["counters"].items() if v))
    q = max(abs(v["rel_error"]) for v in rep["quantisation"].values())
    print(f"largest coefficient quantisation error: {q:.2e} (relative)")
    if args.closed_loop:
        from twin.sim.runner import closed_loop_fixed_vs_float
        cl = closed_loop_fixed_vs_float(args.params)
        rep["closed_loop"] = cl
        print(f"closed loop on the twin ({Path(cl['scenario']).name}, {cl['ticks']} ticks, same noise): "
              "max |fixed - float|")
        for (k, v), pf, pl in zip(cl["max_abs_difference_m"].items(), cl["peak_deflection_fixed_m"],
                                  cl["peak_deflection_float_m"]):
            print(f"  {k:<24} {v * 1e9:8.1f} nm   (peaks {pf * 1e6:.2f} / {pl * 1e6:.2f} um)")
        print("  control current: " + ", ".join(f"{k} {v * 1e3:.1f} mA" for k, v in cl["max_abs_difference_a"].items()))
    print("RESULT:", "bit-exact" if rep["ok"] else "MISMATCH")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(rep, indent=1) + "\n")
    return 0 if rep["ok"] else 1
