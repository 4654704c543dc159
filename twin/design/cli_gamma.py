"""``twin gamma``: Gamma(Omega) of Eq. 23 for a controller parameter set, with the permissibility verdict."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from twin import checks
from twin.design import cli_options as options
from twin.errors import InputError

HELP = "Gamma(Omega) of Eq. 23 for a parameter set over 0-30,000 rpm, with a verdict"
DESCRIPTION = ("Gamma(Omega) = max(||G_zw||, ||W_S S_ii|| / 10^0.6) of Eq. 23 over 0-30,000 rpm for a controller "
               "parameter set; permissible when Gamma <= 1 at every speed.")


def add_arguments(g: argparse.ArgumentParser) -> None:
    g.add_argument("rig", help=options.RIG_HELP)
    g.add_argument("params", help="controller parameter set (TOML, e.g. firmware_model/params/opt_ib_4p3.toml)")
    g.add_argument("--json", metavar="OUT", help="write the curve (speeds, Gamma, ||G_zw||, ||W_S S_ii||) as JSON")
    g.add_argument("--png", metavar="OUT", help="write the Gamma figure as PNG")
    g.add_argument("--comp-from-rpm", type=float, default=13_000.0, metavar="R",
                   help="for a set with its force-free compensation on: the speed from which the notch runs "
                   "(rpm, in [0, 40,000]; default 13,000, as scenarios/runup_comp_ff.toml switches it on)")


def run(args) -> int:
    from firmware_model.params import load_params
    from twin.design import structure as S
    from twin.design.gamma import gamma_curve
    from twin.design.plant import PlantModel
    from twin.design.report import plot_gamma
    for opt, val in (("--json", args.json), ("--png", args.png)):
        if val:
            checks.check_output_file(val, opt, overwrite=True)
    rig = options.design_rig(args.rig)
    ps = load_params(args.params)
    theta, st = S.from_params(ps)
    from twin.design.compensation import DesignCompensation
    options.check_comp_from_rpm(args.comp_from_rpm)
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
