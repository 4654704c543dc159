"""``twin campbell``: Campbell diagram of a rig, as a table, JSON and PNG."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from twin import checks, units


def run_campbell(rig, speeds_rpm, *, amb_spring_n_per_m=None, with_stator=False, include_pmsm=False,
                 reduced=True, fmax_hz=2000.0):
    """Campbell analysis of a rig with its AMBs as springs (or its linear supports).

    Returns
    -------
    twin.campbell.CampbellResult
    """
    from twin.campbell import campbell
    from twin.linear import mechanics

    if rig.is_full and amb_spring_n_per_m is None:
        amb_spring_n_per_m = rig.reference_support_stiffness_n_per_m
    mech = mechanics(rig, with_stator=with_stator, amb_spring_n_per_m=amb_spring_n_per_m if rig.is_full else None,
                     include_pmsm=include_pmsm, reduced=reduced)
    cx, cy = mech.rotor_translations()
    cx = np.hstack([cx, np.zeros_like(cx)])
    cy = np.hstack([cy, np.zeros_like(cy)])
    return campbell(mech.state_matrix, units.rpm_to_rad_s(np.asarray(speeds_rpm, float)), cx, cy,
                    fmax_hz=fmax_hz)


def plot_campbell(res, path: Path, *, title: str) -> None:
    """Campbell diagram PNG: tracked branches (forward solid, backward dashed), 1x line, criticals."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=120)
    s = res.speeds_rpm
    for f, w in zip(res.branches_hz, res.branch_whirl):
        fw = w > 0
        ax.plot(s, np.where(fw, f, np.nan), "-", color="tab:blue", lw=1.4)
        ax.plot(s, np.where(~fw, f, np.nan), "--", color="tab:red", lw=1.2)
    ax.plot(s, s / 60.0, "k-", lw=1.0, label="1x (synchronous)")
    for c in res.critical_speeds_rpm:
        ax.plot([c], [c / 60.0], "ko", mfc="none", ms=7)
    ax.axvspan(15000, 30000, color="0.9", zorder=0, label="operating range 15k-30k rpm")
    ax.plot([], [], "-", color="tab:blue", label="forward whirl")
    ax.plot([], [], "--", color="tab:red", label="backward whirl")
    ax.plot([], [], "ko", mfc="none", label="critical speed")
    top = min(float(np.nanmax(res.branches_hz)), 2000.0) if res.branches_hz.size else 100.0
    ax.set_ylim(0, top * 1.05)
    ax.set_xlim(s[0], s[-1])
    ax.set_xlabel("spin speed (rpm)")
    ax.set_ylabel("damped natural frequency (Hz)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def format_table(res, max_modes: int = 12) -> str:
    """Plain-text table: per speed, frequencies (Hz) with F/B and damping ratio."""
    lines = ["speed_rpm  modes: frequency_hz whirl(F/B) damping_ratio"]
    for s, ms in zip(res.speeds_rpm, res.modes):
        cells = [f"{m.frequency_hz:8.1f} {m.whirl[0].upper()} {m.damping_ratio:6.4f}" for m in ms[:max_modes]]
        lines.append(f"{s:9.0f}  " + " | ".join(cells))
    lines.append("critical speeds (rpm): " + ", ".join(f"{c:.0f}" for c in res.critical_speeds_rpm))
    return "\n".join(lines)


def _cmd(args) -> int:
    from twin.rig import load_rig

    rig = load_rig(args.rig)
    speeds = args.speeds_rpm
    for option, out in (("--json", args.json), ("--png", args.png)):
        if out is not None:
            checks.check_output_file(out, option, overwrite=True)
    if args.controller:
        from firmware_model.params import load_params
        from twin.closedloop import closed_loop_campbell
        from twin.rig import require_controlled_rig
        require_controlled_rig(rig, "a closed-loop Campbell diagram (--controller)")
        ps = load_params(args.controller)
        res = closed_loop_campbell(rig, lambda rpm: ps, speeds, fmax_hz=args.fmax_hz)
    else:
        res = run_campbell(rig, speeds, amb_spring_n_per_m=args.amb_as_springs, with_stator=args.with_stator,
                           include_pmsm=args.pmsm, reduced=not args.full, fmax_hz=args.fmax_hz)
    print(format_table(res))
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


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``twin campbell``."""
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
    p.set_defaults(func=_cmd)
