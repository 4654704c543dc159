"""Figures and tables of the linear analysis: Campbell diagram, sensitivity functions with ISO 14839-3 zones."""
from __future__ import annotations

from pathlib import Path

import numpy as np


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
