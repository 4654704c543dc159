"""``twin design explain``: what binds a design, and gamma's sensitivity to each parameter (:mod:`twin.design.explain`)."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from types import SimpleNamespace

from twin import checks
from twin.design import cli_options as options
from twin.errors import InputError

HELP = "which parameters bind a design: sensitivities of gamma and the binding systems"
DESCRIPTION = ("The binding systems and frequencies of a design (Eq. 22's active constraints) and d gamma / d ln p "
               "for each rig and weight parameter over its plausible range; writes N.explain.json and N.tornado.png.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", help=options.RIG_HELP)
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
    options.add_s_objective(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs of the same name")
    options.add_levers(p)


def run(a) -> int:
    from firmware_model.params import PARAMS_DIR, load_params
    from twin.design import explain as E
    from twin.design import structure as S
    from twin.design.procedure import firmware_tick_s
    from twin.design.sweep import bias_tag
    bias = options.bias(a.bias_a)
    rig = options.design_rig(a.rig)
    known = {q.name for q in E.PERTURBATIONS}
    only = [v.strip() for v in a.only.split(",") if v.strip()] if a.only else None
    for v in only or []:
        if v not in known:
            raise InputError("command line", "--only", f"{v!r} is not a parameter; one of {', '.join(sorted(known))}")
    path = a.params or str(PARAMS_DIR / f"{bias_tag(bias)}.toml")
    sets = {"G": [0.0, 31_000.0], "S": [0.0, 31_000.0]}
    levers = options.levers(a)
    if path.endswith(".json"):
        ps, sets, _ = options.resumed(path, bias)
        d = checks.read_json(path, "PARAMS")
        for key, opt in (("lower_bias_current_a", "lower_bias_a"), ("compensation", "compensation"),
                         ("position_noise_m", "position_noise_m")):     # the design's own levers, unless given
            if d.get(key) is not None and opt not in levers:
                levers[opt] = d[key]
    else:
        if not Path(path).exists():
            raise InputError("command line", "PARAMS", f"{path}: not found (give a parameter set or a design JSON)")
        ps = load_params(path)
    sets.update(options.given_speeds(a))
    name = bias_tag(bias)
    out = options.output_dir(a.out, (f"{name}.explain.json", f"{name}.tornado.png"), overwrite=a.overwrite)
    theta, st = S.from_params(ps)
    st = S.Structure(bias, st.current_lowpass)
    tick = firmware_tick_s(SimpleNamespace(rig=rig))
    t0 = time.perf_counter()
    res = E.explain(rig, bias, theta, st, sets, tick_s=tick, names=only, target=a.target, max_outer=a.max_outer,
                    polish=not a.no_polish, reoptimise=a.reoptimise, **options.s_objective(a),
                    log=options.progress(), **levers)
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
