"""``twin view`` and ``twin replay``: look at run logs in Rerun.

``twin view LOG`` sends the log's view layer (``LOG.view.rrd``, see
``twin/runlog/viewlayer.py``; written by ``twin run``, built here once for
older logs) to a Rerun viewer: the whole run, decimated so that every peak is
kept. ``--from/--to`` adds the full-rate data of a window. ``--web`` serves
the web viewer and prints the address that loads the data. ``twin replay
LOG`` writes the same (view layer, optional window) as a self-contained
Rerun recording (``twin/runlog/replay.py``).

The raw log also opens without this module: ``rerun RUN.mcap RUN.rbl``.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from twin import checks
from twin.errors import InputError
from twin.runlog.reader import check_run_log


def _window(args) -> tuple[float | None, float | None]:
    t0, t1 = args.t_from, args.t_to
    if t0 is not None and t1 is not None and t1 <= t0:
        raise InputError("command line", "--to", f"must be after --from ({t0} s), got {t1} s")
    return t0, t1


def no_display() -> bool:
    """True on Linux without an X11 or Wayland display (``DISPLAY``, ``WAYLAND_DISPLAY`` unset), where the
    native viewer cannot open a window."""
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _require_display(args) -> None:
    """Refuse the native viewer without a display, in one line that suggests ``--web`` (checked after the
    inputs, before any viewer starts)."""
    if not args.web and no_display():
        raise InputError("command line", "--web", "no display for the native viewer (neither DISPLAY nor "
                         "WAYLAND_DISPLAY is set); add --web to serve the web viewer and open it in a browser")


def cmd_view(args) -> int:
    """Open a log's view layer in the Rerun viewer (or the web viewer with ``--web``).

    The whole run is shown from its view layer (built once beside the log);
    ``--from/--to`` adds the full-rate data of that window in its own tab;
    ``--compare OTHER`` draws another run's 1x per AMB beside this run's (tab "over speed").
    A Rerun recording (``.rrd``, e.g. from ``twin replay`` or ``twin thermal``)
    opens as it is.
    """
    path = Path(args.log)
    if path.suffix == ".rrd" and args.compare:
        raise InputError("command line", "--compare", "compares run logs (.mcap); a recording opens as it is")
    if path.name.endswith(".thermal.rrd"):      # a thermal run (twin thermal): its own recording
        return _view_thermal(path, args)
    if path.suffix == ".rrd":                   # a recording (twin replay, a view layer): opened as it is
        return _view_recording(path, args)
    import rerun as rr

    from twin.runlog.viewer import open_view, web_address
    info = check_run_log(path)
    if not info.complete:
        print(f"note: {path} is incomplete (the run did not finish cleanly); showing what was written")
    t0, t1 = _window(args)
    one_x = _comparison_figure(path, args.compare) if args.compare else None
    _require_display(args)
    session = open_view(path, sink="web" if args.web else "spawn", t_from=t0, t_to=t1, grpc_port=args.grpc_port,
                        rebuild=args.rebuild)
    if one_x is not None:
        session.rec.log("/figures/one_x", rr.EncodedImage(contents=one_x, media_type="image/png"), static=True)
        session.params["has_one_x"] = True
        session.show_tab(session.tab_names().index("over speed"))
        session.rec.flush()
    if args.web:
        rr.serve_web_viewer(web_port=args.web_port, open_browser=not args.no_browser, connect_to=session.grpc_uri)
        print(f"web viewer with the data: {web_address(args.web_port, session.grpc_uri)}  (Ctrl-C to stop)",
              flush=True)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    session.rec.disconnect()
    return 0


def _comparison_figure(path: Path, other: str) -> bytes:
    """The 1x figure of the log's run and of the run ``other`` (its summary JSON, or a log with its
    ``<stem>.summary.json`` beside it), checked before any viewer starts."""
    import json

    from twin.runlog.viewlayer import load_summary
    from twin.runlog.viewpanels import figure_one_x

    this = load_summary(path)
    if not (this or {}).get("synchronous_1x"):
        raise InputError(str(path), "--compare", f"no summary with a 1x table beside the log "
                         f"({path.with_name(path.stem + '.summary.json').name}; written by twin run)")
    p = Path(other)
    if p.suffix == ".mcap":
        p = p.with_name(p.stem + ".summary.json")
    checks.check_input_file(p, "--compare")
    try:
        summary = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(str(p), "--compare", f"not a run summary (JSON): {exc}") from None
    if not isinstance(summary, dict) or not summary.get("synchronous_1x"):
        raise InputError(str(p), "--compare", "holds no 1x table (synchronous_1x); run it again with twin run")
    png = figure_one_x(this, summary)
    if png is None:
        raise InputError(str(path), "--compare", "the run's 1x table holds no value (no speed bin with at least "
                         "3 revolutions above 300 rpm)")
    return png


def _view_thermal(path: Path, args) -> int:
    """``twin view NAME.thermal.rrd``: a thermal run's temperatures and losses (:mod:`twin.thermal.view`)."""
    import rerun as rr

    from twin.runlog.viewer import web_address
    from twin.thermal.view import open_thermal
    checks.check_input_file(path, "LOG")
    if args.t_from is not None or args.t_to is not None:
        raise InputError("command line", "--from", "a thermal run has no full-rate data; drop --from/--to")
    _require_display(args)
    rec, uri = open_thermal(path, sink="web" if args.web else "spawn", grpc_port=args.grpc_port)
    if args.web:
        rr.serve_web_viewer(web_port=args.web_port, open_browser=not args.no_browser, connect_to=uri)
        print(f"web viewer with the data: {web_address(args.web_port, uri)}  (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    rec.disconnect()
    return 0


def _view_recording(path: Path, args) -> int:
    """``twin view NAME.rrd``: a Rerun recording (its blueprint included) in the Rerun viewer, through the
    ``rerun`` command: native, or with ``--web`` its web viewer on ``--web-port`` until Ctrl-C."""
    import subprocess

    from twin.runlog import rerun_cli
    checks.check_input_file(path, "LOG")
    if args.t_from is not None or args.t_to is not None:
        raise InputError("command line", "--from", "a recording (.rrd) holds its data already; drop --from/--to")
    _require_display(args)
    if not args.web:
        subprocess.Popen([rerun_cli(), str(path)])
        print(f"opened {path} in the Rerun viewer")
        return 0
    cmd = [rerun_cli(), "--serve-web" if args.no_browser else "--web-viewer", "--web-viewer-port", str(args.web_port)]
    if args.grpc_port is not None:
        cmd += ["--port", str(args.grpc_port)]
    proc = subprocess.Popen(cmd + [str(path)])
    print(f"web viewer with {path}: http://localhost:{args.web_port}  (Ctrl-C to stop)", flush=True)
    try:
        proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
    return 0


def cmd_replay(args) -> int:
    """Write a self-contained Rerun recording (.rrd) of a log: its view layer, plus the full-rate window."""
    from twin.runlog.replay import replay

    path = Path(args.log)
    check_run_log(path)
    t0, t1 = _window(args)
    out = checks.check_output_file(args.rrd if args.rrd else path.with_suffix(".rrd"), "--rrd",
                                   overwrite=args.overwrite)
    replay(path, out, t_from=t0, t_to=t1)
    if args.spawn:
        import subprocess
        from twin.runlog import rerun_cli
        subprocess.Popen([rerun_cli(), str(out)])
    return 0


def register(subparsers) -> None:
    """Add the ``view`` and ``replay`` subcommands to the ``twin`` CLI."""
    p = subparsers.add_parser("view", help="open a run log (.mcap) or a recording (.rrd) in the Rerun viewer",
                              description=cmd_view.__doc__)
    p.add_argument("log", metavar="LOG", help="run log (.mcap), or a Rerun recording (.rrd) from twin replay or "
                   "twin thermal")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead of the native one")
    p.add_argument("--web-port", type=checks.port, default=9090, help="port of the web viewer (default 9090)")
    p.add_argument("--grpc-port", type=checks.port, default=None, help="with --web: port of the data server (default 9876)")
    p.add_argument("--rebuild", action="store_true", help="rebuild the view layer even if it is up to date")
    p.add_argument("--no-browser", action="store_true", help="with --web: do not open a browser")
    p.add_argument("--from", dest="t_from", type=checks.nonnegative_float, default=None, metavar="T",
                   help="start of a full-rate window (s), sent besides the whole run")
    p.add_argument("--to", dest="t_to", type=checks.nonnegative_float, default=None, metavar="T", help="end of the full-rate window (s)")
    p.add_argument("--compare", metavar="OTHER", default=None,
                   help="another run's summary (OTHER.summary.json, or its log OTHER.mcap): its 1x control current "
                        "and displacement per AMB are drawn dashed beside this run's in the 'over speed' tab, "
                        "which opens first (e.g. the same run-up without compensation)")
    p.set_defaults(func=cmd_view)

    p = subparsers.add_parser("replay", help="write a run log's view layer (+ a full-rate window) as a Rerun recording",
                              description=cmd_replay.__doc__)
    p.add_argument("log", metavar="LOG", help="run log (.mcap)")
    p.add_argument("--rrd", metavar="OUT", default=None, help="output recording (default LOG with .rrd)")
    p.add_argument("--from", dest="t_from", type=checks.nonnegative_float, default=None, metavar="T",
                   help="start of the full-rate window (s)")
    p.add_argument("--to", dest="t_to", type=checks.nonnegative_float, default=None, metavar="T", help="end of the full-rate window (s)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    p.add_argument("--spawn", action="store_true", help="open the recording in the Rerun viewer afterwards")
    p.set_defaults(func=cmd_replay)
