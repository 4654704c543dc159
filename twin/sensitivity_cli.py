"""``twin sensitivity``: sensitivity functions of the controlled rig with ISO 14839-3 zones."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from twin import checks
from twin.errors import InputError


def sensitivity_curves(rig, ps, speeds_rpm, freqs_hz):
    """``|S_ii(j w)|`` (dB) per speed and channel: noise on the measured position -> measured position.

    Returns ``(nspeed, 4, nfreq)`` in dB (paper Eq. 7).
    """
    from twin.closedloop import closed_loop, sensitivity
    out = np.zeros((len(speeds_rpm), 4, len(freqs_hz)))
    for k, rpm in enumerate(speeds_rpm):
        cl = closed_loop(rig, ps, speed_rad_s=rpm * np.pi / 30)
        import scipy.linalg as sla
        eig = sla.eigvals(cl.A, check_finite=False)
        if eig.real.max() >= 0:
            raise InputError(ps.source, "(closed loop)", f"the linear closed loop on rig {rig.name} is unstable at "
                                                         f"{checks.num(rpm)} rpm (largest pole real part "
                                                         f"{eig.real.max():+.3g} 1/s): no sensitivity")
        out[k] = sensitivity(cl, freqs_hz)
    return out


def plot_sensitivity(freqs, curves, speeds, path: Path, *, title: str) -> None:
    """``|S_ii|`` over frequency, upper and lower bearing, one line per speed, ISO zone limits."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.closedloop import ISO_14839_ZONES_DB
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5), dpi=110, sharey=True)
    for ax, ch, name in ((axs[0], 0, "upper AMB (x)"), (axs[1], 2, "lower AMB (x)")):
        for k, rpm in enumerate(speeds):
            ax.semilogx(freqs, curves[k, ch], lw=1.0, label=f"{rpm:,.0f} rpm")
        for lim, zone in zip(ISO_14839_ZONES_DB, ("A/B", "B/C", "C/D")):
            ax.axhline(lim, color="r", ls=":", lw=0.8)
            ax.text(freqs[0] * 1.1, lim + 0.3, f"ISO 14839-3 {zone} {lim:g} dB", fontsize=7, color="r")
        ax.set_title(name)
        ax.set_xlabel("frequency (Hz)")
        ax.grid(True, which="both", alpha=0.3)
    axs[0].set_ylabel("|S_ii| (dB)")
    axs[1].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _cmd(args) -> int:
    from firmware_model.params import load_params
    from twin.closedloop import iso_zone
    from twin.rig import load_rig, require_controlled_rig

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
    """Add ``twin sensitivity``."""
    p = sub.add_parser("sensitivity", help="sensitivity functions S_ii with ISO 14839-3 zones",
                       description="Diagonal sensitivity functions of the linearised closed loop (plant of the "
                                   "paper's Fig. 5 with the controller in continuous form), their peaks and "
                                   "ISO 14839-3 zones, per speed.")
    p.add_argument("rig", help="rig file (TOML)")
    p.add_argument("params", help="controller parameter set (firmware_model/params/*.toml)")
    p.add_argument("--speeds-rpm", type=checks.speeds_rpm, default="0,15000,30000",
                   help="start:stop:count or a comma list (rpm)")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--png", metavar="OUT")
    p.set_defaults(func=_cmd)
