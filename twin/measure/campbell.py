"""Measured Campbell diagram from a run-up log (paper Fig. 7B).

The paper's Fig. 7B is a spectrogram of the upper position sensor during the
0 -> 30,000 rpm run-up: amplitude over speed and frequency, colour cut off at
1 um so that the blurry eigenfrequency lines show beside the dominant 1x and
its harmonics, and the model's eigenfrequencies dashed on top.

Here the logged sensor signal (``sensor_position``: the ADC's view of the
relative deflection, noise and target runout included, as on the rig) is cut
into windows of ``window_s`` (Hann, 50 % overlap); each window gives the
single-sided amplitude spectrum ``A(f) = 2 |X(f)| / sum(w)`` (the amplitude of a
sinusoid exactly on a bin) and the mean speed of the window. The model lines
are the closed-loop rotor modes of :func:`twin.analysis.closedloop.closed_loop_campbell`
with the controller set in force at each speed, rig and sets taken from the
log's own attachments.
"""
from __future__ import annotations

import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import units
from twin.errors import InputError

CHANNELS = ("upper_x", "upper_y", "lower_x", "lower_y")


@dataclass
class MeasuredCampbell:
    """Spectrogram of one sensor channel over speed."""
    speed_rpm: np.ndarray        # (nwin,) mean speed of each window
    frequency_hz: np.ndarray     # (nf,)
    amplitude_m: np.ndarray      # (nwin, nf) single-sided amplitude spectrum
    channel: str
    log: str


def _read(log, channel: str):
    from twin.checks import warn
    from twin.runlog.reader import check_run_log, read_log
    path = Path(log)
    info = check_run_log(path, "LOG")
    for need in ("sensor_position", "speed"):
        if need not in info.channels:
            raise InputError(str(path), f"channel {need}", "missing: a full-rate log of `twin run` is needed "
                                                         "(log = \"full\")")
    _, pos = read_log(path, "sensor_position")
    _, spd = read_log(path, "speed")
    # a truncated log (a crashed copy) holds each channel up to its own last complete chunk:
    # keep the ticks both channels have
    n = min(len(pos), len(spd))
    if n == 0:
        raise InputError(str(path), "LOG", f"truncated: the file ({path.stat().st_size:,} bytes) ends before the "
                                           "first complete block of sensor_position and speed; nothing to measure")
    if not info.complete or n < max(len(pos), len(spd)):
        warn(str(path), "LOG", f"truncated or not closed by its writer: measuring the first "
                               f"{n * info.tick_ns * 1e-9:.3f} s, in which both channels are complete")
    fields = info.channels["sensor_position"]["fields"]
    col = fields.index(channel) if channel in fields else CHANNELS.index(channel)
    return info, pos[:n, col].astype(float), spd[:n, 0].astype(float)


def measured_campbell(log, *, window_s: float = 0.2, fmax_hz: float = 1000.0,
                      channel: str = "upper_x") -> MeasuredCampbell:
    """Spectrogram of ``channel``'s sensor signal over speed (windows of ``window_s``, 50 % overlap)."""
    from scipy import signal

    info, x, w = _read(log, channel)
    fs = 1e9 / info.tick_ns
    nper = int(round(window_s * fs))
    if x.size < nper:
        raise InputError(str(log), "sensor_position", f"{x.size / fs:.3g} s logged; the window of {window_s:g} s "
                                                      "needs at least that much")
    win = signal.get_window("hann", nper)
    step = nper // 2
    starts = np.arange(0, x.size - nper + 1, step)
    f = np.fft.rfftfreq(nper, 1.0 / fs)
    keep = f <= fmax_hz
    amp = np.empty((starts.size, int(keep.sum())))
    spd = np.empty(starts.size)
    for k, s in enumerate(starts):
        seg = x[s:s + nper]
        spec = np.fft.rfft((seg - seg.mean()) * win)
        amp[k] = 2.0 * np.abs(spec[keep]) / win.sum()
        spd[k] = units.rad_s_to_rpm(w[s:s + nper].mean())
    return MeasuredCampbell(spd, f[keep], amp, channel, str(log))


def _attached_schedule(log):
    """Rig and ``schedule(speed_rpm) -> ParameterSet`` from the log's attachments (the files the run used)."""
    from firmware_model.params import load_params
    from twin.inputs.rig import load_rig
    from twin.runlog.reader import log_info
    info = log_info(log)
    att = info.attachments
    scn_name = next((n for n, b in att.items() if n.endswith(".toml") and b"[scenario]" in b), None)
    if scn_name is None:
        raise InputError(str(log), "attachments", "no scenario file attached; the log was not written by `twin run`")
    scn = tomllib.loads(att[scn_name].decode())
    tmp = Path(tempfile.mkdtemp(prefix="twin-campbell-"))
    for n, b in att.items():
        (tmp / Path(n).name).write_bytes(b)
    rig = load_rig(tmp / Path(scn["scenario"]["rig"]).name)
    first = load_params(tmp / Path(scn["scenario"]["controller"]).name)
    steps = sorted((float(s["at_speed_rpm"]), load_params(tmp / Path(s["controller"]).name))
                   for s in scn.get("switch", []) if "at_speed_rpm" in s)

    def schedule(rpm):
        ps = first
        for at, p in steps:
            if rpm >= at:
                ps = p
        return ps
    return rig, schedule


def model_lines(log, meas: MeasuredCampbell, *, n_speeds: int = 40, fmax_hz: float = 1000.0):
    """Closed-loop rotor eigenfrequencies over the log's speed range (``twin.analysis.campbell.CampbellResult``)."""
    from twin.analysis.closedloop import closed_loop_campbell
    rig, schedule = _attached_schedule(log)
    speeds = np.linspace(max(meas.speed_rpm.min(), 0.0), meas.speed_rpm.max(), n_speeds)
    return closed_loop_campbell(rig, schedule, speeds, fmax_hz=fmax_hz)


def plot(meas: MeasuredCampbell, model, path: Path, *, cut_um: float = 1.0) -> None:
    """Fig. 7B: amplitude colour map over speed and frequency (cut off at ``cut_um``), model lines dashed red."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = np.argsort(meas.speed_rpm, kind="stable")
    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=120)
    mesh = ax.pcolormesh(meas.speed_rpm[order], meas.frequency_hz, 1e6 * meas.amplitude_m[order].T,
                         shading="nearest", vmin=0.0, vmax=cut_um, cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=f"amplitude (µm), cut off at {cut_um:g} µm")
    if model is not None:
        for k, (f, wh) in enumerate(zip(model.branches_hz, model.branch_whirl)):
            ax.plot(model.speeds_rpm, f, "--", color="r", lw=1.0, label="closed-loop model" if k == 0 else None)
        ax.legend(loc="upper left", fontsize=8)
    ax.set_xlim(meas.speed_rpm.min(), meas.speed_rpm.max())
    ax.set_ylim(0, meas.frequency_hz.max())
    ax.set_xlabel("speed (rpm)")
    ax.set_ylabel("frequency (Hz)")
    ax.set_title(f"measured Campbell diagram, {meas.channel} sensor ({Path(meas.log).name})")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
