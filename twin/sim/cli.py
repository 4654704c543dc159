"""``twin run`` and ``twin bench``: run a scenario; measure the kernel's speed."""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from twin import checks, units
from twin.errors import InputError


def plot_envelopes(env: np.ndarray, summary: dict, path: Path, *, title: str, sync_rpm=None, sync_amp=None) -> None:
    """Deflection and control-current envelopes over speed (like the paper's Fig. 7A), and the 1x response, as PNG.

    Air-gap limits are drawn where they fit the data's scale and named in the
    legend otherwise, so that small deflections stay readable.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.sim import onex

    rpm = units.rad_s_to_rpm(env[:, 1])
    n = 4 if sync_rpm is not None and len(sync_rpm) else 3
    one_x = summary.get("synchronous_1x")
    n += onex.has_values(one_x)
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.8 * n + 0.6), dpi=110, sharex=True)
    names = ("node 2 (TDB upper)", "node 3 (AMB upper)", "node 6 (AMB lower)", "node 8 (TDB lower)",
             "node 9 (specimen)")
    lims = list(summary["limits_m"].values())

    def panel(ax, cols, labels, limits, ylabel):
        top = max(float(np.max(env[:, c])) if len(env) else 0.0 for c in cols) * 1e6
        for c, lab, lim in zip(cols, labels, limits):
            line, = ax.plot(rpm, env[:, c] * 1e6, lw=0.8, label=f"{lab}, gap {lim * 1e6:.0f} µm")
            if lim * 1e6 < 3 * max(top, 1e-3):
                ax.axhline(lim * 1e6, color=line.get_color(), ls=":", lw=0.9)
        ax.set_ylim(0, max(1.2 * top, 1e-3) if top < min(limits) * 1e6 / 3 else 1.1 * max(limits) * 1e6)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7, ncol=2, loc="upper right")

    panel(axs[0], range(2, 6), names[:4], lims[:4], "max radial deflection (µm)")
    panel(axs[1], [6], names[4:], lims[4:], "specimen deflection (µm)")
    for i, ch in enumerate(("upper x", "upper y", "lower x", "lower y")):
        axs[2].plot(rpm, env[:, 7 + i], lw=0.8, label=f"|I_c| {ch}")
    for ib in sorted({v for b in summary["bias_current_a"] for v in (b if isinstance(b, list) else [b])}):
        axs[2].axhline(ib, color="k", ls=":", lw=0.8)
    axs[2].set_ylabel("max |I_c| (A); dotted: I_B")
    axs[2].legend(fontsize=7, ncol=4, loc="upper right")
    if sync_rpm is not None and len(sync_rpm):
        for a, lab in zip(sync_amp, ("upper sensor", "lower sensor", "specimen")):
            axs[3].plot(sync_rpm, a * 1e6, lw=0.9, label=lab)
        axs[3].set_ylabel("1x forward response (µm)")
        axs[3].legend(fontsize=7, loc="upper right")
    if onex.has_values(one_x):
        # the summary's 1x table: per AMB, compensated bins filled and shaded (twin.sim.onex)
        onex.shade_compensated([axs[-1]], one_x)
        onex.draw([axs[-1], None], one_x, label="1x", colors=("C0", "C3"))
        axs[-1].set_yscale("log")
        axs[-1].set_ylabel("1x control current\nper AMB (mA)")
        axs[-1].legend(fontsize=7, ncol=2, loc="upper right")
    for c in summary.get("critical_speeds_rpm", []):
        for ax in axs:
            ax.axvline(c, color="0.5", lw=0.7, ls="--")
        # the value just above the top panel's frame, clear of the curves and the legends
        axs[0].text(c, 1.005, f"{c:,.0f} rpm", transform=axs[0].get_xaxis_transform(), ha="center", va="bottom",
                    fontsize=7, color="0.3")
    axs[-1].set_xlabel("spin speed (rpm); dashed: critical speeds from the 1x response")
    for ax in axs:
        ax.grid(True, alpha=0.3)
    axs[0].set_title(title, pad=14)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _bias_text(b) -> str:
    """One entry of the summary's ``bias_current_a``: a number, or ``upper / lower`` for a dissimilar set."""
    return f"{b[0]:g} / {b[1]:g} (upper / lower)" if isinstance(b, list) else f"{b:g}"


def format_summary(s: dict) -> str:
    """The summary as a short human-readable table."""
    lines = [f"scenario {s['scenario']} on rig {s['rig']}, seed {s['seed']}: "
             f"{s['sim_time_s']:.2f} s simulated in {s['wall_time_s']:.1f} s (real-time factor {s['real_time_factor']:.1f})"]
    lines.append("  max radial deflection (µm) / limit (µm):")
    for k, v in s["max_abs_deflection_m"].items():
        lim = s["limits_m"][k]
        flag = "" if v < lim else "   <-- beyond the gap"
        lines.append(f"    {k:24s} {v * 1e6:8.1f} / {lim * 1e6:6.0f}{flag}")
    lines.append("  max |I_c| (A): " + ", ".join(f"{k} {v:.2f}" for k, v in s["max_abs_control_current_a"].items())
                 + f"   I_B: {', '.join(_bias_text(b) for b in s['bias_current_a'])} A")
    lines.append("  voltage use: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in s["voltage_use"].items()))
    lines.append("  touchdown contacts: " + ", ".join(f"{k} {v}" for k, v in s["touchdown_contacts"].items()))
    lines.append("  critical speeds from the 1x response (rpm): "
                 + (", ".join(f"{c:.0f}" for c in s["critical_speeds_rpm"]) or "none"))
    from twin.sim.onex import format_table
    lines += format_table(s.get("synchronous_1x"))
    lines.append(f"  within all limits: {'yes' if s['within_limits'] else 'NO'}")
    rl = s.get("amb_rotor_loss_w")
    if rl:
        lines.append(f"  AMB rotor loss from the run's pole fluxes (mean): upper {rl['run_mean_upper']:.2f} W, "
                     f"lower {rl['run_mean_lower']:.2f} W")
    if s.get("aborted_at_s") is not None:
        lines.append(f"  RUN STOPPED at {s['aborted_at_s']:.4f} s: deflection beyond every clearance (see stderr)")
    return "\n".join(lines)


#: log size per simulated second (bytes), measured with twin bench (docs/performance.md); "overview"
#: keeps only the 1 kHz view streams, taken as 1/40 of the full log
LOG_BYTES_PER_S = {"full": 6.0e6, "overview": 6.0e6 / 40, "off": 0.0}
#: summary JSON and envelope PNG (bytes, generous)
OTHER_OUTPUT_BYTES = 2e6


def duration_text(seconds: float) -> str:
    """A duration (s) for the screen: a sum of scenario steps without float noise, 0.1 + 0.2 -> "0.3"
    (rounded to the nanosecond, then as short as reads back)."""
    return checks.num(round(float(seconds), 9))


def run_outputs(out_dir: Path, stem: str, log: str) -> dict[str, Path]:
    """Every file ``twin run`` writes into ``out_dir`` (the log and its blueprint only when logging)."""
    exts = [("summary", ".summary.json"), ("png", ".envelope.png")]
    if log != "off":
        exts = [("mcap", ".mcap"), ("rbl", ".rbl"), ("view", ".view.rrd")] + exts
    return {k: out_dir / f"{stem}{ext}" for k, ext in exts}


#: wall time per simulated second on the 2-core development machine (27x real time, docs/performance.md)
WALL_S_PER_SIM_S = 1.0 / 27.0


def _check_run_length(scn, source: str, out_dir: Path, rate: float) -> None:
    """Warn on an implausibly long run and refuse one whose log does not fit, naming the likely cause.

    A scenario step of 300,000 s (milliseconds written as seconds) is allowed by the scenario
    reader but means 83 h simulated, about 3 h of wall time and 1.7 TB of full-rate log: the
    warning (also with ``--log off``) and the disk-space error name the scenario's longest
    step, not only ``--out``.
    """
    from twin.inputs.scenario import PLAUSIBLE_RUN_S
    key, longest = scn.longest_step
    cause = (f"; the longest step is {key} = {checks.num(longest)} s (milliseconds written as seconds?)"
             if key else "")
    if scn.duration_s > PLAUSIBLE_RUN_S:
        checks.warn(str(source), key or "speed",
                    f"the run simulates {checks.num(scn.duration_s)} s ({scn.duration_s / 3600:.3g} h), about "
                    f"{scn.duration_s * WALL_S_PER_SIM_S / 3600:.2g} h of wall time{cause}")
    need = rate * scn.duration_s + OTHER_OUTPUT_BYTES
    try:
        checks.check_free_space(out_dir, need, "--out",
                                what=f"this run ({checks.num(scn.duration_s)} s simulated"
                                     + (f", log '{scn.log}' {rate / 1e6:.3g} MB per simulated s)" if rate
                                        else ", no log)"))
    except InputError as exc:
        if scn.duration_s <= PLAUSIBLE_RUN_S:
            raise
        raise InputError(str(source), key or "speed",
                         f"{checks.num(scn.duration_s)} s simulated need about {checks.bytes_text(need)} of log in "
                         f"--out {out_dir}, more than is free there{cause}; shorten the run or use --log off") from exc


def load_run_inputs(args):
    """``(scenario, rig, output stem)`` of a run command: ``args.scenario`` with its ``--seed`` and ``--log``
    overrides, its rig, and the stem of its output files (``NAME`` or ``NAME.seedS``)."""
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario

    scn = load_scenario(args.scenario)
    if args.seed is not None:
        scn = dataclasses.replace(scn, seed=args.seed)
    if args.log is not None:
        scn = dataclasses.replace(scn, log=args.log)
    stem = f"{scn.name}" if args.seed is None else f"{scn.name}.seed{scn.seed}"
    return scn, load_rig(scn.rig_path), stem


def _cmd_run(args) -> int:
    out_dir = checks.check_output_dir(args.out, "--out")
    scn, rig, stem = load_run_inputs(args)
    if args.float_controller:
        stem += ".float"
    paths = run_outputs(out_dir, stem, scn.log)
    checks.check_new_outputs(paths.values(), "--out", overwrite=args.overwrite)
    rate = LOG_BYTES_PER_S[scn.log]
    _check_run_length(scn, args.scenario, out_dir, rate)
    # a cold cache: the tick loop's callees and the rotor-loss meter compile on the second core meanwhile
    # (twin.sim.warmup), started before the simulator's modules are imported
    from twin.sim import warmup
    warm = warmup.start(scn.rig_path)
    try:
        return _run_checked(args, scn, rig, out_dir, paths, rate)
    finally:
        warm.close()


def _run_checked(args, scn, rig, out_dir: Path, paths: dict[str, Path], rate: float) -> int:
    """``twin run`` once its inputs and outputs have been checked: the levitation checks, the run, its results."""
    from twin.sim.logio import BlockLogger, open_log
    from twin.sim.runner import simulate

    if not args.force:
        from twin.analysis.closedloop import require_levitation
        require_levitation(rig, scn)
        from twin.comp.stability import require_notch_stability  # a compensated set's notch
        require_notch_stability(rig, scn)
    out_dir.mkdir(parents=True, exist_ok=True)
    log_mb = f", log about {rate * scn.duration_s / 1e6:.3g} MB" if rate else ""
    print(f"compiling {scn.name} ({duration_text(scn.duration_s)} s, rig {rig.name}{log_mb}) ...", file=sys.stderr)
    if scn.log == "off":
        res = simulate(scn, rig=rig, progress=not args.quiet, float_controller=args.float_controller,
                       rotor_losses=not args.no_rotor_losses)
    else:
        writer = open_log(paths["mcap"], scn, rig, overwrite=args.overwrite)
        live = live_view(writer, scn, rig)
        try:
            res = simulate(scn, rig=rig, log_writer=BlockLogger(writer, tap=live), progress=not args.quiet,
                           float_controller=args.float_controller, rotor_losses=not args.no_rotor_losses)
        except BaseException as exc:
            live.close()
            writer.close(complete=False, reason=f"{type(exc).__name__}: {exc}")
            print(f"run interrupted; {paths['mcap']} is kept, marked incomplete", file=sys.stderr)
            raise
        t0 = time.perf_counter()
        writer.close()
        res.summary["log_close_s"] = time.perf_counter() - t0
        res.summary["log_path"] = str(paths["mcap"])
        res.summary["log_bytes"] = paths["mcap"].stat().st_size
    write_run_results(res, scn, paths, out_dir, quiet=args.quiet, title=f"{scn.name}: envelopes over speed",
                      live=None if scn.log == "off" else live)
    return 0


def live_view(writer, scn, rig, ticks: int | None = None):
    """A :class:`twin.runlog.liveview.LiveView` for a run of ``scn`` logged by ``writer``: the view layer's
    data collected while the run goes (``ticks``: the run's planned ticks, default the scenario's)."""
    from twin.runlog.liveview import LiveView
    from twin.sim.runner import limits_m

    planned = int(round(scn.duration_s / (writer.tick_ns * 1e-9))) if ticks is None else int(ticks)
    return LiveView(writer.channels, writer.tick_ns, planned, limits_m(rig))


def write_run_results(res, scn, paths: dict[str, Path], out_dir: Path, *, quiet: bool, title: str,
                      report: str = "", texts: dict[str, str] | None = None, live=None) -> None:
    """Print a run's summary (and ``report``), then write its summary JSON, view layer (when logged),
    envelope PNG and ``texts`` (``{paths key: file contents}``) into ``paths``; print what was written.

    The summary goes to the screen first: a failing write cannot lose the run's result. The view layer
    is written from ``live`` (:func:`live_view`, the data collected during the run) when it matches the
    closed log, else built by reading the log back.
    """
    from twin.sim.runner import write_summary
    print(format_summary(res.summary))
    if report:
        print(report)
    try:
        write_summary(paths["summary"], res.summary)
        for key, text in (texts or {}).items():
            paths[key].write_text(text)
        if scn.log != "off":
            from twin.runlog.liveview import write_live_view_layer
            write_live_view_layer(live, paths["mcap"], paths["view"], summary=res.summary,
                                  progress=(lambda _: None) if quiet else None)
        plot_envelopes(res.envelope, res.summary, paths["png"], title=title, sync_rpm=res.sync_rpm,
                       sync_amp=res.sync_amp_m)
    except OSError as exc:
        raise InputError(str(out_dir), "--out", f"writing the results failed ({exc.strerror}); "
                                                "the summary is printed above") from None
    print("wrote " + ", ".join(str(p) for p in paths.values()))


def _spread_text(rtf: list[float]) -> str:
    """Median, range and spread ((max - min) / median) of repeated real-time factors."""
    med = float(np.median(rtf))
    return (f"median {med:.1f} (min {min(rtf):.1f}, max {max(rtf):.1f}, spread {100 * (max(rtf) - min(rtf)) / med:.0f} %"
            f", {len(rtf)} runs)")


def bench_pass(scn, rig, m, ticks: int, *, rotor_losses: bool, log_dir: Path | None = None, seed: int | None = None):
    """One measured run of ``ticks`` ticks as ``twin run`` makes it (``simulate``: kernel, rotor-loss
    meter, progress bookkeeping, summary; with ``log_dir`` the full-rate MCAP log too). Returns
    (wall s, simulated s, log bytes or 0, CPU s of the whole process)."""
    from twin.sim.logio import BlockLogger, open_log
    from twin.sim.runner import simulate

    scn = dataclasses.replace(scn, log="full" if log_dir else "off", seed=scn.seed if seed is None else seed)
    t0, c0 = time.perf_counter(), time.process_time()
    if log_dir is None:
        res = simulate(scn, rig=rig, model=m, progress=False, max_ticks=ticks, rotor_losses=rotor_losses)
        size = 0
    else:
        path = Path(log_dir) / f"bench{seed or 0}.mcap"
        writer = open_log(path, scn, rig, overwrite=True)
        res = simulate(scn, rig=rig, model=m, log_writer=BlockLogger(writer), progress=False, max_ticks=ticks,
                       rotor_losses=rotor_losses)
        writer.close()
        size = path.stat().st_size
        path.unlink()
    return time.perf_counter() - t0, float(res.data.tick[0] * m.dt_s), size, time.process_time() - c0


def bench_lanes(scn, rig, m, ticks: int, lanes: int, *, rotor_losses: bool = True) -> tuple[float, float]:
    """``lanes`` independent runs (seeds ``seed, seed + 1, ...``) on as many threads in one process
    (the kernel runs without Python's lock). Returns (wall s, simulated s summed over the runs, CPU s)."""
    from concurrent.futures import ThreadPoolExecutor

    t0, c0 = time.perf_counter(), time.process_time()
    with ThreadPoolExecutor(max_workers=lanes) as pool:
        runs = list(pool.map(lambda k: bench_pass(scn, rig, m, ticks, rotor_losses=rotor_losses, seed=scn.seed + k),
                             range(lanes)))
    return time.perf_counter() - t0, sum(r[1] for r in runs), time.process_time() - c0


def _cmd_bench(args) -> int:
    """Benchmark the loop as ``twin run`` runs it (prints figures; it asserts nothing)."""
    import os
    import tempfile

    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    from twin.sim import model as mdl

    scn = load_scenario(args.scenario)
    rig = load_rig(scn.rig_path)
    if args.log_pass:
        checks.check_free_space(tempfile.gettempdir(), LOG_BYTES_PER_S["full"] * args.seconds + OTHER_OUTPUT_BYTES,
                                "--seconds", what=f"the logging pass ({checks.num(args.seconds)} s, full log)")
    t0 = time.perf_counter()
    m = mdl.compile_model(rig, scn)
    print(f"compile (Python, once per run): {time.perf_counter() - t0:.2f} s; modal states {m.n_z}, "
          f"speed cells {m.cell_lam_re.shape[0]}")
    ticks = max(1, int(round(args.seconds / m.dt_s)))
    ticks = min(ticks, int(round(scn.duration_s / m.dt_s)))
    sim = ticks * m.dt_s
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {checks.num(sim)} s of "
          f"{scn.name} per run, {args.repeats} runs of each kind, interleaved")
    t0 = time.perf_counter()
    for losses in (True, False):
        bench_pass(scn, rig, m, min(ticks, 400), rotor_losses=losses)  # warm up (JIT from cache)
    kinds = [("meter on, log off (twin run --log off)", dict(rotor_losses=True)),
             ("meter off, log off (--no-rotor-losses)", dict(rotor_losses=False))]
    tmpdir = None
    if args.log_pass:
        tmpdir = tempfile.TemporaryDirectory(prefix="twin-bench-")
        bench_pass(scn, rig, m, min(ticks, 400), rotor_losses=True, log_dir=Path(tmpdir.name))
        kinds.append(("meter on, full log (twin run)", dict(rotor_losses=True, log_dir=Path(tmpdir.name))))
    print(f"warm-up (compilation or cache load): {time.perf_counter() - t0:.2f} s")
    # a run's setup (the meter's rig tables, the summary; once per twin run) measured on one-tick runs and
    # taken off, so that short measurements give the loop's rate
    setup = {}
    for name, kw in kinds:
        one = [bench_pass(scn, rig, m, 1, **kw) for _ in range(3)]
        setup[name] = (float(np.median([r[0] for r in one])), float(np.median([r[3] for r in one])))
    rtf = {k: [] for k, _ in kinds}
    cpu = {k: [] for k, _ in kinds}
    size = 0
    for _ in range(args.repeats):
        for name, kw in kinds:
            wall, simulated, nbytes, cpu_s = bench_pass(scn, rig, m, ticks, **kw)
            rtf[name].append(simulated / max(wall - setup[name][0], 1e-9))
            cpu[name].append(max(cpu_s - setup[name][1], 0.0) / simulated * m.dt_s * 1e6)
            size = max(size, nbytes)
    print("real-time factor: simulated s per wall s; CPU: the process's CPU time per tick (what a loaded machine "
          "changes least); a run's setup (" + ", ".join(f"{w:.2f}" for w, _ in setup.values())
          + " s) taken off")
    for name, _ in kinds:
        med = float(np.median(rtf[name]))
        print(f"{name}: real-time factor {_spread_text(rtf[name])}; {1e6 / (med / m.dt_s):.2f} us per tick wall, "
              f"{float(np.median(cpu[name])):.2f} us CPU (median)")
    if args.log_pass:
        print(f"  full log: {size / 1e6:.1f} MB = {size / 1e6 / sim:.1f} MB per simulated s")
        tmpdir.cleanup()
    if args.lanes > 1:
        tput, par = [], []
        for _ in range(args.repeats):
            wall, simulated, cpu_s = bench_lanes(scn, rig, m, ticks, args.lanes)
            tput.append(simulated / wall)
            par.append(cpu_s / wall)
        med = float(np.median(tput))
        one = float(np.median(rtf[kinds[0][0]]))
        print(f"{args.lanes} lanes (threads, independent runs, meter on, log off): {_spread_text(tput)} simulated s "
              f"per wall s in all, {med / one:.2f} x one run; CPU s per wall s {float(np.median(par)):.2f} "
              f"(the cores the lanes got)")
    return 0


#: the scenario ``twin bench`` runs when none is given (the repository's scenarios/ folder)
DEFAULT_BENCH_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "runup_0_30k.toml"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``twin run`` and ``twin bench``."""
    p = sub.add_parser("run", help="run a scenario: summary JSON, envelope PNG; with a log also MCAP, "
                       "Rerun blueprint and view layer",
                       description="Validate a scenario (and its rig and controller files), run it at 40 kHz "
                                   "with progress, print the summary and write into --out: <name>.summary.json "
                                   "and <name>.envelope.png, and when the run is logged (log 'full') also "
                                   "<name>.mcap (the log), <name>.rbl (its Rerun blueprint) and "
                                   "<name>.view.rrd (the view layer that twin view opens).")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--out", default="logs", help="output folder (default: logs)")
    p.add_argument("--seed", type=checks.seed, help="override the scenario's noise seed (0 .. 2^31-1)")
    p.add_argument("--log", choices=("full", "off"), help="override the scenario's logging")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs of the same name")
    p.add_argument("--force", action="store_true",
                   help="run even if a controller set cannot levitate the rotor on the linear model")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--no-rotor-losses", action="store_true",
                   help="skip the AMB rotor-loss meter (twin.thermal.rotorloss; it samples the run every 8th "
                        "tick, about 10 %% of a tick at 15,000 rpm)")
    p.add_argument("--float-controller", action="store_true",
                   help="run the float64 reference controller instead of the bit-exact fixed-point firmware")
    p.set_defaults(func=_cmd_run)
    b = sub.add_parser("bench", help="benchmark the loop as twin run runs it (real-time factor with the rotor-loss "
                       "meter on and off, repeated; --lanes N for N runs on threads)")
    b.add_argument("scenario", nargs="?", default=str(DEFAULT_BENCH_SCENARIO),
                   help="scenario file (TOML) whose rig and speed profile are run (default "
                        "scenarios/runup_0_30k.toml)")
    b.add_argument("--seconds", type=checks.positive_float, default=2.0,
                   help="simulated seconds per measured run (> 0, default 2; at most the scenario's length)")
    b.add_argument("--repeats", type=checks.positive_int, default=5,
                   help="measured runs of each kind, interleaved (>= 1, default 5): median, range and spread")
    b.add_argument("--lanes", type=checks.positive_int, default=1,
                   help="also run N independent runs (seeds seed, seed + 1, ...) on N threads in one process and "
                        "report their throughput in simulated seconds per wall second (default 1: not measured)")
    b.add_argument("--no-log-pass", dest="log_pass", action="store_false",
                   help="leave out the pass with the full-rate log")
    b.set_defaults(func=_cmd_bench)
