"""Steady rotor temperatures over the chamber pressure (windage and gas conduction, :func:`twin.thermal.losses.windage_coefficients`).

``python -m twin.thermal.pressure RIG OUT.png [--bias-a 2.4] [--t30k-s 1] [--t15k-s 12]``: the periodic
steady state (cycle-mean losses at their own temperatures) of the upper and lower measurement
positions and the specimen for chamber pressures from 1e-3 to 100 Pa (the range the rig reader
admits), with the windage the rotor takes and the heat the gas conducts. Prints the table and
writes the figure and ``OUT.json``.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

PRESSURES_PA = np.concatenate(([0.0], np.logspace(-3, 2, 26)))


def sweep(trig, i_b: float, t30k_s: float, t15k_s: float, pressures=PRESSURES_PA) -> dict:
    """Steady temperatures (deg C) and gas loads (W) at each pressure."""
    from twin.thermal import cycle as C
    from twin.thermal.losses import loss_model
    from twin.thermal.network import KELVIN, build_network
    cyc = C.CycleTimes.paper(t30k_s, t15k_s)
    rows = []
    for p in pressures:
        s = replace(trig, thermal=replace(trig.thermal, chamber_pressure_pa=float(p)))
        net = build_network(s)
        model = loss_model(s, i_b)
        t, m = C.steady_with_feedback(net, model, cyc)
        comp = C.cycle_mean_components(m, cyc)
        wind = sum(comp[k] for k, n in enumerate(m.names) if n.startswith("windage_") and not n.endswith("_wall"))
        rows.append({"pressure_pa": float(p), "upper_c": float(t[net.upper] - KELVIN),
                     "lower_c": float(t[net.lower] - KELVIN),
                     "specimen_c": float(t[net.index("specimen")] - KELVIN) if "specimen" in net.names else None,
                     "windage_on_rotor_w": float(wind)})
    return {"rig": trig.rig.source, "bias_current_a": i_b, "t30k_s": t30k_s, "t15k_s": t15k_s, "rows": rows}


def figure(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in res["rows"] if r["pressure_pa"] > 0]
    vac = res["rows"][0]
    p = [r["pressure_pa"] for r in rows]
    fig, ax = plt.subplots(figsize=(8.0, 4.6), dpi=110)
    for key, lab, c in (("upper_c", "upper measurement position", "C0"), ("lower_c", "lower measurement position", "C1"),
                        ("specimen_c", "specimen", "C2")):
        if rows[0][key] is None:
            continue
        ax.semilogx(p, [r[key] for r in rows], color=c, lw=1.6, label=lab)
        ax.axhline(vac[key], color=c, lw=0.7, ls=":")
    ax.axhline(92.0, color="k", lw=0.8, ls="--", alpha=0.7)
    ax.annotate("92 C (magnet limit, paper Section 4)", (p[-1], 92.0), textcoords="offset points", xytext=(-4, 3),
                fontsize=7, ha="right")
    ax.set_xlabel("chamber pressure (Pa, air)")
    ax.set_ylabel("steady rotor temperature (C)")
    ax.grid(True, which="both", alpha=0.3)
    ax2 = ax.twinx()
    ax2.loglog(p, [max(r["windage_on_rotor_w"], 1e-6) for r in rows], color="0.4", lw=1.0, ls="-.",
               label="windage heating the rotor (cycle mean)")
    ax2.set_ylabel("windage on the rotor (W)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="center left")
    ax.set_title(f"periodic steady state over the chamber pressure, I_B = {res['bias_current_a']:g} A, "
                 f"t30k/t15k = {res['t30k_s']:g}/{res['t15k_s']:g} s (dotted: perfect vacuum)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    from twin.thermal.params import load_thermal_rig
    ap = argparse.ArgumentParser(prog="python -m twin.thermal.pressure", description=__doc__.split("\n")[0])
    ap.add_argument("rig")
    ap.add_argument("out", help="figure (PNG); the table goes beside it as .json")
    ap.add_argument("--bias-a", type=float, default=2.4)
    ap.add_argument("--t30k-s", type=float, default=1.0)
    ap.add_argument("--t15k-s", type=float, default=12.0)
    a = ap.parse_args(argv)
    res = sweep(load_thermal_rig(a.rig), a.bias_a, a.t30k_s, a.t15k_s)
    print(f"{'p (Pa)':>9} {'upper (C)':>10} {'lower (C)':>10} {'specimen (C)':>13} {'windage (W)':>12}")
    for r in res["rows"]:
        print(f"{r['pressure_pa']:9.3g} {r['upper_c']:10.2f} {r['lower_c']:10.2f} {r['specimen_c']:13.2f} "
              f"{r['windage_on_rotor_w']:12.3g}")
    out = Path(a.out)
    figure(res, out)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    print(f"wrote {out}, {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
