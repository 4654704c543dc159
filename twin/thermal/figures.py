"""Figures of the thermal runs and the planner (PNG, matplotlib Agg)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

LIMIT_LINES_C = ((94.0, "94 °C: the paper's heating runs"), (92.0, "92 °C: magnet limit (paper Section 4)"))


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def thermal_figure(results: list[dict], path, *, title: str = "") -> None:
    """Fig. 15-like: rotor temperature at the upper and lower position over cycles (bottom axis) and
    hours (top axis), one colour per run, with the 94 °C and 92 °C lines and each run's steady state.

    The two limit lines, 2 °C apart, are named in the legend (labels on the axes collided with each
    other and with the curves); the cycle at which a run reaches its limit is written in a boxed label
    in the empty lower part of the axes, one row per run, with a line to the crossing.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9.5, 5.2), dpi=110)
    for k, r in enumerate(results):
        c = f"C{k}"
        cyc = np.asarray(r["cycles"])
        lab = f"I_B = {r['bias_current_a']:g} A, t30k/t15k = {r['cycle']['t30k_s']:g}/{r['cycle']['t15k_s']:g} s"
        ax.plot(cyc, r["rotor_upper_c"], color=c, lw=1.6, label=f"{lab}: upper")
        ax.plot(cyc, r["rotor_lower_c"], color=c, lw=1.0, ls="--", label=f"{lab}: lower")
        ax.axhline(r["steady_rotor_upper_c"], color=c, lw=0.6, ls=":")
        if r.get("cycles_to_limit") is not None:
            n = r["cycles_to_limit_fractional"]
            ax.plot([n], [r["until_c"]], "o", color=c, ms=4)
            ax.annotate(f"{r['until_c']:g} °C in cycle {r['cycles_to_limit']:,} ({r['hours_to_limit']:.1f} h)",
                        (n, r["until_c"]), textcoords="axes fraction", xytext=(0.25, 0.08 + 0.07 * k), fontsize=7,
                        color=c, arrowprops={"arrowstyle": "-", "color": c, "lw": 0.6},
                        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": c, "lw": 0.5, "alpha": 0.9})
    for t, lab in LIMIT_LINES_C:
        ax.axhline(t, color="k", lw=0.8, ls="-." if t == 94.0 else "--", alpha=0.7, label=lab)
    ax.plot([], [], color="0.4", lw=0.6, ls=":", label="periodic steady state (upper)")
    ax.set_xlabel("cycles")
    ax.set_ylabel("rotor temperature (°C)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.95)
    if results:
        r = results[0]
        cyc_s = r["cycle"]["cycle_s"]
        off = r["initial_acceleration_s"]
        top = ax.secondary_xaxis("top", functions=(lambda n: (off + n * cyc_s) / 3600.0,
                                                   lambda h: (h * 3600.0 - off) / cyc_s))
        top.set_xlabel(f"time (h) of the first run ({cyc_s:g} s cycles)")
    fig.suptitle(title or "rotor temperature over fatigue cycles", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _dissimilar(row: dict) -> bool:
    """A plan row with a different bias in the upper and lower radial AMB."""
    return row.get("lower_bias_current_a", row["bias_current_a"]) != row["bias_current_a"]


def _bias_tick(row: dict) -> str:
    """``2.4 A``, or ``2.0/3.0 A`` (upper/lower) for a dissimilar bias."""
    from twin.thermal.planner import bias_label
    return f"{bias_label((row['bias_current_a'], row.get('lower_bias_current_a', row['bias_current_a'])))} A"


def plan_figure(plan: dict, path) -> None:
    """Test days per bias as categorical bars (one bar per planned bias, in the order given; a dissimilar bias
    as upper/lower), each with its shortest t_15k, cycle time and steady upper rotor temperature (and the
    lower one's for a dissimilar bias); biases a design sweep excluded are named in their own hatched slot."""
    plt = _plt()
    rows = [r for r in plan["biases"] if r.get("test_days") is not None]
    excl = list(plan.get("excluded") or [])
    per = 2.1 if any(r.get("band") for r in rows) else 1.3          # inches per bar: its label fits beside the next
    fig, ax = plt.subplots(figsize=(max(5.5, per * (len(rows) + len(excl)) + 1.5), 4.4), dpi=110)
    labels = [_bias_tick(r) for r in rows] + [_bias_tick(r) for r in excl]
    x = np.arange(len(labels))
    d = [r["test_days"] for r in rows]
    ax.bar(x[:len(rows)], d, width=0.6, color="C0")
    for xi, r in zip(x, rows):
        b = r.get("band")       # the posterior's 5-95 % band (twin plan fatigue --posterior)
        if b:
            # the band itself, drawn about its centre (with few samples it need not contain the nominal value)
            lo_d, hi_d = b["test_days"]
            ax.errorbar([xi], [0.5 * (lo_d + hi_d)], yerr=[[0.5 * (hi_d - lo_d)], [0.5 * (hi_d - lo_d)]],
                        color="k", capsize=4, lw=1.0)
        y = max(r["test_days"], b["test_days"][1]) if b else r["test_days"]
        ax.annotate(f"{r['test_days']:.1f} days" + (f" ({b['test_days'][0]:.1f}-{b['test_days'][1]:.1f})" if b else "")
                    + f"\nt15k {r['t15k_s']:.1f} s" + (f" ({b['t15k_s'][0]:.1f}-{b['t15k_s'][1]:.1f})" if b else "")
                    + f", cycle {r['cycle_s']:.1f} s\nsteady {r['steady_rotor_upper_c']:.1f} °C"
                    + (f" (lower {r['steady_rotor_lower_c']:.1f} °C)" if _dissimilar(r) else "")
                    + ("" if r.get("limit_binding", True) else "\n(limit not binding)"),
                    (xi, y), textcoords="offset points", xytext=(0, 3), ha="center", fontsize=7)
    top = max([r["band"]["test_days"][1] if r.get("band") else r["test_days"] for r in rows]) * 1.3 if d else 1.0
    for xi, r in zip(x[len(rows):], excl):
        ax.bar([xi], [top * 0.25], width=0.6, color="none", edgecolor="C3", hatch="//")
        ax.annotate("excluded:\nnot permissible", (xi, top * 0.25), textcoords="offset points", xytext=(0, 3),
                    ha="center", fontsize=7, color="C3")
    ax.set_xticks(x)
    ax.set_xticklabels(labels)
    ax.set_xlabel("bias current I_B" + (" (upper/lower radial AMB where they differ)"
                                        if any(_dissimilar(r) for r in rows + excl) else ""))
    ax.set_ylabel(f"test time for {plan['cycles']:,} cycles (days)")
    ax.set_title(f"shortest t15k with the upper rotor below {plan['max_rotor_temp_c']:g} °C, "
                 f"t30k = {plan['t30k_s']:g} s" + ("\nerror bars: 5-95 % over the calibration's posterior"
                                                   if any(r.get("band") for r in rows) else ""), fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_ylim(0, top)
    ax.set_xlim(-0.6, len(labels) - 0.4)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def stator_figure(results: list[dict], path) -> None:
    """Fig. A4-like: the AMB coil and stator temperatures over the cycles, one colour per run (the paper's
    Pt100s sit on the coils; solid: coils, dashed: the stator iron they conduct to)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(11.0, 4.6), dpi=110)
    for k, r in enumerate(results):
        c = f"C{k}"
        cyc = np.asarray(r["cycles"])
        lab = f"I_B = {r['bias_current_a']:g} A"
        for name, ls, lw in (("coil_amb_upper", "-", 1.6), ("coil_amb_lower", "-", 0.9),
                             ("stator_amb_upper", "--", 1.2), ("stator_amb_lower", "--", 0.7)):
            if name in r["stator_c"]:
                ax.plot(cyc, r["stator_c"][name], color=c, ls=ls, lw=lw, label=f"{lab}: {name.replace('_', ' ')}")
    ax.set_xlabel("cycles")
    ax.set_ylabel("temperature (°C)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("AMB coils and stators over fatigue cycles (Fig. A4-like)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    """``python -m twin.thermal.figures [--stators] OUT.png RUN.thermal.json ...``: several runs in one Fig. 15-like
    figure (``--stators``: the Fig. A4-like coil and stator temperatures)."""
    import json
    import sys
    argv = sys.argv[1:] if argv is None else argv
    stators = bool(argv) and argv[0] == "--stators"
    argv = argv[1:] if stators else argv
    if len(argv) < 2:
        print("usage: python -m twin.thermal.figures [--stators] OUT.png RUN.thermal.json [...]", file=sys.stderr)
        return 2
    runs = [json.loads(Path(p).read_text()) for p in argv[1:]]
    (stator_figure if stators else thermal_figure)(runs, Path(argv[0]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
