"""``twin notch``: the generalized notch filter's phase per speed for a compensated parameter set.

The table the method asks for (Herzog, Bühler, Gähler, Larsonneur 1996): per speed the phase of the
loop the notch closes at 1x, ``arg eig G(j Omega)`` with ``G = S`` (force-free) or ``S - I`` (runout),
the set's phase compensation ``xi`` per AMB, the first-order phase margin ``90 deg - max |arg eig(E G)|``
(``E = diag(e^{j xi})``), the slowest convergence rate ``(1/2) min Re eig(K E G)`` (1/s), and the exact
largest closed-loop pole real part with and without the notch and of the poles next to ``+-j Omega`` (the
notch's own; LTI at a fixed speed, :func:`twin.comp.stability.notch_poles`). The last column says whether
the loop is stable with the notch at that speed.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from twin import checks


def phase_table(rig, ps, speeds_rpm) -> dict:
    """The per-speed table of the module docstring for parameter set ``ps`` (its ``[compensation]``) on ``rig``.

    Returns
    -------
    dict
        ``speeds_rpm``; ``arg_eig_g_deg`` (nspeed, 4) the phases of ``eig G`` (ascending), ``arg_g_diag_deg``
        (nspeed, 2) ``arg G_ii`` at the upper and lower x channel; ``phase_deg`` ``{upper, lower}`` (xi);
        ``phase_margin_deg``; ``rate_per_s``; ``max_pole_re_per_s`` with and ``..._without`` the notch,
        ``max_pole_re_near_1x_per_s`` of the poles within 600 rad/s of ``+-j Omega`` with it (the notch's own);
        ``verdict`` per speed ("stable", "unstable with the notch", "unstable without it").
    """
    from twin.comp.stability import _FrequencyModel, notch_poles, notch_stability

    comp = ps.compensation
    speeds = np.asarray(speeds_rpm, float)
    model = _FrequencyModel(rig, ps)
    arg_g, diag = [], []
    for rpm in speeds:
        S = model.sensitivity(rpm * math.pi / 30)
        G = S if comp.mode == "force_free" else S - np.eye(4)
        arg_g.append(np.sort(np.degrees(np.angle(np.linalg.eigvals(G)))))
        diag.append(np.degrees(np.angle([G[0, 0], G[2, 2]])))
    st = notch_stability(rig, ps, speeds)
    poles = notch_poles(rig, ps, speeds, model)
    k_max = max(comp.upper.gain_per_s, comp.lower.gain_per_s)
    verdict = ["unstable without it" if wo >= 0 else ("unstable with the notch" if w >= 0 else "stable")
               for w, wo in zip(poles.max_re_with, poles.max_re_without)]
    return {"mode": comp.mode, "enabled": comp.enabled, "bias_current_a": ps.bias_current_a,
            "gain_per_s": {"upper": comp.upper.gain_per_s, "lower": comp.lower.gain_per_s},
            "phase_deg": {"upper": comp.upper.phase_deg, "lower": comp.lower.phase_deg},
            "speeds_rpm": speeds.tolist(), "arg_eig_g_deg": np.array(arg_g).tolist(),
            "arg_g_diag_deg": np.array(diag).tolist(), "phase_margin_deg": st.phase_margin_deg.tolist(),
            "rate_per_s": st.rate_per_s(k_max).tolist(), "max_pole_re_per_s": poles.max_re_with.tolist(),
            "max_pole_re_without_per_s": poles.max_re_without.tolist(),
            "max_pole_re_near_1x_per_s": poles.slowest_near_1x.tolist(), "verdict": verdict}


def format_phase_table(t: dict, *, name: str) -> str:
    """The table as text (Markdown-compatible)."""
    g = "S" if t["mode"] == "force_free" else "S - I"
    lines = [f"{name}: {t['mode'].replace('_', '-')} notch, k = {t['gain_per_s']['upper']:g} / "
             f"{t['gain_per_s']['lower']:g} 1/s, xi = {t['phase_deg']['upper']:g} / {t['phase_deg']['lower']:g} deg "
             f"(upper / lower AMB), I_B = {t['bias_current_a']:g} A; G = {g}"
             + ("" if t["enabled"] else "  (the set has the compensation switched off)"), "",
             "| speed (rpm) | arg eig G (deg) | arg G_ii upper / lower (deg) | xi + arg G_ii (deg) | phase margin "
             "(deg) | rate (1/s) | max Re pole with / without notch (1/s) | max Re near 1x (1/s) | |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    xu, xl = t["phase_deg"]["upper"], t["phase_deg"]["lower"]
    for k, rpm in enumerate(t["speeds_rpm"]):
        eg = ", ".join(f"{a:.0f}" for a in t["arg_eig_g_deg"][k])
        du, dl = t["arg_g_diag_deg"][k]
        wrap = lambda a: (a + 180.0) % 360.0 - 180.0  # noqa: E731
        lines.append(f"| {rpm:,.0f} | {eg} | {du:.0f} / {dl:.0f} | {wrap(xu + du):.0f} / {wrap(xl + dl):.0f} | "
                     f"{t['phase_margin_deg'][k]:.1f} | {t['rate_per_s'][k]:.1f} | {t['max_pole_re_per_s'][k]:.2f} / "
                     f"{t['max_pole_re_without_per_s'][k]:.2f} | {t['max_pole_re_near_1x_per_s'][k]:.2f} | "
                     f"{t['verdict'][k]} |")
    return "\n".join(lines)


def _cmd_notch(args) -> int:
    from firmware_model.params import load_params
    from twin.inputs.rig import load_rig, require_controlled_rig

    rig = load_rig(args.rig)
    require_controlled_rig(rig, "twin notch")
    ps = load_params(args.params)
    if args.json is not None:
        checks.check_output_file(args.json, "--json", overwrite=True)
    t = phase_table(rig, ps, args.speeds_rpm)
    print(format_phase_table(t, name=Path(args.params).name))
    if args.json:
        Path(args.json).write_text(json.dumps({"params": str(args.params), "rig": rig.name, **t}, indent=1))
        print(f"wrote {args.json}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``twin notch``."""
    p = sub.add_parser("notch", help="the synchronous compensation's phase per speed: arg eig S (or S - I) at 1x, "
                       "phase compensation, phase margin, exact closed-loop poles",
                       description="For a parameter set with a [compensation] section: per speed the phases of "
                                   "the eigenvalues of G(j Omega) (the input sensitivity S in force-free mode, "
                                   "S - I in runout mode) at the spin frequency, arg G_ii at the upper and lower "
                                   "AMB, the first-order phase margin 90 - max |arg eig(E G)| with the set's "
                                   "phase xi, the slowest convergence rate, and the largest real part of the "
                                   "exact closed-loop poles with and without the notch (generalized notch "
                                   "filter, Herzog et al. 1996). Prints a Markdown table.")
    p.add_argument("rig", help="rig file (TOML)")
    p.add_argument("params", help="controller parameter set with [compensation] (firmware_model/params/*.toml)")
    p.add_argument("--speeds-rpm", type=checks.speeds_rpm, default="500:30000:60",
                   help="start:stop:count or a comma list (rpm, default 500:30000:60: every 500 rpm)")
    p.add_argument("--json", metavar="OUT", help="write the table as JSON")
    p.set_defaults(func=_cmd_notch)
