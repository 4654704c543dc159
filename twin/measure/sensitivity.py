"""Sensitivity functions measured on the running twin, as on the rig (paper Eq. 7, Fig. 6).

The paper adds artificial noise ``n_i`` to the measured position signal of
AMB channel ``i`` in the closed loop and estimates

    S_ii(jw) = (y_i + n_i) / n_i                         (paper Eq. 7, ISO 14839-3)

where ``y_i + n_i`` is the signal the controller sees. Here the twin does the
same: the excitation goes into the firmware's test-signal register of channel
``i`` (DATAPATH.md step 0, added to the position ADC code, bit-exact), the
nonlinear fixed-point twin runs at a held speed, and

* **noise**: ``S_ii = P_ny / P_nn`` (the H1 estimator, Bendat & Piersol,
  *Random Data*, 4th ed., sec. 9.1) from Welch cross and auto spectra
  (``scipy.signal.csd``/``welch``, Hann window, 50 % overlap) with the
  coherence ``|P_ny|^2 / (P_nn P_yy)``. The spectra are summed over
  1/24-octave bands before the ratios are taken (frequency smoothing, same
  reference sec. 11.5: the random error of ``|H|`` falls with the square root
  of the bins in a band; below ~85 Hz a band is one bin); at a held speed the
  bins under the spin harmonics (unbalance, target runout: lines, not noise)
  are left out. Sensor
  noise, target runout and unbalance responses enter ``y`` uncorrelated with
  ``n`` and lower the coherence, most at low frequency where ``|S_ii|`` is
  small: the paper's "low coherence below 100 Hz".
* **stepped sine** (the paper's "x" points): one sine per frequency on the
  same channel; the same H1 estimate at the sine's bin (the sine lies
  exactly on a bin of the noise grid), coherence almost one.

``analytic_db`` is ``|S_ii|`` of the linear closed loop (``twin.analysis.closedloop``:
the linearised plant with the controller in continuous form) at the same
speed and bias. Rotor at the held speed from the start, centred; the first
``settle_s`` are dropped (the integrators' slow poles).
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from firmware_model import formats as fwf
from twin import units
from twin.errors import InputError
from twin.inputs.scenario import CHANNELS, Scenario, SpeedSegment

NPERSEG = 1 << 14          # Welch segment: 0.41 s at 40 kHz, 2.44 Hz resolution
BANDS_PER_OCTAVE = 24      # output grid: Welch bins summed in 1/24-octave bands (one bin each below ~85 Hz)
COHERENCE_MIN = 0.9        # noise points below this are not trusted (sine points replace them below SINE_FMAX_HZ)
SINE_FMAX_HZ = 100.0       # the paper's sine points: below 100 Hz
N_SINE_MAX = 8             # at most this many sine frequencies per channel
FMIN_HZ, FMAX_HZ = 5.0, 5000.0
NOISE_CUTOFF_HZ = 6000.0   # the injected noise is low-passed here (above the evaluated band)


@dataclass
class ChannelResult:
    """One channel's measured and analytic ``|S_ii|``."""
    measured_db: np.ndarray            # on ``frequency_hz`` (noise, H1)
    coherence: np.ndarray
    analytic_db: np.ndarray
    sine_frequency_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sine_db: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sine_coherence: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sine_analytic_db: np.ndarray = field(default_factory=lambda: np.zeros(0))
    voltage_limit_ticks: int = 0       # linearity check: ticks at the duty limit, current limit
    current_limit_ticks: int = 0
    ticks: int = 0                     # ticks simulated for this channel (all runs)

    def peak_db(self) -> float:
        """Largest trusted measured ``|S_ii|`` (noise points with coherence > 0.9, and sine points)."""
        good = self.measured_db[self.coherence > COHERENCE_MIN]
        return float(max(np.max(good, initial=-np.inf), np.max(self.sine_db, initial=-np.inf)))


@dataclass
class SensitivityMeasurement:
    """``|S_ii|`` measured on the twin at one held speed."""
    speed_rpm: float
    params: str
    bias_current_a: float
    excitation: str
    amplitude_m: float
    frequency_hz: np.ndarray
    channels: dict[str, ChannelResult]

    def to_json(self) -> dict:
        """JSON form (dB, Hz; per channel ``measured_db``, ``coherence``, ``analytic_db``, ``peak_db``)."""
        def lst(a):  # JSON has no NaN: a point not measured (sine-only runs) is null
            return [round(float(v), 5) if np.isfinite(v) else None for v in a]
        chans = {}
        for name, c in self.channels.items():
            chans[name] = {
                "measured_db": lst(c.measured_db), "coherence": lst(c.coherence), "analytic_db": lst(c.analytic_db),
                "peak_db": c.peak_db(), "analytic_peak_db": float(np.max(c.analytic_db, initial=-np.inf)),
                "sine": {"frequency_hz": lst(c.sine_frequency_hz), "measured_db": lst(c.sine_db),
                         "coherence": lst(c.sine_coherence), "analytic_db": lst(c.sine_analytic_db)},
                "voltage_limit_ticks": c.voltage_limit_ticks, "current_limit_ticks": c.current_limit_ticks,
                "ticks": c.ticks,
            }
        return {"speed_rpm": self.speed_rpm, "params": self.params, "bias_current_a": self.bias_current_a,
                "excitation": self.excitation, "amplitude_m": self.amplitude_m,
                "frequency_hz": lst(self.frequency_hz), "channels": chans}


def controller_at_speed(scn: Scenario, speed_rad_s: float) -> Path:
    """The parameter set a scenario has loaded when it reaches ``speed_rad_s`` on its way up.

    The last ``at_speed`` switch at or below that speed, else the scenario's
    first set (switches at a time are not speed-bound and are ignored).
    """
    ctrl = scn.controller
    for sw in scn.switches:
        if sw.at_speed_rad_s is not None and sw.at_speed_rad_s <= speed_rad_s:
            ctrl = sw.controller
    return ctrl


def held_scenario(scn: Scenario, speed_rpm: float, seconds: float, controller: Path | None = None) -> Scenario:
    """``scn`` held at ``speed_rpm`` from t = 0 for ``seconds``, no switches or faults.

    The speed grid is chosen so that the held speed is a speed cell's own
    speed (the compiled model is exact there).
    """
    w = units.rpm_to_rad_s(speed_rpm)
    ctrl = controller if controller is not None else controller_at_speed(scn, w)
    return dataclasses.replace(scn, controller=ctrl, switches=(), faults=(), log="off",
                               segments=(SpeedSegment(0.0, seconds, w, w),),
                               speed_cell_rpm=float(speed_rpm) if speed_rpm > 0 else 1000.0)


def _run(model, seed: int, exc: np.ndarray, ch: int, progress: str | None):
    """Run the model with the test-signal sequence ``exc`` ``(n, 8)``; return ``y + n`` of channel ``ch`` (codes)."""
    from twin.sim import kernel as kn
    from twin.sim import state
    from twin.sim.runner import BLOCK_TICKS, make_block, make_data
    m = model._replace(exc_on=True, exc_codes=np.ascontiguousarray(exc, dtype=np.int64))
    d = make_data(m, seed)
    out = make_block(m, BLOCK_TICKS, log_on=True, shapes_per_block=1)
    n = exc.shape[0]
    y = np.empty(n, np.int64)
    done = 0
    last = 0.0
    while done < n:
        k = min(BLOCK_TICKS, n - done)
        kn.run_ticks(m, d, k, True, out)
        if d.counts[state.K_ABORT]:
            raise RuntimeError("the rotor left every clearance during the sensitivity measurement "
                               "(excitation too large?)")
        y[done:done + k] = out.log_adc[:k, ch]
        done += k
        if progress and (time.perf_counter() - last > 1.0 or done == n):
            last = time.perf_counter()
            print(f"\r  {progress}: {100 * done / n:5.1f} %", end="", file=sys.stderr, flush=True)
    if progress:
        print("\r" + " " * 60 + "\r", end="", file=sys.stderr, flush=True)
    ymeas = np.clip(y + exc[:, ch], fwf.ADC_MIN, fwf.ADC_MAX)  # what the firmware sees (step 0)
    return ymeas, int(d.counts[state.K_ULIM_T + ch]), int(d.counts[state.K_ILIM_T + ch])


def band_index(f: np.ndarray) -> np.ndarray:
    """1/24-octave band of each Welch bin from ``FMIN_HZ`` (-1 outside ``[FMIN_HZ, FMAX_HZ]``)."""
    with np.errstate(divide="ignore"):
        b = np.floor(BANDS_PER_OCTAVE * np.log2(np.maximum(f, 1e-300) / FMIN_HZ)).astype(int)
    b[(f < FMIN_HZ) | (f > FMAX_HZ)] = -1
    return b


def _spectra(n: np.ndarray, y: np.ndarray, fs: float):
    """Welch ``P_nn``, ``P_ny`` (``conj(N) Y``) and ``P_yy`` on the bin grid."""
    f, pnn = signal.welch(n, fs, nperseg=NPERSEG)
    _, pny = signal.csd(n, y, fs, nperseg=NPERSEG)
    _, pyy = signal.welch(y, fs, nperseg=NPERSEG)
    return f, pnn, pny, pyy


def spin_harmonic_mask(f: np.ndarray, speed_rpm: float, fs: float) -> np.ndarray:
    """True for Welch bins clear of the spin harmonics ``k Omega`` (k >= 1).

    Unbalance and target runout put deterministic lines there; they are not
    noise and do not average out of the H1 estimate, so the bins under a
    line's Hann main lobe (+-2 bins) are left out of the bands.
    """
    keep = np.ones(f.size, bool)
    f1 = speed_rpm / 60.0
    if f1 <= 0.0:
        return keep
    width = 2.0 * fs / NPERSEG
    k = np.round(f / f1)
    return ~((k >= 1) & (np.abs(f - k * f1) <= width))


def _banded(f, pnn, pny, pyy, mask=None):
    """Band centres, H1 and coherence from band sums of the spectra (bands that hold a bin)."""
    b = band_index(f)
    keep = b >= 0 if mask is None else (b >= 0) & mask
    bands, inv = np.unique(b[keep], return_inverse=True)
    def tot(x):
        return np.bincount(inv, weights=x[keep].real, minlength=bands.size) + (
            1j * np.bincount(inv, weights=x[keep].imag, minlength=bands.size) if np.iscomplexobj(x) else 0.0)
    snn, sny, syy = tot(pnn), tot(pny), tot(pyy)
    fc = np.bincount(inv, weights=f[keep]) / np.bincount(inv)
    return fc, sny / snn, np.abs(sny) ** 2 / (snn * syy)


def _h1(n: np.ndarray, y: np.ndarray, fs: float, mask=None):
    """H1 estimate ``P_ny / P_nn`` and coherence on the banded grid (bins where ``mask``)."""
    return _banded(*_spectra(n, y, fs), mask)


def _h1_at(n: np.ndarray, y: np.ndarray, fs: float, f_hz: float):
    """H1 and coherence at the Welch bin nearest ``f_hz`` (a sine on that bin)."""
    f, pnn, pny, pyy = _spectra(n, y, fs)
    j = int(np.argmin(np.abs(f - f_hz)))
    return pny[j] / pnn[j], float(abs(pny[j]) ** 2 / (pnn[j] * pyy[j]))


def analytic_sensitivity_db(cl, freqs_hz: np.ndarray) -> np.ndarray:
    """``|S_ii|`` (dB, ``(4, nf)``) of the linear closed loop, through one eigen-decomposition.

    ``C (jw - A)^-1 B`` as ``(C V) diag(1/(jw - lambda)) (V^-1 B)``: one
    ``O(n^3)`` decomposition instead of a solve per frequency. Checked against
    :func:`twin.analysis.closedloop.sensitivity` (a solve per frequency) at five
    frequencies; if they differ by more than 1e-6 dB (an ill-conditioned
    eigenbasis) that function is used throughout.
    """
    import scipy.linalg as sla

    from twin.analysis.closedloop import sensitivity
    n_in = [cl.input_labels.index(f"n[{i}]") for i in range(4)]
    y_out = [cl.output_labels.index(f"y_meas[{i}]") for i in range(4)]
    A, (sc, _) = sla.matrix_balance(cl.A, permute=False, separate=True)
    B = cl.B[:, n_in] / sc[:, None]
    C = cl.C[y_out] * sc[None, :]
    lam, V = np.linalg.eig(A)
    cv = C @ V
    vb = np.linalg.solve(V, B)
    d = np.diag(cl.D[np.ix_(y_out, n_in)])
    s = 2j * np.pi * np.asarray(freqs_hz, float)
    h = np.einsum("ik,fk,ki->if", cv, 1.0 / (s[:, None] - lam[None, :]), vb) + d[:, None]
    out = 20 * np.log10(np.abs(h))
    probe = np.unique(np.linspace(0, len(s) - 1, 5).astype(int))
    if np.max(np.abs(out[:, probe] - sensitivity(cl, np.asarray(freqs_hz)[probe])), initial=0.0) > 1e-6:
        return sensitivity(cl, freqs_hz)
    return out


def band_limited_noise(rng, n: int, fs: float) -> np.ndarray:
    """Unit-RMS Gaussian noise, low-passed at ``NOISE_CUTOFF_HZ`` (4th-order Butterworth, ``scipy.signal``).

    Power above the evaluated band would only drive the amplifier into its
    voltage limit (a white 2 um noise spends 3/4 of its power above 5 kHz).
    """
    sos = signal.butter(4, NOISE_CUTOFF_HZ, fs=fs, output="sos")
    x = signal.sosfilt(sos, rng.standard_normal(n + 4096))[4096:]
    return x / np.std(x)


def _sine_grid(bins: np.ndarray, freqs: np.ndarray, coherence: np.ndarray, excitation: str,
               measured_db: np.ndarray, analytic_db: np.ndarray) -> np.ndarray:
    """Sine frequencies, each on a Welch bin.

    Noise mode: below 100 Hz where the noise coherence is low, log-spaced, plus the
    peaks of the (noisy) noise estimate and of the linear model in that range (where an
    experimenter would place a sine: on the expected resonance). Sine mode: a log grid.
    """
    if excitation == "sine":
        want = list(np.geomspace(2 * FMIN_HZ, 2000.0, 14))
    else:
        sel = (freqs <= SINE_FMAX_HZ) & (coherence <= COHERENCE_MIN)
        low = freqs[sel]
        if low.size == 0:
            return low
        want = list(np.geomspace(low.min(), low.max(), min(N_SINE_MAX, low.size)))
        want += [low[int(np.nanargmax(measured_db[sel]))], low[int(np.argmax(analytic_db[sel]))]]
    return np.unique(bins[[int(np.argmin(np.abs(bins - w))) for w in want]])


def measure(rig, scn: Scenario, *, speed_rpm: float, channels=CHANNELS, excitation: str = "noise",
            amplitude_m: float = 1.0e-6, seconds: float = 16.0, settle_s: float = 1.0,
            controller: Path | None = None, seed: int | None = None,
            progress: bool = True) -> SensitivityMeasurement:
    """Measure ``|S_ii|`` of ``channels`` on the twin at a held speed.

    Parameters
    ----------
    rig : RigSpec
    scn : Scenario
        Supplies the rig's options (noise, unbalance, seed) and, unless
        ``controller`` is given, the parameter set in force at ``speed_rpm``.
    speed_rpm : float
    channels : sequence of str
        Subset of ``upper_x, upper_y, lower_x, lower_y``.
    excitation : "noise" or "sine"
        Noise (plus sine points below 100 Hz where its coherence is low) or stepped sine only.
    amplitude_m : float
        RMS of the noise, RMS of the sines (m at the sensor; applied as ADC codes). The
        default 1 um (band-limited to 6 kHz) drives the reference rig's amplifier to its
        voltage limit in about 4 % of the ticks (``voltage_limit_ticks``; the D term's
        gain above 1 kHz is ~24 V/um), and keeps the coherence above 0.9 where the
        sensor noise (0.4 um white) is the only competitor.
    seconds : float
        Evaluated record length per channel (noise); each sine point uses a quarter of it.
    settle_s : float
        Dropped start of every run.
    """
    from firmware_model.params import load_params
    from twin.analysis.closedloop import closed_loop, max_real_pole
    from twin.sim import model as mdl

    if excitation not in ("noise", "sine"):
        raise InputError("command line", "--excitation", f"{excitation!r}: expected noise or sine")
    if not 0.0 <= units.rpm_to_rad_s(speed_rpm) <= rig.max_speed_rad_s:
        raise InputError("command line", "--speed-rpm", f"{speed_rpm:g} rpm outside the rig's range "
                                                         f"[0, {units.rad_s_to_rpm(rig.max_speed_rad_s):g}] rpm")
    run_s = settle_s + seconds
    hs = held_scenario(scn, speed_rpm, run_s, controller)
    model = mdl.compile_model(rig, hs)
    fs = 1.0 / model.dt_s
    if seconds * fs < 4 * NPERSEG:
        raise InputError("command line", "--seconds", f"{seconds:g} s is too short: at least "
                                                       f"{4 * NPERSEG / fs:.2f} s (four Welch segments)")
    ps = load_params(hs.controller)
    seed = hs.seed if seed is None else seed
    settle = int(round(settle_s * fs))
    amp_codes = amplitude_m / fwf.POSITION_LSB_M
    rng = np.random.default_rng(seed + 1000)
    cl = closed_loop(rig, ps, speed_rad_s=units.rpm_to_rad_s(speed_rpm))
    if max_real_pole(cl) >= 0.0:
        raise InputError(str(hs.controller), "(parameter set)", f"the linear closed loop is unstable at {speed_rpm:g} rpm "
                                                                f"(pole at {max_real_pole(cl):.3g} 1/s): no sensitivity "
                                                                "to measure")
    bins = np.fft.rfftfreq(NPERSEG, 1.0 / fs)
    mask = spin_harmonic_mask(bins, speed_rpm, fs)
    freqs = _banded(bins, np.ones(bins.size), np.ones(bins.size, complex), np.ones(bins.size), mask)[0]
    analytic = analytic_sensitivity_db(cl, freqs)
    results = {}
    for name in channels:
        ch = CHANNELS.index(name)
        res = ChannelResult(np.full(freqs.size, np.nan), np.zeros(freqs.size), analytic[ch])
        if excitation == "noise":
            n_tot = settle + int(round(seconds * fs))
            exc = np.zeros((n_tot, 8), np.int64)
            exc[:, ch] = np.round(amp_codes * band_limited_noise(rng, n_tot, fs))
            ymeas, ulim, ilim = _run(model, seed, exc, ch, f"{speed_rpm:g} rpm {name} noise" if progress else None)
            _, h, coh = _h1(exc[settle:, ch].astype(float), ymeas[settle:].astype(float), fs, mask)
            res.measured_db = 20 * np.log10(np.abs(h))
            res.coherence = coh
            res.voltage_limit_ticks, res.current_limit_ticks, res.ticks = ulim, ilim, n_tot
        fsine = _sine_grid(bins, freqs, res.coherence, excitation, res.measured_db, res.analytic_db)
        sdb, scoh = [], []
        n_sine = settle + max(4 * NPERSEG, int(round(0.25 * seconds * fs)))
        t = np.arange(n_sine) / fs
        for k, fz in enumerate(fsine):
            exc = np.zeros((n_sine, 8), np.int64)
            exc[:, ch] = np.round(amp_codes * math.sqrt(2.0) * np.sin(2 * np.pi * fz * t))
            ymeas, ulim, ilim = _run(model, seed, exc, ch,
                                     f"{speed_rpm:g} rpm {name} sine {k + 1}/{len(fsine)}" if progress else None)
            h, coh = _h1_at(exc[settle:, ch].astype(float), ymeas[settle:].astype(float), fs, fz)
            sdb.append(20 * np.log10(abs(h)))
            scoh.append(coh)
            res.voltage_limit_ticks += ulim
            res.current_limit_ticks += ilim
            res.ticks += n_sine
        res.sine_frequency_hz = np.asarray(fsine, float)
        res.sine_db = np.asarray(sdb, float)
        res.sine_coherence = np.asarray(scoh, float)
        res.sine_analytic_db = analytic_sensitivity_db(cl, res.sine_frequency_hz)[ch] if fsine.size else np.zeros(0)
        results[name] = res
    return SensitivityMeasurement(float(speed_rpm), str(hs.controller), ps.bias_current_a, excitation,
                                  float(amplitude_m), freqs, results)


def plot(meas: list[SensitivityMeasurement], path: Path, *, title: str) -> None:
    """Figure like the paper's Fig. 6: measured noise line, sine points "x", analytic line; one panel per channel."""
    import matplotlib.pyplot as plt

    fig = figure(meas, title=title)
    fig.savefig(path)
    plt.close(fig)


def figure(meas: list[SensitivityMeasurement], *, title: str):
    """The figure of :func:`plot` (a matplotlib ``Figure``); the title is wrapped to the figure's width."""
    import textwrap

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.analysis.closedloop import ISO_14839_ZONES_DB
    names = list(meas[0].channels)
    width_in = max(6.0, 4.2 * len(names))  # one channel: wide enough for its legend and a two-line title
    fig, axs = plt.subplots(len(meas), len(names), figsize=(width_in, 3.6 * len(meas) + 0.3), dpi=110,
                            sharex=True, sharey=True, squeeze=False)
    for r, mm in enumerate(meas):
        for c, name in enumerate(names):
            ax = axs[r, c]
            ch = mm.channels[name]
            good = ch.coherence > COHERENCE_MIN
            ax.semilogx(mm.frequency_hz, np.where(good, ch.measured_db, np.nan), color="C0", lw=0.9,
                        label=f"twin, noise (coherence > {COHERENCE_MIN:g})")
            ax.semilogx(mm.frequency_hz, np.where(good, np.nan, ch.measured_db), color="C0", lw=0.5, alpha=0.35,
                        label="twin, noise (low coherence)")
            if ch.sine_db.size:
                ax.semilogx(ch.sine_frequency_hz, ch.sine_db, "x", color="k", ms=6, label="twin, sine")
            ax.semilogx(mm.frequency_hz, ch.analytic_db, color="C3", lw=1.2, ls="--", label="linear model")
            ax.axhline(ISO_14839_ZONES_DB[1], color="r", ls=":", lw=0.8)
            ax.set_title(f"{name}, {mm.speed_rpm:,.0f} rpm, I_B = {mm.bias_current_a:g} A", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if r == len(meas) - 1:
                ax.set_xlabel("frequency (Hz)")
            if c == 0:
                ax.set_ylabel("|S_ii| (dB)")
    axs[0, 0].legend(fontsize=7, loc="lower right")
    axs[0, 0].set_ylim(-25, 25)
    # about 13 characters of 9 pt text per inch of figure width
    fig.suptitle("\n".join(textwrap.wrap(title, width=int(11 * width_in))), fontsize=9)
    fig.tight_layout()
    return fig
