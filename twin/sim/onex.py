"""The synchronous (1x) control current and displacement per AMB over speed, for every run.

A run's 1x table: per speed bin (``BIN_RPM`` wide, centred on multiples of it) of each ramp
direction, per whole hold, and per parameter set in use, the amplitude of the once-per-revolution
component of each AMB's control current and of the rotor's displacement at that AMB, with the set's
synchronous compensation (firmware datapath version 3: off, force-free or runout). This is the
table that shows what the compensation does (``twin run`` prints it and writes it into the summary's
``synchronous_1x``; the view layer plots it over speed).

Demodulation (a synchronous detector against the spin angle ``phi`` of the speed profile). From the
rotor-loss meter's sample rows the kernel writes every ``state.METER_EVERY`` = 8 ticks (5 kHz: ten
samples per revolution at 30,000 rpm = 500 Hz, enough for the 1x; the only harmonics that alias onto
1x at 30,000 rpm are the 9th and 11th), a signal ``x_k = A cos(phi_k + alpha) + ...`` gives the
complex 1x amplitude

    X = (2 / N) sum_k x_k e^{-j phi_k} = A e^{j alpha}    (N samples over many revolutions)

per channel. Per bearing the amplitude is the RMS of its two axes' 1x amplitudes,

    A_1x = sqrt((|X_x|^2 + |X_y|^2) / 2),

which is the radius of a circular 1x orbit (``sqrt(|X_x|^2 + |X_y|^2)`` is sqrt(2) times it). Over
a ramp the phasor turns with speed (by up to 180 deg through a critical speed), so each
``FINE_RPM`` sub-bin is demodulated on its own and a bin's value is the dwell-weighted RMS of its
sub-bins' amplitudes (sub-bins with less than ``MIN_REVOLUTIONS`` revolutions are left out: too few
turns to separate the 1x from the rest); a hold is one sub-bin, demodulated over the whole hold.

The displacement is the rotor minus stator at the AMB (the model's truth, without the sensor
chain's runout); the sensors' forward 1x response is the summary's ``synchronous_response_m``.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_model.regmap import R_COMP_EN, R_COMP_MODE
from twin.sim.state import METER_EVERY

BIN_RPM = 1000.0
FINE_RPM = 50.0
MIN_RPM = 300.0
MIN_REVOLUTIONS = 3.0
BEARINGS = ("upper", "lower")
#: window codes: ramps by direction, holds by their speed segment (code >= 0)
RAMP_UP, RAMP_DOWN = -1, -2
_RPM = 30.0 / math.pi


def compensation_names(regs: np.ndarray) -> list[str]:
    """Per register set (rows of ``regs``): ``off``, ``force-free`` or ``runout``."""
    return ["off" if not r[R_COMP_EN] else ("runout" if r[R_COMP_MODE] else "force-free") for r in regs]


def spin_angle(m, ticks: np.ndarray) -> np.ndarray:
    """Spin angle (rad) of the model's speed profile at ``ticks`` (vectorised ``parts.profile_at``)."""
    s = np.clip(np.searchsorted(m.seg_tick0, ticks, side="right") - 1, 0, len(m.seg_tick0) - 1)
    tau = (ticks - m.seg_tick0[s]) * m.dt_s
    return m.seg_phi0[s] + m.seg_omega0[s] * tau + 0.5 * m.seg_alpha[s] * tau * tau


def demodulate(x: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Complex 1x amplitude ``(2 / N) sum x_k e^{-j phi_k}`` per column of ``x`` (N, ncol)."""
    return 2.0 * (np.exp(-1j * phi) @ x) / len(phi)


def bearing_amplitude(X: np.ndarray) -> np.ndarray:
    """``sqrt((|X_x|^2 + |X_y|^2) / 2)`` per bearing of the four channel phasors (..., 4) -> (..., 2)."""
    p = np.abs(X) ** 2
    return np.sqrt(0.5 * (p[..., 0::2] + p[..., 1::2]))


class OneXMeter:
    """Accumulates the 1x phasors of a run from the kernel's sample rows, block by block."""

    def __init__(self, m, set_names: list[str]):
        self.m = m
        self.dt_row = METER_EVERY * m.dt_s
        self.set_names = list(set_names)
        self.comp = compensation_names(m.regs)
        hold = m.seg_alpha == 0.0
        self._seg_window = np.where(hold, np.arange(len(hold)), np.where(m.seg_alpha > 0, RAMP_UP, RAMP_DOWN))
        self._sw_tick, self._sw_set = np.asarray(m.sw_tick), np.asarray(m.sw_set)
        # (window, set, sub-bin) -> [sum of x e^{-j phi} (8,), samples, t0 s, t1 s, sum of rpm, min rpm, max rpm]
        self.acc: dict[tuple[int, int, int], list] = {}

    def samples(self, rows: np.ndarray, first_tick: int, n: int) -> None:
        """Add a block of ``n`` ticks from ``first_tick``: its sample rows (ceil(n / 8), >= 9 columns:
        control currents (A) and AMB displacements (m) upper x, y, lower x, y, spin speed (rad/s))."""
        ns = (n + METER_EVERY - 1) // METER_EVERY
        if ns == 0:
            return
        rows = rows[:ns]
        ticks = first_tick + METER_EVERY * np.arange(ns, dtype=np.int64)
        rpm = rows[:, 8] * _RPM
        if rpm.min() < MIN_RPM:
            keep = rpm >= MIN_RPM
            if not keep.any():
                return
            ticks, rpm, rows = ticks[keep], rpm[keep], rows[keep]
        m = self.m
        seg = np.maximum(np.searchsorted(m.seg_tick0, ticks, side="right") - 1, 0)
        tau = (ticks - m.seg_tick0[seg]) * m.dt_s
        phi = m.seg_phi0[seg] + (m.seg_omega0[seg] + 0.5 * m.seg_alpha[seg] * tau) * tau
        c, s = np.cos(phi), np.sin(phi)
        win = self._seg_window[seg]
        fine = (rpm * (1.0 / FINE_RPM)).astype(np.int64)
        k = np.searchsorted(self._sw_tick, ticks, side="right")            # switches fired by then
        sets = np.where(k > 0, self._sw_set[k - 1], 0)
        code = ((win + 2) * 64 + sets) * (1 << 24) + fine                  # (window, set, sub-bin)
        x = rows[:, :8]
        if code[0] == code[-1] and (code == code[0]).all():              # one group: most blocks
            self._add(win[0], sets[0], fine[0], c @ x - 1j * (s @ x), len(code), ticks[0], ticks[-1], rpm.sum(),
                      rpm.min(), rpm.max())
            return
        for cc in np.unique(code):
            sel = np.nonzero(code == cc)[0]
            xs = x[sel]
            self._add(win[sel[0]], sets[sel[0]], fine[sel[0]], c[sel] @ xs - 1j * (s[sel] @ xs), len(sel),
                      ticks[sel[0]], ticks[sel[-1]], rpm[sel].sum(), rpm[sel].min(), rpm[sel].max())

    def _add(self, win, s, fine, acc, n, tick0, tick1, rpm_sum, rpm_lo, rpm_hi) -> None:
        key = (int(win), int(s), int(fine))
        t0, t1 = tick0 * self.m.dt_s, tick1 * self.m.dt_s
        a = self.acc.get(key)
        if a is None:
            self.acc[key] = [acc, n, t0, t1, rpm_sum, rpm_lo, rpm_hi]
        else:
            a[0] = a[0] + acc
            a[1] += n
            a[2], a[3] = min(a[2], t0), max(a[3], t1)
            a[4] += rpm_sum
            a[5], a[6] = min(a[5], rpm_lo), max(a[6], rpm_hi)

    def summary(self) -> dict:
        """The summary's ``synchronous_1x``: one entry per (window, speed bin, set), in time order."""
        groups: dict[tuple[int, int, int], list] = {}
        for (win, s, fine), a in self.acc.items():
            centre = (fine + 0.5) * FINE_RPM
            coarse = int(math.floor(centre / BIN_RPM + 0.5))
            groups.setdefault((win, coarse, s), []).append((centre, a))
        cols: dict[str, list] = {k: [] for k in ("window", "speed_rpm", "speed_mean_rpm", "speed_min_rpm",
                                                 "speed_max_rpm",
                                                 "t_start_s", "t_end_s", "revolutions", "set", "compensation")}
        amp = {q: {b: [] for b in BEARINGS} for q in ("current_a", "displacement_m")}
        for (win, coarse, s), parts in sorted(groups.items(), key=lambda kv: min(p[1][2] for p in kv[1])):
            w2 = np.zeros(2)
            wi = np.zeros(2)
            weight = 0.0
            revs = 0.0
            for _, (acc, n, _, _, rpm_sum, _, _) in parts:
                r = self.dt_row * rpm_sum / 60.0           # revolutions: sum of rpm / 60 * dt per sample
                revs += r
                if r < MIN_REVOLUTIONS:
                    continue
                X = 2.0 * acc / n
                wi += n * bearing_amplitude(X[:4]) ** 2
                w2 += n * bearing_amplitude(X[4:]) ** 2
                weight += n
            hold = win >= 0
            cols["window"].append("hold" if hold else ("ramp up" if win == RAMP_UP else "ramp down"))
            mean_rpm = sum(p[1][4] for p in parts) / sum(p[1][1] for p in parts)
            cols["speed_rpm"].append(round(float(mean_rpm), 1) if hold else coarse * BIN_RPM)
            cols["speed_mean_rpm"].append(round(float(mean_rpm), 1))
            cols["speed_min_rpm"].append(round(float(min(p[1][5] for p in parts)), 1))
            cols["speed_max_rpm"].append(round(float(max(p[1][6] for p in parts)), 1))
            cols["t_start_s"].append(float(min(p[1][2] for p in parts)))
            cols["t_end_s"].append(float(max(p[1][3] for p in parts) + self.dt_row))
            cols["revolutions"].append(float(revs))
            cols["set"].append(self.set_names[s] if s < len(self.set_names) else str(s))
            cols["compensation"].append(self.comp[s])
            for q, v in (("current_a", wi), ("displacement_m", w2)):
                for b, name in enumerate(BEARINGS):
                    amp[q][name].append(float(math.sqrt(v[b] / weight)) if weight > 0 else None)
        return {
            "definition": "per AMB sqrt((|X_x|^2 + |X_y|^2) / 2), X = (2/N) sum x_k exp(-j phi_k) the 1x amplitude "
                          "of an axis against the spin angle phi (the radius of a circular 1x orbit), from samples "
                          f"every {METER_EVERY} ticks; ramps in {BIN_RPM:g} rpm bins (RMS of {FINE_RPM:g} rpm sub-bins "
                          f"with at least {MIN_REVOLUTIONS:g} revolutions), holds as a whole, split where the "
                          "parameter set changes; displacement: rotor minus stator at the AMB",
            "speed_bin_rpm": BIN_RPM,
            **cols, **amp,
        }


def set_names_of(scn) -> list[str]:
    """Names (file stems) of a scenario's parameter sets in model order (initial set, then each switch)."""
    return [scn.controller.stem] + [sw.controller.stem for sw in scn.switches]


def format_table(t: dict | None) -> list[str]:
    """The 1x table as summary lines (mA, um), or [] without one."""
    if not t or not t.get("speed_rpm"):
        return []

    def v(x, scale, fmt):
        return "   -  " if x is None else format(x * scale, fmt)

    lines = ["  1x per AMB (amplitude per axis, RMS of x and y; control current mA, displacement at the AMB um):",
             "        speed rpm  window     revs  compensation   I_1x upper  lower    d_1x upper  lower"]
    for k in range(len(t["speed_rpm"])):
        lo, hi = t["speed_min_rpm"][k], t["speed_max_rpm"][k]
        speed = f"{t['speed_rpm'][k]:,.0f}" if t["window"][k] == "hold" else f"{lo:,.0f}-{hi:,.0f}"
        lines.append(f"    {speed:>13s}  {t['window'][k]:9s} {t['revolutions'][k]:6.0f}  "
                     f"{t['compensation'][k]:12s}  {v(t['current_a']['upper'][k], 1e3, '9.1f')} "
                     f"{v(t['current_a']['lower'][k], 1e3, '6.1f')}    "
                     f"{v(t['displacement_m']['upper'][k], 1e6, '9.2f')} "
                     f"{v(t['displacement_m']['lower'][k], 1e6, '6.2f')}")
    return lines


#: marker of a bin by its compensation: filled (on) or hollow (off)
_MARKERS = {"off": "o", "force-free": "o", "runout": "s"}


def _series(t: dict, quantity: str, bearing: str):
    """``[(window kind, speeds, values, compensations)]``: one series per window kind, bins without a value left
    out (holds: points; ramps: lines in time order)."""
    out = []
    for kind in ("ramp up", "ramp down", "hold"):
        idx = [k for k, w in enumerate(t["window"]) if w == kind and t[quantity][bearing][k] is not None]
        if idx:
            out.append((kind, np.array([t["speed_mean_rpm"][k] for k in idx]),
                        np.array([t[quantity][bearing][k] for k in idx]), [t["compensation"][k] for k in idx]))
    return out


def draw(axes, t: dict, *, label: str, colors, compared: bool = False) -> None:
    """Draw the 1x table ``t`` (a summary's ``synchronous_1x``) on two axes: control current (mA) and
    displacement at the AMB (um) over speed (``axes[1]`` None: the current only), one colour per AMB
    (``colors``: upper, lower). Bins with the compensation on have filled markers (squares for runout mode),
    off hollow; ``compared``: the other run of a comparison, dashed and lighter."""
    for ax, q, scale in ((axes[0], "current_a", 1e3), (axes[1], "displacement_m", 1e6)):
        if ax is None:
            continue
        for b, bearing in enumerate(BEARINGS):
            for kind, rpm, val, comp in _series(t, q, bearing):
                col = colors[b]
                name = f"{bearing} AMB, {label}" + ("" if kind == "ramp up" else f" ({kind})")
                if kind != "hold":
                    ax.plot(rpm, val * scale, ls="--" if compared else "-", lw=0.9, color=col,
                            alpha=0.55 if compared else 1.0, label=name)
                    name = None
                for c in ("off", "force-free", "runout"):
                    sel = np.array([x == c for x in comp])
                    if sel.any():
                        ax.plot(rpm[sel], val[sel] * scale, ls="none", marker=_MARKERS[c],
                                ms=3.5 if compared else 4.5, color=col, alpha=0.55 if compared else 1.0,
                                markerfacecolor="white" if c == "off" else col, label=name)
                        name = None


def compensated_spans(t: dict) -> list[tuple[float, float, str]]:
    """Speed ranges (rpm) of the bins with the compensation on: ``(low, high, mode)``, neighbours merged."""
    spans: list[list] = []
    for k in sorted(range(len(t["speed_rpm"])), key=lambda k: t["speed_min_rpm"][k]):
        c = t["compensation"][k]
        if c == "off":
            continue
        lo, hi = t["speed_min_rpm"][k], t["speed_max_rpm"][k]
        if spans and spans[-1][2] == c and lo <= spans[-1][1] + 1e-6:
            spans[-1][1] = max(spans[-1][1], hi)
        else:
            spans.append([lo, hi, c])
    return [tuple(s) for s in spans]


def shade_compensated(axes, t: dict) -> None:
    """Shade the speeds where the compensation was on, its mode written above ``axes[0]``."""
    for lo, hi, mode in compensated_spans(t):
        for ax in axes:
            ax.axvspan(lo, hi, color="0.85", alpha=0.6, lw=0)
        axes[0].text(0.5 * (lo + hi), 1.005, f"{mode} compensation on", transform=axes[0].get_xaxis_transform(),
                     ha="center", va="bottom", fontsize=7, color="0.3")


def has_values(t: dict | None) -> bool:
    """True if the table holds at least one 1x value."""
    return bool(t) and any(v is not None for v in t["current_a"]["upper"])


def figure(t: dict, *, name: str, other: dict | None = None, other_name: str = "", colors=("C0", "C3")):
    """Matplotlib figure of the run's 1x table (and of ``other``, a comparison run's table, dashed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 1, figsize=(9, 6.4), dpi=100, sharex=True)
    shade_compensated(axs, t)
    if other is not None:
        draw(axs, other, label=other_name or "comparison run", colors=colors, compared=True)
    draw(axs, t, label=name, colors=colors)
    axs[0].set_ylabel("1x control current (mA)")
    axs[1].set_ylabel("1x displacement\nat the AMB (µm)")
    for ax in axs:
        if any(line.get_ydata().size and np.nanmax(line.get_ydata()) > 0 for line in ax.get_lines()):
            ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="best", framealpha=0.8)
        ax.margins(x=0.02)
    axs[-1].set_xlabel("spin speed (rpm); filled markers: compensation on (squares: runout mode), hollow: off; "
                       "shaded: compensated speeds", fontsize=8)
    axs[0].set_title(f"synchronous (1x) amplitude per AMB over speed ({t['speed_bin_rpm']:g} rpm bins, holds whole)",
                     pad=14)
    fig.tight_layout()
    return fig
