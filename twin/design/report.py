"""What a design writes: the firmware parameter file, the JSON record, the Gamma figure; the sweep's figure.

Files are written to a temporary name and renamed, so an interrupted run leaves no
half-written result behind.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from firmware_model.params import ParameterSet
from twin.design import switches


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text)
    os.replace(tmp, path)


def _save(fig, path: Path, *, tight: bool = True) -> None:
    """Save a figure under a temporary name, then rename it into place."""
    import matplotlib.pyplot as plt
    if tight:
        fig.tight_layout()
    tmp = path.with_name(path.name + ".part.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)


def _num(v: float) -> str:
    return f"{float(v):.7g}".replace("e+0", "e").replace("e+", "e")


def params_toml(ps: ParameterSet, *, header: list[str]) -> str:
    """A ``firmware_model/params`` TOML text of a parameter set (loads with ``load_params``)."""
    def cpl_gain(v, scale):
        return 0.0 if abs(v) < 1e-6 * scale else v     # a negligible coupling gain is off
    lines = [f"# {h}" if h else "#" for h in header]
    lines += [f'name = "{ps.name}"', f"bias_current_a = {_num(ps.bias_current_a)}"]
    if ps.lower_bias_current_a is not None:
        lines.append(f"lower_bias_current_a = {_num(ps.lower_bias_current_a)}")
    lines.append("")
    for tab, p, fig in (("position.upper", ps.pos_upper, "C_q,uu"), ("position.lower", ps.pos_lower, "C_q,ll")):
        lines += [f"[{tab}]  # {fig}", f"kp_a_per_m = {_num(p.kp_a_per_m)}", f"ki_a_per_m_s = {_num(p.ki_a_per_m_s)}",
                  f"kd_a_s_per_m = {_num(p.kd_a_s_per_m)}", f"d_lowpass_hz = {_num(p.d_lowpass_hz)}",
                  f"lowpass_hz = {_num(p.lowpass_hz)}", ""]
    for tab, p, fig in (("coupling.upper_from_lower", ps.cpl_upper_from_lower, "C_q,ul"),
                        ("coupling.lower_from_upper", ps.cpl_lower_from_upper, "C_q,lu")):
        lines += [f"[{tab}]  # {fig}", f"kp_a_per_m = {_num(cpl_gain(p.kp_a_per_m, 1e4))}",
                  f"kd_a_s_per_m = {_num(cpl_gain(p.kd_a_s_per_m, 10.0))}", f"lowpass_hz = {_num(p.lowpass_hz)}", ""]
    for tab, p, fig in (("current.upper", ps.cur_upper, "C_I,uu"), ("current.lower", ps.cur_lower, "C_I,ll")):
        lines += [f"[{tab}]  # {fig}", f"kp_v_per_a = {_num(p.kp_v_per_a)}", f"ki_v_per_a_s = {_num(p.ki_v_per_a_s)}",
                  f"lowpass_enabled = {'true' if p.lowpass_enabled else 'false'}"]
        if p.lowpass_enabled:
            lines.append(f"lowpass_hz = {_num(p.lowpass_hz)}")
        lines.append("")
    c = ps.compensation
    if c.enabled:
        lines += ["[compensation]  # synchronous (1x) compensation, generalized notch filter (DATAPATH.md step 0b)",
                  "enabled = true", f'mode = "{c.mode}"']
        for tab, b in (("upper", c.upper), ("lower", c.lower)):
            lines += [f"[compensation.{tab}]", f"gain_per_s = {_num(b.gain_per_s)}", f"phase_deg = {_num(b.phase_deg)}"]
        lines.append("")
    return "\n".join(lines)


def _shown_path(path: str) -> str:
    """A rig path as the outputs show it: relative to the repository when it lies inside it (a sweep's workers
    get absolute paths), else as given."""
    root = Path(__file__).resolve().parents[2]
    try:
        return str(Path(path).resolve().relative_to(root))
    except ValueError:
        return str(path)


def lever_lines(result) -> list[str]:
    """Header lines for the levers below the paper's bias a design used (none for the paper's design model)."""
    out = []
    lower, c = getattr(result, "lower_bias_a", None), getattr(result, "compensation", None)
    noise = getattr(result, "position_noise_m", 1.0e-6)
    if lower is not None:
        out.append(f"Dissimilar bias: upper {result.bias_current_a:g} A, lower {lower:g} A (bias_current_a and "
                   f"lower_bias_current_a below).")
    if c is not None:
        out.append(f"Force-free notch in the design model from {c.from_rpm:,.0f} rpm: k {c.gain_per_s[0]:g} / "
                   f"{c.gain_per_s[1]:g} 1/s, xi {c.phase_deg[0]:g} / {c.phase_deg[1]:g} deg (upper / lower); "
                   f"switch it on at that speed ([compensation] below).")
    if abs(noise - 1.0e-6) > 1e-12:
        out.append(f"Position noise n_q,max {noise * 1e6:g} µm (Eq. 14; the paper's 1 µm).")
    return out


def write_design(result, out_dir: Path, *, rig_source: str, extra: dict | None = None) -> dict[str, Path]:
    """``N.toml``, ``N.design.json``, ``N.gamma.png`` of a :class:`twin.design.procedure.DesignResult`."""
    out_dir = Path(out_dir)
    n = result.name
    rig_source = _shown_path(rig_source)
    paths = {"toml": out_dir / f"{n}.toml", "json": out_dir / f"{n}.design.json", "png": out_dir / f"{n}.gamma.png"}
    G = ", ".join(f"{v:,.0f}" for v in result.speeds_G_rpm)
    Sx = ", ".join(f"{v:,.0f}" for v in result.speeds_S_rpm)
    header = [f"Structured multi-speed H-infinity design (twin design, paper Section 3) on {rig_source}.",
              f"I_B = {result.bias_current_a:g} A; gamma = {result.gamma_exact:.4f} (exact H-inf norm of the continuous "
              f"loops), {result.tustin.get('tustin', float('nan')):.4f} with the firmware's Tustin controller (grid), "
              f"Gamma over 0-30,000 rpm {result.curve.Gamma_min:.4f} .. {result.curve.Gamma_max:.4f}; "
              f"{'feasible' if result.feasible else 'NOT feasible (Gamma_max > 1)'}.",
              f"Design speeds: G_zw at {{{G}}} rpm, W_S S at {{{Sx}}} rpm.",
              *lever_lines(result),
              f"Stop: {result.stop_reason}. {result.evaluations} objective evaluations, {result.wall_time_s:.0f} s.", ""]
    # the set carries the bias of each bearing (a dissimilar design: the lower one as lower_bias_current_a)
    lower = getattr(result, "lower_bias_a", None)
    ps = result.params
    if ps is not None and (lower is not None or ps.lower_bias_current_a is not None):
        ps = dataclasses.replace(ps, lower_bias_current_a=lower, lower_command_limit_a=None if lower is None else
                                 lower * ps.command_limit_a / ps.bias_current_a)
    _atomic_write(paths["toml"], params_toml(ps, header=header))
    on = switches.active()          # developer switches set by hand: never taken for the default method
    _atomic_write(paths["json"], json.dumps({**result.to_json(), "rig": rig_source,
                                             **({"switches": on} if on else {}), **(extra or {})}, indent=1))
    plot_gamma(result.curve, paths["png"], G=result.speeds_G_rpm, S=result.speeds_S_rpm, name=n,
               bias_a=result.bias_current_a, permissible=result.feasible, gamma=result.gamma_exact)
    return paths


#: what the sensitivity curves are, for the figures' captions (paper Eq. 21 and Section 3.3)
S_CAPTION = ("S curves: ||W_S S_ii|| with the weight of Eq. 21, which is 10^-0.6 at the frequencies where S peaks, "
             "i.e. |S_ii| / 10^0.6: below 1 means |S_ii| below 12 dB (ISO 14839-3 zone B).")


def gamma_title(name: str, bias_a: float, Gamma_max: float, permissible: bool, gamma: float | None = None) -> str:
    """The Gamma figure's title: the verdict of Eq. 23 (``Gamma_max`` and permissible or not) first."""
    gm = "inf (unstable at some speed)" if not np.isfinite(Gamma_max) else f"{Gamma_max:.3f}"
    rel = "<=" if permissible else ">"
    verdict = "permissible" if permissible else "not permissible"
    tail = "" if gamma is None or not np.isfinite(gamma) else f"\n(gamma = {gamma:.3f} at the design speeds)"
    return f"{name}, I_B = {bias_a:g} A: Gamma_max = {gm} {rel} 1, {verdict}{tail}"


def _value_axis(ax, values, *, floor: float = 0.0) -> None:
    """A readable value axis: linear with plain ticks, or logarithmic with plain ticks when the finite
    values span more than a factor of 5; 1 (the limit of Eq. 23) always inside."""
    from matplotlib.ticker import FuncFormatter, LogLocator
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (1.0, 1.0)
    lo, hi = min(lo, 1.0), max(hi, 1.0)
    if hi / lo > 5.0:
        ax.set_yscale("log")
        ax.set_ylim(lo / 1.3, hi * 1.3)
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_minor_locator(LogLocator(base=10, subs=np.arange(1, 10)))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda y, _: ""))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
    else:
        pad = 0.06 * (hi - lo) if hi > lo else 0.05
        ax.set_ylim(max(floor, lo - pad), hi + 2 * pad)      # room for the design-speed ticks at the top


def plot_gamma(curve, path: Path, *, G=(), S=(), title: str = "", name: str | None = None,
               bias_a: float | None = None, permissible: bool | None = None, gamma: float | None = None) -> str:
    """``||G_zw||``, ``||W_S S_uu||``, ``||W_S S_ll||`` over speed (like the paper's Figs. 10B and 11B); returns the title.

    With ``name`` and ``bias_a`` the title states the verdict (:func:`gamma_title`: ``Gamma_max`` and
    permissible or not; ``permissible`` defaults to ``Gamma_max <= 1``); else ``title`` as given. A
    line at 1 (the limit of Eq. 23), the legend below the axes, the design speeds as ticks at the top,
    and a caption that says what the S curves are.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sp = np.asarray(curve.speeds_rpm, float)
    su = curve.S_weighted_channels[:, :2].max(axis=1)
    sl = curve.S_weighted_channels[:, 2:].max(axis=1)
    gmax = float(np.max(curve.Gamma)) if len(sp) else np.inf
    if name is not None and bias_a is not None:
        title = gamma_title(name, bias_a, gmax, bool(gmax <= 1.0) if permissible is None else permissible, gamma)
    fig, ax = plt.subplots(figsize=(8, 4.9), dpi=110)
    ax.plot(sp, curve.G_norm, lw=1.5, color="C0", label=r"$\|G_{zw}(s,\Omega)\|_\infty$")
    ax.plot(sp, su, lw=1.1, color="C1", label=r"$\|W_S S_{uu}\|_\infty$ (upper AMB)")
    ax.plot(sp, sl, lw=1.1, color="C2", label=r"$\|W_S S_{ll}\|_\infty$ (lower AMB)")
    ax.axhline(1.0, color="k", lw=1.0, ls="--", label="1: the limit of Eq. 23")
    bad = ~np.isfinite(np.asarray(curve.Gamma, float))
    if bad.any():
        ax.plot(sp[bad], np.full(bad.sum(), 1.0), "|", color="C3", ms=12, label="unstable")
    _value_axis(ax, np.concatenate([np.asarray(curve.G_norm, float), su, sl]))
    ax.set_xlim(0, max(31_500, float(sp.max()) if len(sp) else 0.0))
    tr = ax.get_xaxis_transform()
    for v in G:
        ax.plot([v, v], [0.97, 1.0], color="C0", lw=1.4, transform=tr, clip_on=False)
    for v in S:
        ax.plot([v, v], [0.0, 0.03], color="C1", lw=1.4, transform=tr, clip_on=False)
    ax.set_xlabel("speed (rpm)")
    ax.set_ylabel(r"largest singular value $\|\cdot\|_\infty$")
    ax.grid(True, which="major", alpha=0.3)
    ax.set_title(title, fontsize=9.5)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4, frameon=False)
    marks = ("Ticks at the top: G_zw design speeds; at the bottom: W_S S design speeds. " if len(G) or len(S)
             else "")
    fig.text(0.01, 0.01, marks + S_CAPTION, fontsize=7, wrap=True, va="bottom", ha="left")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    _save(fig, path, tight=False)
    return title


def sweep_verdict(bias, gamma, feasible) -> str:
    """One line: the permissible bias range of a sweep, or that there is none, and the smallest gamma."""
    b, g = np.asarray(bias, float), np.asarray(gamma, float)
    ok = np.asarray(feasible, bool)
    k = int(np.argmin(np.where(np.isfinite(g), g, np.inf)))
    best = f"smallest gamma {g[k]:.3f} at {b[k]:g} A"
    if not ok.any():
        return f"no permissible bias current; {best}"
    return f"permissible at {b[ok].min():g} .. {b[ok].max():g} A ({ok.sum()} of {len(b)}); {best}"


def plot_sweep(bias, gamma, feasible, path: Path, *, title: str = "", gamma_max=None,
               permissible: str = "Gamma_max <= 1") -> None:
    """Smallest gamma over the bias current (like the paper's Fig. 12), and ``Gamma_max`` over speed beside it.

    ``gamma`` is Eq. 22 at the design speeds, ``gamma_max`` (optional) the largest ``Gamma`` over
    0-30,000 rpm, which decides permissibility; ``permissible``: the legend's criterion. Every finite
    value is drawn where it lies (a logarithmic axis when they span more than a factor of 5) and the
    line at 1 is always inside the axes; a bias with no stabilising design is marked at the top.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    b, g, ok = (np.asarray(v, float) for v in (bias, gamma, feasible))
    ok = ok.astype(bool)
    gm = (None if gamma_max is None else np.asarray([np.inf if v is None else v for v in gamma_max], float))
    fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
    fin = np.isfinite(g)
    _value_axis(ax, np.concatenate([g[fin]] + ([gm[np.isfinite(gm)]] if gm is not None else [])))
    ax.plot(b[fin], g[fin], "-", color="0.6", lw=0.8)
    if gm is not None:
        ax.plot(b, np.where(np.isfinite(gm), gm, np.nan), "--", color="C0", lw=0.9,
                label="Gamma_max over 0-30,000 rpm")
    if (ok & fin).any():
        ax.plot(b[ok & fin], g[ok & fin], "o", color="C2", ms=4, label=f"gamma, permissible ({permissible})")
    if (~ok & fin).any():
        ax.plot(b[~ok & fin], g[~ok & fin], "x", color="C3", ms=5, label="gamma, not permissible")
    if (~fin).any():
        top = ax.get_ylim()[1]
        ax.plot(b[~fin], np.full((~fin).sum(), top), "^", color="C3", ms=6, clip_on=False,
                label="no stabilising design (gamma = inf)")
    ax.axhline(1.0, color="k", lw=1.0, ls="--", label="1: permissible below")
    ax.set_xlabel("bias current I_B (A)")
    ax.set_ylabel("gamma (Eq. 22), Gamma_max (Eq. 23)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=1 if len(permissible) > 20 else 2,
              frameon=False)
    ax.set_title(title + "\n" + sweep_verdict(b, g, ok), fontsize=10)
    fig.tight_layout()
    _save(fig, path, tight=False)


def curve_from_json(d: dict):
    """The :class:`twin.design.gamma.GammaCurve` stored in a ``N.design.json`` (``null`` read as inf)."""
    from twin.design.gamma import GammaCurve

    def f(k):
        return np.array([np.inf if v is None else v for v in d[k]], float)
    u, lo = f("S_weighted_upper"), f("S_weighted_lower")
    return GammaCurve(f("speeds_rpm"), f("G_norm"), np.maximum(u, lo), np.stack([u, u, lo, lo], axis=1),
                      None if d.get("S_full_weighted") is None else f("S_full_weighted"))


def redraw(path: Path) -> Path:
    """Draw the figure of a stored result again, beside it: ``N.design.json`` -> ``N.gamma.png``,
    ``sweep.json`` -> ``sweep.png`` (no design is run)."""
    path = Path(path)
    d = json.loads(path.read_text())
    if path.name.endswith(".design.json"):
        png = path.with_name(path.name[:-len(".design.json")] + ".gamma.png")
        plot_gamma(curve_from_json(d), png, G=d["design_speeds_G_rpm"], S=d["design_speeds_S_rpm"], name=d["name"],
                   bias_a=d["bias_current_a"], permissible=d["feasible"],
                   gamma=np.inf if d["gamma_exact"] is None else d["gamma_exact"])
        return png
    png = path.with_suffix(".png")
    g = [np.inf if v is None else v for v in d["gamma"]]
    bound = d.get("s_full_bound", 1.6)
    perm = ("Gamma_max <= 1" if d["s_objective"] == "full" else
            f"Gamma_max <= 1, ||W_S S|| <= {bound:g} at every speed")
    plot_sweep(d["bias_current_a"], g, d["feasible"], png, gamma_max=d["Gamma_max"], permissible=perm,
               title=f"smallest gamma over I_B ({Path(d['rig']).name}, {d['s_objective']} W_S S)")
    return png


def main(argv=None) -> int:
    """``python -m twin.design.report RESULT.json ...``: redraw the Gamma or Fig. 12 figure of stored results."""
    import sys
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("usage: python -m twin.design.report N.design.json|sweep.json [...]", file=sys.stderr)
        return 2
    for p in argv:
        print(f"wrote {redraw(Path(p))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
