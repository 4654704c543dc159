"""Run a scenario: compile, step the kernel block by block, log, summarise.

``simulate`` is the Python side of the loop: it allocates everything, calls
the kernel for blocks of ``BLOCK_TICKS`` ticks (0.1 s), hands each block to
the log writer, prints progress and, at the end, builds the summary. The
kernel never sees a Python object.
"""
from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_model.kernel import make_counters, make_state
from firmware_model.regmap import COUNTER_NAMES
from twin import units
from twin.inputs.rig import RigSpec, load_rig
from twin.inputs.scenario import Scenario
from twin.sim import kernel as kn
from twin.sim import state
from twin.sim import model as mdl
from twin.sim import parts

BLOCK_TICKS = 4000            # 0.1 s per kernel call
DEFLECTION_LOCATIONS = ("touchdown_upper", "amb_upper", "amb_lower", "touchdown_lower", "specimen")
PAPER_NODES = (2, 3, 6, 8, 9)
CHANNELS = ("upper_x", "upper_y", "lower_x", "lower_y")


def make_data(m: mdl.SimModel, seed: int) -> state.SimData:
    """Allocate the run state: rotor centred and at rest, coils at zero control current."""
    ss = np.random.SeedSequence(seed).generate_state(2, np.uint64)
    d = state.SimData(
        tick=np.zeros(1, np.int64), cell=np.zeros(1, np.int64), set_idx=np.zeros(1, np.int64),
        sw_pos=np.zeros(1, np.int64), zr=np.zeros(m.n_z), zi=np.zeros(m.n_z), y=np.zeros(mdl.NOUT),
        coil_i=np.zeros(4), cur_filt=np.zeros(4), sen_s=np.zeros((4, 3)), sen_in=np.zeros(4),
        pos_next=np.zeros(4), fw_state=make_state(), fw_counters=make_counters(),
        fw_regs=m.regs[0].copy(), fw_fregs=m.fregs[0].copy(),
        rng=np.array([ss[0]], np.uint64), flags=np.zeros(12, np.int64), stats=np.zeros(state.NSTAT),
        counts=np.zeros(state.NCOUNT, np.int64), sync_acc=np.zeros((len(mdl.SYNC_LOCATIONS), m.nsync), complex),
        sync_n=np.zeros(m.nsync, np.int64), env_acc=np.zeros(state.ENV_COLS), duty=np.zeros(4, np.int64), duty_f=np.zeros(4),
        fw_fstate=np.zeros(make_state().shape[0]),
        adc=np.zeros(8, np.int64), u=np.zeros(mdl.NIN), cycle=np.zeros(12), race_omega=np.zeros(3),
        con_scratch=np.zeros((3, 8)), x_scratch=np.zeros(2 * m.n_xi), harm=np.zeros((2, mdl.N_HARMONICS)),
        runout_m=np.zeros(4), gauss=np.zeros(8),
        bias=np.array([[ib, ib, ib, 0.0, 1.0, 0.0] for ib in m.set_bias_a[0]]),
        trip=np.zeros(1, np.int64), ext_ctrl=np.zeros(3, np.int64))
    parts.harmonics(1.0, 0.0, d.harm)
    parts.runout(m.runout_re, m.runout_im, d.harm, d.sen_in)
    return d


def make_block(m: mdl.SimModel, n: int, *, log_on: bool, shapes_per_block: int,
               meter: bool = False) -> state.BlockOut:
    """Preallocate one block's outputs (with ``meter`` the rotor-loss meter's sample rows too)."""
    nl = n if log_on else 0
    nm = -(-n // state.METER_EVERY) if meter else 0
    nwin = n // m.env_every_ticks + 1
    return state.BlockOut(
        log_adc=np.zeros((nl, 8), np.int64), log_f=np.zeros((nl, state.NLOGF, 4)), log_defl=np.zeros((nl, 10)),
        log_duty=np.zeros((nl, 4), np.int64), log_speed=np.zeros((nl, 3)), log_rloss=np.zeros((nl, 2)),
        env=np.zeros((nwin, state.ENV_COLS)),
        shape_xi=np.zeros((shapes_per_block, m.n_xi)), shape_tick=np.zeros(shapes_per_block, np.int64),
        events=np.zeros((4096, 4)), nevents=np.zeros(1, np.int64), nshape=np.zeros(1, np.int64),
        nenv=np.zeros(1, np.int64), meter=np.zeros((nm, state.METER_COLS)))


@dataclass
class RunResult:
    """What a run produced (arrays SI)."""
    summary: dict
    envelope: np.ndarray        # (nwin, ENV_COLS)
    sync_rpm: np.ndarray        # (nbin,) speed bins of the synchronous response
    sync_amp_m: np.ndarray      # (3, nbin) 1x amplitude at upper sensor, lower sensor, specimen (all: summary)
    events: list
    data: state.SimData
    model: mdl.SimModel


def synchronous_response(m: mdl.SimModel, d: state.SimData):
    """Forward synchronous (1x) response amplitude per 50 rpm speed bin.

    The kernel demodulates the relative deflection ``x + j y`` with ``e^{-j phi}``
    (phi the spin angle) at the locations of :data:`twin.sim.model.SYNC_LOCATIONS`;
    the mean over a bin is the complex amplitude of the forward 1x orbit (the
    quantity :func:`twin.analysis.unbalance_response.unbalance_response` calls ``forward``).

    Returns
    -------
    speed_rpm : ndarray (nbin,)
        Bin centres of the bins the run visited.
    amplitude_m : ndarray (len(SYNC_LOCATIONS), nbin)
        Upper sensor, lower sensor, specimen, upper and lower AMB, upper and lower touchdown bearing (m).
    """
    seen = d.sync_n > 0
    rpm = (np.arange(len(d.sync_n)) + 0.5) * units.rad_s_to_rpm(m.sync_bin_width_rad_s)
    amp = np.abs(d.sync_acc[:, seen]) / d.sync_n[seen]
    return rpm[seen], amp


#: a speed bin's 1x phasor averages y e^{-j phi} over the ticks spent in it; with less than a few
#: revolutions there it is dominated by the non-synchronous response (a 0.3 s ramp to 3,000 rpm
#: spends 5 ms, 0.1 revolution, per 50 rpm bin at 1,000 rpm); the 300 s run-up spends 5 at 650 rpm
MIN_SYNC_REVOLUTIONS = 3.0


def sync_revolutions(m: mdl.SimModel, d: state.SimData) -> np.ndarray:
    """Revolutions of dwell per visited speed bin (the bins of :func:`synchronous_response`)."""
    seen = d.sync_n > 0
    rev_s = (np.arange(len(d.sync_n)) + 0.5) * m.sync_bin_width_rad_s / (2 * np.pi)
    return (d.sync_n * m.dt_s * rev_s)[seen]


def critical_speeds_from_sync(speed_rpm: np.ndarray, amp: np.ndarray, *, min_rpm: float = 300.0,
                              prominence: float = 1.5, min_share: float = 0.05) -> list[float]:
    """Speeds (rpm) where the synchronous response peaks (any of the three signals).

    A peak of the 5-bin moving average counts if it is at least ``prominence``
    times the lowest value between it and the neighbouring higher ground on
    both sides, and at least ``min_share`` of that signal's largest value.
    Nearby peaks of the three signals (within 5 %) are merged.
    """
    out: list[float] = []
    if len(speed_rpm) < 7:
        return out
    kernel = np.ones(5) / 5
    for a in amp:
        sm = np.convolve(a, kernel, mode="same")
        top = sm.max()
        for k in range(3, len(sm) - 3):  # the moving average is biased at both ends
            if speed_rpm[k] > 0.98 * speed_rpm[-1]:
                break  # a response still rising when the run ends is not a peak
            if speed_rpm[k] < min_rpm or not (sm[k] > sm[k - 1] and sm[k] >= sm[k + 1]) or sm[k] < min_share * top:
                continue
            left = sm[:k][::-1]
            right = sm[k + 1:]
            lmin = left[:np.argmax(left > sm[k])].min() if np.any(left > sm[k]) else left.min()
            rmin = right[:np.argmax(right > sm[k])].min() if np.any(right > sm[k]) else right.min()
            if sm[k] >= prominence * max(lmin, rmin):
                out.append(float(speed_rpm[k]))
    out.sort()
    merged: list[float] = []
    for c in out:
        if merged and c < 1.05 * merged[-1]:
            continue
        merged.append(c)
    return merged


def bias_summary(set_bias_a: np.ndarray) -> list:
    """The summary's ``bias_current_a``: the biases in force, ascending; a number per set when both bearings
    have the same bias, an ``[upper, lower]`` pair for every set when a set's bearings differ."""
    pairs = {(float(u), float(lo)) for u, lo in set_bias_a}
    if all(u == lo for u, lo in pairs):
        return sorted({u for u, _ in pairs})
    return [list(p) for p in sorted(pairs)]


def limits_m(rig: RigSpec) -> dict:
    """The summary's ``limits_m``: the radial clearance (m) at every deflection location, from the rig
    (touchdown and specimen gaps, the AMB air gap; NaN where the rig gives none)."""
    gaps = dict(touchdown_upper=rig.touchdown_gaps_m.get("touchdown_upper", math.nan),
                amb_upper=rig.amb.air_gap_m, amb_lower=rig.amb.air_gap_m,
                touchdown_lower=rig.touchdown_gaps_m.get("touchdown_lower", math.nan),
                specimen=rig.touchdown_gaps_m.get("specimen", math.nan))
    return {f"node{n}_{loc}": float(gaps[loc]) for n, loc in zip(PAPER_NODES, DEFLECTION_LOCATIONS)}


def summarise(scn: Scenario, rig: RigSpec, m: mdl.SimModel, d: state.SimData, wall_s: float) -> dict:
    """The run summary (``<name>.summary.json``; SI values, speeds in rpm)."""
    sim_t = d.tick[0] * m.dt_s
    sync_rpm, sync_amp = synchronous_response(m, d)
    dwell_ok = sync_revolutions(m, d) >= MIN_SYNC_REVOLUTIONS
    volt_max = m.duty_max * m.supply_v / m.duty_counts_per_cycle
    defl = {f"node{n}_{loc}": float(d.stats[state.S_DEFL + i]) for i, (n, loc) in
            enumerate(zip(PAPER_NODES, DEFLECTION_LOCATIONS))}
    limits = limits_m(rig)
    return {
        "scenario": scn.name,
        "controller": "float64 reference" if m.float_ctrl else "fixed-point firmware (bit-exact)",
        "rig": rig.name,
        "seed": scn.seed,
        "sim_time_s": sim_t,
        "wall_time_s": wall_s,
        "real_time_factor": sim_t / wall_s if wall_s > 0 else math.inf,
        "max_abs_deflection_m": defl,
        "deflection_note": "radial relative deflection sqrt(x^2 + y^2), rotor minus stator",
        "limits_m": limits,
        "within_limits": bool(all(defl[k] < limits[k] for k in defl)) and not d.counts[state.K_ABORT],
        "max_abs_control_current_a": {c: float(d.stats[state.S_IC + i]) for i, c in enumerate(CHANNELS)},
        "bias_current_a": bias_summary(m.set_bias_a),
        "max_abs_voltage_v": {c: float(d.stats[state.S_U + i]) for i, c in enumerate(CHANNELS)},
        "voltage_use": {c: float(d.stats[state.S_U + i] / volt_max) for i, c in enumerate(CHANNELS)},
        "voltage_limit_ticks": {c: int(d.counts[state.K_ULIM_T + i]) for i, c in enumerate(CHANNELS)},
        "current_limit_ticks": {c: int(d.counts[state.K_ILIM_T + i]) for i, c in enumerate(CHANNELS)},
        "touchdown_contacts": {loc: int(d.counts[state.K_CON_ON + i]) for i, loc in enumerate(mdl.CONTACT_LOCATIONS)},
        "touchdown_contact_ticks": {loc: int(d.counts[state.K_CON_T + i]) for i, loc in enumerate(mdl.CONTACT_LOCATIONS)},
        "amb_max_flux_density_t": [float(d.stats[state.S_B]), float(d.stats[state.S_B + 1])],
        "amb_saturation_ticks": [int(d.counts[state.K_SAT_T]), int(d.counts[state.K_SAT_T + 1])],
        "fixed_point_counters": {n: int(v) for n, v in zip(COUNTER_NAMES, d.fw_counters)},
        "critical_speeds_rpm": critical_speeds_from_sync(sync_rpm[dwell_ok], sync_amp[:3, dwell_ok]),
        "critical_speeds_note": f"peaks of the 1x response over speed bins with at least {MIN_SYNC_REVOLUTIONS:g} "
                                "revolutions of dwell (a bin passed faster holds no synchronous estimate)",
        "synchronous_response_m": {"speeds_rpm": [float(v) for v in sync_rpm],
                                   **{loc: [float(v) for v in a] for loc, a in zip(mdl.SYNC_LOCATIONS, sync_amp)}},
        "events_dropped": int(d.counts[state.K_EV_DROP]),
        "aborted_at_s": (float((d.counts[state.K_ABORT] - 1) * m.dt_s) if d.counts[state.K_ABORT] else None),
    }


def simulate(scn: Scenario, *, rig: RigSpec | None = None, log_writer=None, progress=True,
             max_ticks: int | None = None, block_ticks: int = BLOCK_TICKS, model: mdl.SimModel | None = None,
             data: state.SimData | None = None, float_controller: bool = False,
             rotor_losses: bool = True) -> RunResult:
    """Run a scenario to its end (or ``max_ticks``), returning summary, envelope and events.

    Parameters
    ----------
    scn : Scenario
    rig : RigSpec, optional
        Defaults to the scenario's rig.
    log_writer : callable, optional
        ``log_writer(block_out, first_tick, n, model)`` called after each block.
    progress : bool
        Print progress to stderr.
    max_ticks : int, optional
        Stop after this many ticks (for chunked runs and tests).
    model, data : optional
        Continue an existing run (``data`` is advanced in place).
    float_controller : bool
        Run the float64 reference controller instead of the fixed-point firmware.
    rotor_losses : bool
        For a rig with ``[losses]``: the AMB rotor losses from the run's own pole fluxes
        (:class:`twin.thermal.rotorloss.RotorLossMeter`, from the kernel's samples every
        ``state.METER_EVERY``-th tick, held per tick in the log's ``amb_rotor_loss``, binned over speed
        into the summary's ``amb_rotor_loss_w``; about +0.1 us per tick at 15,000 rpm).
    """
    rig = rig or load_rig(scn.rig_path)
    m = model or mdl.compile_model(rig, scn, float_controller=float_controller)
    d = data if data is not None else make_data(m, scn.seed)
    total = int(round(scn.duration_s / m.dt_s))
    if max_ticks is not None:
        total = min(total, int(d.tick[0]) + max_ticks)
    log_on = log_writer is not None and scn.log == "full"
    meter = None
    if rotor_losses:
        from twin.thermal.rotorloss import RotorLossMeter
        meter = RotorLossMeter.for_rig(rig, m.dt_s, window_ticks=m.env_every_ticks)
    # the rotor losses need the currents, deflections and speed every METER_EVERY-th tick: the kernel
    # writes those sample rows (out.meter), the full-rate rows only when the run is logged
    if meter is not None and meter.decimation != state.METER_EVERY:
        raise ValueError(f"the rotor-loss meter samples every {meter.decimation} ticks, the kernel every "
                         f"{state.METER_EVERY}")
    # the 1x table (twin.sim.onex) demodulates the same sample rows: the kernel writes them on every run
    from twin.sim.onex import OneXMeter, set_names_of
    onex = OneXMeter(m, set_names_of(scn))
    shapes = max(1, int(round(scn.shape_rate_hz * block_ticks * m.dt_s)))
    # two blocks: the kernel (which releases the GIL) fills one while a worker thread hands the other to the
    # rotor-loss meter, the 1x table and the log writer, in block order (on a second core the meter and the
    # 1x table then cost the loop nothing: about 0.15 us of its 0.8 us per tick at 15,000 rpm)
    outs = [make_block(m, block_ticks, log_on=log_on, shapes_per_block=shapes, meter=True) for _ in range(2)]
    # what the writer gets when the scenario does not log at full rate: the block without its tick rows
    writer_views = [out if log_on else out._replace(**{f: getattr(out, f)[:0] for f in (
        "log_adc", "log_f", "log_defl", "log_duty", "log_speed", "log_rloss")}) for out in outs]

    def consume(j: int, first: int, n: int) -> None:
        if meter is not None:
            meter.samples(outs[j].meter, n, outs[j].log_rloss if log_on else None)
        onex.samples(outs[j].meter, first, n)
        if log_writer is not None:
            log_writer(writer_views[j], first, n, m)

    pool = ThreadPoolExecutor(1, thread_name_prefix="twin-writer")
    jobs: list = [None, None]
    env_rows, events = [], []
    t_wall = time.perf_counter()
    last_print = 0.0
    k_block = 0
    try:
        while d.tick[0] < total:
            j = k_block % len(outs)
            k_block += 1
            if jobs[j] is not None:
                jobs[j].result()           # that block has been written: it may be filled again
            out = outs[j]
            first = int(d.tick[0])
            n = min(block_ticks, total - first)
            kn.run_ticks(m, d, n, log_on, out)
            env_rows.append(out.env[:out.nenv[0]].copy())
            for row in out.events[:out.nevents[0]]:
                events.append((int(row[0]), state.EVENT_NAMES[int(row[1])], int(row[2]), float(row[3])))
            stopped = bool(d.counts[state.K_ABORT] or d.counts[state.K_EXT_STOP])
            if stopped:
                n = int(d.tick[0]) - first  # the block ended early
            jobs[j] = pool.submit(consume, j, first, n)
            last_print = _after_block(d, m, stopped, progress, total, t_wall, last_print)
            if last_print is None:
                break
    finally:
        pool.shutdown(wait=True)           # every block handed on before the caller closes its writer
    for job in jobs:
        if job is not None:
            job.result()                   # a writer's error surfaces here
    if progress:
        print(file=sys.stderr)
    wall = time.perf_counter() - t_wall
    env = np.vstack(env_rows) if env_rows else np.zeros((0, state.ENV_COLS))
    sync_rpm, sync_amp = synchronous_response(m, d)
    summary = summarise(scn, rig, m, d, wall)
    summary["amb_rotor_loss_w"] = meter.summary() if meter is not None else None
    summary["synchronous_1x"] = onex.summary()
    return RunResult(summary, env, sync_rpm, sync_amp[:3], events, d, m)


def _after_block(d, m, stopped: bool, progress: bool, total: int, t_wall: float, last_print: float):
    """After a kernel block: say why a run stopped (None: stop), or print the progress line at most once a
    second (returns the time it was last printed)."""
    if stopped:
        if d.counts[state.K_ABORT]:
            print(f"\nrun stopped at {d.tick[0] * m.dt_s:.4f} s: a relative deflection exceeded "
                  f"{m.abort_deflection_m * 1e3:.1f} mm (beyond every clearance of the rig; the contact model "
                  "cannot represent this), or the state was not finite", file=sys.stderr)
        return None  # (an external controller that ended the run: its caller says why)
    now = time.perf_counter()
    if progress and (now - last_print > 1.0 or d.tick[0] >= total):
        last_print = now
        t_s = d.tick[0] * m.dt_s
        w = parts.speed_phase(m, int(d.tick[0]), t_s)[0]
        el = now - t_wall
        frac = (d.tick[0]) / total
        eta = el / max(frac, 1e-9) - el
        print(f"\r  {t_s:8.2f} / {total * m.dt_s:.2f} s  {units.rad_s_to_rpm(w):7.0f} rpm  "
              f"{100 * frac:5.1f} %  RTF {t_s / max(el, 1e-9):6.1f}  ETA {eta:6.1f} s", end="",
              file=sys.stderr, flush=True)
    return last_print


def write_summary(path: Path, summary: dict) -> None:
    """Write the summary JSON atomically (temp file, then rename)."""
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(path)


def record_adc(scenario_path, *, ticks: int) -> tuple[np.ndarray, Path, dict]:
    """Run a scenario and return the ADC codes the firmware saw, for HDL test-bench vectors.

    The run stops after ``ticks`` ticks or before the first controller switch
    (a vector set holds one register set), whichever comes first.

    Returns
    -------
    adc : ndarray (N, 8) int64
    params : Path
        The parameter set in use during those ticks.
    meta : dict
        Provenance for the vector header.
    """
    from twin.inputs.scenario import load_scenario
    scn = load_scenario(scenario_path)
    rig = load_rig(scn.rig_path)
    m = mdl.compile_model(rig, scn)
    n = min(int(ticks), int(round(scn.duration_s / m.dt_s)), int(m.sw_tick[0]))
    d = make_data(m, scn.seed)
    out = make_block(m, n, log_on=True, shapes_per_block=1)
    kn.run_ticks(m, d, n, True, out)
    meta = {"stimulus": "scenario", "scenario": str(scn.source), "seed": scn.seed, "ticks": n,
            "note": "ADC codes recorded from the closed-loop simulation (twin.sim)"}
    return out.log_adc[:n].copy(), scn.controller, meta


def closed_loop_fixed_vs_float(params_path, *, scenario_path=None, seconds: float = 0.5) -> dict:
    """Closed-loop comparison of the fixed-point firmware and its float reference on the twin.

    Runs the smoke scenario (levitation at standstill, then a ramp) with the
    given parameter set as the controller, once with each controller and the
    same noise seed, and compares the full-rate deflections and control
    currents tick by tick.

    Returns
    -------
    dict
        ``max_abs_difference_m`` per deflection location, ``max_abs_difference_a``
        per channel, the peaks of both runs, and the scenario used.
    """
    import dataclasses

    from twin.inputs.scenario import load_scenario
    scn_path = Path(scenario_path) if scenario_path else Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"
    scn = load_scenario(scn_path)
    scn = dataclasses.replace(scn, controller=Path(params_path).resolve(), switches=())
    rig = load_rig(scn.rig_path)
    runs = {}
    for flt in (False, True):
        m = mdl.compile_model(rig, scn, float_controller=flt)
        n = min(int(round(seconds / m.dt_s)), int(round(scn.duration_s / m.dt_s)))
        d = make_data(m, scn.seed)
        out = make_block(m, n, log_on=True, shapes_per_block=1)
        kn.run_ticks(m, d, n, True, out)
        runs[flt] = (out.log_defl[:n].copy(), out.log_f[:n, state.LF_IC].copy())
    (dfx, icx), (dfl, icl) = runs[False], runs[True]
    radial = lambda a: np.hypot(a[:, 0::2], a[:, 1::2])  # noqa: E731
    return {
        "scenario": str(scn_path), "ticks": n,
        "max_abs_difference_m": {f"node{p}_{loc}": float(v) for p, loc, v in
                                 zip(PAPER_NODES, DEFLECTION_LOCATIONS, radial(dfx - dfl).max(axis=0))},
        "max_abs_difference_a": {c: float(v) for c, v in zip(CHANNELS, np.abs(icx - icl).max(axis=0))},
        "peak_deflection_fixed_m": [float(v) for v in radial(dfx).max(axis=0)],
        "peak_deflection_float_m": [float(v) for v in radial(dfl).max(axis=0)],
    }
