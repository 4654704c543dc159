"""What a design writes: the firmware parameter file, the JSON record, the Gamma figure; the sweep's figure.

Files are written to a temporary name and renamed, so an interrupted run leaves no
half-written result behind.
"""
from __future__ import annotations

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


def _save(fig, path: Path) -> None:
    """Save a figure under a temporary name, then rename it into place."""
    import matplotlib.pyplot as plt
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
    lines += [f'name = "{ps.name}"', f"bias_current_a = {_num(ps.bias_current_a)}", ""]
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
    return "\n".join(lines)


def write_design(result, out_dir: Path, *, rig_source: str, extra: dict | None = None) -> dict[str, Path]:
    """``N.toml``, ``N.design.json``, ``N.gamma.png`` of a :class:`twin.design.procedure.DesignResult`."""
    out_dir = Path(out_dir)
    n = result.name
    paths = {"toml": out_dir / f"{n}.toml", "json": out_dir / f"{n}.design.json", "png": out_dir / f"{n}.gamma.png"}
    G = ", ".join(f"{v:,.0f}" for v in result.speeds_G_rpm)
    Sx = ", ".join(f"{v:,.0f}" for v in result.speeds_S_rpm)
    header = [f"Structured multi-speed H-infinity design (twin design, paper Section 3) on {rig_source}.",
              f"I_B = {result.bias_current_a:g} A; gamma = {result.gamma_exact:.4f} (exact H-inf norm of the continuous "
              f"loops), {result.tustin.get('tustin', float('nan')):.4f} with the firmware's Tustin controller (grid), "
              f"Gamma over 0-30,000 rpm {result.curve.Gamma_min:.4f} .. {result.curve.Gamma_max:.4f}; "
              f"{'feasible' if result.feasible else 'NOT feasible (Gamma_max > 1)'}.",
              f"Design speeds: G_zw at {{{G}}} rpm, W_S S at {{{Sx}}} rpm.",
              f"Stop: {result.stop_reason}. {result.evaluations} objective evaluations, {result.wall_time_s:.0f} s.", ""]
    _atomic_write(paths["toml"], params_toml(result.params, header=header))
    on = switches.active()          # developer switches set by hand: never taken for the default method
    _atomic_write(paths["json"], json.dumps({**result.to_json(), "rig": rig_source,
                                             **({"switches": on} if on else {}), **(extra or {})}, indent=1))
    plot_gamma(result.curve, paths["png"], G=result.speeds_G_rpm, S=result.speeds_S_rpm,
               title=f"{n}: I_B = {result.bias_current_a:g} A, gamma = {result.gamma_exact:.3f}")
    return paths


def plot_gamma(curve, path: Path, *, G=(), S=(), title: str = "") -> None:
    """``||G_zw||``, ``||W_S S_uu||``, ``||W_S S_ll||`` over speed (like the paper's Figs. 10B and 11B)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
    sp = curve.speeds_rpm
    ax.semilogy(sp, curve.G_norm, lw=1.4, label=r"$\|G_{zw}(s,\Omega)\|_\infty$")
    ax.semilogy(sp, curve.S_weighted_channels[:, :2].max(axis=1), lw=1.1,
                label=r"$\|S_{uu}\|_\infty / 10^{0.6}$ (with $W_S$)")
    ax.semilogy(sp, curve.S_weighted_channels[:, 2:].max(axis=1), lw=1.1,
                label=r"$\|S_{ll}\|_\infty / 10^{0.6}$ (with $W_S$)")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    for v in G:
        ax.axvline(v, color="C0", lw=0.6, ls=":")
    for v in S:
        ax.axvline(v, color="C1", lw=0.6, ls="-.")
    ax.set_xlim(0, max(31_500, sp.max()))
    ax.set_xlabel("speed (rpm)   [dotted: G_zw design speeds, dash-dot: S design speeds]")
    ax.set_ylabel("largest singular value")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title, fontsize=10)
    _save(fig, path)


def plot_sweep(bias, gamma, feasible, path: Path, *, title: str = "", gamma_max=None,
               permissible: str = "Gamma_max <= 1") -> None:
    """Smallest gamma over the bias current (like the paper's Fig. 12), and ``Gamma_max`` over speed beside it.

    ``gamma`` is Eq. 22 at the design speeds, ``gamma_max`` (optional) the largest ``Gamma`` over
    0-30,000 rpm, which decides permissibility; ``permissible``: the legend's criterion.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    b, g, ok = (np.asarray(v, float) for v in (bias, gamma, feasible))
    ok = ok.astype(bool)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    fin = np.isfinite(g)
    top = max(1.5, float(np.nanmin(np.where(fin, g, np.nan))) * 1.5) if fin.any() else 1.5
    off = ~fin | (g > top)                  # the lowest biases are orders of magnitude off: mark them at the edge
    gc = np.where(off, top, g)
    ax.plot(b, gc, "-", color="0.6", lw=0.8)
    if gamma_max is not None:
        gm = np.asarray([np.inf if v is None else v for v in gamma_max], float)
        ax.plot(b, np.where(np.isfinite(gm) & (gm <= top), gm, np.nan), "--", color="C0", lw=0.8,
                label="Gamma_max over 0-30,000 rpm")
    ax.plot(b[ok & ~off], g[ok & ~off], "o", color="C2", ms=4, label=f"permissible ({permissible})")
    ax.plot(b[~ok & ~off], g[~ok & ~off], "x", color="C3", ms=5, label="not permissible")
    if off.any():
        ax.plot(b[off], gc[off], "^", color="C3", ms=5, label=f"not permissible, gamma > {top:.2f} (value above)")
        for bi, gi in zip(b[off], g[off]):
            ax.annotate("inf" if not np.isfinite(gi) else f"{gi:.3g}", (bi, top), textcoords="offset points",
                        xytext=(0, 4), ha="center", fontsize=6, rotation=90)
        ax.set_ylim(top=top * 1.12)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("bias current I_B (A)")
    ax.set_ylabel("gamma")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    _save(fig, path)
