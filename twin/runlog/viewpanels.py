"""The view layer's summary panel (Markdown) and its figures over speed (PNG with axes).

Rerun plots against one time line at a time, so quantities over *speed* are
drawn here with matplotlib and logged as images: they need no time-line
switch and keep their axes. Peaks come from the view layer's min/max
envelopes, which hold every extreme of the full-rate log.
"""
from __future__ import annotations

import io

import numpy as np

from twin.runlog.episodes import EPISODE_TEXT, HOLD_S
from twin.runlog.viewdata import LOCATIONS, ViewData

SPEED_BIN_RPM = 100.0


def _peaks(d: ViewData, key: str) -> np.ndarray:
    """Largest |value| per column over the run."""
    return np.max(np.abs(d.env_values[key]), axis=(0, 1))


def summary_markdown(info, d: ViewData, summary: dict | None) -> str:
    """Markdown of the run: scenario, verdict, peaks vs limits, critical speeds, switches, episodes."""
    run = info.metadata.get("twin.run", {})
    ts = d.tick_s
    lines = [f"# {run.get('scenario', 'run')}"]
    about = _scenario_description(info, run.get("scenario", ""))
    if about:
        lines.append(f"*{about}*\n")
    dur = d.end_tick * ts
    lines.append(f"rig **{run.get('rig', '?')}**, seed {run.get('seed', '?')}, {dur:.2f} s simulated"
                 + ("" if info.complete else " — **log incomplete** (the run did not finish cleanly)"))
    defl = _peaks(d, "deflection")
    gaps = d.gaps_m
    over = [LOCATIONS[n][1] for n, p, g in zip(d.node_ids, defl * 1e-6, gaps) if p >= g]
    if summary is not None:
        ok = summary.get("within_limits")
        verdict = "**within all limits**" if ok else "**NOT within the limits**"
        if summary.get("aborted_at_s") is not None:
            verdict += f" — run stopped at {summary['aborted_at_s']:.3f} s"
    else:
        verdict = "**within the clearances**" if not over else "**beyond a clearance**: " + ", ".join(over)
        verdict += " (no summary file: verdict from the deflections only)"
    lines += ["", f"Verdict: {verdict}", "", "| location | peak radial deflection (µm) | clearance (µm) | use |",
              "|---|---:|---:|---:|"]
    for n, p, g in zip(d.node_ids, defl, gaps):
        lines.append(f"| {LOCATIONS[n][1]} | {p:.1f} | {g * 1e6:.0f} | {p / (g * 1e6):.0%} |")
    ic = _peaks(d, "current")
    u = _peaks(d, "voltage")
    ib = ", ".join(f"{b:g}" for b in sorted(set(d.bias_a))) or "?"
    if d.lower_bias_a:
        ib = f"{ib} (upper), {', '.join(f'{b:g}' for b in sorted(set(d.lower_bias_a)))} (lower)"
    lines += ["", "| axis | peak abs I_c (A) | peak abs U (V) |", "|---|---:|---:|"]
    for k, name in enumerate(("upper x", "upper y", "lower x", "lower y")):
        lines.append(f"| {name} | {ic[k]:.3f} | {u[k]:.2f} |")
    lines.append(f"\nI_B: {ib} A")
    crit = (summary or {}).get("critical_speeds_rpm")
    lines.append("\n**Critical speeds** (peaks of the 1x response): "
                 + (", ".join(f"{c:.0f} rpm" for c in crit) if crit else
                    ("none found" if summary is not None else "not known (no summary file)")))
    rl = (summary or {}).get("amb_rotor_loss_w")
    if rl and rl.get("speeds_rpm"):
        lines += ["", f"**AMB rotor loss** (W, from the run's pole fluxes; {rl['speed_bin_rpm']:g} rpm bins, "
                      f"run mean upper {rl['run_mean_upper']:.2f} W, lower {rl['run_mean_lower']:.2f} W)", "",
                  "| speed (rpm) | upper mean | upper max | lower mean | lower max |", "|---:|---:|---:|---:|---:|"]
        step = max(1, len(rl["speeds_rpm"]) // 12)
        for k in range(0, len(rl["speeds_rpm"]), step):
            lines.append(f"| {rl['speeds_rpm'][k]:.0f} | {rl['upper']['mean'][k]:.2f} | {rl['upper']['max'][k]:.2f} | "
                         f"{rl['lower']['mean'][k]:.2f} | {rl['lower']['max'][k]:.2f} |")
    lines += one_x_markdown((summary or {}).get("synchronous_1x"))
    hil = (summary or {}).get("hil")
    if hil:
        lines += ["", hil_markdown(hil)]
    lines.append("\n**Milestones**\n")
    lines += [f"- {m.tick * ts:.3f} s — {m.kind}: {m.text}" for m in d.milestones] or ["- none"]
    lines.append(f"\n**Limit episodes** (gaps under {HOLD_S:g} s merged)\n")
    kinds: dict[str, list] = {}
    for ep in d.episodes:
        kinds.setdefault(ep.kind, []).append(ep)
    for kind, eps in kinds.items():
        total = sum(e.end_tick - e.start_tick for e in eps) * ts
        lines.append(f"- {EPISODE_TEXT[kind][0]}: {len(eps)} episodes, {total:.2f} s in all, first at "
                     f"{eps[0].start_tick * ts:.2f} s")
    if not kinds:
        lines.append("- none")
    return "\n".join(lines) + "\n"


def one_x_markdown(t: dict | None) -> list[str]:
    """The summary's 1x table (:mod:`twin.sim.onex`) as Markdown lines, or [] without one."""
    if not t or not t.get("speed_rpm"):
        return []

    def v(x, scale, digits):
        return "–" if x is None else f"{x * scale:.{digits}f}"

    out = ["", "**1x per AMB** (control current mA, displacement at the AMB µm; amplitude per axis, RMS of x "
               "and y; the figure in the tab *over speed*)", "",
           "| speed (rpm) | window | revolutions | compensation | I upper | I lower | d upper | d lower |",
           "|---:|---|---:|---|---:|---:|---:|---:|"]
    for k in range(len(t["speed_rpm"])):
        lo, hi = t["speed_min_rpm"][k], t["speed_max_rpm"][k]
        speed = f"{t['speed_rpm'][k]:,.0f}" if t["window"][k] == "hold" else f"{lo:,.0f}–{hi:,.0f}"
        comp = t["compensation"][k]
        out.append(f"| {speed} | {t['window'][k]} | {t['revolutions'][k]:,.0f} | "
                   + (f"**{comp}**" if comp != "off" else comp)
                   + f" | {v(t['current_a']['upper'][k], 1e3, 1)} | {v(t['current_a']['lower'][k], 1e3, 1)} | "
                   f"{v(t['displacement_m']['upper'][k], 1e6, 2)} | {v(t['displacement_m']['lower'][k], 1e6, 2)} |")
    return out


def hil_markdown(h: dict) -> str:
    """The ``hil`` section of a HIL run's summary (``twin.hil.stats``) as a small table."""
    rows = [("controller", f"{h['controller']}, {h['mode']}"), ("ticks", f"{h['ticks']:,}"),
            ("answers on time / late / missing", f"{h['on_time']:,} / {h['late']:,} / {h['missing']:,}"),
            ("discarded: stale, duplicate, malformed, bad CRC, wrong session, wrong sender",
             f"{h['stale']}, {h['duplicate']}, {h['malformed']}, {h['bad_crc']}, {h['wrong_session']}, "
             f"{h['wrong_sender']}"),
            ("held / zeroed duties, longest run of misses", f"{h['holds']:,} / {h['zeroed']:,}, {h['longest_miss_run']:,}"),
            ("watchdog trips / re-arms", f"{h['watchdog_trips']} / {h['rearms']}"),
            ("loop delay: own tick / one tick late / older",
             f"{h['loop_delay_ticks']['applied_in_own_tick']:,} / {h['loop_delay_ticks']['applied_one_tick_late']:,}"
             f" / {h['loop_delay_ticks']['older']:,}")]
    al = h["answer_latency_us"]
    if al.get("mean") is not None:
        rows.append(("answer latency (us): mean, p99 <=, max", f"{al['mean']:.2f}, {al['p99_le']:.2f}, {al['max']:.1f}"))
    if h["mode"] != "lockstep":
        rows.append(("deadline misses (per million ticks)",
                     f"{h['deadline_misses']:,} ({h['deadline_miss_per_million']:,.0f})"))
        rows.append(("late starts / overruns", f"{h['late_starts']:,} / {h['overruns']:,}"))
        if h.get("min_headroom_percent") is not None:
            rows.append(("smallest headroom (% of 25 us)", f"{h['min_headroom_percent']:.0f}"))
        pf = h.get("preflight")
        if pf:
            rt = pf["round_trip"]
            rows.append(("pre-flight: load, scheduler", f"{pf['load_1min']:.2f} on {pf['cores']} cores, {pf['scheduler']}"))
            rows.append(("pre-flight: pacing alone, late > 1 us", f"{pf['pacing_late_over_1us']:,} of {pf['pacing_periods']:,}"))
            rows.append(("pre-flight: round trip p50 / p99 (us)", f"{rt['p50_us']:.1f} / {rt['p99_us']:.1f}"))
    if h.get("stop_reason"):
        rows.append(("run stopped", f"tick {h['stop_tick']:,}: {h['stop_reason']}"))
    return "\n".join(["**Hardware in the loop**", "", "| | |", "|---|---:|"] + [f"| {a} | {b} |" for a, b in rows])


def _scenario_description(info, name: str) -> str:
    """``[scenario] description`` of the scenario file attached to the log, or ''."""
    import tomllib

    for key, data in info.attachments.items():
        if name and key.startswith(name) and key.endswith(".toml"):
            try:
                return str(tomllib.loads(data.decode()).get("scenario", {}).get("description", ""))
            except (UnicodeDecodeError, tomllib.TOMLDecodeError):
                return ""
    return ""


def _color(k: int) -> tuple[float, float, float]:
    """The k-th series color of the time plots (``blueprint.PALETTE``), for matplotlib."""
    from twin.runlog.blueprint import PALETTE
    return tuple(c / 255 for c in PALETTE[k % len(PALETTE)])


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _figure(nrows: int, height: float):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, 1, figsize=(9, height), dpi=100, sharex=True, squeeze=False)


def over_speed(d: ViewData, key: str):
    """Peak |value| per ``SPEED_BIN_RPM`` speed bin: ``(bin centres rpm (nb,), peaks (nb, ncol))``."""
    t = d.env_ticks[key]
    v = np.abs(d.env_values[key])
    rpm = np.interp(t, d.speed_ticks, d.speed_rpm)  # (nw, 2, ncol): every sample at its own tick
    b = np.floor(rpm / SPEED_BIN_RPM).astype(np.int64)
    nb = int(b.max()) + 1
    out = np.full((nb, v.shape[-1]), np.nan)
    for j in range(v.shape[-1]):
        np.fmax.at(out[:, j], b[..., j].ravel(), v[..., j].ravel())
    keep = ~np.isnan(out[:, 0])
    return (np.arange(nb)[keep] + 0.5) * SPEED_BIN_RPM, out[keep]


def figure_over_speed(d: ViewData, summary: dict | None) -> bytes:
    """PNG: peak radial deflection (bearings, specimen) and peak |I_c| over speed, critical speeds dashed."""
    fig, axs = _figure(3, 8.2)
    axs = axs[:, 0]
    rpm, defl = over_speed(d, "deflection")
    gaps = d.gaps_m
    for j, n in enumerate(d.node_ids):
        ax = axs[1] if n == 9 else axs[0]
        line, = ax.plot(rpm, defl[:, j], lw=0.9, color=_color(j),
                        label=f"{LOCATIONS[n][1]} (gap {gaps[j] * 1e6:.0f} µm)")
        if gaps[j] * 1e6 < 3 * np.max(defl[:, j]):
            ax.axhline(gaps[j] * 1e6, color=line.get_color(), ls=":", lw=0.9)
    axs[0].set_ylabel("peak radial\ndeflection (µm)")
    axs[1].set_ylabel("specimen peak\ndeflection (µm)")
    rpm_i, ic = over_speed(d, "current")
    for k, name in enumerate(("upper x", "upper y", "lower x", "lower y")):
        axs[2].plot(rpm_i, ic[:, k], lw=0.9, color=_color(k), label=name)
    axs[2].set_ylabel("peak |I_c| (A)")
    for c in (summary or {}).get("critical_speeds_rpm", []):
        for ax in axs:
            ax.axvline(c, color="0.5", lw=0.8, ls="--")
    axs[-1].set_xlabel("spin speed (rpm); dashed: critical speeds (1x response peaks); dotted: gaps")
    for ax in axs:
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="upper left", bbox_to_anchor=(0.0, 1.0), framealpha=0.8)
        ax.margins(x=0.01)
    axs[0].set_title("peaks over speed (from the full-rate extremes, 100 rpm bins)")
    fig.tight_layout()
    return _png(fig)


def figure_one_x(summary: dict | None, other: dict | None = None) -> bytes | None:
    """PNG: the run's 1x control current and displacement per AMB over speed (the summary's ``synchronous_1x``,
    :mod:`twin.sim.onex`), compensated bins filled; with ``other`` (a comparison run's summary) that run's too,
    dashed. None when the summary holds no 1x value."""
    from twin.sim.onex import figure, has_values

    t = (summary or {}).get("synchronous_1x")
    if not has_values(t):
        return None
    o = (other or {}).get("synchronous_1x")
    return _png(figure(t, name=summary.get("scenario", "this run"), other=o,
                       other_name=(other or {}).get("scenario", ""), colors=(_color(0), _color(3))))


def stft_campbell(x: np.ndarray, speed_rad_s: np.ndarray, fs_hz: float, *, fmax_hz: float = 1000.0,
                   nbins: int = 400):
    """Campbell-style magnitude map.

    Returns
    -------
    image : ndarray (nfreq, nbins)
        Peak STFT magnitude (dB) per frequency (row, ascending) and speed bin (column).
    freq_hz : ndarray (nfreq,)
    rpm_edges : ndarray (nbins + 1,)
    """
    # decimate by block averaging to about 4 * fmax
    q = max(1, int(fs_hz // (4 * fmax_hz)))
    n = len(x) // q * q
    xd = x[:n].reshape(-1, q).mean(axis=1)
    sd = speed_rad_s[:n].reshape(-1, q).mean(axis=1)
    fs = fs_hz / q
    nseg = 2048 if len(xd) >= 4096 else max(16, 1 << int(np.log2(max(len(xd) // 2, 16))))
    hop = nseg // 2
    starts = np.arange(0, len(xd) - nseg + 1, hop)
    win = np.hanning(nseg)
    segs = np.stack([xd[s:s + nseg] for s in starts]) if len(starts) else np.zeros((0, nseg))
    mag = np.abs(np.fft.rfft((segs - segs.mean(axis=1, keepdims=True)) * win, axis=1)) * 2 / win.sum()
    freq = np.fft.rfftfreq(nseg, 1 / fs)
    keep = freq <= fmax_hz
    mag, freq = mag[:, keep], freq[keep]
    rpm = np.array([sd[s:s + nseg].mean() for s in starts]) * 60 / (2 * np.pi)
    lo, hi = (float(rpm.min()), float(rpm.max())) if len(rpm) else (0.0, 1.0)
    hi = hi if hi > lo else lo + 1.0
    edges = np.linspace(lo, hi, nbins + 1)
    col = np.clip(np.searchsorted(edges, rpm, side="right") - 1, 0, nbins - 1)
    img = np.full((len(freq), nbins), np.nan)
    for j in range(len(rpm)):
        img[:, col[j]] = np.fmax(img[:, col[j]], mag[j])
    # fill empty speed bins from the nearest filled one
    filled = np.where(~np.isnan(img[0]))[0] if len(freq) else np.array([], int)
    if len(filled):
        nearest = filled[np.abs(np.arange(nbins)[:, None] - filled[None, :]).argmin(axis=1)]
        img = img[:, nearest]
    db = 20 * np.log10(np.maximum(np.nan_to_num(img, nan=0.0), 1e-12))
    return db, freq, edges


def figure_campbell(d: ViewData, *, fmax_hz: float = 1000.0) -> bytes | None:
    """PNG: Campbell map (STFT magnitude of the upper x sensor, dB) over speed with the 1x and 2x orders."""
    from twin.runlog.viewdata import CAMPBELL_DECIMATION

    x = d.campbell_x
    if len(x) < 4096:
        return None
    fs = 1.0 / (d.tick_s * CAMPBELL_DECIMATION)
    db, freq, edges = stft_campbell(x, d.campbell_speed, fs, fmax_hz=fmax_hz)
    fig, axs = _figure(1, 4.6)
    ax = axs[0, 0]
    top = float(np.max(db))
    im = ax.imshow(db, origin="lower", aspect="auto", cmap="viridis", vmin=top - 60, vmax=top,
                   extent=(edges[0], edges[-1], freq[0], freq[-1]))
    rpm = np.linspace(edges[0], edges[-1], 50)
    for order, col in ((1, "w"), (2, "orange")):
        ax.plot(rpm, order * rpm / 60, color=col, lw=0.9, ls="--", label=f"{order}x")
    ax.set_ylim(freq[0], freq[-1])
    ax.set_xlabel("spin speed (rpm)")
    ax.set_ylabel("frequency (Hz)")
    ax.set_title("Campbell map: upper x sensor, STFT magnitude (dB re 1 m)")
    ax.legend(loc="upper left", fontsize=8)
    fig.colorbar(im, ax=ax, label="dB")
    fig.tight_layout()
    return _png(fig)

