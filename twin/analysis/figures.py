"""Figures and tables of the linear analysis: Campbell diagram, sensitivity functions with ISO 14839-3 zones."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def backward_crossings(res) -> list[tuple[int, float, float]]:
    """Where a rotor mode's backward-whirl branch crosses the 1x line: ``(mode, speed_rpm, frequency_hz)``,
    linear between the computed speeds. A rotor mode's backward branch falls with speed (gyroscopic
    stiffening splits the pair, paper Section 2.1); backward-labelled branches that stay flat (within 2 %:
    stator modes, the closed loop's own poles) are not rotor modes and are left out. ``mode`` numbers the
    falling backward branches by their frequency at the first speed (1 = the lowest), as the paper
    numbers the eigenmodes at standstill (its Fig. 3)."""
    s = np.asarray(res.speeds_rpm, float)
    back = [k for k in range(len(res.branches_hz)) if np.mean(res.branch_whirl[k] < 0) > 0.5
            and res.branches_hz[k][-1] < 0.98 * res.branches_hz[k][0]]
    back.sort(key=lambda k: float(res.branches_hz[k][0]))
    out = []
    for mode, k in enumerate(back, start=1):
        d = np.asarray(res.branches_hz[k], float) - s / 60.0
        for a in np.nonzero((d[:-1] > 0) & (d[1:] <= 0))[0]:
            if s[a] <= 0.0:
                continue                        # every branch starts above 1x = 0 Hz at standstill
            t = d[a] / (d[a] - d[a + 1])
            rpm = float(s[a] + t * (s[a + 1] - s[a]))
            out.append((mode, rpm, rpm / 60.0))
    return out


#: the backward crossing the figure names: mode pair 4's backward branch crosses 1x near 21,500 rpm, where
#: the unbalance response (G_zw) sets gamma of the designs (docs/design.md, "What limits gamma")
GAMMA_MODE = 4


def plot_campbell(res, path: Path, *, title: str) -> None:
    """Campbell diagram PNG: tracked branches (forward solid, backward dashed), 1x line, the critical
    speeds labelled with their values, and the crossing of mode 4's backward branch with 1x (the
    unbalance response there is what limits gamma of the designs) marked with its speed and frequency.
    The labels sit in the empty band between the low modes and the 1 kHz pair, with leader lines."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 5.8), dpi=120)
    s = res.speeds_rpm
    for f, w in zip(res.branches_hz, res.branch_whirl):
        fw = w > 0
        ax.plot(s, np.where(fw, f, np.nan), "-", color="tab:blue", lw=1.4)
        ax.plot(s, np.where(~fw, f, np.nan), "--", color="tab:red", lw=1.2)
    ax.plot(s, s / 60.0, "k-", lw=1.0, label="1x (synchronous)")
    box = {"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85}
    crit = sorted(res.critical_speeds_rpm)
    if crit:
        ax.text(0.02, 0.47, "critical speeds:", transform=ax.transAxes, fontsize=7.5, bbox=box)
    for k, c in enumerate(crit):                # one row, in speed order: the leader lines do not cross
        ax.plot([c], [c / 60.0], "ko", mfc="none", ms=7)
        ax.annotate(f"{c:,.0f} rpm", (c, c / 60.0), textcoords="axes fraction",
                    xytext=(0.02 + 0.9 * k / max(len(crit), 5), 0.42),
                    ha="left", fontsize=7.5, bbox=box, arrowprops={"arrowstyle": "-", "color": "k", "lw": 0.6})
    cross = [c for c in backward_crossings(res) if c[0] == GAMMA_MODE]
    for mode, rpm, hz in cross:
        ax.plot([rpm], [hz], "D", color="tab:red", mfc="none", ms=8, mew=1.5)
        ax.annotate(f"mode {mode} backward x 1x: {rpm:,.0f} rpm, {hz:.0f} Hz\n(the unbalance response here "
                    "sets the designs' gamma)", (rpm, hz), textcoords="axes fraction", xytext=(0.98, 0.64), fontsize=7.5,
                    ha="right", color="tab:red", bbox=box, arrowprops={"arrowstyle": "-", "color": "tab:red",
                                                                          "lw": 0.7})
    ax.axvspan(15000, 30000, color="0.9", zorder=0, label="operating range 15,000-30,000 rpm")
    ax.plot([], [], "-", color="tab:blue", label="forward whirl")
    ax.plot([], [], "--", color="tab:red", label="backward whirl")
    ax.plot([], [], "ko", mfc="none", label="critical speed (forward whirl x 1x)")
    if cross:
        ax.plot([], [], "D", color="tab:red", mfc="none", label=f"mode {GAMMA_MODE} backward x 1x")
    top = min(float(np.nanmax(res.branches_hz)), 2000.0) if res.branches_hz.size else 100.0
    ax.set_ylim(0, top * 1.05)
    ax.set_xlim(s[0], s[-1])
    ax.set_xlabel("spin speed (rpm)")
    ax.set_ylabel("damped natural frequency (Hz)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.95)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def campbell_table(res, max_modes: int = 12) -> str:
    """Plain-text table: per speed, frequencies (Hz) with F/B and damping ratio."""
    lines = ["speed_rpm  modes: frequency_hz whirl(F/B) damping_ratio"]
    for s, ms in zip(res.speeds_rpm, res.modes):
        cells = [f"{m.frequency_hz:8.1f} {m.whirl[0].upper()} {m.damping_ratio:6.4f}" for m in ms[:max_modes]]
        lines.append(f"{s:9.0f}  " + " | ".join(cells))
    lines.append("critical speeds (rpm): " + ", ".join(f"{c:.0f}" for c in res.critical_speeds_rpm))
    return "\n".join(lines)


def plot_sensitivity(freqs, curves, speeds, path: Path, *, title: str) -> None:
    """``|S_ii|`` over frequency, upper and lower bearing, one line per speed, ISO zone limits."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.analysis.closedloop import ISO_14839_ZONES_DB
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
