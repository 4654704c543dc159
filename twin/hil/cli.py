"""``twin hil`` (the twin's side of a HIL run) and ``twin hil-controller`` (the reference controller)."""
from __future__ import annotations

import argparse
import json
import sys

from twin import checks
from twin.errors import InputError


def _priority(text: str) -> int:
    v = checks.nonnegative_int(text)
    if v > 99:
        raise argparse.ArgumentTypeError(f"{text}: a SCHED_FIFO priority is 1..99 (0: do not ask)")
    return v


def _settings(args):
    from twin.hil.port import PortSettings
    return PortSettings(mode=args.mode, answer_budget_s=args.answer_budget_us * 1e-6,
                        lockstep_timeout_s=args.lockstep_timeout_s, vanish_s=args.vanish_s, connect_s=args.connect_s,
                        hold_ticks=args.hold_ticks, trip_ticks=args.trip_ticks, max_misses=args.max_misses,
                        max_late_ticks=args.max_late_ticks)


def _check_bind(url, bind: str | None) -> str:
    """The twin's own UDP address: loopback unless given; a remote controller needs it given."""
    import ipaddress
    if bind is not None:
        try:
            ipaddress.IPv4Address(bind)
        except ValueError:
            raise InputError("--bind", bind, "not an IPv4 address") from None
        return bind
    if url.scheme == "udp" and not url.loopback:
        raise InputError("--controller", str(url), "is not a loopback address: give --bind with the address of "
                                                   "this host's interface that reaches it (the twin binds to the "
                                                   "loopback address unless told otherwise)")
    return "127.0.0.1"


def _cmd_hil(args) -> int:
    from twin.hil.url import parse_url
    from twin.sim.cli import duration_text, load_run_inputs, run_outputs, write_run_results

    url = parse_url(args.controller)
    bind = _check_bind(url, args.bind)
    out_dir = checks.check_output_dir(args.out, "--out")
    scn, rig, stem = load_run_inputs(args)
    stem += ".hil"
    paths = run_outputs(out_dir, stem, scn.log)
    paths["hil"] = out_dir / f"{stem}.json"
    checks.check_new_outputs(paths.values(), "--out", overwrite=args.overwrite)
    if not args.force:
        from twin.analysis.closedloop import require_levitation
        require_levitation(rig, scn)
        from twin.comp.stability import require_notch_stability  # a compensated set's notch
        require_notch_stability(rig, scn)
    settings = _settings(args)
    from twin.hil.native import build
    build()
    made_dir = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    seconds = scn.duration_s if args.seconds is None else min(scn.duration_s, args.seconds)
    max_ticks = int(round(seconds * rig.amplifier.main_cycle_hz))
    print(f"hil {scn.name} ({duration_text(seconds)} s, rig {rig.name}) with the controller at {url}, "
          f"{args.mode} ...", file=sys.stderr)
    from twin.hil.runner import hil_channels, run_hil
    from twin.sim.logio import BlockLogger, open_log
    writer = None
    logger = None
    live = None
    if scn.log != "off":
        writer = open_log(paths["mcap"], scn, rig, overwrite=args.overwrite, extra_channels=hil_channels())
        if args.mode == "lockstep":
            # the view layer's data collected during the run (a thread of Python work beside the tick loop:
            # not in the real-time modes, whose runs build it from the log afterwards)
            from twin.sim.cli import live_view
            live = live_view(writer, scn, rig, max_ticks)
        logger = BlockLogger(writer, tap=live)
    try:
        res = run_hil(scn, rig, url, settings, log_writer=logger, progress=not args.quiet,
                      realtime={"core": args.core, "fifo": args.fifo}, preflight=not args.no_preflight, bind=bind,
                      max_ticks=max_ticks)
    except ConnectionError as exc:
        if live is not None:
            live.close()
        if writer is not None:
            writer.close(complete=False, reason=str(exc))
            for p in paths.values():
                p.unlink(missing_ok=True)
        if made_dir and not any(out_dir.iterdir()):
            out_dir.rmdir()   # nothing was written
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BaseException as exc:
        if live is not None:
            live.close()
        if writer is not None:
            writer.close(complete=False, reason=f"{type(exc).__name__}: {exc}")
            print(f"run interrupted; {paths['mcap']} is kept, marked incomplete", file=sys.stderr)
        raise
    summary = res.run.summary
    if writer is not None:
        for ev_tick, text in _hil_events(res.hil):
            writer.event(ev_tick, "fault", text)
            if live is not None:
                live.event(ev_tick, "fault", text)
        writer.close(complete=res.exit_code == 0, reason=res.message)
        summary["log_path"] = str(paths["mcap"])
    from twin.hil.stats import report
    write_run_results(res.run, scn, paths, out_dir, quiet=args.quiet, report=report(res.hil),
                      title=f"{scn.name} (HIL, {args.mode}): envelopes over speed",
                      texts={"hil": json.dumps(res.hil, indent=1)}, live=live)
    if res.exit_code:
        print(f"error: {res.message}", file=sys.stderr)
    return res.exit_code


def _hil_events(h: dict):
    """Events of the port for the log: the watchdog's first trip and the end of a stopped run."""
    if h.get("first_trip_tick") is not None:
        yield h["first_trip_tick"], (f"HIL watchdog tripped the amplifier after {h['settings']['trip_ticks']} "
                                     "missing answers in a row")
    if h.get("stop_reason"):
        yield h["stop_tick"], f"HIL run stopped: {h['stop_reason']}"


def _cmd_controller(args) -> int:
    from firmware_model.params import registers_from_file
    from twin.hil.controller import serve
    from twin.hil.faults import parse_faults
    from twin.hil.url import parse_url

    url = parse_url(args.listen, "--listen")
    params = args.firmware or args.rtl
    checks.check_input_file(params, "--firmware" if args.firmware else "--rtl")
    regs = registers_from_file(params)
    faults = parse_faults(args.fault)
    if url.scheme == "udp" and not url.loopback and not args.allow_remote:
        raise InputError("--listen", str(url), "is not a loopback address; add --allow-remote to listen on it")
    what = f"{'RTL' if args.rtl else 'firmware'} {params}"
    if args.core is not None or args.fifo:
        from twin.hil.realtime import request_realtime
        what += "; " + "; ".join(request_realtime(args.core, args.fifo).values())
    res = serve(url, regs, rtl=bool(args.rtl), faults=faults, accept_s=args.accept_timeout_s,
                idle_s=args.idle_timeout_s, rearm_after=args.rearm_after,
                ready=lambda: print(f"listening at {url} ({what})", flush=True))
    s = res.stats
    print(f"{res.reason}: {s['samples']:,} samples, {s['answers']:,} answers, {s['reg_frames']:,} register frames; "
          f"discarded {s['malformed']} malformed, {s['bad_crc']} bad CRC, {s['wrong_session']} wrong session, "
          f"{s['wrong_sender']} wrong sender; injected {s['dropped']} drops, {s['delayed']} delays, "
          f"{s['corrupted']} corrupt CRCs, {s['duplicated']} duplicates, {s['old']} old ticks, "
          f"{s['from_other']} from another address" + (f", stopped answering at tick {s['stopped_at']:,}"
                                                       if s["stopped_at"] >= 0 else ""), flush=True)
    return 0 if res.code == 0 else 2


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``twin hil`` and ``twin hil-controller``."""
    p = sub.add_parser("hil", help="run a scenario with the controller outside the process (hardware in the loop)",
                       description="Run a scenario with the controller on the other side of the HIL port "
                                   "(twin/hil/PROTOCOL.md): each 40 kHz tick the 8 ADC codes go out and the 4 duty "
                                   "codes come back. Writes what twin run writes (summary, envelope, with a log "
                                   "also MCAP, blueprint and view layer) plus <name>.hil.json, the port's "
                                   "statistics. Exit 2 if the controller cannot be reached or is lost, or a strict "
                                   "run reaches its miss limit.")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--controller", required=True, metavar="URL",
                   help="where the controller listens: shm://NAME (same host, shared memory) or udp://HOST:PORT")
    p.add_argument("--mode", choices=("lockstep", "soft", "strict"), default="lockstep",
                   help="lockstep: every tick waits for its answer, no wall clock (deterministic); soft: locked "
                        "to the wall clock at 25 us, misses counted; strict: soft, stopped at the miss limit "
                        "(default: lockstep)")
    p.add_argument("--seconds", type=checks.positive_float, help="simulate at most this long (s; default: the whole scenario)")
    p.add_argument("--out", default="logs", help="output folder (default: logs)")
    p.add_argument("--log", choices=("full", "off"), help="override the scenario's logging")
    p.add_argument("--seed", type=checks.seed, help="override the scenario's noise seed (0 .. 2^31-1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs of the same name")
    p.add_argument("--force", action="store_true",
                   help="run even if a controller set cannot levitate the rotor on the linear model")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--max-misses", type=checks.nonnegative_int, default=0,
                   help="strict: stop at deadline miss number N+1 (default: 0, stop at the first)")
    p.add_argument("--answer-budget-us", type=checks.positive_float, default=20.0,
                   help="soft/strict: an answer must arrive this long after its sample was sent (us; default 20)")
    p.add_argument("--hold-ticks", type=checks.nonnegative_int, default=2,
                   help="a missing answer holds the last duty this many ticks, then the duty is zero (default 2)")
    p.add_argument("--trip-ticks", type=checks.positive_int, default=40,
                   help="this many missing answers in a row trip the amplifier (default 40 = 1 ms)")
    p.add_argument("--max-late-ticks", type=checks.nonnegative_int, default=1,
                   help="an answer up to this many ticks old is applied late; older ones are stale (default 1)")
    p.add_argument("--lockstep-timeout-s", type=checks.positive_float, default=0.5,
                   help="lockstep: a tick whose answer has not come after this long counts as missing (s; default 0.5)")
    p.add_argument("--vanish-s", type=checks.positive_float, default=2.0,
                   help="no valid frame for this long: the controller is lost and the run ends, exit 2 (s; default 2)")
    p.add_argument("--connect-s", type=checks.positive_float, default=5.0,
                   help="time-out of the start handshake (s; default 5)")
    p.add_argument("--bind", metavar="ADDR",
                   help="udp: the twin's own IPv4 address (default 127.0.0.1; required for a non-loopback controller)")
    p.add_argument("--core", type=checks.nonnegative_int,
                   help="soft/strict: pin the loop to this core (default: the last allowed core)")
    p.add_argument("--fifo", type=_priority, default=80,
                   help="soft/strict: ask for SCHED_FIFO at this priority 1-99 and lock memory (mlockall); "
                        "0: do not ask (default 80; a refusal is reported, not an error)")
    p.add_argument("--no-preflight", action="store_true", help="soft/strict: skip the pre-flight check")
    p.set_defaults(func=_cmd_hil)

    c = sub.add_parser("hil-controller", help="the reference controller for twin hil: the bit-exact firmware or "
                                              "the Verilated RTL behind the HIL protocol",
                       description="Listen at URL, accept one twin whose first register set equals PARAMS's, "
                                   "answer every sample with one main cycle of the controller (compiled; no Python "
                                   "per tick), and exit when the twin stops the run (exit 0) or goes silent or "
                                   "never comes (exit 2). --fault injects faults for tests.")
    c.add_argument("--listen", required=True, metavar="URL", help="shm://NAME or udp://HOST:PORT to listen at")
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--firmware", metavar="PARAMS", help="run the bit-exact fixed-point firmware with this parameter set")
    g.add_argument("--rtl", metavar="PARAMS", help="run the Verilated RTL with this parameter set")
    c.add_argument("--fault", action="append", metavar="KIND@TICK[:TICKS[:ARG]]",
                   help="inject a fault (repeatable): drop, delay (ARG ticks), corrupt (CRC), duplicate, old "
                        "(ARG ticks old), stop (answering for good), sender (from another UDP port)")
    c.add_argument("--rearm-after", type=checks.nonnegative_int, default=0,
                   help="after a watchdog trip, request a re-arm after this many samples (default 0: never)")
    c.add_argument("--accept-timeout-s", type=checks.nonnegative_float, default=0.0,
                   help="give up if no twin connects within this time (s; default 0: wait for ever)")
    c.add_argument("--idle-timeout-s", type=checks.positive_float, default=60.0,
                   help="end the session when the twin is silent this long (s; default 60)")
    c.add_argument("--core", type=checks.nonnegative_int, help="pin the controller to this core")
    c.add_argument("--fifo", type=_priority, default=0,
                   help="ask for SCHED_FIFO at this priority 1-99 and lock memory, for paced runs (default 0: do not ask)")
    c.add_argument("--allow-remote", action="store_true", help="allow listening on a non-loopback UDP address")
    c.set_defaults(func=_cmd_controller)

    b = sub.add_parser("hil-bench", help="benchmark: lockstep ticks per second over shm and UDP against the "
                                         "in-process loop (prints figures)",
                       description="Run a scenario with logging off in process, then in lockstep with the "
                                   "reference controller in its own process over each transport, and print the "
                                   "ticks per second (median and best of the repeats).")
    b.add_argument("scenario", nargs="?", default=str(_bench_default()),
                   help="scenario file (TOML; default: scenarios/hold_15k.toml)")
    b.add_argument("--seconds", type=checks.positive_float, default=2.0,
                   help="simulated time per run (s; default 2, at most the scenario's duration)")
    b.add_argument("--transports", default="shm,udp", help="comma-separated transports (default: shm,udp)")
    b.add_argument("--repeats", type=checks.positive_int, default=3, help="runs per row (default 3)")
    b.set_defaults(func=_cmd_bench)


def _bench_default():
    from twin.hil.bench import DEFAULT_SCENARIO
    return DEFAULT_SCENARIO


def _cmd_bench(args) -> int:
    from twin.hil.bench import main
    return main(args)
